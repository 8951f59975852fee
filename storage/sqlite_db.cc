#include "storage/sqlite_db.h"

#include <sys/stat.h>

#include <cerrno>
#include <cstring>

namespace matscan::storage::internal {
namespace {

// The schema, one migration per version. Never edit a released migration:
// append a new one. Each runs in its own transaction with the version bump.
struct Migration {
  int version;
  const char* description;
  const char* sql;
};

const Migration kMigrations[] = {
    {1, "training set: materials and their samples",
     R"sql(
CREATE TABLE schema_migrations (
  version     INTEGER PRIMARY KEY,
  description TEXT NOT NULL,
  applied_at  TEXT NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now'))
);
CREATE TABLE materials (
  id         INTEGER PRIMARY KEY,
  name       TEXT NOT NULL UNIQUE CHECK (length(name) > 0),
  family     TEXT NOT NULL DEFAULT '',
  source     TEXT NOT NULL DEFAULT '',
  created_at TEXT NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now'))
);
CREATE TABLE material_samples (
  id           INTEGER PRIMARY KEY,
  material_id  INTEGER NOT NULL REFERENCES materials(id) ON DELETE CASCADE,
  model        TEXT NOT NULL CHECK (model IN ('radiometric', 'blend')),
  signature    BLOB NOT NULL,
  source       TEXT NOT NULL DEFAULT '',
  observations INTEGER NOT NULL DEFAULT 0 CHECK (observations >= 0),
  rmse         REAL NOT NULL DEFAULT 0,
  created_at   TEXT NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now'))
);
CREATE INDEX material_samples_by_material ON material_samples(material_id);
CREATE VIEW training_set AS
  SELECT m.name, m.family, count(s.id) AS samples, m.source
  FROM materials m LEFT JOIN material_samples s ON s.material_id = m.id
  GROUP BY m.id;
)sql"},
    {2, "training samples keep a summary of what their capture saw",
     R"sql(
ALTER TABLE material_samples ADD COLUMN observed BLOB;
)sql"},
    {3, "job system: blobs, batches, objects, captures, tasks, workers",
     R"sql(
CREATE TABLE blobs (
  sha256     TEXT PRIMARY KEY CHECK (length(sha256) = 64),
  size       INTEGER NOT NULL CHECK (size >= 0),
  created_at TEXT NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now'))
) WITHOUT ROWID;
CREATE TABLE batches (
  id         INTEGER PRIMARY KEY,
  name       TEXT NOT NULL UNIQUE CHECK (length(name) > 0),
  created_at TEXT NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now'))
);
CREATE TABLE objects (
  id         INTEGER PRIMARY KEY,
  batch_id   INTEGER NOT NULL REFERENCES batches(id),
  name       TEXT NOT NULL CHECK (length(name) > 0),
  state      TEXT NOT NULL DEFAULT 'ACTIVE' CHECK (state IN ('ACTIVE', 'DONE', 'FAILED', 'CANCELLED')),
  priority   INTEGER NOT NULL DEFAULT 0,
  created_at TEXT NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
  updated_at TEXT NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now'))
);
CREATE INDEX objects_by_batch ON objects(batch_id);
CREATE TABLE captures (
  id              INTEGER PRIMARY KEY,
  object_id       INTEGER NOT NULL UNIQUE REFERENCES objects(id),
  manifest_sha256 TEXT NOT NULL UNIQUE REFERENCES blobs(sha256),
  created_at      TEXT NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now'))
);
CREATE TABLE capture_files (
  capture_id INTEGER NOT NULL REFERENCES captures(id),
  name       TEXT NOT NULL CHECK (length(name) > 0),
  sha256     TEXT NOT NULL REFERENCES blobs(sha256),
  PRIMARY KEY (capture_id, name)
) WITHOUT ROWID;
CREATE TABLE tasks (
  id            INTEGER PRIMARY KEY,
  object_id     INTEGER REFERENCES objects(id),
  kind          TEXT NOT NULL CHECK (length(kind) > 0),
  state         TEXT NOT NULL DEFAULT 'PENDING'
                CHECK (state IN ('WAITING', 'PENDING', 'LEASED', 'DONE', 'DEAD', 'CANCELLED')),
  priority      INTEGER NOT NULL DEFAULT 0,
  attempt       INTEGER NOT NULL DEFAULT 0 CHECK (attempt >= 0),
  retry_base    INTEGER NOT NULL DEFAULT 0 CHECK (retry_base >= 0 AND retry_base <= attempt),
  not_before_ms INTEGER NOT NULL DEFAULT 0,
  lease_owner   TEXT,
  lease_expires_ms INTEGER,
  input         BLOB NOT NULL,
  output        BLOB,
  last_error    TEXT NOT NULL DEFAULT '',
  created_at    TEXT NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
  finished_at   TEXT,
  CHECK ((state = 'LEASED') = (lease_owner IS NOT NULL AND lease_expires_ms IS NOT NULL))
);
CREATE INDEX tasks_ready ON tasks(priority DESC, id) WHERE state = 'PENDING';
CREATE INDEX tasks_leased ON tasks(lease_expires_ms) WHERE state = 'LEASED';
CREATE INDEX tasks_by_object ON tasks(object_id);
CREATE TABLE workers (
  worker_id   TEXT PRIMARY KEY,
  incarnation INTEGER NOT NULL,
  host        TEXT NOT NULL DEFAULT '',
  slots       INTEGER NOT NULL CHECK (slots > 0),
  first_seen  TEXT NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
  last_seen   TEXT NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
  state       TEXT NOT NULL DEFAULT 'CONNECTED' CHECK (state IN ('CONNECTED', 'GONE'))
) WITHOUT ROWID;
)sql"},
    {4, "job system: the analysis's results (object_results, object_pictures, regions), training scans, task timings",
     R"sql(
ALTER TABLE objects ADD COLUMN train_material TEXT;
ALTER TABLE objects ADD COLUMN train_family TEXT NOT NULL DEFAULT '';
ALTER TABLE tasks ADD COLUMN started_ms INTEGER;
ALTER TABLE tasks ADD COLUMN finished_ms INTEGER;
CREATE INDEX objects_by_state ON objects(state);
CREATE TABLE object_results (
  object_id           INTEGER PRIMARY KEY REFERENCES objects(id),
  points              INTEGER NOT NULL CHECK (points >= 0),
  regions             INTEGER NOT NULL CHECK (regions >= 0),
  segments_before_hac INTEGER NOT NULL,
  segments_after_hac  INTEGER NOT NULL,
  method              TEXT NOT NULL,
  dataset_sha256      TEXT NOT NULL REFERENCES blobs(sha256),
  map_sha256          TEXT NOT NULL REFERENCES blobs(sha256),
  ply_sha256          TEXT NOT NULL REFERENCES blobs(sha256),
  point_regions       BLOB NOT NULL CHECK (length(point_regions) = 4 * points),
  created_at          TEXT NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now'))
);
CREATE TABLE object_pictures (
  object_id INTEGER NOT NULL REFERENCES objects(id),
  view      INTEGER NOT NULL CHECK (view >= 0),
  sha256    TEXT NOT NULL REFERENCES blobs(sha256),
  PRIMARY KEY (object_id, view)
) WITHOUT ROWID;
CREATE TABLE regions (
  object_id    INTEGER NOT NULL REFERENCES objects(id),
  region       INTEGER NOT NULL CHECK (region >= 1),
  points       INTEGER NOT NULL,
  observations INTEGER NOT NULL,
  fitted       INTEGER NOT NULL CHECK (fitted IN (0, 1)),
  material     TEXT NOT NULL,
  status       TEXT NOT NULL CHECK (status IN ('known', 'ambiguous', 'unknown')),
  confidence   REAL NOT NULL,
  distance     REAL NOT NULL,
  nearest      TEXT NOT NULL,
  signature    BLOB,
  fit_report   BLOB,
  fit_ms       REAL NOT NULL,
  PRIMARY KEY (object_id, region)
) WITHOUT ROWID;
CREATE INDEX regions_by_material ON regions(material, object_id);
CREATE VIEW material_shares AS
  SELECT o.id AS object_id, o.name AS object, b.name AS batch, r.material,
         sum(r.points) AS points, round(1.0 * sum(r.points) / res.points, 4) AS share
  FROM regions r JOIN objects o ON o.id = r.object_id JOIN batches b ON b.id = o.batch_id
       JOIN object_results res ON res.object_id = r.object_id
  GROUP BY r.object_id, r.material;
CREATE VIEW regions_to_review AS
  SELECT o.id AS object_id, o.name AS object, r.region, r.points, r.material, r.status,
         r.confidence, r.distance, r.nearest
  FROM regions r JOIN objects o ON o.id = r.object_id
  WHERE r.fitted = 1 AND (r.status != 'known' OR r.confidence < 0.5);
CREATE VIEW stage_timings AS
  SELECT object_id, kind, count(*) AS tasks,
         round(sum(finished_ms - started_ms) / 1000.0, 3) AS task_seconds,
         round((max(finished_ms) - min(started_ms)) / 1000.0, 3) AS wall_seconds
  FROM tasks WHERE state = 'DONE' AND started_ms IS NOT NULL AND object_id IS NOT NULL
  GROUP BY object_id, kind;
CREATE VIEW failures AS
  SELECT t.id AS task, t.object_id, o.name AS object, t.kind, t.attempt, t.last_error
  FROM tasks t LEFT JOIN objects o ON o.id = t.object_id WHERE t.state = 'DEAD';
)sql"},
    {5, "the operator's dashboard: objects.started_ms, objects.finished_ms, task_counts kept by triggers, indices for matscan status",
     R"sql(
ALTER TABLE objects ADD COLUMN started_ms INTEGER;
ALTER TABLE objects ADD COLUMN finished_ms INTEGER;
UPDATE objects SET started_ms = (SELECT min(t.started_ms) FROM tasks t WHERE t.object_id = objects.id);
UPDATE objects SET finished_ms = (SELECT max(t.finished_ms) FROM tasks t WHERE t.object_id = objects.id)
  WHERE state IN ('DONE', 'FAILED');
CREATE INDEX objects_by_batch_state ON objects(batch_id, state, started_ms);
CREATE INDEX objects_running ON objects(state, started_ms);
CREATE INDEX objects_finished ON objects(finished_ms, batch_id) WHERE finished_ms IS NOT NULL;
DROP INDEX tasks_by_object;
CREATE INDEX tasks_by_object_kind ON tasks(object_id, kind, state);
CREATE INDEX tasks_finished ON tasks(finished_ms, object_id) WHERE finished_ms IS NOT NULL;
CREATE INDEX tasks_failing ON tasks(state, id) WHERE last_error <> '';
DROP INDEX regions_by_material;
CREATE INDEX regions_by_material ON regions(material, object_id, points);
CREATE TABLE task_counts (
  batch_id INTEGER NOT NULL,
  kind     TEXT NOT NULL,
  state    TEXT NOT NULL,
  n        INTEGER NOT NULL,
  PRIMARY KEY (batch_id, kind, state)
) WITHOUT ROWID;
INSERT INTO task_counts (batch_id, kind, state, n)
  SELECT coalesce(o.batch_id, 0), t.kind, t.state, count(*)
  FROM tasks t LEFT JOIN objects o ON o.id = t.object_id GROUP BY 1, 2, 3;
CREATE TRIGGER task_counts_insert AFTER INSERT ON tasks BEGIN
  INSERT INTO task_counts (batch_id, kind, state, n)
    VALUES (coalesce((SELECT batch_id FROM objects WHERE id = NEW.object_id), 0), NEW.kind, NEW.state, 1)
    ON CONFLICT (batch_id, kind, state) DO UPDATE SET n = n + 1;
END;
CREATE TRIGGER task_counts_update AFTER UPDATE OF state ON tasks WHEN OLD.state IS NOT NEW.state BEGIN
  UPDATE task_counts SET n = n - 1
    WHERE batch_id = coalesce((SELECT batch_id FROM objects WHERE id = OLD.object_id), 0)
      AND kind = OLD.kind AND state = OLD.state;
  INSERT INTO task_counts (batch_id, kind, state, n)
    VALUES (coalesce((SELECT batch_id FROM objects WHERE id = NEW.object_id), 0), NEW.kind, NEW.state, 1)
    ON CONFLICT (batch_id, kind, state) DO UPDATE SET n = n + 1;
END;
CREATE TRIGGER task_counts_delete AFTER DELETE ON tasks BEGIN
  UPDATE task_counts SET n = n - 1
    WHERE batch_id = coalesce((SELECT batch_id FROM objects WHERE id = OLD.object_id), 0)
      AND kind = OLD.kind AND state = OLD.state;
END;
)sql"},
    {6, "dispatch without reading waiting tasks: tasks_ready holds the PENDING tasks without a not-before time, tasks_backoff the others by that time",
     R"sql(
DROP INDEX tasks_ready;
CREATE INDEX tasks_ready ON tasks(priority DESC, id, kind) WHERE state = 'PENDING' AND not_before_ms = 0;
CREATE INDEX tasks_backoff ON tasks(not_before_ms, priority, kind) WHERE state = 'PENDING' AND not_before_ms <> 0;
)sql"},
};

constexpr int kLatestVersion = sizeof(kMigrations) / sizeof(kMigrations[0]);

}  // namespace

sqlite3* OpenReadOnlyFile(const std::string& path) {
  // A clearer message than SQLite's "unable to open database file"; the
  // guarantee that nothing is created is the missing SQLITE_OPEN_CREATE.
  struct stat st;
  if (::stat(path.c_str(), &st) != 0) {
    throw StorageError(path + ": no such database (" + std::strerror(errno) + ")");
  }
  if (S_ISDIR(st.st_mode)) throw StorageError(path + ": is a directory, not a database");
  sqlite3* db = nullptr;
  if (sqlite3_open_v2(path.c_str(), &db, SQLITE_OPEN_READONLY | SQLITE_OPEN_NOMUTEX, nullptr) != SQLITE_OK) {
    const std::string message = db ? sqlite3_errmsg(db) : "out of memory";
    sqlite3_close(db);
    throw StorageError(path + ": cannot open database (" + message + ")");
  }
  sqlite3_busy_timeout(db, 5000);
  return db;
}

Connection::Connection(const std::string& path) : Connection(path, kLatestVersion) {}

Connection::Connection(const std::string& path, int up_to_version) : path_(path) {
  const int flags = SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE | SQLITE_OPEN_NOMUTEX;
  if (sqlite3_open_v2(path.c_str(), &db_, flags, nullptr) != SQLITE_OK) {
    const std::string message = db_ ? sqlite3_errmsg(db_) : "out of memory";
    sqlite3_close(db_);
    db_ = nullptr;
    throw StorageError(path + ": cannot open database (" + message + ")");
  }
  try {
    sqlite3_extended_result_codes(db_, 1);
    sqlite3_busy_timeout(db_, 5000);
    Exec("PRAGMA foreign_keys = ON");
    // WAL: readers never block the writer; FULL: a commit survives power loss.
    Exec("PRAGMA journal_mode = WAL");
    Exec("PRAGMA synchronous = FULL");
    Migrate(up_to_version);
  } catch (const StorageError& e) {
    sqlite3_close(db_);
    db_ = nullptr;
    throw StorageError(path + ": " + e.what());
  }
}

Connection::~Connection() { sqlite3_close(db_); }

int Connection::SchemaVersion() {
  Statement s(db_, "PRAGMA user_version");
  s.Step();
  return static_cast<int>(s.Int(0));
}

void Connection::Exec(const std::string& sql) {
  char* error = nullptr;
  if (const int rc = sqlite3_exec(db_, sql.c_str(), nullptr, nullptr, &error); rc != SQLITE_OK) {
    const std::string message = error ? error : sqlite3_errmsg(db_);
    sqlite3_free(error);
    if ((rc & 0xff) == SQLITE_FULL) throw StorageFull("sqlite exec failed: " + message + " (in: " + sql.substr(0, 200) + ")");
    throw StorageError("sqlite exec failed: " + message + " (in: " + sql.substr(0, 200) + ")");
  }
}

// BEGIN IMMEDIATE: a write transaction that takes the lock up front, so
// busy_timeout is honoured (a deferred one upgrading to write is not).
void Connection::InTransaction(const std::function<void()>& body) {
  if (InOpenTransaction()) {
    body();
    return;
  }
  Exec("BEGIN IMMEDIATE");
  try {
    body();
    Exec("COMMIT");
  } catch (...) {
    char* ignored = nullptr;
    sqlite3_exec(db_, "ROLLBACK", nullptr, nullptr, &ignored);
    sqlite3_free(ignored);
    throw;
  }
}

void Connection::Migrate(int up_to_version) {
  const int current = SchemaVersion();
  if (current > kLatestVersion) {
    throw StorageError("schema version " + std::to_string(current) +
                       " is newer than this matscan knows (" + std::to_string(kLatestVersion) +
                       "); upgrade matscan");
  }
  for (const Migration& m : kMigrations) {
    if (m.version <= current || m.version > up_to_version) continue;
    InTransaction([&] {
      Exec(m.sql);
      Statement s(db_, "INSERT INTO schema_migrations (version, description) VALUES (?1, ?2)");
      s.Bind(1, static_cast<int64_t>(m.version)).Bind(2, std::string(m.description)).Run();
      Exec("PRAGMA user_version = " + std::to_string(m.version));
    });
  }
}

int LatestVersion() { return kLatestVersion; }

std::optional<int64_t> BatchIdOf(sqlite3* db, const std::string& name) {
  Statement s(db, "SELECT id FROM batches WHERE name = ?1");
  s.Bind(1, name);
  if (!s.Step()) return std::nullopt;
  return s.Int(0);
}

}  // namespace matscan::storage::internal
