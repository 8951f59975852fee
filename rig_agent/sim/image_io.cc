#include "rig_agent/sim/image_io.h"

#include <cmath>
#include <filesystem>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <png.h>

#include <csetjmp>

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

void AppendPng(png_structp png, png_bytep data, png_size_t length) {
  static_cast<std::string*>(png_get_io_ptr(png))->append(reinterpret_cast<const char*>(data), length);
}
void FlushPng(png_structp) {}

// libpng directly, for the camera's frames: OpenCV's encoder lets libpng try
// every row filter, which on a noisy frame doubles the time and gains little.
// Plain C between setjmp and any longjmp: no destructors to skip.
bool WritePngRows(const Frame& f, int compression, uint8_t* row, std::string* out) {
  png_structp png = png_create_write_struct(PNG_LIBPNG_VER_STRING, nullptr, nullptr, nullptr);
  if (!png) return false;
  png_infop info = png_create_info_struct(png);
  if (!info || setjmp(png_jmpbuf(png))) {
    png_destroy_write_struct(&png, &info);
    return false;
  }
  png_set_write_fn(png, out, AppendPng, FlushPng);
  const int depth = f.bit_depth > 8 ? 16 : 8;
  png_set_IHDR(png, info, static_cast<png_uint_32>(f.width), static_cast<png_uint_32>(f.height), depth,
               PNG_COLOR_TYPE_RGB, PNG_INTERLACE_NONE, PNG_COMPRESSION_TYPE_DEFAULT, PNG_FILTER_TYPE_DEFAULT);
  // Noise defeats prediction: no row filter at the fast levels.
  png_set_filter(png, 0, compression <= 1 ? PNG_FILTER_NONE : PNG_ALL_FILTERS);
  png_set_compression_level(png, compression);
  png_write_info(png, info);
  const size_t values = static_cast<size_t>(f.width) * 3;
  for (int y = 0; y < f.height; ++y) {
    const uint16_t* p = &f.pixels[static_cast<size_t>(y) * values];
    if (depth == 16) {
      for (size_t i = 0; i < values; ++i) {  // PNG is big-endian
        row[2 * i] = static_cast<uint8_t>(p[i] >> 8);
        row[2 * i + 1] = static_cast<uint8_t>(p[i] & 0xff);
      }
    } else {
      for (size_t i = 0; i < values; ++i) row[i] = static_cast<uint8_t>(p[i]);
    }
    png_write_row(png, row);
  }
  png_write_end(png, nullptr);
  png_destroy_write_struct(&png, &info);
  return true;
}

}  // namespace

std::string EncodePng(const Frame& frame, int compression) {
  if (frame.width <= 0 || frame.height <= 0 ||
      frame.pixels.size() != static_cast<size_t>(frame.width) * frame.height * 3) {
    throw ImageIoError("frame: pixel buffer does not match its size");
  }
  std::vector<uint8_t> row(static_cast<size_t>(frame.width) * 3 * (frame.bit_depth > 8 ? 2 : 1));
  std::string out;
  out.reserve(static_cast<size_t>(frame.width) * frame.height);
  if (!WritePngRows(frame, std::clamp(compression, 0, 9), row.data(), &out)) {
    throw ImageIoError("frame: PNG encoding failed");
  }
  return out;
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
