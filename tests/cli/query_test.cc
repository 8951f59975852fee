// matscan query and matscan workers as an operator runs them: the real
// binary (no shell between: the SQL passes as one argv word) against a real
// database, with the coordinator's connection open (the coordinator running)
// or closed (down).

#include <fcntl.h>
#include <gtest/gtest.h>
#include <stdlib.h>
#include <sys/stat.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <memory>
#include <string>
#include <vector>

#include "storage/checksum.h"
#include "storage/database.h"
#include "storage/job_store.h"
#include "tests/cli/run.h"

namespace matscan {
namespace {

using testing::Lines;
using Output = testing::Run;
using testing::Slurp;

bool Exists(const std::string& path) {
  struct stat st;
  return ::stat(path.c_str(), &st) == 0;
}

// What a file holds: "absent", or the SHA-256 of its bytes.
std::string Fingerprint(const std::string& path) {
  return Exists(path) ? Sha256Hex(Slurp(path)) : "absent";
}

class Query : public ::testing::Test {
 public:
  Output Matscan(std::vector<std::string> args) { return testing::MatscanArgv(args, dir_); }
  Output Sql(const std::string& sql, const std::string& format = "") {
    std::vector<std::string> args = {"query", sql, "--db", db_};
    if (!format.empty()) args.push_back(format);
    return Matscan(args);
  }

 protected:
  void SetUp() override {
    char name[] = "/tmp/matscan_query_test_XXXXXX";
    ASSERT_NE(::mkdtemp(name), nullptr);
    dir_ = name;
    db_ = dir_ + "/matscan.db";
    {
      auto training = storage::OpenDatabase(db_);
      training->AddMaterial("wool", "fabric", "hand-set");
      training->AddMaterial("glass", "tile", "");
    }
    store_ = storage::OpenJobStore(db_);
    store_->RecordBlob(std::string(64, 'a'), 10);
    store_->RecordBlob(std::string(64, 'b'), 20);
    storage::NewCapture capture;
    capture.batch = "evening";
    capture.object = "shoe";
    capture.manifest_sha256 = std::string(64, 'a');
    capture.files = {{"v00_light0.png", std::string(64, 'b')}};
    object_ = store_->AddCapture(capture).object_id;
    const int64_t geometry = store_->AddTask(object_, "geometry", "in", 0);
    const int64_t fit = store_->AddTask(object_, "fit", std::string("\0\1\2", 3), 0);
    auto first = store_->ClaimTask("w1/1", 1000, 60000, {});
    auto second = store_->ClaimTask("w1/1", 1000, 60000, {});
    ASSERT_TRUE(first && second);
    ASSERT_EQ(first->id, geometry);
    ASSERT_TRUE(store_->CompleteTask(geometry, first->attempt, "out", 1000));
    ASSERT_EQ(store_->FailTask(fit, second->attempt, "worker crashed: exit 9", false, 1000, {}),
              storage::AfterFailure::kDead);
    pending_ = store_->AddTask(0, "noop", "x", 0);
    store_->WorkerSeen("w0", 1, "scan0", 1);
    store_->WorkerGone("w0");
    store_->WorkerSeen("w1", 1, "scan1", 2);
  }
  void TearDown() override {
    store_.reset();
    std::filesystem::remove_all(dir_);
  }

  std::string dir_, db_;
  std::unique_ptr<storage::JobStore> store_;
  int64_t object_ = 0, pending_ = 0;
};

// Every kind of write, and what the one-line refusal must name.
struct Write {
  std::string sql, refusal;
};

std::vector<Write> Writes(const std::string& dir) {
  return {
      {"INSERT INTO materials (name) VALUES ('velvet')", "INSERT into materials is a write"},
      {"UPDATE tasks SET state = 'DONE'", "UPDATE of tasks is a write"},
      {"DELETE FROM workers", "DELETE from workers is a write"},
      {"REPLACE INTO materials (id, name) VALUES (1, 'velvet')", "INSERT into materials"},
      {"DROP TABLE tasks", "DROP changes the schema"},
      {"DROP VIEW training_set", "DROP changes the schema"},
      {"CREATE TABLE t (a)", "CREATE changes the schema"},
      {"CREATE TEMP TABLE t (a)", "CREATE changes the schema"},
      {"CREATE INDEX i ON tasks (kind)", "CREATE changes the schema"},
      {"ALTER TABLE tasks ADD COLUMN c", "ALTER TABLE is a write"},
      {"ATTACH '" + dir + "/other.db' AS other", "ATTACH is refused"},
      {"DETACH main", "DETACH is refused"},
      {"PRAGMA user_version = 9", "PRAGMA user_version = 9 is a write"},
      {"PRAGMA journal_mode = DELETE", "PRAGMA journal_mode"},
      {"PRAGMA writable_schema = ON", "PRAGMA writable_schema is not one of the read-only pragmas"},
      {"VACUUM", "VACUUM is a write"},
      {"/* tidy up */ -- first\n vacuum", "VACUUM is a write"},
      {"VACUUM INTO '" + dir + "/copy.db'", "VACUUM is a write"},
      {"REINDEX", "REINDEX"},
      {"ANALYZE", "ANALYZE"},
      {"BEGIN IMMEDIATE", "BEGIN is refused"},
      {"WITH x AS (SELECT 1) INSERT INTO materials (name) SELECT 'velvet' FROM x",
       "INSERT into materials is a write"},
      {"SELECT 1; DELETE FROM tasks", "more than one statement"},
      {"SELECT 1; SELECT 2", "more than one statement"},
      {"SELECT load_extension('/tmp/x.so')", "load_extension() is refused"},
  };
}

void ExpectAllRefused(Query* test, const std::string& dir) {
  for (const Write& w : Writes(dir)) {
    SCOPED_TRACE(w.sql);
    const Output r = test->Sql(w.sql);
    EXPECT_EQ(r.code, 1) << r.out << r.err;
    EXPECT_EQ(r.err.rfind("matscan query: refused: ", 0), 0u) << r.err;
    EXPECT_NE(r.err.find(w.refusal), std::string::npos) << r.err;
    EXPECT_EQ(Lines(r.err), 1) << r.err;
    EXPECT_EQ(r.out, "");
  }
  EXPECT_FALSE(Exists(dir + "/other.db"));
  EXPECT_FALSE(Exists(dir + "/copy.db"));
}

TEST_F(Query, RefusesEveryWriteWhileTheCoordinatorRuns) {
  // The writer's connection is open and its last commits are in the -wal.
  ASSERT_TRUE(Exists(db_ + "-wal"));
  const std::string db = Fingerprint(db_), wal = Fingerprint(db_ + "-wal");
  ExpectAllRefused(this, dir_);
  EXPECT_EQ(Fingerprint(db_), db);
  EXPECT_EQ(Fingerprint(db_ + "-wal"), wal);
  // Nothing was left locked: the coordinator still writes, and a write is
  // what the fingerprints would have seen.
  EXPECT_GT(store_->AddTask(0, "noop", "after", 0), pending_);
  EXPECT_NE(Fingerprint(db_ + "-wal"), wal);
}

TEST_F(Query, RefusesEveryWriteWhileTheCoordinatorIsDown) {
  store_.reset();  // the last connection closed: checkpointed, -wal removed
  const std::string db = Fingerprint(db_);
  ExpectAllRefused(this, dir_);
  EXPECT_EQ(Fingerprint(db_), db);
  // A reader may create the empty -wal WAL mode needs, never fill it.
  const std::string wal = db_ + "-wal";
  EXPECT_TRUE(!Exists(wal) || std::filesystem::file_size(wal) == 0);
}

TEST_F(Query, SelectsPrintAnAlignedTableOrJson) {
  const std::string by_state =
      "SELECT state, count(*) AS n FROM tasks GROUP BY state ORDER BY state";
  const Output text = Sql(by_state);
  ASSERT_EQ(text.code, 0) << text.err;
  EXPECT_EQ(text.out, "state    n\nDEAD     1\nDONE     1\nPENDING  1\n");
  EXPECT_EQ(text.err, "");
  const Output json = Sql(by_state, "--json");
  ASSERT_EQ(json.code, 0) << json.err;
  EXPECT_EQ(json.out,
            "[\n"
            "  {\"state\": \"DEAD\", \"n\": 1},\n"
            "  {\"state\": \"DONE\", \"n\": 1},\n"
            "  {\"state\": \"PENDING\", \"n\": 1}\n"
            "]\n");
  const Output cells = Sql(
      "SELECT input, output, object_id, 0.5 AS r FROM tasks WHERE id = " + std::to_string(pending_),
      "--json");
  ASSERT_EQ(cells.code, 0) << cells.err;
  EXPECT_EQ(cells.out,
            "[\n  {\"input\": \"<blob 1 bytes>\", \"output\": null, \"object_id\": null, "
            "\"r\": 0.5}\n]\n");
  const Output empty = Sql("SELECT * FROM tasks WHERE 0", "--json");
  ASSERT_EQ(empty.code, 0) << empty.err;
  EXPECT_EQ(empty.out, "[]\n");
}

TEST_F(Query, BlobsAndNullsInTheTable) {
  const Output r = Sql("SELECT id, kind, input, output FROM tasks ORDER BY id");
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_EQ(r.out,
            "id  kind      input           output\n"
            " 1  geometry  <blob 2 bytes>  <blob 3 bytes>\n"
            " 2  fit       <blob 3 bytes>\n"
            " 3  noop      <blob 1 bytes>\n");
}

TEST_F(Query, JoinsCtesViewsAndPragmas) {
  const Output join =
      Sql("SELECT o.name AS object, t.kind, t.state, t.last_error FROM objects o "
          "JOIN tasks t ON t.object_id = o.id WHERE t.state = 'DEAD'",
          "--csv");
  ASSERT_EQ(join.code, 0) << join.err;
  EXPECT_EQ(join.out, "object,kind,state,last_error\r\nshoe,fit,DEAD,worker crashed: exit 9\r\n");

  const Output cte =
      Sql("WITH RECURSIVE c(n) AS (SELECT 1 UNION ALL SELECT n + 1 FROM c WHERE n < 10) "
          "SELECT sum(n) AS total FROM c");
  ASSERT_EQ(cte.code, 0) << cte.err;
  EXPECT_EQ(cte.out, "total\n   55\n");

  const Output view = Sql("SELECT name, family, samples FROM training_set ORDER BY name");
  ASSERT_EQ(view.code, 0) << view.err;
  EXPECT_EQ(view.out,
            "name   family  samples\n"
            "glass  tile          0\n"
            "wool   fabric        0\n");

  const Output version = Sql("PRAGMA user_version");
  ASSERT_EQ(version.code, 0) << version.err;
  EXPECT_NE(version.out.find(std::to_string(storage::LatestSchemaVersion())), std::string::npos);
  const Output info = Sql("PRAGMA table_info(workers)");
  ASSERT_EQ(info.code, 0) << info.err;
  EXPECT_NE(info.out.find("last_seen"), std::string::npos);

  // Comments and empty statements after the one statement are fine.
  const Output tail = Sql("SELECT 1 AS one; -- the end\n;");
  ASSERT_EQ(tail.code, 0) << tail.err;
  EXPECT_EQ(tail.out, "one\n  1\n");
}

TEST_F(Query, ErrorsAreOneLine) {
  const Output syntax = Sql("SELEC * FROM tasks");
  EXPECT_EQ(syntax.code, 1);
  EXPECT_NE(syntax.err.find("syntax error"), std::string::npos) << syntax.err;
  EXPECT_EQ(Lines(syntax.err), 1) << syntax.err;

  const Output table = Sql("SELECT * FROM nonesuch");
  EXPECT_EQ(table.code, 1);
  EXPECT_NE(table.err.find("no such table: nonesuch"), std::string::npos) << table.err;

  // A missing database is named and not created (nor its -wal and -shm).
  const std::string missing = dir_ + "/none.db";
  for (const std::vector<std::string>& args :
       {std::vector<std::string>{"query", "SELECT 1", "--db", missing},
        std::vector<std::string>{"query", "SELECT 1", "--data", dir_ + "/none"},
        std::vector<std::string>{"workers", "--db", missing}}) {
    const Output r = Matscan(args);
    EXPECT_EQ(r.code, 1) << args[0];
    EXPECT_NE(r.err.find("none"), std::string::npos) << r.err;
    EXPECT_NE(r.err.find("no such database"), std::string::npos) << r.err;
    EXPECT_EQ(Lines(r.err), 1) << r.err;
  }
  EXPECT_FALSE(Exists(missing));
  EXPECT_FALSE(Exists(missing + "-wal"));
  EXPECT_FALSE(Exists(missing + "-shm"));
  EXPECT_FALSE(Exists(dir_ + "/none"));

  const std::string junk = dir_ + "/junk.db";
  std::ofstream(junk) << "not a database at all";
  const Output notdb = Matscan({"query", "SELECT 1", "--db", junk});
  EXPECT_EQ(notdb.code, 1);
  EXPECT_NE(notdb.err.find("junk.db: file is not a database"), std::string::npos) << notdb.err;
}

TEST_F(Query, ReadsTheSqlFromStdin) {
  const std::string sql = dir_ + "/q.sql";
  std::ofstream(sql) << "SELECT count(*) AS workers\nFROM workers;\n";
  const int in = ::open(sql.c_str(), O_RDONLY | O_CLOEXEC);
  ASSERT_GE(in, 0);
  testing::ChildIo io;
  io.stdin_fd = in;
  io.stdout_path = dir_ + "/stdin.out";
  const int code = testing::Child({MATSCAN_CLI, "query", "-", "--db", db_}, io).Wait();
  ::close(in);
  EXPECT_EQ(code, 0);
  EXPECT_EQ(Slurp(io.stdout_path), "workers\n      2\n");
}

TEST_F(Query, UsageAndHelp) {
  EXPECT_EQ(Matscan({"query", "--db", db_}).code, 2);
  EXPECT_EQ(Sql(" \n ").code, 2);
  EXPECT_EQ(Matscan({"query", "SELECT", "1", "--db", db_}).code, 2);
  EXPECT_EQ(Sql("SELECT 1", "--json").code, 0);
  EXPECT_EQ(Matscan({"query", "SELECT 1", "--db", db_, "--json", "--csv"}).code, 2);
  EXPECT_EQ(Matscan({"query", "SELECT 1", "--db", db_, "--data", dir_}).code, 2);
  EXPECT_EQ(Matscan({"workers", "--db", db_, "--bogus"}).code, 2);
  for (const char* command : {"query", "workers"}) {
    const Output r = Matscan({command, "--help"});
    EXPECT_EQ(r.code, 0) << command;
    EXPECT_NE(r.out.find(std::string("usage: matscan ") + command), std::string::npos);
    EXPECT_NE(r.out.find("example"), std::string::npos) << command;
  }
  const Output help = Matscan({"help"});
  EXPECT_NE(help.out.find("query"), std::string::npos);
  EXPECT_NE(help.out.find("workers"), std::string::npos);
}

TEST_F(Query, WorkersListsConnectedFirstAndWorksWithTheCoordinatorDown) {
  store_.reset();
  const Output r = Matscan({"workers", "--data", dir_});
  ASSERT_EQ(r.code, 0) << r.err;
  ASSERT_EQ(Lines(r.out), 3) << r.out;
  EXPECT_EQ(r.out.rfind("worker_id  host   slots  state      last_seen\n", 0), 0u) << r.out;
  const size_t w1 = r.out.find("w1         scan1      2  CONNECTED  ");
  const size_t w0 = r.out.find("w0         scan0      1  GONE       ");
  EXPECT_NE(w1, std::string::npos) << r.out;
  EXPECT_NE(w0, std::string::npos) << r.out;
  EXPECT_LT(w1, w0);

  const Output json = Matscan({"workers", "--db", db_, "--json"});
  ASSERT_EQ(json.code, 0) << json.err;
  EXPECT_EQ(json.out.rfind("[\n  {\"worker_id\": \"w1\", \"host\": \"scan1\", \"slots\": 2, "
                           "\"state\": \"CONNECTED\", \"last_seen\": \"",
                           0),
            0u)
      << json.out;

  // A SQLite file that is not a coordinator's database.
  const std::string other = dir_ + "/empty.db";
  std::ofstream(other).flush();
  const Output none = Matscan({"workers", "--db", other});
  EXPECT_EQ(none.code, 1);
  EXPECT_NE(none.err.find("no workers table"), std::string::npos) << none.err;
}

}  // namespace
}  // namespace matscan
