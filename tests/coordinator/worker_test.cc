// matscan-worker against matscan-coordinator (both real processes, loopback):
// tasks run within credit, a killed or stopped worker's task is re-run
// elsewhere with exactly one result stored, poison tasks end DEAD, SIGTERM
// hands tasks back.

#include <gtest/gtest.h>
#include <signal.h>
#include <sqlite3.h>

#include "tests/child_process.h"
#include "tests/coordinator/coordinator_process.h"
#include "tests/coordinator/database_query.h"

namespace matscan::testing {
namespace {

using std::chrono::milliseconds;

// Heartbeats every 100 ms, liveness 10 (1 s): a loaded machine must not declare
// a busy worker dead in tests that are not about that.
const std::vector<std::string> kFast = {"--heartbeat-ms", "100", "--liveness", "10",
                                        "--backoff-ms",   "10"};

class Workers : public ::testing::Test {
 protected:
  void SetUp() override { coordinator_ = std::make_unique<CoordinatorProcess>(data(), kFast); }
  void TearDown() override {
    workers_.clear();
    if (coordinator_) {
      EXPECT_EQ(coordinator_->Terminate(), 0);
    }
  }
  std::string data() const { return dir_.path() + "/data"; }
  std::string db() const { return data() + "/matscan.db"; }

  Child& StartWorker(const std::string& id, int slots) {
    ChildIo io;
    io.stdout_path = io.stderr_path = dir_.path() + "/" + id + ".log";
    workers_.push_back(std::make_unique<Child>(
        std::vector<std::string>{MATSCAN_WORKER_PATH, "--coordinator", coordinator_->endpoint(),
                                 "--id", id, "--slots", std::to_string(slots), "--heartbeat-ms",
                                 "100", "--liveness", "10", "--cache-dir",
                                 dir_.path() + "/cache-" + id},
        io));
    return *workers_.back();
  }

  void Submit(int n, uint64_t sleep_ms, bool fail = false) {
    Peer client(coordinator_->endpoint());
    Envelope e;
    SubmitTasks* s = e.mutable_submit_tasks();
    s->set_request_id(1);
    s->set_kind("noop");
    NoopInput input;
    input.set_sleep_ms(sleep_ms);
    input.set_fail(fail);
    for (int i = 0; i < n; ++i) s->add_inputs(input.SerializeAsString());
    std::optional<Envelope> r = client.Request(e, 1);
    ASSERT_TRUE(r && r->has_done());
  }

  StatusReply Status() {
    Peer client(coordinator_->endpoint());
    Envelope e;
    e.mutable_status()->set_request_id(2);
    std::optional<Envelope> r = client.Request(e, 2);
    if (!r || !r->has_status_reply()) throw std::runtime_error("no status");
    return r->status_reply();
  }
  static uint64_t Value(const google::protobuf::RepeatedPtrField<Counter>& c,
                        const std::string& name) {
    for (const Counter& x : c) {
      if (x.name() == name) return x.value();
    }
    return 0;
  }
  // Polls STATUS until `done` holds (60 s at most).
  bool WaitFor(const std::function<bool(const StatusReply&)>& done) {
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(60);
    while (std::chrono::steady_clock::now() < deadline) {
      if (done(Status())) return true;
      std::this_thread::sleep_for(milliseconds(20));
    }
    return false;
  }

  TempDir dir_;
  std::unique_ptr<CoordinatorProcess> coordinator_;
  std::vector<std::unique_ptr<Child>> workers_;
};

// workers.last_seen follows an idle worker's heartbeats (persisted every
// 2 s, not per heartbeat), so `matscan status --data` can tell how fresh a
// worker is while the coordinator is down.
TEST_F(Workers, LastSeenFollowsAnIdleWorkersHeartbeats) {
  StartWorker("idle", 1);
  ASSERT_TRUE(WaitFor([](const StatusReply& s) { return s.workers() == 1; }));
  const std::string since =
      "SELECT CAST(round((julianday(last_seen) - julianday(first_seen)) * 86400000) AS INTEGER) "
      "FROM workers WHERE worker_id = 'idle'";
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(60);
  int64_t ms = 0;
  while ((ms = QueryInt(db(), since)) < 2500 && std::chrono::steady_clock::now() < deadline) {
    std::this_thread::sleep_for(milliseconds(100));
  }
  EXPECT_GE(ms, 2500) << "last_seen did not move past the worker's READY";
  EXPECT_EQ(QueryText(db(), "SELECT state FROM workers WHERE worker_id = 'idle'"), "CONNECTED");
}

TEST_F(Workers, TwoWorkersRunEveryTaskOnce) {
  // Both workers are connected before the tasks exist: otherwise the first
  // can run all 300 before the second's READY arrives (seen under load).
  StartWorker("a", 2);
  StartWorker("b", 2);
  ASSERT_TRUE(WaitFor([](const StatusReply& s) { return s.workers() == 2; }));
  Submit(300, 0);
  ASSERT_TRUE(
      WaitFor([](const StatusReply& s) { return Value(s.tasks_by_state(), "DONE") == 300; }));
  const StatusReply s = Status();
  EXPECT_EQ(Value(s.counters(), "results_accepted"), 300u);
  EXPECT_EQ(Value(s.counters(), "tasks_assigned"), 300u);
  EXPECT_EQ(s.workers(), 2u);
  EXPECT_EQ(QueryInt(db(), "SELECT count(*) FROM tasks WHERE state = 'DONE' AND attempt = 1"), 300);
  EXPECT_EQ(QueryInt(db(), "SELECT count(DISTINCT lease_owner) FROM tasks"), 0)
      << "DONE tasks keep no lease";
}

// A SIGKILLed worker's task runs again elsewhere; exactly one result is stored.
TEST_F(Workers, KilledWorkersTaskIsRerunElsewhere) {
  Submit(1, 1500);
  Child& a = StartWorker("a", 1);
  ASSERT_TRUE(
      WaitFor([](const StatusReply& s) { return Value(s.tasks_by_state(), "LEASED") == 1; }));
  a.Kill();
  StartWorker("b", 1);
  ASSERT_TRUE(WaitFor([](const StatusReply& s) { return Value(s.tasks_by_state(), "DONE") == 1; }));
  EXPECT_EQ(Value(Status().counters(), "results_accepted"), 1u);
  // 2, or more if a loaded machine made b miss its liveness too.
  EXPECT_GE(QueryInt(db(), "SELECT attempt FROM tasks"), 2);
  EXPECT_EQ(QueryInt(db(), "SELECT count(*) FROM tasks WHERE output IS NOT NULL"), 1);
}

// A worker stopped past liveness loses its task; its late result after
// SIGCONT is ignored and the task keeps the other worker's one result.
TEST_F(Workers, StoppedWorkersLateResultIsIgnored) {
  Submit(1, 1500);
  Child& a = StartWorker("a", 1);
  ASSERT_TRUE(
      WaitFor([](const StatusReply& s) { return Value(s.tasks_by_state(), "LEASED") == 1; }));
  a.Signal(SIGSTOP);
  ASSERT_TRUE(
      WaitFor([](const StatusReply& s) { return Value(s.counters(), "workers_lost") == 1; }));
  StartWorker("b", 1);
  ASSERT_TRUE(WaitFor([](const StatusReply& s) { return Value(s.tasks_by_state(), "DONE") == 1; }));
  a.Signal(SIGCONT);
  // A reconnects (new session) once it has seen the DISCONNECT or its silence.
  ASSERT_TRUE(WaitFor([](const StatusReply& s) { return s.workers() == 2; }));
  const StatusReply s = Status();
  EXPECT_EQ(Value(s.counters(), "results_accepted"), 1u);
  EXPECT_GE(QueryInt(db(), "SELECT attempt FROM tasks"), 2);
}

// A poison task ends DEAD after --max-attempts (3) with its error.
TEST_F(Workers, PoisonTaskEndsDead) {
  Submit(1, 0, /*fail=*/true);
  Submit(5, 0);
  StartWorker("a", 1);
  ASSERT_TRUE(WaitFor([](const StatusReply& s) {
    return Value(s.tasks_by_state(), "DEAD") == 1 && Value(s.tasks_by_state(), "DONE") == 5;
  }));
  EXPECT_EQ(QueryInt(db(), "SELECT attempt FROM tasks WHERE state = 'DEAD'"), 3);
  EXPECT_EQ(
      QueryInt(db(),
               "SELECT count(*) FROM tasks WHERE state = 'DEAD' AND last_error LIKE '%failing "
               "as asked%'"),
      1);
}

// SIGTERM hands the running task back: another worker runs it.
TEST_F(Workers, SigtermHandsTheTaskBack) {
  Submit(1, 1000);
  Child& a = StartWorker("a", 1);
  ASSERT_TRUE(
      WaitFor([](const StatusReply& s) { return Value(s.tasks_by_state(), "LEASED") == 1; }));
  EXPECT_EQ(a.Terminate(std::chrono::seconds(10)), 0);
  ASSERT_TRUE(WaitFor(
      [](const StatusReply& s) { return Value(s.counters(), "workers_disconnected") == 1; }));
  StartWorker("b", 1);
  ASSERT_TRUE(WaitFor([](const StatusReply& s) { return Value(s.tasks_by_state(), "DONE") == 1; }));
  EXPECT_GE(QueryInt(db(), "SELECT attempt FROM tasks"), 2) << "the task was not handed back";
}

// Workers ride out a coordinator restart: leases of running tasks are kept
// (adopted), nothing DONE runs again.
TEST_F(Workers, CoordinatorRestartKeepsRunningTasks) {
  Submit(4, 800);
  StartWorker("a", 2);
  ASSERT_TRUE(
      WaitFor([](const StatusReply& s) { return Value(s.tasks_by_state(), "LEASED") == 2; }));
  const std::string endpoint = coordinator_->endpoint();
  ASSERT_EQ(coordinator_->Terminate(), 0);
  coordinator_ = std::make_unique<CoordinatorProcess>(data(), kFast, endpoint);
  ASSERT_TRUE(WaitFor([](const StatusReply& s) { return Value(s.tasks_by_state(), "DONE") == 4; }));
  EXPECT_EQ(QueryInt(db(), "SELECT max(attempt) FROM tasks"), 1) << "a task ran twice";
}

// SIGKILL the coordinator while results are being committed, restart it:
// the database is intact, nothing that was DONE runs again, every task ends
// DONE once.
TEST_F(Workers, CoordinatorKilledDuringResultCommits) {
  Submit(3000, 1);  // 1 ms each: over a second of work is left after the 500th
  StartWorker("a", 1);
  StartWorker("b", 1);
  ASSERT_TRUE(
      WaitFor([](const StatusReply& s) { return Value(s.tasks_by_state(), "DONE") >= 500; }));
  const std::string endpoint = coordinator_->endpoint();
  ASSERT_EQ(coordinator_->Kill(), 128 + SIGKILL);
  const int64_t done_at_kill = QueryInt(db(), "SELECT count(*) FROM tasks WHERE state = 'DONE'");
  const std::string done_ids = QueryText(
      db(), "SELECT group_concat(id) FROM (SELECT id FROM tasks WHERE state = 'DONE' ORDER BY id)");
  const std::string attempts_sql =
      "SELECT group_concat(id || ':' || attempt) FROM (SELECT id, attempt FROM tasks "
      "WHERE id IN (" +
      done_ids + ") ORDER BY id)";
  const std::string attempts_at_kill = QueryText(db(), attempts_sql);
  EXPECT_GE(done_at_kill, 500);
  coordinator_ = std::make_unique<CoordinatorProcess>(data(), kFast, endpoint);
  // Not a timing assertion: if this thread slept through the rest, the kill
  // was not during the commits and the test has nothing to say.
  if (done_at_kill == 3000) GTEST_SKIP() << "every task was DONE before the kill";
  ASSERT_TRUE(
      WaitFor([](const StatusReply& s) { return Value(s.tasks_by_state(), "DONE") == 3000; }));
  sqlite3* handle = nullptr;
  ASSERT_EQ(sqlite3_open_v2(db().c_str(), &handle, SQLITE_OPEN_READONLY, nullptr), SQLITE_OK);
  sqlite3_stmt* s = nullptr;
  sqlite3_prepare_v2(handle, "PRAGMA integrity_check", -1, &s, nullptr);
  ASSERT_EQ(sqlite3_step(s), SQLITE_ROW);
  EXPECT_STREQ(reinterpret_cast<const char*>(sqlite3_column_text(s, 0)), "ok");
  sqlite3_finalize(s);
  sqlite3_close(handle);
  // The tasks DONE before the kill kept their attempt: none ran again.
  EXPECT_FALSE(attempts_at_kill.empty());
  EXPECT_EQ(QueryText(db(), attempts_sql), attempts_at_kill);
  EXPECT_EQ(QueryInt(db(), "SELECT count(*) FROM tasks WHERE output IS NULL"), 0);
}

}  // namespace
}  // namespace matscan::testing
