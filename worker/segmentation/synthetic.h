#pragma once
// Synthetic image stacks for the tests, the benchmarks and a first run of the
// CLI without a rig: an "object" of flat facets (a Voronoi tiling of an
// ellipse), each with its own albedo and normal, lit in turn by a point light
// circling it (the thesis's light spin), plus camera noise. The true facet of
// every pixel comes with it, so results can be scored.

#include <cstdint>
#include <vector>

#include "worker/segmentation/image.h"

namespace matscan::segmentation {

struct SyntheticStackOptions {
  int width = 481;
  int height = 321;
  // Images in the stack: light azimuths evenly spaced over a turn.
  int images = 6;
  // Facets of the object.
  int facets = 40;
  // Distinct albedos the facets draw from (fewer than facets: several
  // facets share a material, as HAC should find).
  int materials = 6;
  // Light elevation above the camera's horizon, degrees.
  double light_elevation_deg = 30;
  // Ambient term relative to direct light.
  double ambient = 0.08;
  // Gaussian camera noise, grey levels (standard deviation).
  double noise = 2.0;
  uint64_t seed = 1;
};

struct SyntheticStack {
  std::vector<RgbImage> images;
  // Facet id per pixel, 1..facets; 0 = background.
  LabelImage truth;
  // Material index per facet id (truth label - 1).
  std::vector<int> facet_material;
  // The object (truth != 0).
  Mask object;
};

SyntheticStack RenderSyntheticStack(const SyntheticStackOptions& options);

// The synthetic image of the thesis's Fig. 2-2: the top half a grey box on
// white, the bottom half a gradient from white (left) to black (right).
RgbImage Figure22Image(int width, int height);

}  // namespace matscan::segmentation
