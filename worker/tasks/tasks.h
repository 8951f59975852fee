#pragma once
// The task kinds a worker executes (proto/jobs.proto: each kind's input and
// output message). No ZeroMQ here: blobs are reached through BlobAccess,
// which the worker's service implements over its connection.

#include <string>
#include <vector>

namespace matscan::tasks {

// Content-addressed blobs of the coordinator, as seen from a task.
class BlobAccess {
 public:
  virtual ~BlobAccess() = default;
  // A local file holding the blob's verified bytes (from the worker's cache,
  // fetched if missing). Throws std::runtime_error naming the blob.
  virtual std::string Path(const std::string& sha256) = 0;
  // Stores `bytes` on the coordinator; returns their SHA-256. Throws.
  virtual std::string Put(const std::string& bytes) = 0;
};

struct TaskOutcome {
  bool ok = false;
  std::string output;     // the kind's output message, serialized (ok)
  std::string error;      // one line (not ok)
  bool retryable = true;  // not ok: may another attempt (elsewhere) succeed?
};

// The kinds this build executes.
std::vector<std::string> Kinds();

// Runs one task. `scratch` is a path (not yet existing) the task may create
// as its working directory (removed by the caller). Never throws: failures come back as outcomes (a
// bad input is not retryable; a missing blob or a full disk is).
TaskOutcome RunTask(const std::string& kind, const std::string& input, BlobAccess& blobs,
                    const std::string& scratch);

}  // namespace matscan::tasks
