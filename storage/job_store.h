#pragma once
// The job system's durable state (storage/SCHEMA.md, version 3): blobs,
// batches, objects, captures, tasks and workers in the same SQLite file as
// the training set. It knows nothing of the wire protocol: the coordinator
// calls it with plain values.
//
// Group commit: Begin() opens one BEGIN IMMEDIATE transaction that every
// write joins until Commit(); without Begin() each write is its own
// transaction. synchronous=FULL, so a returned Commit() is on disk. Every
// failure throws StorageError (one line, the statement in it).
//
// Task states: WAITING (reserved for dependencies of the task graph),
// PENDING (runnable once now >= not_before_ms), LEASED (owner, attempt,
// expiry), DONE (output stored), DEAD (attempts exhausted or not retryable,
// last_error kept), CANCELLED (its object was cancelled). A failed attempt
// with attempts left goes back to PENDING with last_error and a backoff.

#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "storage/dashboard.h"
#include "storage/database.h"

namespace matscan::storage {

struct NamedBlob {
  std::string name;    // a file name inside a capture
  std::string sha256;  // 64 lowercase hex digits
};

struct NewCapture {
  std::string batch;             // created on first use
  std::string object;            // the object's name
  std::string manifest_sha256;   // the capture's identity (a stored blob)
  std::vector<NamedBlob> files;  // every one a stored blob
  int priority = 0;
  std::string train_material;    // non-empty: a training scan of this material
  std::string train_family;
};

struct ObjectInfo {
  int64_t id = 0;
  std::string name, batch, state;
  int priority = 0;
  std::string train_material, train_family;  // a training scan when non-empty
  int64_t capture_id = 0;
  std::string manifest_sha256;
  std::vector<NamedBlob> files;
};

// One region of an object's material map, as stored (SCHEMA.md `regions`).
struct RegionRow {
  int region = 0;  // 1..
  int64_t points = 0, observations = 0;
  bool fitted = false;
  std::string material;  // the answer: a material name, or "unknown"
  std::string status;    // known, ambiguous, unknown
  double confidence = 0, distance = 0;
  std::string nearest;   // the nearest material compared (also when unknown)
  std::string signature, fit_report;  // serialized matscan.Signature / FitReport; empty = none
  double fit_ms = 0;
};

// An object's analysis, stored at once (SCHEMA.md `object_results`).
struct ObjectResult {
  int64_t points = 0;
  int segments_before_hac = 0, segments_after_hac = 0;
  std::string method;
  std::string dataset_sha256, map_sha256, ply_sha256;  // stored blobs
  std::string point_regions;                           // uint32 little-endian per point
  std::vector<std::string> pictures;                   // per view, stored blobs
  std::vector<RegionRow> regions;
};

struct CaptureIds {
  int64_t capture_id = 0;
  int64_t object_id = 0;
  bool duplicate = false;  // the capture was stored before; nothing was added
};

struct ClaimedTask {
  int64_t id = 0;
  int64_t object_id = 0;  // 0 when the task belongs to no object
  std::string kind;
  int attempt = 0;  // this attempt's number, 1 for the first
  std::string input;
};

struct LeasedTask {
  int64_t id = 0;
  int attempt = 0;
  std::string owner;
  int64_t expires_ms = 0;
};

struct TaskInfo {
  int64_t id = 0;
  int64_t object_id = 0;
  std::string kind;
  std::string state;
  int attempt = 0;
  std::string last_error;
  std::string output;
  std::string input;
};

// What a failed attempt leads to.
enum class AfterFailure { kRetry, kDead, kStale };

struct RetryPolicy {
  int max_attempts = 3;       // DEAD after this many failed attempts
  int64_t backoff_ms = 1000;  // before attempt 2; doubled per attempt
  int64_t max_backoff_ms = 60000;
  // False: the attempt was not the task's fault (its result was refused for
  // want of room, PROTOCOL.md §7.4): it is retried and does not count towards
  // max_attempts (retry_base is raised by one).
  bool counted = true;
};

class JobStore {
 public:
  virtual ~JobStore() = default;

  // --- Group commit -------------------------------------------------------
  virtual void Begin() = 0;
  virtual void Commit() = 0;
  virtual void Rollback() = 0;
  virtual bool InTransaction() const = 0;
  // Inside a transaction: a savepoint that one request's writes can be
  // undone to without losing the rest of the group.
  virtual void Savepoint() = 0;
  virtual void ReleaseSavepoint() = 0;
  virtual void RollbackToSavepoint() = 0;

  // --- Blobs (the bytes live in BlobStore; these are the records) ---------
  // Records a stored blob; false if it was recorded already.
  virtual bool RecordBlob(const std::string& sha256, uint64_t size) = 0;
  // Its recorded size, or nothing.
  virtual std::optional<uint64_t> BlobSize(const std::string& sha256) = 0;

  // --- Captures, batches, objects ----------------------------------------
  // Adds the capture (batch, object, files) unless a capture with the same
  // manifest exists, which is returned with duplicate = true. Throws
  // StorageError when a blob is not recorded or a name is empty.
  virtual CaptureIds AddCapture(const NewCapture& capture) = 0;
  // A new object of no capture (its tasks are added with AddTask) in
  // `batch`, created on first use; its id. Throws StorageError for an empty
  // batch or object name.
  virtual int64_t AddObject(const std::string& batch, const std::string& object, int priority) = 0;
  // The object's state (ACTIVE, DONE, FAILED, CANCELLED), or nothing.
  virtual std::optional<std::string> ObjectState(int64_t object_id) = 0;
  // The object with its batch, training-scan material and capture, or nothing.
  virtual std::optional<ObjectInfo> Object(int64_t object_id) = 0;
  // Stores the object's results (replacing any earlier ones). Throws
  // StorageError when a blob is not recorded or the object does not exist.
  virtual void StoreObjectResult(int64_t object_id, const ObjectResult& result) = 0;
  // The training set in the same file and on the same connection: its writes
  // join the open transaction (a training scan's sample is stored with the
  // result that made it).
  virtual Database& Training() = 0;

  // --- Tasks ---------------------------------------------------------------
  // A new PENDING task (object_id 0 = none); its object is ACTIVE again (the
  // task graph adds each stage when the one before it is DONE).
  virtual int64_t AddTask(int64_t object_id, const std::string& kind, const std::string& input,
                          int priority) = 0;
  // Atomically leases the runnable task of highest priority (then oldest) to
  // `owner` until now_ms + lease_ms, attempt + 1. `kinds` empty = any kind.
  virtual std::optional<ClaimedTask> ClaimTask(const std::string& owner, int64_t now_ms,
                                               int64_t lease_ms,
                                               const std::vector<std::string>& kinds) = 0;
  // Re-leases a LEASED task to `owner` (same attempt) until `expires_ms`;
  // false when the task is not LEASED at that attempt.
  virtual bool RenewLease(int64_t task_id, int attempt, const std::string& owner,
                          int64_t expires_ms) = 0;
  // DONE with `output` when LEASED at `attempt`, finished at `now_ms` (the
  // same clock as the lease's start: ClaimTask's now_ms); false (nothing
  // changed) when the result is stale (another attempt, or no longer leased).
  virtual bool CompleteTask(int64_t task_id, int attempt, const std::string& output,
                            int64_t now_ms) = 0;
  // A failed attempt: PENDING again after a backoff, DEAD when attempts are
  // exhausted or `retryable` is false; kStale when not LEASED at `attempt`.
  virtual AfterFailure FailTask(int64_t task_id, int attempt, const std::string& error,
                                bool retryable, int64_t now_ms, const RetryPolicy& policy) = 0;
  // Every LEASED task (a restart's recovery), soonest expiry first.
  virtual std::vector<LeasedTask> LeasedTasks() = 0;
  // LEASED tasks whose lease ended before `now_ms` (at most `limit`).
  virtual std::vector<LeasedTask> ExpiredLeases(int64_t now_ms, int limit) = 0;
  virtual std::optional<TaskInfo> Task(int64_t task_id) = 0;
  virtual std::vector<TaskInfo> ObjectTasks(int64_t object_id) = 0;
  // The object's tasks of `kind` (only those not DONE when `not_done`):
  // one indexed count, no inputs or outputs read.
  virtual int64_t CountObjectTasks(int64_t object_id, const std::string& kind, bool not_done) = 0;
  // (state, count) for every state that has tasks.
  virtual std::vector<std::pair<std::string, int64_t>> CountTasksByState() = 0;
  // Cancels the object and its not-yet-DONE tasks; the number of tasks
  // changed, or nothing when there is no such object.
  virtual std::optional<int> CancelObject(int64_t object_id) = 0;
  // Every DEAD or CANCELLED task of the object back to PENDING with
  // max_attempts more attempts (attempt numbers go on, so a late result of an
  // attempt before the retry is still stale); the object ACTIVE again.
  // Nothing when there is no such object.
  virtual std::optional<int> RetryObject(int64_t object_id) = 0;
  // One task back to PENDING with max_attempts more attempts (as RetryObject)
  // when it is DEAD or CANCELLED; its object ACTIVE again (a CANCELLED object
  // stays CANCELLED while another of its tasks is: RetryObject brings them
  // all back). Returns the state
  // the task was in (it changed only when that was DEAD or CANCELLED) and its
  // object (0: none), or nothing when there is no such task. A DONE task is
  // never changed.
  struct RetriedTask {
    std::string was;
    int64_t object_id = 0;
  };
  virtual std::optional<RetriedTask> RetryTask(int64_t task_id) = 0;
  struct Changed {
    int tasks = 0;
    int objects = 0;
  };
  // Every DEAD task back to PENDING as RetryTask, only those of the batch's
  // objects when `batch` is not empty (then nothing when there is no such
  // batch); `objects` counts the objects they belong to. Without a batch
  // every task row is read (no index on DEAD tasks).
  virtual std::optional<Changed> RetryDeadTasks(const std::string& batch) = 0;
  // Cancels every ACTIVE object of the batch as CancelObject; nothing when
  // there is no such batch.
  virtual std::optional<Changed> CancelBatch(const std::string& batch) = 0;

  // --- Workers -------------------------------------------------------------
  virtual void WorkerSeen(const std::string& worker_id, uint64_t incarnation,
                          const std::string& host, int slots) = 0;
  virtual void WorkerGone(const std::string& worker_id) = 0;
  // The time each CONNECTED worker was last heard from (wall-clock ms), as
  // `workers.last_seen`: one statement per worker, joining the open
  // transaction (the coordinator calls it every few seconds, not per message).
  virtual void WorkersHeard(const std::vector<std::pair<std::string, int64_t>>& heard) = 0;

  // --- The operator's dashboard ----------------------------------------------
  // storage/dashboard.h's reads on this store's connection (inside an open
  // transaction they see its writes).
  virtual Dashboard ReadDashboard(const DashboardOptions& options) = 0;
};

struct JobStoreOptions {
  // When > 0, PRAGMA max_page_count on the connection after its migrations:
  // the file may not grow beyond this many bytes (rounded down to pages; a
  // file already larger keeps its size as the limit). A write that needs
  // more fails with StorageFull and changes nothing.
  uint64_t max_bytes = 0;
};

// Opens (creating and migrating) the database at `path` (":memory:" too).
std::unique_ptr<JobStore> OpenJobStore(const std::string& path, const JobStoreOptions& options = {});

}  // namespace matscan::storage
