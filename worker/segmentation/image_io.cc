#include "worker/segmentation/image_io.h"

#include <algorithm>
#include <array>
#include <fstream>
#include <iterator>
#include <cstdio>
#include <filesystem>
#include <system_error>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

namespace matscan::segmentation {
namespace {

namespace fs = std::filesystem;

std::string SizeText(int w, int h) { return std::to_string(w) + "x" + std::to_string(h); }

uint32_t Crc32(const uint8_t* data, size_t n) {
  static const std::array<uint32_t, 256> table = [] {
    std::array<uint32_t, 256> t{};
    for (uint32_t i = 0; i < 256; ++i) {
      uint32_t c = i;
      for (int k = 0; k < 8; ++k) c = (c & 1) ? 0xEDB88320u ^ (c >> 1) : c >> 1;
      t[i] = c;
    }
    return t;
  }();
  uint32_t c = 0xffffffffu;
  for (size_t i = 0; i < n; ++i) c = table[(c ^ data[i]) & 0xff] ^ (c >> 8);
  return c ^ 0xffffffffu;
}

// Walks a PNG's chunks (lengths, CRCs, IEND) before decoding. libpng reports
// a truncated or damaged file on stderr by itself, which would break the
// one-line error contract; damage is found here first and named.
void CheckPngStructure(const std::string& path, const std::string& bytes) {
  static const char kSignature[] = "\x89PNG\r\n\x1a\n";
  if (bytes.size() < 8 || bytes.compare(0, 8, kSignature, 8) != 0) return;  // not a PNG: the decoder decides
  const auto* b = reinterpret_cast<const uint8_t*>(bytes.data());
  size_t at = 8;
  for (;;) {
    if (at + 12 > bytes.size()) throw ImageIoError(path + ": cannot be decoded (truncated PNG)");
    const uint32_t length = (uint32_t{b[at]} << 24) | (uint32_t{b[at + 1]} << 16) | (uint32_t{b[at + 2]} << 8) | b[at + 3];
    if (length > bytes.size() - at - 12) throw ImageIoError(path + ": cannot be decoded (truncated PNG)");
    const uint32_t stored = (uint32_t{b[at + 8 + length]} << 24) | (uint32_t{b[at + 9 + length]} << 16) |
                            (uint32_t{b[at + 10 + length]} << 8) | b[at + 11 + length];
    if (Crc32(b + at + 4, length + 4) != stored) {
      throw ImageIoError(path + ": cannot be decoded (corrupt PNG: checksum mismatch in chunk " +
                         bytes.substr(at + 4, 4) + ")");
    }
    const bool end = bytes.compare(at + 4, 4, "IEND") == 0;
    at += 12 + length;
    if (end) return;
  }
}

cv::Mat ReadUnchanged(const std::string& path) {
  std::error_code ec;
  if (!fs::exists(path, ec)) throw ImageIoError(path + ": no such file");
  if (fs::is_directory(path, ec)) throw ImageIoError(path + ": is a directory, not an image");
  std::ifstream in(path, std::ios::binary);
  if (!in) throw ImageIoError(path + ": cannot be opened");
  const std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  if (bytes.empty()) throw ImageIoError(path + ": is empty");
  CheckPngStructure(path, bytes);
  cv::Mat m;
  try {
    const cv::Mat buffer(1, static_cast<int>(bytes.size()), CV_8UC1, const_cast<char*>(bytes.data()));
    m = cv::imdecode(buffer, cv::IMREAD_UNCHANGED);
  } catch (const cv::Exception&) {
    m.release();
  }
  if (m.empty()) throw ImageIoError(path + ": cannot be decoded (corrupt, truncated or not an image)");
  return m;
}

void WriteAtomically(const std::string& path, const cv::Mat& m) {
  const fs::path target(path);
  // imwrite picks the encoder by extension: keep it on the temporary name.
  std::string name = ".";
  name.append(target.stem().string()).append(".tmp").append(target.extension().string());
  const fs::path tmp = target.parent_path() / name;
  bool ok = false;
  try {
    ok = cv::imwrite(tmp.string(), m);
  } catch (const cv::Exception&) {
    ok = false;
  }
  if (!ok) {
    std::error_code ec;
    fs::remove(tmp, ec);
    throw ImageIoError(path + ": cannot be written (directory missing or not writable, or not a .png path)");
  }
  std::error_code ec;
  fs::rename(tmp, target, ec);
  if (ec) {
    fs::remove(tmp, ec);
    throw ImageIoError(path + ": cannot be written: " + ec.message());
  }
}

}  // namespace

RgbImage ReadRgbImage(const std::string& path) {
  const cv::Mat m = ReadUnchanged(path);
  if (m.depth() != CV_8U) {
    throw ImageIoError(path + ": is " + (m.depth() == CV_16U ? std::string("16-bit") : std::string("not 8-bit")) +
                       "; matscan segments 8-bit RGB images");
  }
  if (m.channels() == 1) throw ImageIoError(path + ": is grayscale; matscan segments 8-bit RGB images");
  if (m.channels() == 2 || m.channels() == 4) {
    throw ImageIoError(path + ": has an alpha channel; save it as RGB without alpha");
  }
  if (m.channels() != 3) throw ImageIoError(path + ": has " + std::to_string(m.channels()) + " channels, not 3");
  RgbImage im;
  im.width = m.cols;
  im.height = m.rows;
  im.rgb.resize(im.pixels() * 3);
  for (int y = 0; y < m.rows; ++y) {
    const uint8_t* bgr = m.ptr<uint8_t>(y);
    uint8_t* out = im.pixel(0, y);
    for (int x = 0; x < m.cols; ++x) {
      out[3 * x] = bgr[3 * x + 2];
      out[3 * x + 1] = bgr[3 * x + 1];
      out[3 * x + 2] = bgr[3 * x];
    }
  }
  return im;
}

std::vector<RgbImage> ReadImageStack(const std::vector<std::string>& paths) {
  if (paths.empty()) throw ImageIoError("no images given");
  std::vector<RgbImage> stack;
  stack.reserve(paths.size());
  for (const std::string& p : paths) {
    stack.push_back(ReadRgbImage(p));
    const RgbImage& first = stack.front();
    const RgbImage& im = stack.back();
    if (im.width != first.width || im.height != first.height) {
      throw ImageIoError(p + ": is " + SizeText(im.width, im.height) + ", but " + paths.front() + " is " +
                         SizeText(first.width, first.height) + "; a stack needs images of one size");
    }
  }
  return stack;
}

std::vector<std::string> ListImages(const std::string& dir) {
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) throw ImageIoError(dir + ": no such directory");
  std::vector<std::string> out;
  for (const fs::directory_entry& e : fs::directory_iterator(dir, ec)) {
    if (!e.is_regular_file()) continue;
    std::string ext = e.path().extension().string();
    std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return std::tolower(c); });
    if (ext == ".png" || ext == ".jpg" || ext == ".jpeg" || ext == ".tif" || ext == ".tiff" || ext == ".bmp") {
      out.push_back(e.path().string());
    }
  }
  if (ec) throw ImageIoError(dir + ": cannot be listed: " + ec.message());
  if (out.empty()) throw ImageIoError(dir + ": holds no images (.png .jpg .jpeg .tif .tiff .bmp)");
  std::sort(out.begin(), out.end());
  return out;
}

Mask ReadMask(const std::string& path, int width, int height) {
  const cv::Mat m = ReadUnchanged(path);
  if (m.cols != width || m.rows != height) {
    throw ImageIoError(path + ": the mask is " + SizeText(m.cols, m.rows) + ", the images are " +
                       SizeText(width, height));
  }
  if (!(m.channels() == 1 && (m.depth() == CV_8U || m.depth() == CV_16U)) &&
      !(m.channels() == 3 && m.depth() == CV_8U)) {
    throw ImageIoError(path + ": a mask must be a single-channel 8/16-bit or an 8-bit colour image");
  }
  Mask mask{width, height, std::vector<uint8_t>(size_t(width) * height)};
  for (int y = 0; y < height; ++y) {
    for (int x = 0; x < width; ++x) {
      bool inside;
      if (m.depth() == CV_16U) inside = m.at<uint16_t>(y, x) != 0;
      else if (m.channels() == 1) inside = m.at<uint8_t>(y, x) != 0;
      else {
        const cv::Vec3b v = m.at<cv::Vec3b>(y, x);
        inside = v[0] || v[1] || v[2];
      }
      mask.inside[size_t(y) * width + x] = inside;
    }
  }
  return mask;
}

LabelImage ReadLabelImage(const std::string& path) {
  const cv::Mat m = ReadUnchanged(path);
  if (m.channels() != 1 || m.depth() != CV_16U) {
    throw ImageIoError(path + ": is not a 16-bit single-channel label image (as matscan segment writes)");
  }
  LabelImage labels{m.cols, m.rows, std::vector<uint32_t>(size_t(m.cols) * m.rows)};
  for (int y = 0; y < m.rows; ++y) {
    const uint16_t* row = m.ptr<uint16_t>(y);
    std::copy(row, row + m.cols, &labels.labels[size_t(y) * m.cols]);
  }
  return labels;
}

void WriteLabelImage(const std::string& path, const LabelImage& labels) {
  cv::Mat m(labels.height, labels.width, CV_16UC1);
  for (int y = 0; y < labels.height; ++y) {
    uint16_t* row = m.ptr<uint16_t>(y);
    for (int x = 0; x < labels.width; ++x) {
      const uint32_t l = labels.labels[size_t(y) * labels.width + x];
      if (l > 65535) {
        throw ImageIoError(path + ": " + std::to_string(l) +
                           " regions do not fit a 16-bit label image (raise k or min_size)");
      }
      row[x] = static_cast<uint16_t>(l);
    }
  }
  WriteAtomically(path, m);
}

void WriteRgbImage(const std::string& path, const RgbImage& image) {
  cv::Mat m(image.height, image.width, CV_8UC3);
  for (int y = 0; y < image.height; ++y) {
    uint8_t* bgr = m.ptr<uint8_t>(y);
    const uint8_t* rgb = image.pixel(0, y);
    for (int x = 0; x < image.width; ++x) {
      bgr[3 * x] = rgb[3 * x + 2];
      bgr[3 * x + 1] = rgb[3 * x + 1];
      bgr[3 * x + 2] = rgb[3 * x];
    }
  }
  WriteAtomically(path, m);
}

}  // namespace matscan::segmentation
