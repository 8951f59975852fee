#include "worker/image/png.h"

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "proto/message_io.h"

namespace matscan::image {

Image DecodePng(const std::string& bytes, const std::string& what) {
  if (bytes.size() < 8 || bytes.compare(1, 3, "PNG") != 0) throw ImageError(what + ": not a PNG");
  const cv::Mat raw(1, static_cast<int>(bytes.size()), CV_8U, const_cast<char*>(bytes.data()));
  cv::Mat m;
  try {
    m = cv::imdecode(raw, cv::IMREAD_UNCHANGED);
  } catch (const cv::Exception& e) {
    throw ImageError(what + ": corrupt PNG (" + e.err + ")");
  }
  if (m.empty()) throw ImageError(what + ": corrupt or truncated PNG");
  if (m.depth() != CV_8U && m.depth() != CV_16U) throw ImageError(what + ": PNG is neither 8- nor 16-bit");
  cv::Mat rgb;
  switch (m.channels()) {
    case 1: cv::cvtColor(m, rgb, cv::COLOR_GRAY2RGB); break;
    case 3: cv::cvtColor(m, rgb, cv::COLOR_BGR2RGB); break;
    case 4: cv::cvtColor(m, rgb, cv::COLOR_BGRA2RGB); break;
    default: throw ImageError(what + ": PNG has " + std::to_string(m.channels()) + " channels");
  }
  Image out;
  out.width = rgb.cols;
  out.height = rgb.rows;
  out.bit_depth = rgb.depth() == CV_16U ? 16 : 8;
  out.channels = m.channels();
  out.rgb.resize(out.pixels() * 3);
  for (int y = 0; y < rgb.rows; ++y) {
    uint16_t* dst = &out.rgb[3 * static_cast<size_t>(y) * out.width];
    if (out.bit_depth == 16) {
      const uint16_t* src = rgb.ptr<uint16_t>(y);
      std::copy(src, src + 3 * out.width, dst);
    } else {
      const uint8_t* src = rgb.ptr<uint8_t>(y);
      std::copy(src, src + 3 * out.width, dst);
    }
  }
  return out;
}

Image ReadPng(const std::string& path) {
  std::string bytes;
  try {
    bytes = ReadFileToString(path);
  } catch (const MessageIoError& e) {
    throw ImageError(e.what());
  }
  return DecodePng(bytes, path);
}

std::string EncodePng(const Image& image, int compression) {
  if (image.width <= 0 || image.height <= 0 || image.rgb.size() != image.pixels() * 3) {
    throw ImageError("cannot encode an empty or inconsistent image");
  }
  const int type = image.bit_depth == 16 ? CV_16UC3 : CV_8UC3;
  cv::Mat m(image.height, image.width, type);
  for (int y = 0; y < image.height; ++y) {
    const uint16_t* src = &image.rgb[3 * static_cast<size_t>(y) * image.width];
    for (int x = 0; x < image.width; ++x) {
      for (int c = 0; c < 3; ++c) {
        const uint16_t v = src[3 * x + (2 - c)];  // RGB -> OpenCV's BGR
        if (image.bit_depth == 16) {
          m.ptr<uint16_t>(y)[3 * x + c] = v;
        } else {
          m.ptr<uint8_t>(y)[3 * x + c] = static_cast<uint8_t>(std::min<uint16_t>(v, 255));
        }
      }
    }
  }
  std::vector<uchar> out;
  if (!cv::imencode(".png", m, out, {cv::IMWRITE_PNG_COMPRESSION, compression})) {
    throw ImageError("PNG encoding failed");
  }
  return std::string(out.begin(), out.end());
}

void WritePng(const std::string& path, const Image& image, int compression) {
  try {
    WriteStringToFileAtomic(path, EncodePng(image, compression));
  } catch (const MessageIoError& e) {
    throw ImageError(e.what());
  }
}

}  // namespace matscan::image
