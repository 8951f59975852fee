#pragma once
// Reading and writing the images of the segmentation stage. Every failure
// throws ImageIoError whose what() is one line naming the file and the
// problem. OpenCV decodes and encodes, inside image_io.cc only.

#include <stdexcept>
#include <string>
#include <vector>

#include "worker/segmentation/image.h"

namespace matscan::segmentation {

class ImageIoError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// An 8-bit, 3-channel colour image (PNG, JPEG, TIFF, BMP). Refuses a missing
// or unreadable (corrupt) file, grayscale, 16-bit and images with alpha,
// rather than guess what they mean.
RgbImage ReadRgbImage(const std::string& path);

// Every path, in order; all must have the first one's size.
std::vector<RgbImage> ReadImageStack(const std::vector<std::string>& paths);

// The image files of a directory (.png .jpg .jpeg .tif .tiff .bmp, any
// case), sorted by name; throws when there are none.
std::vector<std::string> ListImages(const std::string& dir);

// An object mask: any single-channel 8- or 16-bit image, or an 8-bit colour
// one; nonzero = inside. Must be width x height.
Mask ReadMask(const std::string& path, int width, int height);

// A label image: 16-bit single-channel PNG, one region id per pixel.
LabelImage ReadLabelImage(const std::string& path);

// Writes labels as a 16-bit PNG; throws if a label exceeds 65535. Atomic:
// written beside `path` and renamed over it.
void WriteLabelImage(const std::string& path, const LabelImage& labels);

// Writes an 8-bit RGB PNG, atomically.
void WriteRgbImage(const std::string& path, const RgbImage& image);

}  // namespace matscan::segmentation
