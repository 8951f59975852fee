#include "worker/image/png.h"

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <type_traits>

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
  const int channels = m.channels();
  if (channels != 1 && channels != 3 && channels != 4) {
    throw ImageError(what + ": PNG has " + std::to_string(channels) + " channels");
  }
  Image out;
  out.width = m.cols;
  out.height = m.rows;
  out.bit_depth = m.depth() == CV_16U ? 16 : 8;
  out.channels = channels;
  out.rgb.resize(out.pixels() * 3);
  // One pass: OpenCV's BGR(A) or grey, 8 or 16 bits, into RGB.
  auto convert = [&](auto* dummy) {
    using T = std::remove_pointer_t<decltype(dummy)>;
    for (int y = 0; y < m.rows; ++y) {
      const T* src = m.ptr<T>(y);
      uint16_t* dst = &out.rgb[3 * static_cast<size_t>(y) * out.width];
      for (int x = 0; x < m.cols; ++x, dst += 3, src += channels) {
        if (channels == 1) {
          dst[0] = dst[1] = dst[2] = src[0];
        } else {
          dst[0] = src[2];
          dst[1] = src[1];
          dst[2] = src[0];
        }
      }
    }
  };
  if (out.bit_depth == 16) {
    convert(static_cast<uint16_t*>(nullptr));
  } else {
    convert(static_cast<uint8_t*>(nullptr));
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
