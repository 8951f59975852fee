#pragma once
// Uploads a capture directory (capture.txtpb + its PNG frames, as the rig
// agent writes it) to a coordinator and submits it (proto/PROTOCOL.md §8):
// each file by its SHA-256, in chunks, resuming where the coordinator's copy
// ends; a file the coordinator already holds is not sent again. A reply that
// does not come within reply_timeout (the coordinator restarted, the network
// dropped) starts a new connection and the upload resumes, until
// give_up_after has passed. Returns only once the capture is acknowledged:
// every byte fsynced and recorded on the coordinator.

#include <chrono>
#include <cstdint>
#include <stdexcept>
#include <string>

#include "coordinator/curve.h"

namespace matscan::jobs {

class UploadError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct UploadOptions {
  std::string endpoint;           // the coordinator, tcp://HOST:PORT
  std::string batch = "default";  // the batch the capture joins
  int priority = 0;               // higher runs first
  std::string train_material;     // a training scan of this material (its sample joins the training set)
  std::string train_family;
  size_t chunk_bytes = 1 << 20;   // 1 .. kMaxChunkBytes
  std::chrono::milliseconds reply_timeout{5000};
  std::chrono::milliseconds give_up_after{120000};
  CurveKeys curve;  // empty: plaintext (a loopback coordinator without keys)
  std::string Check() const;
};

struct UploadReport {
  std::string object;
  uint64_t object_id = 0;
  uint64_t capture_id = 0;
  std::string capture_sha256;
  bool duplicate = false;  // the coordinator had this capture already
  size_t files = 0;
  size_t files_already_stored = 0;
  uint64_t bytes_total = 0;
  uint64_t bytes_sent = 0;     // chunk bytes actually sent
  uint64_t bytes_resumed = 0;  // bytes the coordinator already held of partial files
  int reconnects = 0;
  double seconds = 0;
};

// Throws UploadError naming the file or the coordinator's reason: a directory
// without a COMPLETE manifest, a frame whose bytes do not match the manifest's
// SHA-256, a refused submit, no acknowledgement within give_up_after.
UploadReport UploadCapture(const std::string& dir, const UploadOptions& options);

}  // namespace matscan::jobs
