#pragma once
// Pieces shared by `matscan segment` and `matscan cluster`.

#include <string>
#include <vector>

#include "ops/cli/cli.h"
#include "worker/segmentation/image.h"

namespace matscan::cli {

// The image paths of --images F... or --dir D (exactly one of them); a
// directory with no images is a Failure naming it.
std::vector<std::string> StackPaths(Args& args);

// Creates a --viz directory (and its parents).
void MakeVizDir(const std::string& dir);

// Writes dir/name as an 8-bit RGB PNG.
void WriteVizImage(const std::string& dir, const std::string& name, const segmentation::RgbImage& image);

}  // namespace matscan::cli
