#pragma once
// PNG files of the simulated rig: rendered frames and their ground truth.
// OpenCV's imgcodecs stays inside image_io.cc.

#include <cstdint>
#include <stdexcept>
#include <string>
#include <vector>

#include "rig_agent/sim/render.h"
#include "worker/image/png.h"

namespace matscan {

class ImageIoError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// An RGB PNG of the frame's pixels, 8 or 16 bits as the frame. zlib level
// 0..9 (1 is fast; noisy images hardly compress further).
std::string EncodePng(const Frame& frame, int compression = 1);

// Decoding is worker/image/png.h's image::DecodePng (one PNG reader in the
// project); the camera's frames come back as image::Image.

// Writes the frame as a PNG (atomically). Throws ImageIoError.
void WriteFramePng(const std::string& path, const Frame& frame, int compression = 3);

// Writes the ground truth of a frame into `dir` (created if missing):
//   material.png  16-bit, material id per pixel (0 = nothing hit)
//   part.png      16-bit, part id per pixel
//   depth.png     16-bit, camera z in tenths of a millimetre (0 = nothing; clipped at 6.5 m)
//   normal.png    8-bit RGB, (n + 1) / 2 of the rig-frame normal, for looking at
//   ground_truth.pb  the GroundTruth message: exact maps, names, rig state
// Throws ImageIoError.
void WriteGroundTruth(const std::string& dir, const GroundTruth& truth);

}  // namespace matscan
