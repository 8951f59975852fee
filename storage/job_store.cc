#include "storage/job_store.h"

#include <algorithm>
#include <map>
#include <set>

#include "storage/sqlite_db.h"

namespace matscan::storage {
namespace {

using internal::Statement;

// A cached statement, reset (bindings cleared) when the use ends, so no
// statement is left active between calls.
class Use {
 public:
  explicit Use(Statement& s) : s_(s) {}
  ~Use() { s_.Reset(); }
  Statement* operator->() { return &s_; }
  Statement& operator*() { return s_; }

 private:
  Statement& s_;
};

class SqliteJobStore final : public JobStore {
 public:
  SqliteJobStore(const std::string& path, const JobStoreOptions& options)
      : conn_(path), db_(conn_.get()), training_(internal::DatabaseOn(conn_)) {
    if (options.max_bytes > 0) {
      internal::Statement page_size(db_, "PRAGMA page_size");
      page_size.Step();
      const int64_t pages = static_cast<int64_t>(options.max_bytes / static_cast<uint64_t>(std::max<int64_t>(1, page_size.Int(0))));
      conn_.Exec("PRAGMA max_page_count = " + std::to_string(std::max<int64_t>(1, pages)));
    }
  }

  void Begin() override {
    if (conn_.InOpenTransaction()) throw StorageError("Begin: a transaction is already open");
    conn_.Exec("BEGIN IMMEDIATE");
  }
  void Commit() override { conn_.Exec("COMMIT"); }
  void Rollback() override {
    if (conn_.InOpenTransaction()) conn_.Exec("ROLLBACK");
  }
  bool InTransaction() const override { return conn_.InOpenTransaction(); }
  void Savepoint() override { conn_.Exec("SAVEPOINT request"); }
  void ReleaseSavepoint() override { conn_.Exec("RELEASE request"); }
  void RollbackToSavepoint() override { conn_.Exec("ROLLBACK TO request; RELEASE request"); }

  bool RecordBlob(const std::string& sha256, uint64_t size) override {
    bool added = false;
    conn_.InTransaction([&] {
      Use s(
          Prep("INSERT INTO blobs (sha256, size) VALUES (?1, ?2) ON CONFLICT(sha256) DO NOTHING"));
      s->Bind(1, sha256).Bind(2, static_cast<int64_t>(size)).Run();
      added = sqlite3_changes(db_) > 0;
    });
    return added;
  }

  std::optional<uint64_t> BlobSize(const std::string& sha256) override {
    Use s(Prep("SELECT size FROM blobs WHERE sha256 = ?1"));
    s->Bind(1, sha256);
    if (!s->Step()) return std::nullopt;
    return static_cast<uint64_t>(s->Int(0));
  }

  CaptureIds AddCapture(const NewCapture& c) override {
    if (c.batch.empty()) throw StorageError("a capture needs a batch name");
    if (c.object.empty()) throw StorageError("a capture needs an object name");
    CaptureIds ids;
    conn_.InTransaction([&] {
      {
        Use s(Prep("SELECT id, object_id FROM captures WHERE manifest_sha256 = ?1"));
        s->Bind(1, c.manifest_sha256);
        if (s->Step()) {
          ids.capture_id = s->Int(0);
          ids.object_id = s->Int(1);
          ids.duplicate = true;
          return;
        }
      }
      if (!BlobSize(c.manifest_sha256))
        throw StorageError("manifest blob " + c.manifest_sha256 + " is not stored");
      for (const NamedBlob& f : c.files) {
        if (f.name.empty()) throw StorageError("a capture file needs a name");
        if (!BlobSize(f.sha256))
          throw StorageError("file " + f.name + ": blob " + f.sha256 + " is not stored");
      }
      ids.object_id = InsertObject(c.batch, c.object, c.priority, c.train_material, c.train_family);
      {
        Use s(Prep("INSERT INTO captures (object_id, manifest_sha256) VALUES (?1, ?2)"));
        s->Bind(1, ids.object_id).Bind(2, c.manifest_sha256).Run();
        ids.capture_id = sqlite3_last_insert_rowid(db_);
      }
      Use s(Prep("INSERT INTO capture_files (capture_id, name, sha256) VALUES (?1, ?2, ?3)"));
      for (const NamedBlob& f : c.files) {
        s->Bind(1, ids.capture_id).Bind(2, f.name).Bind(3, f.sha256).Run();
        s->Reset();
      }
    });
    return ids;
  }

  int64_t AddObject(const std::string& batch, const std::string& object, int priority) override {
    if (batch.empty()) throw StorageError("an object needs a batch name");
    if (object.empty()) throw StorageError("an object needs a name");
    int64_t id = 0;
    conn_.InTransaction([&] { id = InsertObject(batch, object, priority, "", ""); });
    return id;
  }

  std::optional<std::string> ObjectState(int64_t object_id) override {
    Use s(Prep("SELECT state FROM objects WHERE id = ?1"));
    s->Bind(1, object_id);
    if (!s->Step()) return std::nullopt;
    return s->Text(0);
  }

  std::optional<ObjectInfo> Object(int64_t object_id) override {
    ObjectInfo o;
    {
      Use s(Prep(
          "SELECT o.id, o.name, b.name, o.state, o.priority, coalesce(o.train_material, ''), "
          "o.train_family, coalesce(c.id, 0), coalesce(c.manifest_sha256, '') FROM objects o "
          "JOIN batches b ON b.id = o.batch_id LEFT JOIN captures c ON c.object_id = o.id "
          "WHERE o.id = ?1"));
      s->Bind(1, object_id);
      if (!s->Step()) return std::nullopt;
      o.id = s->Int(0);
      o.name = s->Text(1);
      o.batch = s->Text(2);
      o.state = s->Text(3);
      o.priority = static_cast<int>(s->Int(4));
      o.train_material = s->Text(5);
      o.train_family = s->Text(6);
      o.capture_id = s->Int(7);
      o.manifest_sha256 = s->Text(8);
    }
    Use f(Prep("SELECT name, sha256 FROM capture_files WHERE capture_id = ?1 ORDER BY name"));
    f->Bind(1, o.capture_id);
    while (f->Step()) o.files.push_back({f->Text(0), f->Text(1)});
    return o;
  }

  void StoreObjectResult(int64_t object_id, const ObjectResult& r) override {
    conn_.InTransaction([&] {
      for (const char* table : {"regions", "object_pictures", "object_results"}) {
        Use d(Prep(std::string("DELETE FROM ") + table + " WHERE object_id = ?1"));
        d->Bind(1, object_id).Run();
      }
      {
        Use s(Prep(
            "INSERT INTO object_results (object_id, points, regions, segments_before_hac, "
            "segments_after_hac, method, dataset_sha256, map_sha256, ply_sha256, point_regions) "
            "VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10)"));
        s->Bind(1, object_id)
            .Bind(2, r.points)
            .Bind(3, static_cast<int64_t>(r.regions.size()))
            .Bind(4, static_cast<int64_t>(r.segments_before_hac))
            .Bind(5, static_cast<int64_t>(r.segments_after_hac))
            .Bind(6, r.method)
            .Bind(7, r.dataset_sha256)
            .Bind(8, r.map_sha256)
            .Bind(9, r.ply_sha256)
            .BindBlob(10, r.point_regions)
            .Run();
      }
      {
        Use s(Prep("INSERT INTO object_pictures (object_id, view, sha256) VALUES (?1, ?2, ?3)"));
        for (size_t v = 0; v < r.pictures.size(); ++v) {
          s->Bind(1, object_id).Bind(2, static_cast<int64_t>(v)).Bind(3, r.pictures[v]).Run();
          s->Reset();
        }
      }
      Use s(Prep(
          "INSERT INTO regions (object_id, region, points, observations, fitted, material, status, "
          "confidence, distance, nearest, signature, fit_report, fit_ms) "
          "VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13)"));
      for (const RegionRow& g : r.regions) {
        s->Bind(1, object_id)
            .Bind(2, static_cast<int64_t>(g.region))
            .Bind(3, g.points)
            .Bind(4, g.observations)
            .Bind(5, static_cast<int64_t>(g.fitted))
            .Bind(6, g.material)
            .Bind(7, g.status)
            .Bind(8, g.confidence)
            .Bind(9, g.distance)
            .Bind(10, g.nearest);
        if (g.signature.empty()) {
          s->BindNull(11);
        } else {
          s->BindBlob(11, g.signature);
        }
        if (g.fit_report.empty()) {
          s->BindNull(12);
        } else {
          s->BindBlob(12, g.fit_report);
        }
        s->Bind(13, g.fit_ms).Run();
        s->Reset();
      }
    });
  }

  Database& Training() override { return *training_; }

  int64_t AddTask(int64_t object_id, const std::string& kind, const std::string& input,
                  int priority) override {
    if (kind.empty()) throw StorageError("a task needs a kind");
    int64_t id = 0;
    conn_.InTransaction([&] {
      Use s(Prep("INSERT INTO tasks (object_id, kind, input, priority) VALUES (?1, ?2, ?3, ?4)"));
      if (object_id > 0) s->Bind(1, object_id);
      s->Bind(2, kind).BindBlob(3, input).Bind(4, static_cast<int64_t>(priority)).Run();
      id = sqlite3_last_insert_rowid(db_);
      if (object_id > 0) UpdateObjectState(object_id, std::nullopt);  // a new stage: ACTIVE again
    });
    return id;
  }

  std::optional<ClaimedTask> ClaimTask(const std::string& owner, int64_t now_ms, int64_t lease_ms,
                                       const std::vector<std::string>& kinds) override {
    std::optional<ClaimedTask> claimed;
    conn_.InTransaction([&] {
      // One statement: the choice and the lease cannot be split by another writer.
      std::string kind_filter;
      if (!kinds.empty()) {
        kind_filter = " AND kind IN (";
        for (size_t i = 0; i < kinds.size(); ++i)
          kind_filter += (i ? ", ?" : "?") + std::to_string(i + 4);
        kind_filter += ")";
      }
      // The tasks whose backoff has ended become ready first (each once: its
      // not-before time goes to 0), then the claim is the first entry of
      // tasks_ready that matches, in its order (priority, id). Tasks still
      // waiting are never read: with one index over all PENDING tasks every
      // claim that found nothing runnable walked every waiting task, and a
      // claim over the ended backoffs by their time would sort them all
      // (SCHEMA.md, v6).
      {
        Use ready(Prep("UPDATE tasks INDEXED BY tasks_backoff SET not_before_ms = 0 "
                       "WHERE state = 'PENDING' AND not_before_ms <> 0 AND not_before_ms <= ?1"));
        ready->Bind(1, now_ms).Run();
      }
      const std::string sql =
          "UPDATE tasks SET state = 'LEASED', attempt = attempt + 1, lease_owner = ?1, "
          "lease_expires_ms = ?2, started_ms = ?3, finished_ms = NULL "
          "WHERE id = (SELECT id FROM tasks INDEXED BY tasks_ready "
          "WHERE state = 'PENDING' AND not_before_ms = 0" +
          kind_filter +
          " ORDER BY priority DESC, id LIMIT 1) "
          "RETURNING id, coalesce(object_id, 0), kind, attempt, input";
      Use s(Prep(sql));
      s->Bind(1, owner).Bind(2, now_ms + lease_ms).Bind(3, now_ms);
      for (size_t i = 0; i < kinds.size(); ++i) s->Bind(static_cast<int>(i + 4), kinds[i]);
      if (!s->Step()) return;
      ClaimedTask t;
      t.id = s->Int(0);
      t.object_id = s->Int(1);
      t.kind = s->Text(2);
      t.attempt = static_cast<int>(s->Int(3));
      t.input = s->Blob(4);
      s->Run();
      if (t.object_id > 0) {
        // The object's first lease: it is running from now (matscan status).
        Use o(Prep("UPDATE objects SET started_ms = ?2 WHERE id = ?1 AND started_ms IS NULL"));
        o->Bind(1, t.object_id).Bind(2, now_ms).Run();
      }
      claimed = std::move(t);
    });
    return claimed;
  }

  bool RenewLease(int64_t task_id, int attempt, const std::string& owner,
                  int64_t expires_ms) override {
    bool renewed = false;
    conn_.InTransaction([&] {
      Use s(
          Prep("UPDATE tasks SET lease_owner = ?3, lease_expires_ms = ?4 "
               "WHERE id = ?1 AND attempt = ?2 AND state = 'LEASED'"));
      s->Bind(1, task_id)
          .Bind(2, static_cast<int64_t>(attempt))
          .Bind(3, owner)
          .Bind(4, expires_ms)
          .Run();
      renewed = sqlite3_changes(db_) > 0;
    });
    return renewed;
  }

  bool CompleteTask(int64_t task_id, int attempt, const std::string& output,
                    int64_t now_ms) override {
    bool done = false;
    conn_.InTransaction([&] {
      int64_t object_id = 0;
      {
        Use s(
            Prep("UPDATE tasks SET state = 'DONE', output = ?3, lease_owner = NULL, "
                 "lease_expires_ms = NULL, last_error = '', "
                 "finished_at = strftime('%Y-%m-%dT%H:%M:%fZ', ?4 / 1000.0, 'unixepoch'), "
                 "finished_ms = ?4 "
                 "WHERE id = ?1 AND attempt = ?2 AND state = 'LEASED' RETURNING "
                 "coalesce(object_id, 0)"));
        s->Bind(1, task_id).Bind(2, static_cast<int64_t>(attempt)).BindBlob(3, output).Bind(4, now_ms);
        if (!s->Step()) return;
        object_id = s->Int(0);
        s->Run();
      }
      done = true;
      if (object_id > 0) UpdateObjectState(object_id, now_ms);
    });
    return done;
  }

  AfterFailure FailTask(int64_t task_id, int attempt, const std::string& error, bool retryable,
                        int64_t now_ms, const RetryPolicy& policy) override {
    AfterFailure after = AfterFailure::kStale;
    conn_.InTransaction([&] {
      int64_t base = 0;  // attempts before the object's last retry
      {
        Use s(Prep(
            "SELECT retry_base FROM tasks WHERE id = ?1 AND attempt = ?2 AND state = 'LEASED'"));
        s->Bind(1, task_id).Bind(2, static_cast<int64_t>(attempt));
        if (!s->Step()) return;
        base = s->Int(0);
      }
      const int64_t since_retry = attempt - base;
      const bool dead = policy.counted && (!retryable || since_retry >= policy.max_attempts);
      int64_t backoff = policy.backoff_ms;
      for (int64_t i = 1; i < since_retry && backoff < policy.max_backoff_ms; ++i) backoff *= 2;
      backoff = std::min(backoff, policy.max_backoff_ms);
      int64_t object_id = 0;
      {
        Use s(Prep(
            "UPDATE tasks SET state = ?3, not_before_ms = ?4, last_error = ?5, lease_owner = NULL, "
            "lease_expires_ms = NULL, retry_base = retry_base + ?7, finished_at = CASE WHEN ?3 = "
            "'DEAD' "
            "THEN strftime('%Y-%m-%dT%H:%M:%fZ', ?6 / 1000.0, 'unixepoch') END, "
            "finished_ms = CASE WHEN ?3 = 'DEAD' THEN ?6 END "
            "WHERE id = ?1 AND attempt = ?2 AND state = 'LEASED' RETURNING coalesce(object_id, "
            "0)"));
        s->Bind(1, task_id)
            .Bind(2, static_cast<int64_t>(attempt))
            .Bind(3, std::string(dead ? "DEAD" : "PENDING"))
            .Bind(4, now_ms + backoff)
            .Bind(5, error)
            .Bind(6, now_ms)
            .Bind(7, int64_t{policy.counted ? 0 : 1});
        if (!s->Step()) return;
        object_id = s->Int(0);
        s->Run();
      }
      after = dead ? AfterFailure::kDead : AfterFailure::kRetry;
      if (object_id > 0 && dead) UpdateObjectState(object_id, now_ms);
    });
    return after;
  }

  std::vector<LeasedTask> LeasedTasks() override {
    Use s(
        Prep("SELECT id, attempt, lease_owner, lease_expires_ms FROM tasks WHERE state = 'LEASED' "
             "ORDER BY lease_expires_ms"));
    std::vector<LeasedTask> out;
    while (s->Step())
      out.push_back({s->Int(0), static_cast<int>(s->Int(1)), s->Text(2), s->Int(3)});
    return out;
  }

  std::vector<LeasedTask> ExpiredLeases(int64_t now_ms, int limit) override {
    Use s(
        Prep("SELECT id, attempt, lease_owner, lease_expires_ms FROM tasks WHERE state = 'LEASED' "
             "AND lease_expires_ms < ?1 ORDER BY lease_expires_ms LIMIT ?2"));
    s->Bind(1, now_ms).Bind(2, static_cast<int64_t>(limit));
    std::vector<LeasedTask> out;
    while (s->Step())
      out.push_back({s->Int(0), static_cast<int>(s->Int(1)), s->Text(2), s->Int(3)});
    return out;
  }

  std::optional<TaskInfo> Task(int64_t task_id) override {
    Use s(Prep(std::string(kTaskSelect) + " WHERE id = ?1"));
    s->Bind(1, task_id);
    if (!s->Step()) return std::nullopt;
    return ReadTask(*s);
  }

  std::vector<TaskInfo> ObjectTasks(int64_t object_id) override {
    Use s(Prep(std::string(kTaskSelect) + " WHERE object_id = ?1 ORDER BY id"));
    s->Bind(1, object_id);
    std::vector<TaskInfo> out;
    while (s->Step()) out.push_back(ReadTask(*s));
    return out;
  }

  int64_t CountObjectTasks(int64_t object_id, const std::string& kind, bool not_done) override {
    Use s(Prep("SELECT count(*) FROM tasks WHERE object_id = ?1 AND kind = ?2 AND (?3 = 0 OR state != 'DONE')"));
    s->Bind(1, object_id).Bind(2, kind).Bind(3, static_cast<int64_t>(not_done));
    s->Step();
    return s->Int(0);
  }

  std::vector<std::pair<std::string, int64_t>> CountTasksByState() override {
    // task_counts is kept by the schema's triggers (version 5): no scan.
    Use s(Prep("SELECT state, sum(n) FROM task_counts GROUP BY state HAVING sum(n) > 0 ORDER BY state"));
    std::vector<std::pair<std::string, int64_t>> out;
    while (s->Step()) out.emplace_back(s->Text(0), s->Int(1));
    return out;
  }

  std::optional<int> CancelObject(int64_t object_id) override {
    std::optional<int> changed;
    conn_.InTransaction([&] {
      if (!ObjectState(object_id)) return;
      changed = CancelObjectTasks(object_id);
    });
    return changed;
  }

  std::optional<int> RetryObject(int64_t object_id) override {
    std::optional<int> changed;
    conn_.InTransaction([&] {
      if (!ObjectState(object_id)) return;
      {
        Use s(Prep(std::string(kRetrySet) + "WHERE object_id = ?1 AND state IN ('DEAD', 'CANCELLED')"));
        s->Bind(1, object_id).Run();
        changed = sqlite3_changes(db_);
      }
      // Nothing to retry (e.g. a DONE object): its state and times stay.
      if (*changed > 0) UpdateObjectState(object_id, std::nullopt);
    });
    return changed;
  }

  std::optional<RetriedTask> RetryTask(int64_t task_id) override {
    std::optional<RetriedTask> out;
    conn_.InTransaction([&] {
      {
        Use s(Prep("SELECT state, coalesce(object_id, 0) FROM tasks WHERE id = ?1"));
        s->Bind(1, task_id);
        if (!s->Step()) return;
        out = RetriedTask{s->Text(0), s->Int(1)};
      }
      if (out->was != "DEAD" && out->was != "CANCELLED") return;
      {
        Use s(Prep(std::string(kRetrySet) + "WHERE id = ?1 AND state IN ('DEAD', 'CANCELLED')"));
        s->Bind(1, task_id).Run();
      }
      if (out->object_id > 0) UpdateObjectState(out->object_id, std::nullopt);
    });
    return out;
  }

  std::optional<Changed> RetryDeadTasks(const std::string& batch) override {
    std::optional<Changed> changed;
    conn_.InTransaction([&] {
      std::optional<int64_t> batch_id;
      if (!batch.empty() && !(batch_id = BatchId(batch))) return;
      std::set<int64_t> objects;
      {
        // With a batch: its objects (objects_by_batch), then their tasks
        // (tasks_by_object_kind); without: every task row.
        Use s(Prep(std::string(kRetrySet) +
                   (batch_id ? "WHERE state = 'DEAD' AND object_id IN (SELECT id FROM objects WHERE batch_id = ?1 "
                               "AND state != 'CANCELLED') "
                             : "WHERE state = 'DEAD' AND (object_id IS NULL OR object_id NOT IN "
                               "(SELECT id FROM objects WHERE state = 'CANCELLED')) ") +
                   "RETURNING coalesce(object_id, 0)"));
        if (batch_id) s->Bind(1, *batch_id);
        changed.emplace();
        while (s->Step()) {
          ++changed->tasks;
          if (s->Int(0) > 0) objects.insert(s->Int(0));
        }
      }
      for (int64_t object_id : objects) UpdateObjectState(object_id, std::nullopt);
      changed->objects = static_cast<int>(objects.size());
    });
    return changed;
  }

  std::optional<Changed> CancelBatch(const std::string& batch) override {
    std::optional<Changed> changed;
    conn_.InTransaction([&] {
      const std::optional<int64_t> batch_id = BatchId(batch);
      if (!batch_id) return;
      std::vector<int64_t> active;
      {
        Use s(Prep("SELECT id FROM objects WHERE batch_id = ?1 AND state = 'ACTIVE' ORDER BY id"));
        s->Bind(1, *batch_id);
        while (s->Step()) active.push_back(s->Int(0));
      }
      changed.emplace();
      for (int64_t object_id : active) changed->tasks += CancelObjectTasks(object_id);
      changed->objects = static_cast<int>(active.size());
    });
    return changed;
  }

  void WorkerSeen(const std::string& worker_id, uint64_t incarnation, const std::string& host,
                  int slots) override {
    conn_.InTransaction([&] {
      Use s(
          Prep("INSERT INTO workers (worker_id, incarnation, host, slots) VALUES (?1, ?2, ?3, ?4) "
               "ON CONFLICT(worker_id) DO UPDATE SET incarnation = ?2, host = ?3, slots = ?4, "
               "state = 'CONNECTED', last_seen = strftime('%Y-%m-%dT%H:%M:%fZ', 'now')"));
      s->Bind(1, worker_id)
          .Bind(2, static_cast<int64_t>(incarnation))
          .Bind(3, host)
          .Bind(4, static_cast<int64_t>(slots));
      s->Run();
    });
  }

  void WorkersHeard(const std::vector<std::pair<std::string, int64_t>>& heard) override {
    if (heard.empty()) return;
    conn_.InTransaction([&] {
      Use s(Prep(
          "UPDATE workers SET last_seen = strftime('%Y-%m-%dT%H:%M:%fZ', ?2 / 1000.0, 'unixepoch') "
          "WHERE worker_id = ?1 AND state = 'CONNECTED'"));
      for (const auto& [worker_id, ms] : heard) {
        s->Bind(1, worker_id).Bind(2, ms).Run();
        s->Reset();
      }
    });
  }

  Dashboard ReadDashboard(const DashboardOptions& options) override {
    return internal::ReadDashboard(db_, options);
  }

  void WorkerGone(const std::string& worker_id) override {
    conn_.InTransaction([&] {
      Use s(Prep(
          "UPDATE workers SET state = 'GONE', last_seen = strftime('%Y-%m-%dT%H:%M:%fZ', 'now') "
          "WHERE worker_id = ?1"));
      s->Bind(1, worker_id).Run();
    });
  }

 private:
  // A retry: PENDING at once, the attempts counted afresh from here.
  static constexpr const char* kRetrySet =
      "UPDATE tasks SET state = 'PENDING', retry_base = attempt, not_before_ms = 0, "
      "finished_at = NULL ";

  std::optional<int64_t> BatchId(const std::string& name) { return internal::BatchIdOf(db_, name); }

  // The object's tasks that are not DONE, then the object, CANCELLED; the
  // number of tasks changed.
  int CancelObjectTasks(int64_t object_id) {
    int changed = 0;
    {
      Use s(Prep(
          "UPDATE tasks SET state = 'CANCELLED', lease_owner = NULL, lease_expires_ms = NULL, "
          "finished_at = strftime('%Y-%m-%dT%H:%M:%fZ', 'now') "
          "WHERE object_id = ?1 AND state IN ('WAITING', 'PENDING', 'LEASED')"));
      s->Bind(1, object_id).Run();
      changed = sqlite3_changes(db_);
    }
    Use s(
        Prep("UPDATE objects SET state = 'CANCELLED', finished_ms = NULL, updated_at = "
             "strftime('%Y-%m-%dT%H:%M:%fZ', 'now') "
             "WHERE id = ?1"));
    s->Bind(1, object_id).Run();
    return changed;
  }

  static constexpr const char* kTaskSelect =
      "SELECT id, coalesce(object_id, 0), kind, state, attempt, last_error, coalesce(output, x''), "
      "input FROM tasks";

  static TaskInfo ReadTask(const Statement& s) {
    TaskInfo t;
    t.id = s.Int(0);
    t.object_id = s.Int(1);
    t.kind = s.Text(2);
    t.state = s.Text(3);
    t.attempt = static_cast<int>(s.Int(4));
    t.last_error = s.Text(5);
    t.output = s.Blob(6);
    t.input = s.Blob(7);
    return t;
  }

  // ACTIVE while any task can still run, FAILED once one is DEAD and none
  // can run, DONE when every task is DONE. A CANCELLED object stays so.
  // finished_ms: when it became DONE or FAILED (`now_ms`), NULL while ACTIVE.
  void UpdateObjectState(int64_t object_id, std::optional<int64_t> now_ms) {
    Use s(
        Prep("UPDATE objects SET updated_at = strftime('%Y-%m-%dT%H:%M:%fZ', 'now'), state = n.state, "
             "finished_ms = CASE WHEN n.state = 'ACTIVE' THEN NULL "
             "WHEN objects.state = n.state THEN objects.finished_ms ELSE ?2 END "
             "FROM (SELECT CASE WHEN sum(state IN ('WAITING', 'PENDING', 'LEASED')) > 0 THEN 'ACTIVE' "
             "WHEN sum(state = 'DEAD') > 0 THEN 'FAILED' ELSE 'DONE' END AS state FROM tasks WHERE "
             "object_id = ?1) AS n "
             "WHERE objects.id = ?1 AND (objects.state != 'CANCELLED' OR "
             "(SELECT count(*) FROM tasks WHERE object_id = ?1 AND state = 'CANCELLED') = 0)"));
    s->Bind(1, object_id);
    if (now_ms) s->Bind(2, *now_ms);
    s->Run();
  }

  // The batch (created if new) and a new object in it; its id.
  int64_t InsertObject(const std::string& batch, const std::string& object, int priority,
                       const std::string& train_material, const std::string& train_family) {
    {
      Use s(Prep("INSERT INTO batches (name) VALUES (?1) ON CONFLICT(name) DO NOTHING"));
      s->Bind(1, batch).Run();
    }
    const int64_t batch_id = *BatchId(batch);
    Use s(Prep(
        "INSERT INTO objects (batch_id, name, priority, train_material, train_family) "
        "VALUES (?1, ?2, ?3, ?4, ?5)"));
    s->Bind(1, batch_id).Bind(2, object).Bind(3, static_cast<int64_t>(priority));
    if (train_material.empty()) {
      s->BindNull(4);
    } else {
      s->Bind(4, train_material);
    }
    s->Bind(5, train_family).Run();
    return sqlite3_last_insert_rowid(db_);
  }

  Statement& Prep(const std::string& sql) {
    auto it = cache_.find(sql);
    if (it == cache_.end()) it = cache_.emplace(sql, std::make_unique<Statement>(db_, sql)).first;
    return *it->second;
  }

  internal::Connection conn_;
  sqlite3* db_;
  std::unique_ptr<Database> training_;
  std::map<std::string, std::unique_ptr<Statement>> cache_;
};

}  // namespace

std::unique_ptr<JobStore> OpenJobStore(const std::string& path, const JobStoreOptions& options) {
  return std::make_unique<SqliteJobStore>(path, options);
}

}  // namespace matscan::storage
