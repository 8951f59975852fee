#pragma once
// The coordinator: one process, one ZeroMQ ROUTER, one SQLite file and a
// blob store under its data directory (proto/PROTOCOL.md, storage/SCHEMA.md).
// It takes uploads and captures from clients, plans each capture's tasks,
// leases tasks to workers within their credit, and records results. It does
// no image maths: task bodies run in the workers.
//
// Durability: every turn of the poll loop is one transaction (group commit);
// replies and assignments of a turn are sent only after it is committed.

#include <atomic>
#include <chrono>
#include <cstdint>
#include <map>
#include <memory>
#include <string>

namespace matscan::coordinator {

struct CoordinatorOptions {
  // The data directory: DATA/matscan.db and the blob store. Created if missing.
  std::string data_dir;
  // Where the ROUTER binds, tcp://HOST:PORT (port 0 = ephemeral) or ipc://PATH.
  std::string bind = "tcp://127.0.0.1:0";
  // A non-loopback bind needs CURVE keys; without them it is refused unless
  // this is set (tests of the refusal's absence only).
  bool allow_remote = false;
  // Require CURVE: DATA/keys/coordinator.key must exist. CURVE is on whenever
  // that file exists (coordinator/curve.h): the ROUTER is a CURVE server whose
  // ZAP handler lets in only the keys of DATA/keys/allowed, and a non-loopback
  // bind is allowed.
  bool curve = false;
  // Heartbeat interval and liveness (a worker silent for liveness intervals is
  // dead; any message counts as a sign of life).
  int heartbeat_ms = 1000;
  int liveness = 3;
  // A task's lease; PROGRESS renews it. A lease that runs out (the per-task
  // time limit) fails that attempt.
  int lease_ms = 30000;
  // Attempts before a task is DEAD; the backoff before attempt 2, doubled per attempt.
  int max_attempts = 3;
  int backoff_ms = 1000;
  int max_backoff_ms = 60000;
  // When > 0, the database file may not grow beyond this (PRAGMA
  // max_page_count): a request that needs more is refused with ERROR
  // STORAGE_FULL and changes nothing (proto/PROTOCOL.md §7.4).
  uint64_t max_db_bytes = 0;
  // A blob (one file of a capture) may not exceed this.
  uint64_t max_blob_bytes = 1ull << 30;
  // Most messages handled in one turn (one commit).
  int max_messages_per_turn = 512;

  // "" when valid, else the field and the constraint it broke.
  std::string Check() const;
};

class CoordinatorError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

class Coordinator {
 public:
  // Opens the data directory and binds. Throws CoordinatorError (a bad
  // option, a refused bind, a database that cannot be opened).
  explicit Coordinator(const CoordinatorOptions& options);
  ~Coordinator();
  Coordinator(const Coordinator&) = delete;
  Coordinator& operator=(const Coordinator&) = delete;

  // The endpoint actually bound, e.g. tcp://127.0.0.1:40123.
  std::string endpoint() const;

  // Serves until `stop` is set (checked at least every 100 ms). Leases in
  // flight stay in the database, so the next start resumes them. Throws
  // CoordinatorError when the database fails (nothing acknowledged is lost).
  void Run(const std::atomic<bool>& stop);

  // True when the ROUTER is a CURVE server (keys configured).
  bool curve() const;

  // Counters (peers dropped by reason, messages, tasks leased, ...;
  // zap_accepted and zap_refused count CURVE handshakes).
  std::map<std::string, uint64_t> Counters() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace matscan::coordinator
