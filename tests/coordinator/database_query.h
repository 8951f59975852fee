#pragma once
// Reads the coordinator's database from a test, read-only (as an operator's
// sqlite3 would, beside the running coordinator): the first column of the
// first row of `sql`. Tests that use it link SQLite::SQLite3.

#include <sqlite3.h>

#include <cstdint>
#include <stdexcept>
#include <string>
#include <vector>

namespace matscan::testing {

// The value as text, or "" when the database or the statement fails or
// returns no row (or NULL).
inline std::string QueryText(const std::string& db_path, const std::string& sql) {
  sqlite3* db = nullptr;
  std::string out;
  if (sqlite3_open_v2(db_path.c_str(), &db, SQLITE_OPEN_READONLY, nullptr) == SQLITE_OK) {
    sqlite3_busy_timeout(db, 5000);
    sqlite3_stmt* s = nullptr;
    if (sqlite3_prepare_v2(db, sql.c_str(), -1, &s, nullptr) == SQLITE_OK &&
        sqlite3_step(s) == SQLITE_ROW && sqlite3_column_text(s, 0)) {
      out = reinterpret_cast<const char*>(sqlite3_column_text(s, 0));
    }
    sqlite3_finalize(s);
  }
  sqlite3_close(db);
  return out;
}

// The value as an integer, or -1 when the database or the statement fails or
// returns no row (e.g. "SELECT count(*) FROM tasks WHERE state = 'DONE'").
inline int64_t QueryInt(const std::string& db_path, const std::string& sql) {
  sqlite3* db = nullptr;
  int64_t n = -1;
  if (sqlite3_open_v2(db_path.c_str(), &db, SQLITE_OPEN_READONLY, nullptr) == SQLITE_OK) {
    sqlite3_busy_timeout(db, 5000);
    sqlite3_stmt* s = nullptr;
    if (sqlite3_prepare_v2(db, sql.c_str(), -1, &s, nullptr) == SQLITE_OK &&
        sqlite3_step(s) == SQLITE_ROW) {
      n = sqlite3_column_int64(s, 0);
    }
    sqlite3_finalize(s);
  }
  sqlite3_close(db);
  return n;
}

// Every row of `sql`, every column as its bytes (text, or a BLOB's bytes;
// "" for NULL). Throws std::runtime_error naming the statement when the
// database or the statement fails (a test must not read an error as "no rows").
inline std::vector<std::vector<std::string>> QueryRows(const std::string& db_path, const std::string& sql) {
  sqlite3* db = nullptr;
  if (sqlite3_open_v2(db_path.c_str(), &db, SQLITE_OPEN_READONLY, nullptr) != SQLITE_OK) {
    sqlite3_close(db);
    throw std::runtime_error(db_path + ": cannot open");
  }
  sqlite3_busy_timeout(db, 5000);
  sqlite3_stmt* s = nullptr;
  if (sqlite3_prepare_v2(db, sql.c_str(), -1, &s, nullptr) != SQLITE_OK) {
    const std::string e = sqlite3_errmsg(db);
    sqlite3_close(db);
    throw std::runtime_error(sql + ": " + e);
  }
  std::vector<std::vector<std::string>> rows;
  int rc;
  while ((rc = sqlite3_step(s)) == SQLITE_ROW) {
    std::vector<std::string>& row = rows.emplace_back();
    for (int c = 0; c < sqlite3_column_count(s); ++c) {
      const void* b = sqlite3_column_blob(s, c);
      row.emplace_back(b ? std::string(static_cast<const char*>(b), sqlite3_column_bytes(s, c)) : "");
    }
  }
  if (rc != SQLITE_DONE) {
    const std::string e = sqlite3_errmsg(db);
    sqlite3_finalize(s);
    sqlite3_close(db);
    throw std::runtime_error(sql + ": " + e);
  }
  sqlite3_finalize(s);
  sqlite3_close(db);
  return rows;
}

}  // namespace matscan::testing
