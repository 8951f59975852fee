#include "storage/query.h"

#include "storage/sqlite_db.h"

#include <sqlite3.h>
#include <strings.h>

#include <cctype>
#include <cstring>

namespace matscan::storage {
namespace {

// Pragmas that only read. The first group names a table or an index in its
// argument (`PRAGMA table_info(tasks)`); the second takes no argument at all,
// because with one it would change the database or the connection
// (`PRAGMA user_version = 9`, `PRAGMA journal_mode = DELETE`).
const char* const kObjectPragmas[] = {"table_info",  "table_xinfo",      "index_list", "index_info",
                                      "index_xinfo", "foreign_key_list", "table_list"};
const char* const kNoArgumentPragmas[] = {"user_version",   "application_id", "schema_version",
                                          "data_version",   "page_count",     "page_size",
                                          "freelist_count", "encoding",       "database_list",
                                          "collation_list", "compile_options"};

bool IsOneOf(const char* name, const char* const* list, size_t n) {
  for (size_t i = 0; i < n; ++i) {
    if (strcasecmp(name, list[i]) == 0) return true;
  }
  return false;
}

std::string ReadOnlyPragmaList() {
  std::string out;
  for (const char* p : kObjectPragmas) out += std::string(out.empty() ? "" : ", ") + p + "(X)";
  for (const char* p : kNoArgumentPragmas) out += std::string(", ") + p;
  return out;
}

// The statement's first word, upper-cased ("VACUUM"), for a refusal message.
std::string FirstWord(const char* sql) {
  for (;;) {  // past spaces, punctuation and comments
    if (sql[0] == '-' && sql[1] == '-') {
      while (*sql && *sql != '\n') ++sql;
    } else if (sql[0] == '/' && sql[1] == '*') {
      const char* end = std::strstr(sql + 2, "*/");
      sql = end ? end + 2 : sql + std::strlen(sql);
    } else if (*sql && !std::isalpha(static_cast<unsigned char>(*sql))) {
      ++sql;
    } else {
      break;
    }
  }
  std::string word;
  while (std::isalpha(static_cast<unsigned char>(*sql))) {
    word += static_cast<char>(std::toupper(static_cast<unsigned char>(*sql++)));
  }
  return word.empty() ? "the statement" : word;
}

const char kReadOnly[] = " is a write (the query connection is read-only)";

bool IsSchemaTable(const std::string& table) {
  return table == "sqlite_master" || table == "sqlite_temp_master" || table == "sqlite_schema" ||
         table == "sqlite_temp_schema";
}

// Actions that write, by what they are called in a refusal.
struct NamedAction {
  int action;
  const char* name;
};
const NamedAction kWrites[] = {
    {SQLITE_CREATE_INDEX, "CREATE INDEX"},
    {SQLITE_CREATE_TEMP_INDEX, "CREATE INDEX"},
    {SQLITE_CREATE_TABLE, "CREATE TABLE"},
    {SQLITE_CREATE_TEMP_TABLE, "CREATE TABLE"},
    {SQLITE_CREATE_TRIGGER, "CREATE TRIGGER"},
    {SQLITE_CREATE_TEMP_TRIGGER, "CREATE TRIGGER"},
    {SQLITE_CREATE_VIEW, "CREATE VIEW"},
    {SQLITE_CREATE_TEMP_VIEW, "CREATE VIEW"},
    {SQLITE_CREATE_VTABLE, "CREATE VIRTUAL TABLE"},
    {SQLITE_DROP_INDEX, "DROP INDEX"},
    {SQLITE_DROP_TEMP_INDEX, "DROP INDEX"},
    {SQLITE_DROP_TABLE, "DROP TABLE"},
    {SQLITE_DROP_TEMP_TABLE, "DROP TABLE"},
    {SQLITE_DROP_TRIGGER, "DROP TRIGGER"},
    {SQLITE_DROP_TEMP_TRIGGER, "DROP TRIGGER"},
    {SQLITE_DROP_VIEW, "DROP VIEW"},
    {SQLITE_DROP_TEMP_VIEW, "DROP VIEW"},
    {SQLITE_DROP_VTABLE, "DROP VIRTUAL TABLE"},
    {SQLITE_ALTER_TABLE, "ALTER TABLE"},
    {SQLITE_REINDEX, "REINDEX"},
    {SQLITE_ANALYZE, "ANALYZE"},
};

// Why `action` (of the statement `sql`) is refused, or "" when a SELECT may
// do it.
std::string Refusal(int action, const char* a1, const char* a2, const char* sql) {
  const std::string arg1 = a1 ? a1 : "", arg2 = a2 ? a2 : "";
  if ((action == SQLITE_INSERT || action == SQLITE_UPDATE || action == SQLITE_DELETE) &&
      IsSchemaTable(arg1)) {
    // CREATE and DROP are checked as a write of the schema table first; so
    // is the first use of a table-valued function in a SELECT.
    const std::string word = FirstWord(sql);
    if (word == "SELECT" || word == "WITH" || word == "VALUES") {
      return "table-valued functions (json_each(), pragma_table_info(), ...) are refused "
             "(SQLite checks them as a schema write); use PRAGMA name(X)";
    }
    return word + " changes the schema, a write (the query connection is read-only)";
  }
  switch (action) {
    case SQLITE_SELECT:
    case SQLITE_READ:
    case SQLITE_RECURSIVE:
      return "";
    case SQLITE_FUNCTION:
      if (strcasecmp(arg2.c_str(), "load_extension") == 0) return "load_extension() is refused";
      return "";
    case SQLITE_PRAGMA: {
      const char* name = arg1.c_str();
      if (IsOneOf(name, kObjectPragmas, std::size(kObjectPragmas))) return "";
      if (IsOneOf(name, kNoArgumentPragmas, std::size(kNoArgumentPragmas))) {
        if (!a2) return "";
        return "PRAGMA " + arg1 + " = " + arg2 + kReadOnly;
      }
      return "PRAGMA " + arg1 + " is not one of the read-only pragmas (" + ReadOnlyPragmaList() +
             ")";
    }
    case SQLITE_INSERT:
      return "INSERT into " + arg1 + kReadOnly;
    case SQLITE_UPDATE:
      return "UPDATE of " + arg1 + kReadOnly;
    case SQLITE_DELETE:
      return "DELETE from " + arg1 + kReadOnly;
    case SQLITE_ATTACH:
      return "ATTACH is refused (the query connection reads one database)";
    case SQLITE_DETACH:
      return "DETACH is refused (the query connection reads one database)";
    case SQLITE_TRANSACTION:
    case SQLITE_SAVEPOINT:
      return arg1 + " is refused (a query is one read-only statement, no transactions)";
    default:
      for (const NamedAction& w : kWrites) {
        if (w.action == action) return w.name + std::string(kReadOnly);
      }
      return "SQLite action " + std::to_string(action) + " is refused (only reads are allowed)";
  }
}

// The first refusal the authorizer met while a statement compiled.
struct Guard {
  const char* sql = "";
  std::string refusal;
};

int Authorize(void* user, int action, const char* a1, const char* a2, const char* /*db*/,
              const char* /*trigger*/) {
  auto* guard = static_cast<Guard*>(user);
  std::string why = Refusal(action, a1, a2, guard->sql);
  if (why.empty()) return SQLITE_OK;
  if (guard->refusal.empty()) guard->refusal = std::move(why);
  return SQLITE_DENY;
}

class ReadOnlyConnection {
 public:
  explicit ReadOnlyConnection(const std::string& path) : path_(path), db_(internal::OpenReadOnlyFile(path)) {
    try {
      Lock();
    } catch (...) {
      sqlite3_close(db_);
      throw;
    }
  }
  ~ReadOnlyConnection() { sqlite3_close(db_); }
  ReadOnlyConnection(const ReadOnlyConnection&) = delete;
  ReadOnlyConnection& operator=(const ReadOnlyConnection&) = delete;

  QueryResult Run(const std::string& sql) {
    const char* tail = nullptr;
    sqlite3_stmt* raw = Prepare(sql.c_str(), &tail);
    if (!raw) throw StorageError("empty query: no SQL statement");
    Finalizer stmt{raw};
    if (!sqlite3_stmt_readonly(raw)) {
      throw QueryRefused("refused: " + FirstWord(sql.c_str()) + kReadOnly);
    }
    RefuseMoreStatements(tail);

    QueryResult result;
    const int n = sqlite3_column_count(raw);
    for (int i = 0; i < n; ++i) {
      const char* type = sqlite3_column_decltype(raw, i);
      result.columns.push_back({sqlite3_column_name(raw, i), type ? type : ""});
    }
    for (;;) {
      const int rc = sqlite3_step(raw);
      if (rc == SQLITE_DONE) break;
      if (rc != SQLITE_ROW) Fail(sqlite3_errmsg(db_));
      std::vector<QueryValue>& row = result.rows.emplace_back();
      for (int i = 0; i < n; ++i) row.push_back(Value(raw, i));
    }
    return result;
  }

 private:
  struct Finalizer {
    sqlite3_stmt* stmt;
    ~Finalizer() { sqlite3_finalize(stmt); }
  };

  // Every layer of "read-only" but the file's open mode.
  void Lock() {
    sqlite3_extended_result_codes(db_, 1);
    for (const int option : {SQLITE_DBCONFIG_DEFENSIVE, SQLITE_DBCONFIG_TRUSTED_SCHEMA,
                             SQLITE_DBCONFIG_ENABLE_LOAD_EXTENSION}) {
      const int on = option == SQLITE_DBCONFIG_DEFENSIVE ? 1 : 0;
      int now = -1;
      if (sqlite3_db_config(db_, option, on, &now) != SQLITE_OK || now != on) {
        throw StorageError(path_ + ": cannot configure a read-only connection (sqlite db_config " +
                           std::to_string(option) + ")");
      }
    }
    sqlite3_limit(db_, SQLITE_LIMIT_ATTACHED, 0);
    char* error = nullptr;
    if (sqlite3_exec(db_, "PRAGMA query_only = 1", nullptr, nullptr, &error) != SQLITE_OK) {
      const std::string message = error ? error : sqlite3_errmsg(db_);
      sqlite3_free(error);
      Fail(message);
    }
    // From here on every statement is compiled under the authorizer.
    sqlite3_set_authorizer(db_, Authorize, &guard_);
    // Opening reads nothing: read the schema now, so that a file that is not
    // a database is said to be one even for "SELECT 1".
    Run("SELECT count(*) FROM sqlite_master");
  }

  // The compiled first statement of `sql` (nullptr when there is none), the
  // rest in *tail. Throws QueryRefused when the authorizer refused it.
  sqlite3_stmt* Prepare(const char* sql, const char** tail) {
    guard_.refusal.clear();
    guard_.sql = sql;
    sqlite3_stmt* stmt = nullptr;
    if (sqlite3_prepare_v2(db_, sql, -1, &stmt, tail) != SQLITE_OK) {
      sqlite3_finalize(stmt);
      if (!guard_.refusal.empty()) throw QueryRefused("refused: " + guard_.refusal);
      Fail(sqlite3_errmsg(db_));
    }
    return stmt;
  }

  // Only comments, spaces and semicolons may follow the statement. The rest
  // is compiled (never run) to tell a comment from a statement.
  void RefuseMoreStatements(const char* tail) {
    while (tail && *tail) {
      sqlite3_stmt* next = nullptr;
      const char* after = nullptr;
      guard_.sql = tail;
      const int rc = sqlite3_prepare_v2(db_, tail, -1, &next, &after);
      sqlite3_finalize(next);
      if (rc != SQLITE_OK || next) {
        throw QueryRefused(
            "refused: more than one statement (matscan query runs exactly one; the second "
            "begins '" +
            Excerpt(tail) + "')");
      }
      if (after == tail) break;
      tail = after;
    }
  }

  static std::string Excerpt(const char* s) {
    while (*s && std::isspace(static_cast<unsigned char>(*s))) ++s;
    std::string out;
    for (; *s && out.size() < 40; ++s) out += (*s == '\n' || *s == '\r') ? ' ' : *s;
    return out;
  }

  static QueryValue Value(sqlite3_stmt* stmt, int i) {
    switch (sqlite3_column_type(stmt, i)) {
      case SQLITE_INTEGER:
        return static_cast<int64_t>(sqlite3_column_int64(stmt, i));
      case SQLITE_FLOAT:
        return sqlite3_column_double(stmt, i);
      case SQLITE_TEXT: {
        const unsigned char* t = sqlite3_column_text(stmt, i);
        return std::string(reinterpret_cast<const char*>(t), sqlite3_column_bytes(stmt, i));
      }
      case SQLITE_BLOB:
        return BlobValue{sqlite3_column_bytes(stmt, i)};
      default:
        return std::monostate{};
    }
  }

  // Errors that concern the file name it; SQL errors are SQLite's message.
  [[noreturn]] void Fail(const std::string& message) {
    const int code = sqlite3_errcode(db_) & 0xff;
    if (code == SQLITE_NOTADB || code == SQLITE_CANTOPEN || code == SQLITE_CORRUPT) {
      throw StorageError(path_ + ": " + message);
    }
    throw StorageError(message);
  }

  std::string path_;
  sqlite3* db_ = nullptr;
  Guard guard_;
};

}  // namespace

QueryResult RunReadOnlyQuery(const std::string& path, const std::string& sql) {
  ReadOnlyConnection c(path);
  return c.Run(sql);
}

std::vector<WorkerRecord> ReadWorkers(const std::string& path) {
  ReadOnlyConnection c(path);
  if (c.Run("SELECT 1 FROM sqlite_master WHERE type = 'table' AND name = 'workers'").rows.empty()) {
    throw StorageError(path + ": no workers table (not a coordinator's database)");
  }
  const QueryResult r = c.Run(
      "SELECT worker_id, incarnation, host, slots, state, first_seen, last_seen FROM workers "
      "ORDER BY state <> 'CONNECTED', last_seen DESC, worker_id");
  const auto text = [](const QueryValue& v) {
    const std::string* s = std::get_if<std::string>(&v);
    return s ? *s : std::string();
  };
  const auto integer = [](const QueryValue& v) {
    const int64_t* i = std::get_if<int64_t>(&v);
    return i ? *i : int64_t{0};
  };
  std::vector<WorkerRecord> out;
  for (const std::vector<QueryValue>& row : r.rows) {
    out.push_back({text(row[0]), integer(row[1]), text(row[2]), integer(row[3]), text(row[4]),
                   text(row[5]), text(row[6])});
  }
  return out;
}

}  // namespace matscan::storage
