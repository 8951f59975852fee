#pragma once
// matscan-worker's service: one session with a coordinator (proto/PROTOCOL.md
// §3-§6): READY with its slots, tasks run on threads (one per slot), RESULT
// per task, PROGRESS renewing the leases of running tasks, heartbeats,
// liveness, and reconnection with exponential backoff and jitter (a new
// socket and READY listing the tasks still running, so their leases are kept
// across a coordinator restart). Inputs are fetched over the connection into
// a size-bounded local cache (no shared filesystem).

#include <atomic>
#include <cstdint>
#include <string>

#include "coordinator/curve.h"

namespace matscan::service {

struct WorkerOptions {
  std::string endpoint;   // the coordinator
  jobs::CurveKeys curve;  // its CURVE keys; empty = plaintext
  std::string worker_id;  // [host:pid]
  int slots = 1;          // tasks run at once (threads), 1..1024
  // Tasks held beyond the running ones, queued here: READY announces
  // slots + prefetch as the credit. Short tasks need it to keep the threads
  // busy across the round trip; long ones do not (prefetched tasks wait).
  int prefetch = 0;
  // The blob cache (worker/service/blob_cache.h), one worker's alone: what an
  // earlier run left there is adopted (blobs) or removed (downloads, scratch).
  std::string cache_dir;  // [/tmp/matscan-worker-<pid>]
  // Least recently used blobs are evicted beyond this; blobs of running tasks
  // never are, so with every blob in use the cache exceeds it for a while.
  uint64_t cache_bytes = 1ull << 30;
  int heartbeat_ms = 1000;
  int liveness = 3;
  int reconnect_min_ms = 250;  // backoff: doubled per failed session, with jitter
  int reconnect_max_ms = 8000;
  // A task running longer than this is no longer renewed: its lease runs out
  // and the coordinator retries it elsewhere (its late result is ignored).
  int time_limit_s = 3600;
  std::string Check() const;
};

struct WorkerStats {
  uint64_t tasks_run = 0, tasks_failed = 0, sessions = 0, bytes_fetched = 0;
};

// Serves until `stop` is set. Then, per the issue: tasks still running are
// handed back (DISCONNECT: the coordinator re-issues them) and it returns
// with them still on their threads (the caller exits the process).
WorkerStats RunWorker(const WorkerOptions& options, const std::atomic<bool>& stop);

}  // namespace matscan::service
