#pragma once
// The simulated camera: the ZeroMQ REQ -> REP endpoint of ARCHITECTURE.md
// ("Camera endpoint"). On each CaptureRequest it takes the rig's state at
// that instant from the RigModel - the angle the table has really reached
// (mid-move if it is moving), the lights at their ramped levels, the
// projector's pattern (two while it settles) - renders it and replies with
// the PNG. It knows nothing of capture plans. Every request gets a reply; a
// malformed one gets CaptureReply.error.

#include <atomic>
#include <cstdint>
#include <memory>
#include <mutex>
#include <string>
#include <thread>

#include "rig_agent/sim/render.h"
#include "rig_agent/sim/rig_model.h"

namespace matscan {

struct CameraServerOptions {
  // A ZeroMQ endpoint to bind; "tcp://127.0.0.1:*" picks a free port.
  std::string endpoint = "tcp://127.0.0.1:*";
  // Larger requests disconnect the peer (ZMQ_MAXMSGSIZE); a CaptureRequest is ~20 bytes.
  int64_t max_request_bytes = 4096;
  // PNG zlib level (1 is fast; noisy frames hardly compress more).
  int png_compression = 1;
  // When not empty: one JSON line per capture with the rig's state at the
  // trigger (angle, lights, projector, status): the sim's ground truth of
  // what each frame shows.
  std::string frame_log;
  // Noise seed; a frame's noise is a function of (seed, request_id).
  uint64_t seed = 0;
  // Longest exposure a request may ask for.
  double max_exposure_ms = 60000;
  // Fault injection, a slow camera: each reply is sent this long (real ms)
  // after its trigger. The frame still shows the trigger's instant.
  double reply_delay_ms = 0;

  std::string Check() const;
};

class CameraServer {
 public:
  // Binds and starts serving. Throws std::runtime_error naming the endpoint
  // when it cannot bind or the frame log cannot be opened.
  CameraServer(RigModel* model, Renderer* renderer, const CameraServerOptions& options);
  ~CameraServer();
  CameraServer(const CameraServer&) = delete;
  CameraServer& operator=(const CameraServer&) = delete;

  // The bound endpoint, e.g. "tcp://127.0.0.1:40124".
  const std::string& endpoint() const { return endpoint_; }
  // Frames rendered (counted before a delayed reply is sent).
  uint64_t captures() const { return captures_; }
  void Stop();

 private:
  struct Impl;
  void Loop();

  RigModel* model_;
  Renderer* renderer_;
  CameraServerOptions options_;
  std::unique_ptr<Impl> impl_;
  std::string endpoint_;
  std::atomic<bool> stopping_{false};
  std::atomic<uint64_t> captures_{0};
  std::thread thread_;
};

}  // namespace matscan
