#include "ops/cli/segmentation_flags.h"

#include <filesystem>

#include "worker/segmentation/image_io.h"

namespace matscan::cli {

std::vector<std::string> StackPaths(Args& args) {
  const bool has_images = args.Has("--images"), has_dir = args.Has("--dir");
  if (has_images && has_dir) throw UsageError("give --images or --dir, not both");
  if (!has_images && !has_dir) throw UsageError("no images: give --images F... or --dir D");
  if (has_images) return args.Values("--images");
  return segmentation::ListImages(args.Require("--dir"));
}

void MakeVizDir(const std::string& dir) {
  std::error_code ec;
  std::filesystem::create_directories(dir, ec);
  if (ec) throw Failure(dir + ": cannot create the directory: " + ec.message());
}

void WriteVizImage(const std::string& dir, const std::string& name, const segmentation::RgbImage& image) {
  segmentation::WriteRgbImage((std::filesystem::path(dir) / name).string(), image);
}

}  // namespace matscan::cli
