#include "rig_agent/sim/image_io.h"

#include <cmath>
#include <filesystem>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include "proto/message_io.h"

namespace matscan {
namespace {

std::string Encode(const cv::Mat& m, int compression, const std::string& what) {
  std::vector<uint8_t> bytes;
  const std::vector<int> params = {cv::IMWRITE_PNG_COMPRESSION, std::clamp(compression, 0, 9)};
  try {
    if (!cv::imencode(".png", m, bytes, params)) throw ImageIoError(what + ": PNG encoding failed");
  } catch (const cv::Exception& e) {
    throw ImageIoError(what + ": PNG encoding failed: " + e.what());
  }
  return std::string(bytes.begin(), bytes.end());
}

void WriteBytes(const std::string& path, const std::string& bytes) {
  try {
    WriteStringToFileAtomic(path, bytes);
  } catch (const MessageIoError& e) {
    throw ImageIoError(e.what());
  }
}

}  // namespace

std::string EncodePng(const Frame& frame, int compression) {
  if (frame.width <= 0 || frame.height <= 0 ||
      frame.pixels.size() != static_cast<size_t>(frame.width) * frame.height * 3) {
    throw ImageIoError("frame: pixel buffer does not match its size");
  }
  try {
    return image::EncodePng(frame.width, frame.height, frame.bit_depth, frame.pixels.data(), compression);
  } catch (const image::ImageError& e) {
    throw ImageIoError(std::string("frame: ") + e.what());
  }
}

void WriteFramePng(const std::string& path, const Frame& frame, int compression) {
  WriteBytes(path, EncodePng(frame, compression));
}

void WriteGroundTruth(const std::string& dir, const GroundTruth& gt) {
  std::error_code ec;
  std::filesystem::create_directories(dir, ec);
  if (ec) throw ImageIoError(dir + ": cannot create directory (" + ec.message() + ")");
  const int w = static_cast<int>(gt.width()), h = static_cast<int>(gt.height());
  const size_t n = static_cast<size_t>(w) * h;
  if (static_cast<size_t>(gt.material_id_size()) != n || static_cast<size_t>(gt.part_id_size()) != n ||
      static_cast<size_t>(gt.depth_size()) != n || static_cast<size_t>(gt.normal_size()) != 3 * n) {
    throw ImageIoError(dir + ": ground truth maps do not match the image size");
  }
  cv::Mat material(h, w, CV_16UC1), part(h, w, CV_16UC1), depth(h, w, CV_16UC1), normal(h, w, CV_8UC3);
  for (int y = 0; y < h; ++y) {
    for (int x = 0; x < w; ++x) {
      const size_t i = static_cast<size_t>(y) * w + x;
      material.at<uint16_t>(y, x) = static_cast<uint16_t>(gt.material_id(static_cast<int>(i)));
      part.at<uint16_t>(y, x) = static_cast<uint16_t>(gt.part_id(static_cast<int>(i)));
      depth.at<uint16_t>(y, x) =
          static_cast<uint16_t>(std::clamp(std::lround(gt.depth(static_cast<int>(i)) * 1e4), 0l, 65535l));
      cv::Vec3b c(0, 0, 0);
      if (gt.material_id(static_cast<int>(i)) != 0) {
        for (int k = 0; k < 3; ++k) {
          const double v = gt.normal(static_cast<int>(3 * i + k));
          c[2 - k] = static_cast<uint8_t>(std::clamp(std::lround((v + 1) * 127.5), 0l, 255l));
        }
      }
      normal.at<cv::Vec3b>(y, x) = c;
    }
  }
  const std::string base = (std::filesystem::path(dir) / "").string();
  WriteBytes(base + "material.png", Encode(material, 3, "material.png"));
  WriteBytes(base + "part.png", Encode(part, 3, "part.png"));
  WriteBytes(base + "depth.png", Encode(depth, 3, "depth.png"));
  WriteBytes(base + "normal.png", Encode(normal, 3, "normal.png"));
  try {
    WriteMessage(base + "ground_truth.pb", gt);
  } catch (const MessageIoError& e) {
    throw ImageIoError(e.what());
  }
}

}  // namespace matscan
