#pragma once
// A capture directory as the rig agent writes it, with random frames: the
// coordinator never decodes images, so uploads and submissions need no render.

#include <filesystem>
#include <random>
#include <string>

#include "capture.pb.h"
#include "proto/message_io.h"
#include "storage/checksum.h"

namespace matscan::testing {

inline std::string RandomBytes(size_t n, uint32_t seed) {
  std::mt19937 rng(seed);
  std::string s(n, '\0');
  for (char& c : s) c = static_cast<char>(rng());
  return s;
}

// A capture directory as the rig agent writes it (the frames' bytes are
// random: the coordinator never decodes images).
inline std::string MakeCapture(const std::string& root, const std::string& object, int frames,
                        size_t frame_bytes, uint32_t seed) {
  const std::string dir = root + "/" + object;
  std::filesystem::create_directories(dir);
  CaptureManifest m;
  m.set_object(object);
  m.set_state(CaptureManifest::COMPLETE);
  for (int i = 0; i < frames; ++i) {
    const std::string bytes = RandomBytes(frame_bytes, seed * 1000 + i);
    CapturedFrame* f = m.add_frames();
    f->set_view(0);
    f->set_kind(CapturedFrame::LIGHT);
    f->set_light(i);
    f->set_file("v00_light" + std::to_string(i) + ".png");
    f->set_sha256(Sha256Hex(bytes));
    WriteStringToFileAtomic(dir + "/" + f->file(), bytes);
  }
  WriteMessage(dir + "/capture.txtpb", m);
  return dir;
}

}  // namespace matscan::testing
