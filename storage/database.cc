#include "storage/database.h"

#include <sqlite3.h>

#include <functional>
#include <set>
#include <utility>

namespace matscan::storage {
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
};

constexpr int kLatestVersion = 2;

std::string ModelName(ReflectanceModel m) { return m == BLEND ? "blend" : "radiometric"; }

class Statement {
 public:
  Statement(sqlite3* db, const std::string& sql) : db_(db), sql_(sql) {
    if (sqlite3_prepare_v2(db, sql.c_str(), -1, &stmt_, nullptr) != SQLITE_OK) Fail("prepare");
  }
  ~Statement() { sqlite3_finalize(stmt_); }
  Statement(const Statement&) = delete;
  Statement& operator=(const Statement&) = delete;

  Statement& Bind(int i, const std::string& v) {
    Check(sqlite3_bind_text(stmt_, i, v.data(), static_cast<int>(v.size()), SQLITE_TRANSIENT), "bind");
    return *this;
  }
  Statement& BindNull(int i) {
    Check(sqlite3_bind_null(stmt_, i), "bind");
    return *this;
  }
  Statement& BindBlob(int i, const std::string& v) {
    Check(sqlite3_bind_blob(stmt_, i, v.data(), static_cast<int>(v.size()), SQLITE_TRANSIENT), "bind");
    return *this;
  }
  Statement& Bind(int i, int64_t v) {
    Check(sqlite3_bind_int64(stmt_, i, v), "bind");
    return *this;
  }
  Statement& Bind(int i, double v) {
    Check(sqlite3_bind_double(stmt_, i, v), "bind");
    return *this;
  }

  // True while there is a row; false when done.
  bool Step() {
    const int rc = sqlite3_step(stmt_);
    if (rc == SQLITE_ROW) return true;
    if (rc == SQLITE_DONE) return false;
    Fail("step");
  }
  void Run() {
    while (Step()) {
    }
  }
  // Ready to run again with new bindings.
  void Reset() {
    sqlite3_reset(stmt_);
    sqlite3_clear_bindings(stmt_);
  }

  int64_t Int(int col) const { return sqlite3_column_int64(stmt_, col); }
  double Real(int col) const { return sqlite3_column_double(stmt_, col); }
  std::string Text(int col) const {
    const unsigned char* t = sqlite3_column_text(stmt_, col);
    return t ? std::string(reinterpret_cast<const char*>(t), sqlite3_column_bytes(stmt_, col)) : "";
  }
  std::string Blob(int col) const {
    const void* b = sqlite3_column_blob(stmt_, col);
    return b ? std::string(static_cast<const char*>(b), sqlite3_column_bytes(stmt_, col)) : "";
  }

 private:
  void Check(int rc, const char* what) {
    if (rc != SQLITE_OK) Fail(what);
  }
  [[noreturn]] void Fail(const char* what) {
    throw StorageError(std::string("sqlite ") + what + " failed: " + sqlite3_errmsg(db_) +
                       " (in: " + OneLine(sql_) + ")");
  }
  static std::string OneLine(std::string s) {
    for (char& c : s) {
      if (c == '\n' || c == '\r') c = ' ';
    }
    const size_t b = s.find_first_not_of(' ');
    return b == std::string::npos ? "" : s.substr(b, 200);
  }

  sqlite3* db_;
  std::string sql_;
  sqlite3_stmt* stmt_ = nullptr;
};

class SqliteDatabase final : public Database {
 public:
  explicit SqliteDatabase(const std::string& path) : path_(path) {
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
      Migrate();
    } catch (const StorageError& e) {
      sqlite3_close(db_);
      db_ = nullptr;
      throw StorageError(path + ": " + e.what());
    }
  }
  ~SqliteDatabase() override { sqlite3_close(db_); }

  int SchemaVersion() override {
    Statement s(db_, "PRAGMA user_version");
    s.Step();
    return static_cast<int>(s.Int(0));
  }

  int64_t AddMaterial(const std::string& name, const std::string& family,
                      const std::string& source) override {
    int64_t id = 0;
    InTransaction([&] { id = InsertMaterial(name, family, source); });
    return id;
  }

  int64_t AddSample(const std::string& material, const TrainingSample& sample) override {
    int64_t id = 0;
    InTransaction([&] {
      const std::optional<MaterialInfo> m = FindMaterial(material);
      if (!m) throw StorageError("no material named '" + material + "'");
      id = InsertSample(m->id, sample);
    });
    return id;
  }

  std::optional<MaterialInfo> FindMaterial(const std::string& name) override {
    Statement s(db_, std::string(kMaterialSelect) + " WHERE m.name = ?1 GROUP BY m.id");
    s.Bind(1, name);
    if (!s.Step()) return std::nullopt;
    return ReadMaterial(s);
  }

  std::vector<MaterialInfo> ListMaterials() override {
    Statement s(db_, std::string(kMaterialSelect) + " GROUP BY m.id ORDER BY m.name");
    std::vector<MaterialInfo> out;
    while (s.Step()) out.push_back(ReadMaterial(s));
    return out;
  }

  bool RemoveMaterial(const std::string& name) override {
    bool removed = false;
    InTransaction([&] {
      Statement s(db_, "DELETE FROM materials WHERE name = ?1");
      s.Bind(1, name).Run();
      removed = sqlite3_changes(db_) > 0;
    });
    return removed;
  }

  TrainingSet LoadTrainingSet() override {
    TrainingSet set;
    Statement m(db_, "SELECT id, name, family, source FROM materials ORDER BY name");
    Statement s(db_,
                "SELECT model, signature, source, observations, rmse, observed FROM material_samples "
                "WHERE material_id = ?1 ORDER BY id");
    while (m.Step()) {
      Material* material = set.add_materials();
      material->set_name(m.Text(1));
      material->set_family(m.Text(2));
      material->set_source(m.Text(3));
      s.Reset();
      s.Bind(1, m.Int(0));
      while (s.Step()) {
        TrainingSample* sample = material->add_samples();
        sample->set_model(s.Text(0) == "blend" ? BLEND : RADIOMETRIC);
        if (!sample->mutable_signature()->ParseFromString(s.Blob(1))) {
          throw StorageError(path_ + ": material '" + material->name() +
                             "' has a corrupt signature blob");
        }
        sample->set_source(s.Text(2));
        sample->set_observations(static_cast<uint64_t>(s.Int(3)));
        sample->set_rmse(s.Real(4));
        const std::string observed = s.Blob(5);
        if (!observed.empty() && !sample->mutable_observed()->ParseFromString(observed)) {
          throw StorageError(path_ + ": material '" + material->name() +
                             "' has a corrupt observation summary blob");
        }
      }
    }
    return set;
  }

  void ImportTrainingSet(const TrainingSet& set, ImportMode mode) override {
    InTransaction([&] {
      std::set<std::string> seen;
      for (const Material& material : set.materials()) {
        if (!seen.insert(material.name()).second) {
          throw StorageError("material '" + material.name() + "' appears twice in the import");
        }
        std::optional<MaterialInfo> existing = FindMaterial(material.name());
        int64_t id;
        if (existing && mode == ImportMode::kFailOnConflict) {
          throw StorageError("material '" + material.name() +
                             "' already exists (use replace or add-samples)");
        }
        if (existing && mode == ImportMode::kReplace) {
          Statement d(db_, "DELETE FROM materials WHERE id = ?1");
          d.Bind(1, existing->id).Run();
          existing.reset();
        }
        id = existing ? existing->id : InsertMaterial(material.name(), material.family(), material.source());
        for (const TrainingSample& sample : material.samples()) InsertSample(id, sample);
      }
    });
  }

 private:
  static constexpr const char* kMaterialSelect =
      "SELECT m.id, m.name, m.family, m.source, count(s.id), m.created_at "
      "FROM materials m LEFT JOIN material_samples s ON s.material_id = m.id";

  MaterialInfo ReadMaterial(const Statement& s) {
    MaterialInfo info;
    info.id = s.Int(0);
    info.name = s.Text(1);
    info.family = s.Text(2);
    info.source = s.Text(3);
    info.num_samples = s.Int(4);
    info.created_at = s.Text(5);
    return info;
  }

  int64_t InsertMaterial(const std::string& name, const std::string& family, const std::string& source) {
    if (name.empty()) throw StorageError("a material needs a name");
    Statement check(db_, "SELECT 1 FROM materials WHERE name = ?1");
    check.Bind(1, name);
    if (check.Step()) throw StorageError("material '" + name + "' already exists");
    Statement s(db_, "INSERT INTO materials (name, family, source) VALUES (?1, ?2, ?3)");
    s.Bind(1, name).Bind(2, family).Bind(3, source).Run();
    return sqlite3_last_insert_rowid(db_);
  }

  int64_t InsertSample(int64_t material_id, const TrainingSample& sample) {
    std::string blob;
    if (!sample.signature().SerializeToString(&blob)) throw StorageError("cannot serialise a signature");
    std::string observed;
    if (sample.has_observed() && !sample.observed().SerializeToString(&observed)) {
      throw StorageError("cannot serialise an observation summary");
    }
    Statement s(db_,
                "INSERT INTO material_samples (material_id, model, signature, source, observations, rmse, observed) "
                "VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7)");
    s.Bind(1, material_id)
        .Bind(2, ModelName(sample.model()))
        .BindBlob(3, blob)
        .Bind(4, sample.source())
        .Bind(5, static_cast<int64_t>(sample.observations()))
        .Bind(6, sample.rmse());
    if (observed.empty()) {
      s.BindNull(7);
    } else {
      s.BindBlob(7, observed);
    }
    s.Run();
    return sqlite3_last_insert_rowid(db_);
  }

  void Exec(const std::string& sql) {
    char* error = nullptr;
    if (sqlite3_exec(db_, sql.c_str(), nullptr, nullptr, &error) != SQLITE_OK) {
      const std::string message = error ? error : sqlite3_errmsg(db_);
      sqlite3_free(error);
      throw StorageError("sqlite exec failed: " + message + " (in: " + sql.substr(0, 200) + ")");
    }
  }

  // BEGIN IMMEDIATE: a write transaction that takes the lock up front, so
  // busy_timeout is honoured (a deferred one upgrading to write is not).
  void InTransaction(const std::function<void()>& body) {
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

  void Migrate() {
    const int current = SchemaVersion();
    if (current > kLatestVersion) {
      throw StorageError("schema version " + std::to_string(current) +
                         " is newer than this matscan knows (" + std::to_string(kLatestVersion) +
                         "); upgrade matscan");
    }
    for (const Migration& m : kMigrations) {
      if (m.version <= current) continue;
      InTransaction([&] {
        Exec(m.sql);
        Statement s(db_, "INSERT INTO schema_migrations (version, description) VALUES (?1, ?2)");
        s.Bind(1, static_cast<int64_t>(m.version)).Bind(2, std::string(m.description)).Run();
        Exec("PRAGMA user_version = " + std::to_string(m.version));
      });
    }
  }

  std::string path_;
  sqlite3* db_ = nullptr;
};

}  // namespace

std::unique_ptr<Database> OpenDatabase(const std::string& path) {
  return std::make_unique<SqliteDatabase>(path);
}

int LatestSchemaVersion() { return kLatestVersion; }

}  // namespace matscan::storage
