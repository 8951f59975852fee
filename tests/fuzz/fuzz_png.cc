// PNG decoding (worker/image/png.h): the camera's frames and uploaded
// captures reach DecodePng as bytes from a peer. libpng refuses a chunk
// whose CRC is wrong, which random mutations nearly always make it, so each
// input is decoded twice: as it is, and with every chunk's CRC made right
// (what a peer crafting a file does). Checked: the decoder either throws
// ImageError or returns a consistent image (sizes, depth, channels).

#include <array>

#include "worker/image/png.h"

using namespace matscan;

namespace {

uint32_t Crc32(const char* p, size_t n) {
  static const std::array<uint32_t, 256> table = [] {
    std::array<uint32_t, 256> t{};
    for (uint32_t i = 0; i < 256; ++i) {
      uint32_t c = i;
      for (int k = 0; k < 8; ++k) c = c & 1 ? 0xedb88320u ^ (c >> 1) : c >> 1;
      t[i] = c;
    }
    return t;
  }();
  uint32_t c = 0xffffffffu;
  for (size_t i = 0; i < n; ++i) c = table[(c ^ static_cast<uint8_t>(p[i])) & 0xff] ^ (c >> 8);
  return c ^ 0xffffffffu;
}

// Chunks after the 8-byte signature: length, type, data, CRC (big-endian).
std::string WithRightCrcs(std::string b) {
  size_t at = 8;
  while (at + 12 <= b.size()) {
    uint32_t len = 0;
    for (int i = 0; i < 4; ++i) len = len << 8 | static_cast<uint8_t>(b[at + i]);
    if (len > b.size() - at - 12) break;
    const uint32_t crc = Crc32(b.data() + at + 4, 4 + len);
    for (int i = 0; i < 4; ++i) b[at + 8 + len + i] = static_cast<char>(crc >> (24 - 8 * i));
    at += 12 + len;
  }
  return b;
}

void Decode(const std::string& bytes) {
  try {
    const image::Image im = image::DecodePng(bytes, "fuzz.png");
    if (im.width <= 0 || im.height <= 0) __builtin_trap();
    if (im.pixels() > image::kMaxPngPixels) __builtin_trap();
    if (im.rgb.size() != im.pixels() * 3) __builtin_trap();
    if (im.bit_depth != 8 && im.bit_depth != 16) __builtin_trap();
    if (im.channels != 1 && im.channels != 3 && im.channels != 4) __builtin_trap();
    if (im.bit_depth == 8) {
      for (uint16_t v : im.rgb) {
        if (v > 255) __builtin_trap();
      }
    }
  } catch (const image::ImageError&) {
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string bytes(reinterpret_cast<const char*>(data), size);
  Decode(bytes);
  const std::string repaired = WithRightCrcs(bytes);
  if (repaired != bytes) Decode(repaired);
  return 0;
}
