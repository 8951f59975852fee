#pragma once
// The operator's dashboard (`matscan status`, `matscan watch`): one read of
// the job system's state, the same SQL whether the coordinator answers it on
// its own connection (JobStore::ReadDashboard, inside its turn) or the CLI
// reads the database file while the coordinator is down (ReadDashboard
// below, read-only). Plain values: no protocol here (the coordinator converts
// them to its STATUS reply).
//
// Every read is an index lookup or a covering-index scan (storage/SCHEMA.md,
// version 5): per-batch task counts come from `task_counts` (kept by
// triggers), objects by state from `objects_by_batch_state`, the last
// minutes' throughput from `tasks_finished` / `objects_finished`, workers'
// current tasks from `tasks_leased`, failures from `tasks_failing`.

#include <cstdint>
#include <string>
#include <vector>

namespace matscan::storage {

struct DashboardOptions {
  // Only this batch (by name); empty = every batch.
  std::string batch;
  // "Now" on the wall clock (ms since the epoch) of whoever reads: the
  // throughput window ends here.
  int64_t now_ms = 0;
  // The throughput window, and the rate the estimated end is based on.
  int64_t window_ms = 5 * 60 * 1000;
  // At most this many running objects and failed tasks are listed (all are counted).
  int max_running = 20;
  int max_failures = 10;

  // "" when valid, else the field and the constraint it broke.
  std::string Check() const;
};

// An object's state as the dashboard splits it: ACTIVE objects none of whose
// tasks was leased yet are `uploaded`, the other ACTIVE ones `running`.
struct ObjectCounts {
  int64_t uploaded = 0, running = 0, done = 0, failed = 0, cancelled = 0;
  int64_t Total() const { return uploaded + running + done + failed + cancelled; }
  int64_t Active() const { return uploaded + running; }
};

struct BatchStatus {
  int64_t id = 0;  // 0 for `overall`
  std::string name;
  ObjectCounts objects;
  // Finished within the window: tasks (DONE or DEAD), objects (DONE or FAILED).
  int64_t tasks_finished = 0, objects_finished = 0;
  // The window the rate is over: window_ms, or less when the batch's first
  // object started more recently (ms).
  int64_t rate_window_ms = 0;
  // objects_finished per minute over rate_window_ms; 0 = no rate.
  double objects_per_minute = 0;
  // now + the ACTIVE objects / that rate (wall-clock ms); 0 = unknown (no
  // rate, or nothing left: then `objects.Active()` is 0).
  int64_t estimated_end_ms = 0;
};

struct TaskCount {
  std::string kind, state;
  int64_t count = 0;
};

struct CurrentTask {
  int64_t task_id = 0;
  std::string kind;
  int64_t object_id = 0;  // 0: a task of no object
  std::string object;
  int attempt = 0;
  int64_t started_ms = 0;
};

struct WorkerStatus {
  std::string worker_id, host, state;  // CONNECTED or GONE
  int slots = 0;
  std::string last_seen;     // ISO 8601 UTC, as stored
  int64_t last_seen_ms = 0;  // the same, in ms since the epoch
  std::vector<CurrentTask> tasks;  // its LEASED tasks
};

struct ObjectProgress {
  int64_t id = 0;
  std::string name, batch;
  int64_t tasks_done = 0, tasks_planned = 0;  // of the tasks planned so far
  std::string stage;  // the kind of its newest task not DONE ('' when none)
  int64_t started_ms = 0;
};

struct FailedTask {
  int64_t task_id = 0, object_id = 0;
  std::string object, batch, kind, state;  // DEAD, or PENDING/LEASED: being retried
  int attempts = 0;  // since the object's last retry
  std::string last_error;
  int64_t finished_ms = 0;  // DEAD: when; 0 otherwise
};

struct Dashboard {
  int64_t now_ms = 0, window_ms = 0;
  std::string batch;                  // the filter, '' = every batch
  std::vector<BatchStatus> batches;   // by id (only the filter's with one)
  BatchStatus overall;                // the sum of `batches` (tasks of no object included)
  std::vector<TaskCount> tasks;       // by kind then state, of the batches shown
  std::vector<WorkerStatus> workers;  // CONNECTED, by id
  std::vector<ObjectProgress> running;  // running objects, earliest started first
  int64_t running_total = 0;
  std::vector<FailedTask> dead;       // newest first
  int64_t dead_total = 0;
  std::vector<FailedTask> retrying;   // tasks with a failed attempt, waiting for the next
  int64_t retrying_total = 0;
};

// Reads the dashboard from the database file at `path` through a read-only
// connection (never created, never written; WAL: works while the coordinator
// writes, and while it is down). Throws StorageError naming the path when it
// is missing or older than schema version 5 (open it with the coordinator
// once to migrate), and naming the batch when `options.batch` does not exist.
Dashboard ReadDashboard(const std::string& path, const DashboardOptions& options);

}  // namespace matscan::storage
