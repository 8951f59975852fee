#pragma once
// The fit done the straightforward way, as the thesis describes it (§7.2.1:
// "each such observation counts as one residual block"): every observation an
// AutoDiff residual block over all seventeen parameters, DENSE_QR, a single
// start, the same bounds and exclusions as FitRegion. The benchmark's peer.
// It is held to FitRegion's lobe rule (MinLobeSupport) the same way: a lobe
// with too little support is dropped and the rest solved again, so that both
// fits answer the same problem; the signature as the solver first left it is
// kept beside it.

#include "observations.pb.h"
#include "signature.pb.h"
#include "worker/reflectance/fit.h"

namespace matscan::bench {

struct StraightforwardResult {
  Signature signature;  // canonical, held to the lobe rule
  Signature unpruned;   // canonical, every lobe the first solve ended with
  int pruned_lobes = 0;
  double first_solve_seconds = 0;  // the first solve alone, before the lobe rule
  int iterations = 0;
  bool converged = false;
};

StraightforwardResult FitStraightforward(const RegionObservations& observations,
                                         const FitOptions& options);

}  // namespace matscan::bench
