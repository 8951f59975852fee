#pragma once
// How the fuzz targets of ZeroMQ messages cut their input into frames: each
// frame is a 2-byte little-endian length and that many bytes; a length of
// 0xffff (or one beyond the input) takes the rest. make_seeds.cc writes the
// same layout.

#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

namespace matscan::fuzz {

inline std::vector<std::string> SplitFrames(const uint8_t* data, size_t size) {
  std::vector<std::string> frames;
  size_t i = 0;
  while (i + 2 <= size) {
    size_t n = data[i] | (static_cast<size_t>(data[i + 1]) << 8);
    i += 2;
    if (n == 0xffff || n > size - i) n = size - i;
    frames.emplace_back(reinterpret_cast<const char*>(data + i), n);
    i += n;
  }
  return frames;
}

inline std::string JoinFrames(const std::vector<std::string>& frames) {
  std::string out;
  for (const std::string& f : frames) {
    // Only the last frame may be 0xffff bytes or more: it takes the rest.
    const size_t n = f.size() >= 0xffff ? 0xffff : f.size();
    out.push_back(static_cast<char>(n & 0xff));
    out.push_back(static_cast<char>(n >> 8));
    out += f;
  }
  return out;
}

}  // namespace matscan::fuzz
