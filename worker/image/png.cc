#include "worker/image/png.h"

#include <opencv2/imgcodecs.hpp>
#include <png.h>

#include <algorithm>
#include <csetjmp>

#include <type_traits>

#include "proto/message_io.h"

namespace matscan::image {

Image DecodePng(const std::string& bytes, const std::string& what) {
  // The whole signature: cv::imdecode gives the bytes to the first codec that
  // claims them, and with anything less that may be another one (GDCM took
  // "\x89PNG\t\n..." for DICOM and allocated 2.3 GB from a length in it).
  if (bytes.size() < 8 || bytes.compare(0, 8, "\x89PNG\r\n\x1a\n", 8) != 0)
    throw ImageError(what + ": not a PNG");
  // The header chunk comes first (8-byte signature, length, "IHDR", width,
  // height, big-endian): OpenCV would allocate the whole image from it
  // before reading a byte of the data.
  if (bytes.size() >= 24 && bytes.compare(12, 4, "IHDR") == 0) {
    auto be32 = [&](size_t at) {
      uint32_t v = 0;
      for (size_t i = 0; i < 4; ++i) v = v << 8 | static_cast<uint8_t>(bytes[at + i]);
      return v;
    };
    const uint64_t width = be32(16), height = be32(20);
    if (width * height > kMaxPngPixels) {
      throw ImageError(what + ": PNG of " + std::to_string(width) + " x " + std::to_string(height) +
                       " pixels, beyond the limit of " + std::to_string(kMaxPngPixels));
    }
  }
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

namespace {

void AppendPng(png_structp png, png_bytep data, png_size_t length) {
  static_cast<std::string*>(png_get_io_ptr(png))->append(reinterpret_cast<const char*>(data), length);
}
void FlushPng(png_structp) {}

// Plain C between setjmp and any longjmp: no destructors to skip.
bool WritePngRows(int width, int height, int bit_depth, const uint16_t* rgb, int compression,
                  uint8_t* row, std::string* out) {
  png_structp png = png_create_write_struct(PNG_LIBPNG_VER_STRING, nullptr, nullptr, nullptr);
  if (!png) return false;
  png_infop info = png_create_info_struct(png);
  if (!info || setjmp(png_jmpbuf(png))) {
    png_destroy_write_struct(&png, &info);
    return false;
  }
  png_set_write_fn(png, out, AppendPng, FlushPng);
  const int depth = bit_depth > 8 ? 16 : 8;
  png_set_IHDR(png, info, static_cast<png_uint_32>(width), static_cast<png_uint_32>(height), depth,
               PNG_COLOR_TYPE_RGB, PNG_INTERLACE_NONE, PNG_COMPRESSION_TYPE_DEFAULT, PNG_FILTER_TYPE_DEFAULT);
  png_set_filter(png, 0, compression <= 1 ? PNG_FILTER_NONE : PNG_ALL_FILTERS);
  png_set_compression_level(png, compression);
  png_write_info(png, info);
  const size_t values = static_cast<size_t>(width) * 3;
  for (int y = 0; y < height; ++y) {
    const uint16_t* p = rgb + static_cast<size_t>(y) * values;
    if (depth == 16) {
      for (size_t i = 0; i < values; ++i) {  // PNG is big-endian
        row[2 * i] = static_cast<uint8_t>(p[i] >> 8);
        row[2 * i + 1] = static_cast<uint8_t>(p[i] & 0xff);
      }
    } else {
      for (size_t i = 0; i < values; ++i) row[i] = static_cast<uint8_t>(std::min<uint16_t>(p[i], 255));
    }
    png_write_row(png, row);
  }
  png_write_end(png, nullptr);
  png_destroy_write_struct(&png, &info);
  return true;
}

}  // namespace

std::string EncodePng(int width, int height, int bit_depth, const uint16_t* rgb, int compression) {
  if (width <= 0 || height <= 0 || rgb == nullptr) {
    throw ImageError("cannot encode an empty image");
  }
  std::vector<uint8_t> row(static_cast<size_t>(width) * 3 * (bit_depth > 8 ? 2 : 1));
  std::string out;
  out.reserve(static_cast<size_t>(width) * height);
  if (!WritePngRows(width, height, bit_depth, rgb, std::clamp(compression, 0, 9), row.data(), &out)) {
    throw ImageError("PNG encoding failed");
  }
  return out;
}

std::string EncodePng(const Image& image, int compression) {
  if (image.width <= 0 || image.height <= 0 || image.rgb.size() != image.pixels() * 3) {
    throw ImageError("cannot encode an empty or inconsistent image");
  }
  return EncodePng(image.width, image.height, image.bit_depth, image.rgb.data(), compression);
}

void WritePng(const std::string& path, const Image& image, int compression) {
  try {
    WriteStringToFileAtomic(path, EncodePng(image, compression));
  } catch (const MessageIoError& e) {
    throw ImageError(e.what());
  }
}

}  // namespace matscan::image
