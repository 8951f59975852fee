#include "storage/dashboard.h"

#include <algorithm>
#include <map>

#include "storage/sqlite_db.h"

namespace matscan::storage {

std::string DashboardOptions::Check() const {
  if (window_ms < 1000) return "window_ms must be >= 1000";
  if (max_running < 0) return "max_running must be >= 0";
  if (max_failures < 0) return "max_failures must be >= 0";
  if (now_ms <= 0) return "now_ms must be > 0";
  return "";
}

namespace internal {
namespace {

// One snapshot for every statement: a read transaction unless one is open
// (the coordinator reads inside its turn's).
class ReadSnapshot {
 public:
  explicit ReadSnapshot(sqlite3* db) : db_(db), own_(sqlite3_get_autocommit(db) != 0) {
    if (own_) Statement(db_, "BEGIN").Run();
  }
  ~ReadSnapshot() {
    if (own_) sqlite3_exec(db_, "COMMIT", nullptr, nullptr, nullptr);
  }

 private:
  sqlite3* db_;
  bool own_;
};

// " AND <column> = ?N" when a batch is chosen.
std::string BatchFilter(int64_t batch_id, const char* column, int param) {
  return batch_id > 0 ? std::string(" AND ") + column + " = ?" + std::to_string(param) : "";
}

void SetRate(int64_t now_ms, int64_t window_ms, int64_t first_started_ms, BatchStatus* b) {
  if (first_started_ms <= 0) return;
  b->rate_window_ms = std::clamp<int64_t>(now_ms - first_started_ms, 1000, window_ms);
  if (b->objects_finished <= 0) return;
  b->objects_per_minute = 60000.0 * static_cast<double>(b->objects_finished) / static_cast<double>(b->rate_window_ms);
  const int64_t left = b->objects.Active();
  if (left > 0) {
    b->estimated_end_ms =
        now_ms + static_cast<int64_t>(static_cast<double>(left) * b->rate_window_ms / b->objects_finished);
  }
}

FailedTask ReadFailed(const Statement& s) {
  FailedTask f;
  f.task_id = s.Int(0);
  f.object_id = s.Int(1);
  f.object = s.Text(2);
  f.batch = s.Text(3);
  f.kind = s.Text(4);
  f.state = s.Text(5);
  f.attempts = static_cast<int>(s.Int(6));
  f.last_error = s.Text(7);
  f.finished_ms = s.Int(8);
  return f;
}

}  // namespace

Dashboard ReadDashboard(sqlite3* db, const DashboardOptions& o) {
  if (const std::string e = o.Check(); !e.empty()) throw StorageError("dashboard options: " + e);
  ReadSnapshot snapshot(db);
  Dashboard d;
  d.now_ms = o.now_ms;
  d.window_ms = o.window_ms;
  d.batch = o.batch;
  const int64_t since = o.now_ms - o.window_ms;

  int64_t batch_id = 0;
  if (!o.batch.empty()) {
    const std::optional<int64_t> id = BatchIdOf(db, o.batch);
    if (!id) throw StorageError("no batch '" + o.batch + "'");
    batch_id = *id;
  }
  std::map<int64_t, BatchStatus> batches;
  {
    Statement s(db, "SELECT id, name FROM batches WHERE 1" + BatchFilter(batch_id, "id", 1) + " ORDER BY id");
    if (batch_id) s.Bind(1, batch_id);
    while (s.Step()) {
      BatchStatus& b = batches[s.Int(0)];
      b.id = s.Int(0);
      b.name = s.Text(1);
    }
  }
  // Objects by batch and state (covering index objects_by_batch_state): an
  // ACTIVE object is running once one of its tasks was leased (started_ms).
  std::map<int64_t, int64_t> first_started;
  int64_t overall_first_started = 0;
  {
    Statement s(db,
                "SELECT batch_id, state, count(*), count(started_ms), min(started_ms) FROM objects WHERE 1" +
                    BatchFilter(batch_id, "batch_id", 1) + " GROUP BY batch_id, state");
    if (batch_id) s.Bind(1, batch_id);
    while (s.Step()) {
      auto it = batches.find(s.Int(0));
      if (it == batches.end()) continue;
      ObjectCounts& c = it->second.objects;
      const std::string state = s.Text(1);
      const int64_t n = s.Int(2), started = s.Int(3);
      if (state == "ACTIVE") {
        c.running += started;
        c.uploaded += n - started;
      } else if (state == "DONE") {
        c.done += n;
      } else if (state == "FAILED") {
        c.failed += n;
      } else if (state == "CANCELLED") {
        c.cancelled += n;
      }
      if (started > 0) {
        const int64_t first = s.Int(4);
        int64_t& f = first_started[it->first];
        if (f == 0 || first < f) f = first;
        if (overall_first_started == 0 || first < overall_first_started) overall_first_started = first;
      }
    }
  }
  // Tasks by kind and state (task_counts, kept by triggers: no scan).
  {
    std::map<std::pair<std::string, std::string>, int64_t> counts;
    Statement s(db, "SELECT kind, state, n FROM task_counts WHERE n > 0" + BatchFilter(batch_id, "batch_id", 1));
    if (batch_id) s.Bind(1, batch_id);
    while (s.Step()) counts[{s.Text(0), s.Text(1)}] += s.Int(2);
    for (const auto& [key, n] : counts) d.tasks.push_back({key.first, key.second, n});
  }
  // Finished within the window (tasks_finished, objects_finished: range scans
  // of the window only).
  int64_t tasks_of_no_batch = 0;
  {
    Statement s(db,
                std::string("SELECT coalesce(o.batch_id, 0), count(*) FROM tasks t ") +
                    (batch_id ? "JOIN" : "LEFT JOIN") +
                    " objects o ON o.id = t.object_id WHERE t.finished_ms >= ?1" +
                    BatchFilter(batch_id, "o.batch_id", 2) + " GROUP BY 1");
    s.Bind(1, since);
    if (batch_id) s.Bind(2, batch_id);
    while (s.Step()) {
      auto it = batches.find(s.Int(0));
      if (it != batches.end()) {
        it->second.tasks_finished += s.Int(1);
      } else {
        tasks_of_no_batch += s.Int(1);
      }
    }
  }
  {
    // INDEXED BY: grouping by batch_id tempts the planner into scanning all
    // of objects_by_batch instead of the window's range.
    Statement s(db, "SELECT batch_id, count(*) FROM objects INDEXED BY objects_finished WHERE finished_ms >= ?1" +
                        BatchFilter(batch_id, "batch_id", 2) + " GROUP BY batch_id");
    s.Bind(1, since);
    if (batch_id) s.Bind(2, batch_id);
    while (s.Step()) {
      auto it = batches.find(s.Int(0));
      if (it != batches.end()) it->second.objects_finished += s.Int(1);
    }
  }
  d.overall.name = o.batch.empty() ? "(all)" : o.batch;
  d.overall.tasks_finished = tasks_of_no_batch;
  for (auto& [id, b] : batches) {
    SetRate(o.now_ms, o.window_ms, first_started[id], &b);
    d.overall.objects.uploaded += b.objects.uploaded;
    d.overall.objects.running += b.objects.running;
    d.overall.objects.done += b.objects.done;
    d.overall.objects.failed += b.objects.failed;
    d.overall.objects.cancelled += b.objects.cancelled;
    d.overall.tasks_finished += b.tasks_finished;
    d.overall.objects_finished += b.objects_finished;
    d.batches.push_back(b);
  }
  SetRate(o.now_ms, o.window_ms, overall_first_started, &d.overall);

  // Workers and their current (LEASED) tasks: tasks_leased, a few rows.
  std::map<std::string, size_t> by_owner;
  {
    Statement s(db,
                "SELECT worker_id, host, slots, state, last_seen, "
                "CAST(round((julianday(last_seen) - 2440587.5) * 86400000) AS INTEGER), incarnation "
                "FROM workers WHERE state = 'CONNECTED' ORDER BY worker_id");
    while (s.Step()) {
      WorkerStatus w;
      w.worker_id = s.Text(0);
      w.host = s.Text(1);
      w.slots = static_cast<int>(s.Int(2));
      w.state = s.Text(3);
      w.last_seen = s.Text(4);
      w.last_seen_ms = s.Int(5);
      // The lease owner is worker_id/incarnation with the incarnation as the
      // worker sent it (uint64; stored as its int64 bits).
      by_owner[w.worker_id + "/" + std::to_string(static_cast<uint64_t>(s.Int(6)))] = d.workers.size();
      d.workers.push_back(std::move(w));
    }
  }
  {
    Statement s(db,
                "SELECT t.id, t.kind, coalesce(t.object_id, 0), coalesce(o.name, ''), t.attempt, "
                "coalesce(t.started_ms, 0), t.lease_owner FROM tasks t INDEXED BY tasks_leased "
                "LEFT JOIN objects o ON o.id = t.object_id WHERE t.state = 'LEASED' ORDER BY t.id");
    while (s.Step()) {
      auto it = by_owner.find(s.Text(6));
      if (it == by_owner.end()) continue;  // a lease of a worker no longer connected
      d.workers[it->second].tasks.push_back(
          {s.Int(0), s.Text(1), s.Int(2), s.Text(3), static_cast<int>(s.Int(4)), s.Int(5)});
    }
  }

  // Running objects, each with its progress (tasks_by_object_kind).
  d.running_total = d.overall.objects.running;
  {
    Statement s(db,
                "SELECT o.id, o.name, b.name, o.started_ms FROM objects o JOIN batches b ON b.id = o.batch_id "
                "WHERE o.state = 'ACTIVE' AND o.started_ms IS NOT NULL" +
                    BatchFilter(batch_id, "o.batch_id", 2) + " ORDER BY o.started_ms, o.id LIMIT ?1");
    s.Bind(1, static_cast<int64_t>(o.max_running));
    if (batch_id) s.Bind(2, batch_id);
    Statement counts(db, "SELECT count(*), coalesce(sum(state = 'DONE'), 0) FROM tasks WHERE object_id = ?1");
    Statement stage(db, "SELECT kind FROM tasks WHERE object_id = ?1 AND state <> 'DONE' ORDER BY id DESC LIMIT 1");
    while (s.Step()) {
      ObjectProgress p;
      p.id = s.Int(0);
      p.name = s.Text(1);
      p.batch = s.Text(2);
      p.started_ms = s.Int(3);
      counts.Bind(1, p.id);
      if (counts.Step()) {
        p.tasks_planned = counts.Int(0);
        p.tasks_done = counts.Int(1);
      }
      counts.Reset();
      stage.Bind(1, p.id);
      if (stage.Step()) p.stage = stage.Text(0);
      stage.Reset();
      d.running.push_back(std::move(p));
    }
  }

  // Failures: DEAD tasks, and tasks being retried after a failed attempt
  // (tasks_failing: only tasks with an error are in it).
  const std::string failed_select =
      "SELECT t.id, coalesce(t.object_id, 0), coalesce(o.name, ''), coalesce(b.name, ''), t.kind, t.state, "
      "t.attempt - t.retry_base, t.last_error, coalesce(t.finished_ms, 0) FROM tasks t "
      "LEFT JOIN objects o ON o.id = t.object_id LEFT JOIN batches b ON b.id = o.batch_id "
      "WHERE t.last_error <> '' AND ";
  {
    Statement s(db, failed_select + "t.state = 'DEAD'" + BatchFilter(batch_id, "o.batch_id", 2) +
                        " ORDER BY t.id DESC LIMIT ?1");
    s.Bind(1, static_cast<int64_t>(o.max_failures));
    if (batch_id) s.Bind(2, batch_id);
    while (s.Step()) d.dead.push_back(ReadFailed(s));
  }
  for (const TaskCount& c : d.tasks) {
    if (c.state == "DEAD") d.dead_total += c.count;
  }
  {
    Statement s(db, failed_select + "t.state IN ('PENDING', 'LEASED')" + BatchFilter(batch_id, "o.batch_id", 2) +
                        " ORDER BY t.id DESC LIMIT ?1");
    s.Bind(1, static_cast<int64_t>(o.max_failures));
    if (batch_id) s.Bind(2, batch_id);
    while (s.Step()) d.retrying.push_back(ReadFailed(s));
  }
  {
    Statement s(db, std::string("SELECT count(*) FROM tasks t ") + (batch_id ? "JOIN objects o ON o.id = t.object_id " : "") +
                        "WHERE t.last_error <> '' AND t.state IN ('PENDING', 'LEASED')" +
                        BatchFilter(batch_id, "o.batch_id", 1));
    if (batch_id) s.Bind(1, batch_id);
    if (s.Step()) d.retrying_total = s.Int(0);
  }
  return d;
}

}  // namespace internal

Dashboard ReadDashboard(const std::string& path, const DashboardOptions& options) {
  sqlite3* db = internal::OpenReadOnlyFile(path);
  struct Close {
    sqlite3* db;
    ~Close() { sqlite3_close(db); }
  } close{db};
  int version = 0;
  try {
    internal::Statement s(db, "PRAGMA user_version");
    if (s.Step()) version = static_cast<int>(s.Int(0));
  } catch (const StorageError&) {
    throw StorageError(path + ": not a matscan database");
  }
  if (version < 5) {
    throw StorageError(path + ": schema version " + std::to_string(version) +
                       " has no dashboard (not a coordinator's database, or one from before version 5: "
                       "start matscan-coordinator on it once to migrate it)");
  }
  try {
    return internal::ReadDashboard(db, options);
  } catch (const StorageError& e) {
    throw StorageError(path + ": " + e.what());
  }
}

}  // namespace matscan::storage
