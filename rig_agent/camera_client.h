#pragma once
// A client of the camera endpoint (ZeroMQ REQ -> REP, proto/camera.proto).
// A request that gets no reply in time is abandoned with its socket (a REQ
// socket cannot send again before it receives) and retried on a new one.
// ZeroMQ stays in camera_client.cc.

#include <chrono>
#include <cstdint>
#include <functional>
#include <memory>
#include <stdexcept>
#include <string>

namespace matscan::rig {

class CameraError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct CameraClientOptions {
  std::string endpoint;                         // e.g. tcp://127.0.0.1:5555
  std::chrono::milliseconds reply_timeout{20000};
  int attempts = 3;
  size_t max_reply_bytes = 256u << 20;          // larger replies disconnect the peer
  std::string Check() const;
};

struct CapturedImage {
  std::string png;
  int64_t timestamp_us = 0;
  uint64_t request_id = 0;
};

class CameraClient {
 public:
  explicit CameraClient(CameraClientOptions options);
  ~CameraClient();
  CameraClient(const CameraClient&) = delete;
  CameraClient& operator=(const CameraClient&) = delete;

  // Triggers the camera. Throws CameraError when every attempt times out, or
  // the camera reports an error, or the reply is not a CaptureReply for this
  // request. While it waits for the reply it calls `waiting` every
  // `waiting_every` (and after a signal interrupted the wait, which is not an
  // error): the caller keeps its other duties there (feeding the rig's
  // watchdog, honouring a stop). An exception from `waiting` abandons the
  // request with its socket and propagates.
  CapturedImage Capture(double exposure_ms, const std::function<void()>& waiting = {},
                        std::chrono::milliseconds waiting_every = std::chrono::milliseconds(50));

 private:
  struct Impl;
  CameraClientOptions options_;
  std::unique_ptr<Impl> impl_;
  uint64_t next_id_ = 1;
};

}  // namespace matscan::rig
