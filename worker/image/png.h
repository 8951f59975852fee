#pragma once
// PNG images as the rig's camera delivers them: RGB (grey expanded), 8 or 16
// bits per channel, kept as 16-bit numbers with their bit depth. OpenCV's
// imgcodecs and libpng stay in png.cc.

#include <cstdint>
#include <stdexcept>
#include <string>
#include <vector>

namespace matscan::image {

class ImageError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct Image {
  int width = 0, height = 0;
  int bit_depth = 8;             // 8 or 16
  int channels = 3;              // in the file: 1 (grey, expanded), 3, or 4 (alpha dropped)
  std::vector<uint16_t> rgb;     // r g b per pixel, row-major

  size_t pixels() const { return static_cast<size_t>(width) * height; }
  double max_value() const { return bit_depth == 16 ? 65535.0 : 255.0; }
  // Channel c of pixel (x, y) as a linear value in [0, 1].
  double Linear(int x, int y, int c) const {
    return rgb[3 * (static_cast<size_t>(y) * width + x) + c] / max_value();
  }
  // Mean of the three channels in [0, 1].
  double Grey(int x, int y) const {
    const uint16_t* p = &rgb[3 * (static_cast<size_t>(y) * width + x)];
    return (p[0] + p[1] + p[2]) / (3.0 * max_value());
  }
};

// The largest image DecodePng accepts, in pixels (8192 x 8192): the size in
// the header is checked before anything is allocated, so a small file from a
// peer cannot make a process allocate gigabytes.
inline constexpr uint64_t kMaxPngPixels = uint64_t{1} << 26;

// Decodes PNG bytes (the 8-byte PNG signature first: no other format is
// handed to OpenCV); `what` names the source in errors (a file, a frame).
// Throws ImageError for anything but a 1-, 3- or 4-channel (alpha dropped)
// 8- or 16-bit PNG of at most kMaxPngPixels.
Image DecodePng(const std::string& bytes, const std::string& what);
Image ReadPng(const std::string& path);
// An RGB PNG, 8 or 16 bits as the image; zlib level 0..9 (clamped). Levels 0
// and 1 use no row filter: noise defeats prediction, and trying every filter
// doubles the time of a noisy camera frame for little gain.
std::string EncodePng(const Image& image, int compression = 3);
// The same for `width` x `height` RGB values at `rgb` (no copy into an Image).
std::string EncodePng(int width, int height, int bit_depth, const uint16_t* rgb, int compression);
// Atomic: written beside `path`, then renamed over it.
void WritePng(const std::string& path, const Image& image, int compression = 3);

}  // namespace matscan::image
