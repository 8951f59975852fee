#pragma once
// The fit done the straightforward way, as the thesis describes it (§7.2.1:
// "each such observation counts as one residual block"): every observation an
// AutoDiff residual block over all seventeen parameters, DENSE_QR, a single
// start, the same bounds and exclusions as FitRegion. The benchmark's peer.

#include "observations.pb.h"
#include "signature.pb.h"
#include "worker/reflectance/fit.h"

namespace matscan::bench {

struct StraightforwardResult {
  Signature signature;  // canonical
  int iterations = 0;
  bool converged = false;
};

StraightforwardResult FitStraightforward(const RegionObservations& observations,
                                         const FitOptions& options);

}  // namespace matscan::bench
