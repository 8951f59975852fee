#include "rig_agent/spool.h"

#include <google/protobuf/util/message_differencer.h>
#include <sys/stat.h>

#include <chrono>
#include <ctime>
#include <filesystem>
#include <set>

#include "proto/message_io.h"
#include "storage/checksum.h"

namespace matscan::rig {
namespace fs = std::filesystem;

std::string UtcNow() {
  const auto now = std::chrono::system_clock::now();
  const std::time_t t = std::chrono::system_clock::to_time_t(now);
  const auto ms = std::chrono::duration_cast<std::chrono::milliseconds>(now.time_since_epoch()).count() % 1000;
  std::tm tm{};
  gmtime_r(&t, &tm);
  char buffer[40];
  std::strftime(buffer, sizeof buffer, "%Y-%m-%dT%H:%M:%S", &tm);
  char out[48];
  std::snprintf(out, sizeof out, "%s.%03lldZ", buffer, static_cast<long long>(ms));
  return out;
}

namespace {

std::string Stamp() {
  std::string s = UtcNow();
  for (char& c : s) {
    if (c == ':') c = '-';
  }
  return s;
}

bool SameSetup(const CaptureManifest& a, const CaptureManifest& b) {
  using google::protobuf::util::MessageDifferencer;
  return MessageDifferencer::Equals(a.plan(), b.plan()) &&
         MessageDifferencer::Equals(a.calibration(), b.calibration()) && a.object() == b.object();
}

}  // namespace

Spool::Spool(const std::string& root, const CaptureManifest& header, bool restart) {
  if (header.object().empty() || header.object().find('/') != std::string::npos || header.object()[0] == '.') {
    throw SpoolError("object name '" + header.object() + "' cannot name a spool directory");
  }
  std::error_code ec;
  fs::create_directories(root, ec);
  if (ec) throw SpoolError(root + ": cannot create the spool (" + ec.message() + ")");
  dir_ = root + "/" + header.object();
  const std::string manifest_path = dir_ + "/capture.txtpb";
  if (fs::exists(manifest_path)) {
    CaptureManifest old;
    bool readable = true;
    try {
      ReadMessage(manifest_path, &old);
    } catch (const MessageIoError&) {
      readable = false;  // a torn manifest cannot happen (atomic writes) but a hand-edited one can
    }
    if (readable && !restart && old.state() == CaptureManifest::COMPLETE) {
      manifest_ = old;
      start_ = Start::kAlreadyComplete;
      return;
    }
    if (readable && !restart && old.state() == CaptureManifest::IN_PROGRESS && SameSetup(old, header)) {
      // Keep the frames whose files are there and match their checksums.
      manifest_ = old;
      manifest_.clear_frames();
      for (const CapturedFrame& f : old.frames()) {
        std::string bytes;
        try {
          bytes = ReadFileToString(dir_ + "/" + f.file());
        } catch (const MessageIoError&) {
          continue;
        }
        if (Sha256Hex(bytes) == f.sha256()) *manifest_.add_frames() = f;
      }
      start_ = Start::kResumed;
      WriteManifest();
      return;
    }
    const std::string aside = dir_ + ".old-" + Stamp();
    fs::rename(dir_, aside, ec);
    if (ec) throw SpoolError(dir_ + ": cannot move the previous capture aside (" + ec.message() + ")");
  } else if (fs::exists(dir_)) {
    // Frames without a manifest: a capture that died before its first frame was recorded.
    fs::rename(dir_, dir_ + ".old-" + Stamp(), ec);
    if (ec) throw SpoolError(dir_ + ": cannot move a stray directory aside (" + ec.message() + ")");
  }
  fs::create_directories(dir_, ec);
  if (ec) throw SpoolError(dir_ + ": cannot create (" + ec.message() + ")");
  manifest_ = header;
  manifest_.clear_frames();
  manifest_.set_state(CaptureManifest::IN_PROGRESS);
  manifest_.set_started_at(UtcNow());
  start_ = Start::kFresh;
  WriteManifest();
}

bool Spool::Has(const PlannedFrame& frame) const {
  const std::string name = frame.file();
  for (const CapturedFrame& f : manifest_.frames()) {
    if (f.file() == name) return true;
  }
  return false;
}

void Spool::Add(const PlannedFrame& frame, const std::string& png, double angle, int64_t timestamp_us,
                uint64_t request_id) {
  if (manifest_.state() != CaptureManifest::IN_PROGRESS) throw SpoolError(dir_ + ": the capture is not in progress");
  const std::string name = frame.file();
  try {
    WriteStringToFileAtomic(dir_ + "/" + name, png);
  } catch (const MessageIoError& e) {
    throw SpoolError(e.what());
  }
  CapturedFrame* f = nullptr;
  for (CapturedFrame& existing : *manifest_.mutable_frames()) {
    if (existing.file() == name) f = &existing;  // a retaken frame replaces the old record
  }
  if (!f) f = manifest_.add_frames();
  f->set_view(frame.view);
  f->set_angle_deg(angle);
  f->set_kind(frame.kind);
  f->set_light(frame.light);
  f->set_level(frame.level);
  f->set_pattern(frame.pattern);
  f->set_file(name);
  f->set_sha256(Sha256Hex(png));
  f->set_timestamp_us(timestamp_us);
  f->set_request_id(request_id);
  WriteManifest();
}

void Spool::Complete() {
  manifest_.set_state(CaptureManifest::COMPLETE);
  manifest_.set_finished_at(UtcNow());
  WriteManifest();
}

void Spool::Abort(const std::string& reason) {
  manifest_.set_state(CaptureManifest::ABORTED);
  manifest_.set_abort_reason(reason);
  manifest_.set_finished_at(UtcNow());
  WriteManifest();
}

void Spool::WriteManifest() {
  try {
    WriteMessage(dir_ + "/capture.txtpb", manifest_);
  } catch (const MessageIoError& e) {
    throw SpoolError(e.what());
  }
}

void Spool::Export(const std::string& out) const {
  if (manifest_.state() != CaptureManifest::COMPLETE) throw SpoolError(dir_ + ": only a complete capture is exported");
  if (fs::exists(out)) throw SpoolError(out + ": already exists");
  const std::string tmp = out + ".partial";
  std::error_code ec;
  fs::remove_all(tmp, ec);
  fs::create_directories(tmp, ec);
  if (ec) throw SpoolError(tmp + ": cannot create (" + ec.message() + ")");
  try {
    for (const CapturedFrame& f : manifest_.frames()) {
      WriteStringToFileAtomic(tmp + "/" + f.file(), ReadFileToString(dir_ + "/" + f.file()));
    }
    WriteMessage(tmp + "/capture.txtpb", manifest_);
  } catch (const MessageIoError& e) {
    throw SpoolError(e.what());
  }
  fs::rename(tmp, out, ec);
  if (ec) throw SpoolError(out + ": cannot rename the exported capture into place (" + ec.message() + ")");
}

}  // namespace matscan::rig
