// matscan retry TASK | --object | --dead [--batch], matscan cancel --batch and
// matscan batch submit against the real matscan-coordinator on loopback
// (proto/PROTOCOL.md §8.5), with this test as the worker so that every
// attempt's outcome is chosen, not raced.

#include <gtest/gtest.h>

#include <algorithm>
#include <chrono>
#include <map>
#include <thread>

#include "tests/child_process.h"
#include "tests/coordinator/coordinator_process.h"
#include "tests/coordinator/database_query.h"
#include "tests/coordinator/fake_capture.h"

namespace matscan::testing {
namespace {

class RetryCancel : public ::testing::Test {
 protected:
  void SetUp() override {
    // Liveness 100 s: the test worker stays alive while the CLI runs.
    coordinator_ = std::make_unique<CoordinatorProcess>(data(), std::vector<std::string>{"--liveness", "100"});
  }
  void TearDown() override {
    if (coordinator_) {
      EXPECT_EQ(coordinator_->Terminate(), 0);
    }
  }
  std::string data() const { return dir_.path() + "/data"; }
  std::string db() const { return data() + "/matscan.db"; }
  const std::string& ep() const { return coordinator_->endpoint(); }

  // The CLI's exit code; what it printed in out_.
  int Cli(std::vector<std::string> argv) {
    const std::string log = dir_.path() + "/cli.log";
    std::filesystem::remove(log);
    argv.insert(argv.begin(), MATSCAN_CLI_PATH);
    const int code = RunToExit(argv, log);
    out_ = ReadFileToString(log);
    return code;
  }

  std::string TaskState(int64_t task) {
    return QueryText(db(), "SELECT state || ' ' || attempt || ' ' || retry_base FROM tasks WHERE id = " +
                               std::to_string(task));
  }
  // Polls the database until the task is in `state` (the coordinator commits
  // a RESULT in the turn that reads it; nothing answers a RESULT).
  bool WaitForState(int64_t task, const std::string& state) {
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(60);
    while (TaskState(task) != state) {
      if (std::chrono::steady_clock::now() > deadline) return false;
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    return true;
  }

  TempDir dir_;
  std::unique_ptr<CoordinatorProcess> coordinator_;
  std::string out_;
};

// The worker's side: READY, then the ASSIGNs and RESULTs the test chooses.
class TestWorker {
 public:
  explicit TestWorker(const std::string& endpoint) : peer_(endpoint) {
    Envelope e;
    Ready* r = e.mutable_ready();
    r->set_worker_id("test-worker");
    r->set_incarnation(1);
    r->set_slots(8);
    r->set_host("test");
    peer_.Send(e);
  }
  // The next ASSIGN (heartbeats skipped).
  Assign Next() {
    std::optional<Envelope> e = peer_.ReceiveUntil([](const Envelope& x) { return x.has_assign(); });
    if (!e) throw std::runtime_error("no ASSIGN");
    return e->assign();
  }
  void Answer(const Assign& a, bool ok) {
    Envelope e;
    Result* r = e.mutable_result();
    r->set_task_id(a.task_id());
    r->set_attempt(a.attempt());
    r->set_ok(ok);
    if (ok) {
      r->set_output(NoopOutput().SerializeAsString());
    } else {
      r->set_error("poison: fails every time");
      r->set_retryable(false);  // DEAD at once
    }
    peer_.Send(e);
  }

 private:
  Peer peer_;
};

TEST_F(RetryCancel, RetryDeadTaskDoneRefusalAndCancelBatch) {
  // Two objects of batch evening (matscan batch submit), one of morning
  // (matscan submit --batch), then a poison noop and a good one.
  const std::string a = MakeCapture(dir_.path(), "lamp", 2, 3000, 1);
  const std::string b = MakeCapture(dir_.path(), "vase", 2, 3000, 2);
  const std::string c = MakeCapture(dir_.path(), "boot", 2, 3000, 3);
  ASSERT_EQ(Cli({"batch", "submit", "--coordinator", ep(), "--batch", "evening", a, b}), 0) << out_;
  ASSERT_EQ(Cli({"submit", "--coordinator", ep(), "--batch", "morning", c}), 0) << out_;
  EXPECT_EQ(QueryText(db(), "SELECT group_concat(x, ', ') FROM (SELECT o.id || ' ' || o.name || ' ' || b.name AS x "
                            "FROM objects o JOIN batches b ON b.id = o.batch_id ORDER BY o.id)"),
            "1 lamp evening, 2 vase evening, 3 boot morning");
  {
    Peer client(ep());
    Envelope e;
    SubmitTasks* s = e.mutable_submit_tasks();
    s->set_request_id(1);
    s->set_kind("noop");
    NoopInput poison;
    poison.set_fail(true);
    s->add_inputs(poison.SerializeAsString());
    s->add_inputs(NoopInput().SerializeAsString());
    ASSERT_TRUE(client.Request(e, 1));
  }
  const int64_t geometry_boot = 3, poison = 4, good = 5;

  // §8.5 cancel of a batch: its ACTIVE objects and their tasks, no other.
  ASSERT_EQ(Cli({"cancel", "--batch", "evening", "--coordinator", ep()}), 0) << out_;
  EXPECT_EQ(out_, "batch evening: 2 objects cancelled, 2 tasks cancelled\n");
  EXPECT_EQ(QueryText(db(), "SELECT group_concat(state, ' ') FROM (SELECT state FROM objects ORDER BY id)"),
            "CANCELLED CANCELLED ACTIVE");
  EXPECT_EQ(QueryText(db(), "SELECT group_concat(state, ' ') FROM (SELECT state FROM tasks ORDER BY id)"),
            "CANCELLED CANCELLED PENDING PENDING PENDING");
  ASSERT_EQ(Cli({"cancel", "--batch", "evening", "--coordinator", ep(), "--json"}), 0) << out_;
  EXPECT_EQ(out_, "{\"tasks_changed\": 0, \"objects_changed\": 0}\n") << "nothing ACTIVE is left in it";

  // The worker: the boot's geometry and the poison fail, the good one succeeds.
  TestWorker worker(ep());
  for (int i = 0; i < 3; ++i) {
    const Assign t = worker.Next();
    EXPECT_EQ(t.attempt(), 1u);
    worker.Answer(t, static_cast<int64_t>(t.task_id()) == good);
  }
  ASSERT_TRUE(WaitForState(geometry_boot, "DEAD 1 0"));
  ASSERT_TRUE(WaitForState(poison, "DEAD 1 0"));
  ASSERT_TRUE(WaitForState(good, "DONE 1 0"));
  EXPECT_EQ(QueryText(db(), "SELECT state FROM objects WHERE id = 3"), "FAILED");

  // A DONE task is refused, with one line naming it; nothing changes.
  EXPECT_EQ(Cli({"retry", std::to_string(good), "--coordinator", ep()}), 1);
  EXPECT_EQ(out_, "matscan retry: WRONG_STATE: task 5 is DONE: its result is stored, and a DONE task is never run "
                  "again\n");
  EXPECT_EQ(TaskState(good), "DONE 1 0");

  // --dead --batch: only the batch's DEAD tasks, with fresh attempts.
  ASSERT_EQ(Cli({"retry", "--dead", "--batch", "morning", "--coordinator", ep()}), 0) << out_;
  EXPECT_EQ(out_, "1 DEAD task of batch morning back to PENDING (1 object)\n");
  EXPECT_EQ(TaskState(poison), "DEAD 1 0");
  Assign again = worker.Next();
  EXPECT_EQ(static_cast<int64_t>(again.task_id()), geometry_boot);
  EXPECT_EQ(again.attempt(), 2u) << "attempt numbers go on";
  EXPECT_EQ(TaskState(geometry_boot), "LEASED 2 1");
  EXPECT_EQ(QueryText(db(), "SELECT state FROM objects WHERE id = 3"), "ACTIVE");
  worker.Answer(again, false);
  ASSERT_TRUE(WaitForState(geometry_boot, "DEAD 2 1"));

  // --dead: every DEAD task, of an object or of none.
  ASSERT_EQ(Cli({"retry", "--dead", "--coordinator", ep(), "--json"}), 0) << out_;
  EXPECT_EQ(out_, "{\"tasks_changed\": 2, \"objects_changed\": 1}\n");
  std::map<int64_t, uint32_t> attempts;
  for (int i = 0; i < 2; ++i) {
    const Assign t = worker.Next();
    attempts[static_cast<int64_t>(t.task_id())] = t.attempt();
    worker.Answer(t, false);
  }
  EXPECT_EQ(attempts, (std::map<int64_t, uint32_t>{{geometry_boot, 3}, {poison, 2}}));
  ASSERT_TRUE(WaitForState(poison, "DEAD 2 1"));

  // TASK: that one task.
  ASSERT_EQ(Cli({"retry", std::to_string(poison), "--coordinator", ep()}), 0) << out_;
  EXPECT_EQ(out_, "task 4: back to PENDING with fresh attempts\n");
  const Assign third = worker.Next();
  EXPECT_EQ(static_cast<int64_t>(third.task_id()), poison);
  EXPECT_EQ(third.attempt(), 3u);
  EXPECT_EQ(TaskState(poison), "LEASED 3 2");
  EXPECT_EQ(Cli({"retry", std::to_string(poison), "--coordinator", ep()}), 1) << "LEASED: nothing to retry";
  EXPECT_EQ(out_, "matscan retry: WRONG_STATE: task 4 is LEASED: only a DEAD or CANCELLED task can be retried\n");

  // --object still works: the cancelled objects' tasks come back.
  ASSERT_EQ(Cli({"retry", "--object", "1", "--coordinator", ep()}), 0) << out_;
  EXPECT_EQ(out_, "object 1: 1 tasks back to PENDING\n");
  ASSERT_EQ(Cli({"cancel", "2", "--coordinator", ep()}), 0) << out_;
  EXPECT_EQ(out_, "object 2: 0 tasks cancelled\n");

  // Refusals: no such task or batch (1), bad usage (2), one line each.
  EXPECT_EQ(Cli({"retry", "999", "--coordinator", ep()}), 1);
  EXPECT_EQ(out_, "matscan retry: NOT_FOUND: no task 999\n");
  EXPECT_EQ(Cli({"cancel", "--batch", "nosuch", "--coordinator", ep()}), 1);
  EXPECT_EQ(out_, "matscan cancel: NOT_FOUND: no batch 'nosuch'\n");
  EXPECT_EQ(Cli({"retry", "--dead", "--batch", "nosuch", "--coordinator", ep()}), 1);
  EXPECT_EQ(out_, "matscan retry: NOT_FOUND: no batch 'nosuch'\n");
  for (const std::vector<std::string>& bad : std::vector<std::vector<std::string>>{
           {"retry", "4", "--dead"},
           {"retry", "4", "--object", "1"},
           {"retry", "--batch", "morning"},
           {"retry", "four"},
           {"retry", "0"},
           {"retry"},
           {"cancel", "1", "--batch", "evening"},
           {"cancel", "lamp"},
           {"cancel", "1", "2"},
       }) {
    std::vector<std::string> argv = bad;
    argv.insert(argv.end(), {"--coordinator", ep()});
    SCOPED_TRACE(::testing::PrintToString(argv));
    EXPECT_EQ(Cli(argv), 2);
    EXPECT_EQ(std::count(out_.begin(), out_.end(), '\n'), 1) << out_;
  }

  // §7.3 A request with fields that do not go together is answered with an
  // ERROR and the coordinator serves on.
  Peer client(ep());
  for (int i = 0; i < 4; ++i) {
    Envelope e;
    const uint64_t id = 100 + i;
    if (i == 0) {
      e.mutable_retry()->set_request_id(id);
      e.mutable_retry()->set_task_id(4);
      e.mutable_retry()->set_object_id(1);
    } else if (i == 1) {
      e.mutable_retry()->set_request_id(id);
      e.mutable_retry()->set_batch("morning");
    } else if (i == 2) {
      e.mutable_cancel()->set_request_id(id);
    } else {
      e.mutable_cancel()->set_request_id(id);
      e.mutable_cancel()->set_object_id(1);
      e.mutable_cancel()->set_batch("evening");
    }
    std::optional<Envelope> r = client.Request(e, id);
    ASSERT_TRUE(r && r->has_error()) << (r ? r->DebugString() : "no reply");
    EXPECT_EQ(r->error().code(), Error::BAD_REQUEST);
  }
  Envelope status;
  status.mutable_status()->set_request_id(200);
  std::optional<Envelope> r = client.Request(status, 200);
  ASSERT_TRUE(r && r->has_status_reply());
  EXPECT_TRUE(coordinator_->Alive());
}

}  // namespace
}  // namespace matscan::testing
