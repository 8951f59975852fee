#pragma once
// The projector's images, PROJECTOR_PATTERN 0 (dark), 1 (white) and 2 + k,
// the k-th image of OpenCV's structured_light GrayCodePattern sequence for
// the projector's resolution, in the order GrayCodePattern::generate gives
// them (the order its getProjPixel decodes). OpenCV stays inside the .cc.

#include <cstdint>
#include <vector>

namespace matscan {

struct ProjectorImages {
  int width = 0, height = 0;
  // images[i]: width x height bytes, row-major, 0 or 255, for pattern i.
  std::vector<std::vector<uint8_t>> images;
  int count() const { return static_cast<int>(images.size()); }
};

// Throws std::invalid_argument for a size OpenCV cannot code (< 2 or > 4096).
ProjectorImages MakeProjectorImages(int width, int height);

}  // namespace matscan
