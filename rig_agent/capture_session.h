#pragma once
// One capture, end to end, against a rig that implements the controller
// contract and a camera endpoint: check the controller, arm the watchdog,
// clear faults, stop a move an earlier run left under way, home; then for
// every planned frame move (waiting for
// LAST_DONE_SEQ = MOVE_SEQ with IN_POSITION - never for a MOVING bit that may
// not have risen yet), set exactly the planned illumination and wait for it
// to settle, trigger the camera only when IN_POSITION, LIGHTS_SETTLED and
// PROJECTOR_SETTLED are set and FAULT is clear (polling the controller while
// the camera works, so a long exposure keeps the watchdog fed and a fault or
// a stop ends it), and spool the frame. Lights and projector are off at the
// end and on every exit path.

#include <atomic>
#include <chrono>
#include <cstdint>
#include <stdexcept>
#include <string>

#include "rig_agent/camera_client.h"
#include "rig_agent/capture_plan.h"
#include "rig_agent/rig_client.h"
#include "rig_agent/spool.h"

namespace matscan::rig {

// The device stopped the capture: a fault, an emergency stop, a controller
// that does not speak the contract. The spool entry is marked ABORTED.
class CaptureAborted : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// The operator asked to stop (SIGINT/SIGTERM). The spool entry stays
// IN_PROGRESS: the next run resumes it.
class CaptureInterrupted : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct SessionOptions {
  uint16_t watchdog_ms = 3000;                      // 0 = leave the watchdog off
  std::chrono::milliseconds poll{2};
  std::chrono::milliseconds settle_timeout{10000};  // lights, projector, in-position
  std::chrono::milliseconds home_timeout{120000};
  // A move may take this many times its trapezoid's time, plus 5 s.
  double move_timeout_factor = 3.0;
  // A frame whose rig state changed during the exposure is retaken this often.
  int frame_attempts = 3;
  // The reported position must be within this of the target (degrees).
  double position_tolerance_deg = 0.05;
  std::string Check() const;
};

struct SessionReport {
  size_t frames_taken = 0, frames_resumed = 0, retakes = 0, moves = 0;
  double seconds = 0;
  double motion_seconds = 0;  // commanding moves until IN_POSITION (incl. homing)
  double settle_seconds = 0;  // waiting for lights and projector to settle
  double camera_seconds = 0;  // the camera's exposure and transfer
  uint64_t rig_requests = 0, reconnects = 0;
  // Time not spent by the rig or the camera, as a share of the total.
  double overhead() const {
    return seconds > 0 ? (seconds - motion_seconds - settle_seconds - camera_seconds) / seconds : 0;
  }
};

// Runs the capture into `spool` (whose manifest holds the complete plan).
// Throws CaptureAborted (spool ABORTED), CaptureInterrupted (spool left
// IN_PROGRESS), RigConnectionError / CameraError (spool left IN_PROGRESS:
// nothing the device decided) or SpoolError. `stop` is polled between steps.
SessionReport RunCapture(RigClient& rig, CameraClient& camera, Spool& spool, const SessionOptions& options,
                         const std::atomic<bool>& stop);

}  // namespace matscan::rig
