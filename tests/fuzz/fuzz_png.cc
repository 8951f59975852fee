// PNG decoding (worker/image/png.h): the camera's frames and uploaded
// captures reach DecodePng as bytes from a peer. Checked: the decoder either
// throws ImageError or returns a consistent image (sizes, depth, channels).

#include "worker/image/png.h"

using namespace matscan;

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string bytes(reinterpret_cast<const char*>(data), size);
  try {
    const image::Image im = image::DecodePng(bytes, "fuzz.png");
    if (im.width <= 0 || im.height <= 0) __builtin_trap();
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
  return 0;
}
