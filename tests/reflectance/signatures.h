#pragma once
// Signatures written out in the tests: colours, lobes, then the diffuse
// lobe's cd and n.

#include <vector>

#include "worker/reflectance/brdf.h"

namespace matscan::testing {

inline Signature MakeSignature(Color specular, Color diffuse, std::vector<LobeParams> lobes, double cd = 1,
                               double nd = 0) {
  BrdfParams p;
  p.specular = specular;
  p.diffuse = diffuse;
  p.lobes = std::move(lobes);
  p.cd = cd;
  p.nd = nd;
  return ToSignature(p);
}

}  // namespace matscan::testing
