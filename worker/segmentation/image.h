#pragma once
// Plain image types of the segmentation library. They carry no OpenCV so that
// every header that mentions an image stays cheap to include; the .cc files
// that decode PNGs or filter convert at their edge.

#include <cstddef>
#include <cstdint>
#include <vector>

namespace matscan::segmentation {

// 8-bit RGB, interleaved, row-major, no padding: pixel (x, y) channel c is
// rgb[3 * (y * width + x) + c], c = 0 red, 1 green, 2 blue.
struct RgbImage {
  int width = 0;
  int height = 0;
  std::vector<uint8_t> rgb;

  size_t pixels() const { return static_cast<size_t>(width) * height; }
  const uint8_t* pixel(int x, int y) const { return &rgb[3 * (static_cast<size_t>(y) * width + x)]; }
  uint8_t* pixel(int x, int y) { return &rgb[3 * (static_cast<size_t>(y) * width + x)]; }
};

// One byte per pixel, row-major: nonzero = inside (the object), 0 = outside.
struct Mask {
  int width = 0;
  int height = 0;
  std::vector<uint8_t> inside;
};

// One region id per pixel, row-major. 0 = no region (masked out); regions are
// numbered 1..num_regions.
struct LabelImage {
  int width = 0;
  int height = 0;
  std::vector<uint32_t> labels;

  size_t pixels() const { return static_cast<size_t>(width) * height; }
};

}  // namespace matscan::segmentation
