#pragma once
// The rig agent's spool: every frame goes to disk - its PNG durably written
// (fsync, rename, fsync of the directory) and its SHA-256 in the manifest -
// before anything else happens. The manifest (capture.txtpb) says
// IN_PROGRESS until the capture is complete, so a partial capture is never
// taken for a whole one; an agent killed mid-capture resumes from the
// manifest (frames re-verified against their checksums).

#include <string>

#include "capture.pb.h"
#include "rig_agent/capture_plan.h"

namespace matscan::rig {

class SpoolError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

class Spool {
 public:
  enum class Start { kFresh, kResumed, kAlreadyComplete };

  // Opens the spool entry `root/object` (creating `root`). `header` holds
  // object, plan (complete), calibration and rig. An IN_PROGRESS entry with
  // the same plan and calibration is resumed (its verified frames kept, a
  // frame whose file is missing or altered dropped); one with another plan,
  // an ABORTED one, or any with `restart`, is moved aside to
  // `object.old-<time>` and a fresh entry begun; a COMPLETE one is kept as is.
  Spool(const std::string& root, const CaptureManifest& header, bool restart);

  Start start() const { return start_; }
  const std::string& dir() const { return dir_; }
  const CaptureManifest& manifest() const { return manifest_; }

  bool Has(const PlannedFrame& frame) const;
  // Stores the PNG and records the frame. Throws SpoolError.
  void Add(const PlannedFrame& frame, const std::string& png, double reported_angle_deg,
           int64_t timestamp_us, uint64_t request_id);
  // Marks the capture COMPLETE / ABORTED (with the device's reason).
  void Complete();
  void Abort(const std::string& reason);
  // Copies a COMPLETE entry to `out` (which must not exist): into a
  // temporary directory beside it, manifest last, then renamed into place.
  void Export(const std::string& out) const;

 private:
  void WriteManifest();
  std::string dir_;
  CaptureManifest manifest_;
  Start start_ = Start::kFresh;
};

// UTC now, ISO 8601 with milliseconds.
std::string UtcNow();

}  // namespace matscan::rig
