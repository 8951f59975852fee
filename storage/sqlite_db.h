#pragma once
// Internal to storage/: the SQLite connection every store of the data layer
// shares (pragmas, migrations) and a prepared-statement wrapper whose errors
// are StorageError with SQLite's message and the statement. Not for use
// outside storage/*.cc.

#include <sqlite3.h>

#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>

#include "storage/dashboard.h"
#include "storage/database.h"

namespace matscan::storage::internal {

class Statement {
 public:
  Statement(sqlite3* db, const std::string& sql) : db_(db), sql_(sql) {
    if (sqlite3_prepare_v2(db, sql.c_str(), -1, &stmt_, nullptr) != SQLITE_OK) Fail("prepare");
  }
  ~Statement() { sqlite3_finalize(stmt_); }
  Statement(const Statement&) = delete;
  Statement& operator=(const Statement&) = delete;

  Statement& Bind(int i, const std::string& v) {
    Check(sqlite3_bind_text(stmt_, i, v.data(), static_cast<int>(v.size()), SQLITE_TRANSIENT),
          "bind");
    return *this;
  }
  Statement& BindNull(int i) {
    Check(sqlite3_bind_null(stmt_, i), "bind");
    return *this;
  }
  Statement& BindBlob(int i, const std::string& v) {
    Check(sqlite3_bind_blob(stmt_, i, v.data(), static_cast<int>(v.size()), SQLITE_TRANSIENT),
          "bind");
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
    if ((sqlite3_errcode(db_) & 0xff) == SQLITE_FULL) {
      throw StorageFull(std::string("sqlite ") + what + " failed: " + sqlite3_errmsg(db_) + " (in: " + OneLine(sql_) + ")");
    }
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

// One open database: foreign keys on, WAL, synchronous=FULL, busy timeout
// 5 s, migrated to the latest schema on open. Throws StorageError naming the
// path.
class Connection {
 public:
  explicit Connection(const std::string& path);
  // Migrated only up to `up_to_version`: the file as an older matscan left
  // it (for tests of the migrations).
  Connection(const std::string& path, int up_to_version);
  ~Connection();
  Connection(const Connection&) = delete;
  Connection& operator=(const Connection&) = delete;

  sqlite3* get() const { return db_; }
  const std::string& path() const { return path_; }
  int SchemaVersion();
  void Exec(const std::string& sql);
  // BEGIN IMMEDIATE ... COMMIT around `body` (ROLLBACK if it throws). Inside
  // an already open transaction, `body` just runs as part of it.
  void InTransaction(const std::function<void()>& body);
  bool InOpenTransaction() const { return sqlite3_get_autocommit(db_) == 0; }

 private:
  void Migrate(int up_to_version);
  std::string path_;
  sqlite3* db_ = nullptr;
};

int LatestVersion();

// Opens an existing database file read-only (SQLITE_OPEN_READONLY, never
// created; busy timeout 5 s). Throws StorageError naming the path: missing,
// a directory, not openable. The caller closes it.
sqlite3* OpenReadOnlyFile(const std::string& path);

// The dashboard's reads (storage/dashboard.h) on any connection: the
// coordinator's own (inside its turn) or a read-only one.
Dashboard ReadDashboard(sqlite3* db, const DashboardOptions& options);

// The id of the batch named `name` in `db`, or nothing.
std::optional<int64_t> BatchIdOf(sqlite3* db, const std::string& name);

// The training set's store over `connection` (which must outlive it).
std::unique_ptr<Database> DatabaseOn(Connection& connection);

}  // namespace matscan::storage::internal
