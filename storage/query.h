#pragma once
// Read-only access to a matscan database for the operator (`matscan query`,
// `matscan workers`; storage/SCHEMA.md, "Querying"). Safe by construction,
// not by inspecting the SQL text:
//
//  - the file is opened SQLITE_OPEN_READONLY without SQLITE_OPEN_CREATE (a
//    missing file is an error and is not created) with PRAGMA query_only,
//    SQLITE_DBCONFIG_DEFENSIVE, no untrusted schema functions, no extension
//    loading and no attached databases (SQLITE_LIMIT_ATTACHED = 0);
//  - an authorizer allows only what a SELECT needs (SELECT, READ, FUNCTION
//    except load_extension, RECURSIVE for CTEs) and a short list of pragmas
//    that only read (see kReadOnlyPragmas in query.cc); everything else —
//    INSERT, UPDATE, DELETE, CREATE, DROP, ALTER, ATTACH, DETACH, BEGIN,
//    `PRAGMA x = y` — is refused while the statement is compiled, so it never
//    runs;
//  - a statement SQLite reports as not read-only (VACUUM, VACUUM INTO, which
//    the authorizer never sees) is refused before it runs;
//  - exactly one statement: anything but comments and semicolons after it is
//    refused (so "SELECT 1; DROP TABLE tasks" runs nothing).
//
// WAL: a reader sees one snapshot and never blocks the coordinator writing.
// Errors are QueryRefused (what was refused) or StorageError (cannot open,
// syntax errors with SQLite's message), each one line.

#include <cstdint>
#include <string>
#include <variant>
#include <vector>

#include "storage/database.h"

namespace matscan::storage {

// A statement the read-only connection will not run. what() is one line,
// "refused: ...", naming what was refused.
class QueryRefused : public StorageError {
 public:
  using StorageError::StorageError;
};

// A BLOB value: only its size is kept (the CLI shows `<blob N bytes>`).
struct BlobValue {
  int64_t bytes = 0;
};

// One cell: NULL, INTEGER, REAL, TEXT or BLOB (SQLite's storage classes).
using QueryValue = std::variant<std::monostate, int64_t, double, std::string, BlobValue>;

struct QueryColumn {
  std::string name;
  std::string declared_type;  // the column's declared type, "" for an expression
};

struct QueryResult {
  std::vector<QueryColumn> columns;
  std::vector<std::vector<QueryValue>> rows;  // each row has columns.size() values
};

// Runs one read-only statement `sql` against the database file at `path`
// and returns every row. Throws QueryRefused for anything that is not a
// read (see above) and StorageError when the file is missing or not a
// database, or the SQL does not compile (SQLite's message).
QueryResult RunReadOnlyQuery(const std::string& path, const std::string& sql);

// A row of the `workers` table (storage/SCHEMA.md), as the coordinator last
// recorded it.
struct WorkerRecord {
  std::string worker_id;
  int64_t incarnation = 0;
  std::string host;
  int64_t slots = 0;
  std::string state;  // CONNECTED or GONE
  std::string first_seen, last_seen;
};

// The workers table through the same read-only connection: CONNECTED first,
// then the most recently seen, then by id. Works while the coordinator is
// down. Throws StorageError as RunReadOnlyQuery, and naming the path when the
// database has no workers table (not a coordinator's database).
std::vector<WorkerRecord> ReadWorkers(const std::string& path);

}  // namespace matscan::storage
