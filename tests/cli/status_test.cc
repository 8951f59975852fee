// matscan status on a database of known content, built through JobStore:
// the table and --json, read directly (--data) and through a live
// coordinator on the same database (the same storage read: the same output),
// and bad input.

#include <google/protobuf/util/json_util.h>
#include <gtest/gtest.h>
#include <sqlite3.h>

#include <chrono>
#include <filesystem>
#include <regex>
#include <thread>

#include "jobs.pb.h"
#include "storage/job_store.h"
#include "tests/cli/run.h"
#include "tests/coordinator/coordinator_process.h"

namespace matscan::testing {
namespace {

int64_t WallMs() {
  return std::chrono::duration_cast<std::chrono::milliseconds>(
             std::chrono::system_clock::now().time_since_epoch())
      .count();
}

constexpr int64_t kMinute = 60 * 1000;

// Two batches:
//   evening: shoe (3 tasks DONE, the last a minute ago; started 10 minutes
//   ago), mug (a geometry DONE, a segment-view LEASED to w1: running), vase
//   (DEAD: failed half a minute ago), lamp (cancelled), toy (PENDING: uploaded);
//   rush: bag (DONE 10 minutes ago, outside the 5-minute window);
//   and a noop task of no object, failed once and waiting for its retry.
class Status : public ::testing::Test {
 protected:
  void SetUp() override {
    ::setenv("TZ", "UTC", 1);
    std::filesystem::create_directories(data());
    now_ = WallMs();
    auto store = storage::OpenJobStore(data() + "/matscan.db");
    const storage::RetryPolicy policy{3, 0, 0};
    const auto run = [&](int64_t object, const std::string& kind, int64_t start, int64_t end) {
      const int64_t id = store->AddTask(object, kind, "in", 0);
      const auto t = store->ClaimTask("w0/1", start, 60 * kMinute, {kind});
      EXPECT_TRUE(t && t->id == id);
      if (end > 0) {
        EXPECT_TRUE(store->CompleteTask(id, t->attempt, "out", end));
      }
      return id;
    };
    const int64_t shoe = store->AddObject("evening", "shoe", 0);
    run(shoe, "geometry", now_ - 10 * kMinute, now_ - 8 * kMinute);
    run(shoe, "segment-view", now_ - 8 * kMinute, now_ - 2 * kMinute);
    run(shoe, "material-map", now_ - 2 * kMinute, now_ - kMinute);
    const int64_t mug = store->AddObject("evening", "mug", 0);
    run(mug, "geometry", now_ - 5 * kMinute, now_ - 3 * kMinute);
    // An incarnation past INT64_MAX, as real workers' random ones can be: the
    // lease owner spells it as the worker sent it.
    const uint64_t incarnation = 0x8000000000000005ull;
    store->WorkerSeen("w1", incarnation, "scan1", 2);
    store->AddTask(mug, "segment-view", "in", 0);
    const auto leased =
        store->ClaimTask("w1/" + std::to_string(incarnation), now_ - 2 * kMinute, 60 * kMinute, {"segment-view"});
    EXPECT_TRUE(leased);
    const int64_t vase = store->AddObject("evening", "vase", 0);
    const int64_t dead = store->AddTask(vase, "geometry", "in", 0);
    const auto v = store->ClaimTask("w0/1", now_ - kMinute, 60 * kMinute, {"geometry"});
    EXPECT_TRUE(v && v->id == dead);
    EXPECT_EQ(store->FailTask(dead, v->attempt, "decode failed: view 3 has no pattern frames", false,
                              now_ - kMinute / 2, policy),
              storage::AfterFailure::kDead);
    const int64_t bag = store->AddObject("rush", "bag", 0);
    run(bag, "geometry", now_ - 12 * kMinute, now_ - 10 * kMinute);
    const int64_t lamp = store->AddObject("evening", "lamp", 0);
    store->AddTask(lamp, "geometry", "in", 0);
    store->CancelObject(lamp);
    const int64_t toy = store->AddObject("evening", "toy", 0);
    store->AddTask(toy, "geometry", "in", 0);
    const int64_t noop = store->AddTask(0, "noop", "in", 0);
    const auto n = store->ClaimTask("w0/1", now_ - kMinute, 60 * kMinute, {"noop"});
    EXPECT_TRUE(n && n->id == noop);
    EXPECT_EQ(store->FailTask(noop, n->attempt, "worker w0 lost (no message for 3000 ms)", true, now_, policy),
              storage::AfterFailure::kRetry);
  }
  void TearDown() override { std::filesystem::remove_all(dir_.path() + "/out"); }

  std::string data() const { return dir_.path() + "/data"; }
  // The CLI run to its end, killed (and failing the test) after 60 s.
  matscan::testing::Run Cli(const std::vector<std::string>& args) {
    const std::string out = dir_.path() + "/out";
    std::filesystem::create_directories(out);
    std::vector<std::string> argv = {MATSCAN_CLI};
    argv.insert(argv.end(), args.begin(), args.end());
    ChildIo io;
    io.stdout_path = out + "/matscan.out";
    io.stderr_path = out + "/matscan.err";
    Child child(argv, io);
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(60);
    while (child.Alive() && std::chrono::steady_clock::now() < deadline) {
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    matscan::testing::Run r;
    const bool ended = !child.Alive();
    r.code = ended ? child.Wait() : child.Kill();
    EXPECT_TRUE(ended) << "matscan " << args[0] << " still ran after 60 s";
    r.out = Slurp(io.stdout_path);
    r.err = Slurp(io.stderr_path);
    return r;
  }
  static StatusReply Parse(const std::string& json) {
    StatusReply r;
    EXPECT_TRUE(google::protobuf::util::JsonStringToMessage(json, &r).ok()) << json;
    return r;
  }
  // The text with the digits of what depends on when it ran turned into N
  // (widths kept): clock times, ages ("3s ago"), how long a task or object
  // has been running.
  static std::string Masked(const std::string& text) {
    static const std::regex kWhen(
        R"(\d{4}-\d\d-\d\d \d\d:\d\d:\d\d|\d\d:\d\d:\d\d|(\d+m)?\d+s ago|\(mug\) \d+m\d\ds|\d+m\d\ds$)",
        std::regex::multiline);
    std::string out = text;
    for (auto it = std::sregex_iterator(text.begin(), text.end(), kWhen); it != std::sregex_iterator(); ++it) {
      for (size_t i = it->position(); i < static_cast<size_t>(it->position() + it->length()); ++i) {
        if (std::isdigit(static_cast<unsigned char>(out[i]))) out[i] = 'N';
      }
    }
    return out;
  }

  TempDir dir_;
  int64_t now_ = 0;
};

TEST_F(Status, TableOfAKnownDatabase) {
  const matscan::testing::Run r = Cli({"status", "--data", data()});
  ASSERT_EQ(r.code, 0) << r.err;
  const std::string expected =
      "matscan status  NNNN-NN-NN NN:NN:NN UTC  (database " + data() + "/matscan.db)\n"
      "\n"
      "all batches  [##########################..............] 4/6 objects ended, estimated end NN:NN:NN (in 5m00s)\n"
      "\n"
      "batch    objects  uploaded  running  done  failed  cancelled  tasks/5m00s  objects/5m00s  objects/min  estimated end\n"
      "evening        5         1        1     1       1          1            4              2          0.4  NN:NN:NN (in 5m00s)\n"
      "rush           1         0        0     1       0          0            0              0            -  ended\n"
      "(all)          6         1        1     2       1          1            4              2          0.4  NN:NN:NN (in 5m00s)\n"
      "estimated end: now + the batch's uploaded and running objects / its objects finished (done or failed)\n"
      "per minute over the last 5m00s (or since its first object started, if later); unknown until one\n"
      "finishes in that window\n"
      "\n"
      "tasks by kind and state:\n"
      "kind          PENDING  LEASED  DONE  DEAD  CANCELLED  total\n"
      "geometry            1       0     3     1          1      6\n"
      "material-map        0       0     1     0          0      1\n"
      "noop                1       0     0     0          0      1\n"
      "segment-view        0       1     1     0          0      2\n"
      "\n"
      "workers: 1 connected\n"
      "worker  host   slots  current tasks               last heartbeat\n"
      "w1      scan1      2  5 segment-view (mug) NmNNs          Ns ago\n"
      "\n"
      "running objects: 1\n"
      "object  name  batch    stage         tasks done/planned            for\n"
      "     2  mug   evening  segment-view  [##########..........] 1/2  NmNNs\n"
      "\n"
      "DEAD tasks: 1\n"
      "task  object    batch    kind      state  attempts  last error\n"
      "   6  vase (3)  evening  geometry  DEAD          1  decode failed: view 3 has no pattern frames\n"
      "\n"
      "tasks being retried after a failed attempt: 1\n"
      "task  object  batch  kind  state    attempts  last error\n"
      "  10  -       -      noop  PENDING         1  worker w0 lost (no message for 3000 ms)\n";
  EXPECT_EQ(Masked(r.out), expected) << r.out;
  EXPECT_EQ(r.out.find("\x1b["), std::string::npos) << "colour when stdout is not a terminal";
}

TEST_F(Status, JsonOfAKnownDatabase) {
  const matscan::testing::Run r = Cli({"status", "--data", data(), "--json"});
  ASSERT_EQ(r.code, 0) << r.err;
  const Dashboard d = Parse(r.out).dashboard();
  ASSERT_EQ(d.batches_size(), 2);
  const DashboardBatch& evening = d.batches(0);
  EXPECT_EQ(evening.name(), "evening");
  EXPECT_EQ(evening.objects().uploaded(), 1u);
  EXPECT_EQ(evening.objects().running(), 1u);
  EXPECT_EQ(evening.objects().done(), 1u);
  EXPECT_EQ(evening.objects().failed(), 1u);
  EXPECT_EQ(evening.objects().cancelled(), 1u);
  // shoe's material-map and segment-view (2 min ago), mug's geometry (3 min),
  // vase's DEAD geometry; not shoe's geometry (8 min ago).
  EXPECT_EQ(evening.tasks_finished(), 4u);
  EXPECT_EQ(evening.objects_finished(), 2u);  // shoe DONE, vase FAILED
  EXPECT_EQ(evening.rate_window_ms(), 5 * kMinute);
  EXPECT_DOUBLE_EQ(evening.objects_per_minute(), 0.4);
  // 2 objects left at 2 per 5 minutes.
  EXPECT_EQ(evening.estimated_end_ms() - d.now_ms(), 5 * kMinute);
  EXPECT_GE(d.now_ms(), now_);
  const DashboardBatch& rush = d.batches(1);
  EXPECT_EQ(rush.objects().done(), 1u);
  EXPECT_EQ(rush.objects_finished(), 0u);
  EXPECT_EQ(rush.estimated_end_ms(), 0);
  EXPECT_EQ(d.overall().tasks_finished(), 4u) << "the noop task failed and is not finished";
  ASSERT_EQ(d.workers_size(), 1);
  EXPECT_EQ(d.workers(0).worker_id(), "w1");
  ASSERT_EQ(d.workers(0).tasks_size(), 1);
  EXPECT_EQ(d.workers(0).tasks(0).object(), "mug");
  EXPECT_EQ(d.workers(0).tasks(0).started_ms(), now_ - 2 * kMinute);
  EXPECT_LE(std::llabs(d.workers(0).last_seen_ms() - now_), 5000);
  ASSERT_EQ(d.running_size(), 1);
  EXPECT_EQ(d.running(0).name(), "mug");
  EXPECT_EQ(d.running(0).tasks_done(), 1u);
  EXPECT_EQ(d.running(0).tasks_planned(), 2u);
  EXPECT_EQ(d.running(0).stage(), "segment-view");
  ASSERT_EQ(d.dead_size(), 1);
  EXPECT_EQ(d.dead(0).object(), "vase");
  EXPECT_EQ(d.dead(0).finished_ms(), now_ - kMinute / 2);
  EXPECT_EQ(d.dead_total(), 1u);
  ASSERT_EQ(d.retrying_size(), 1);
  EXPECT_EQ(d.retrying(0).kind(), "noop");

  const matscan::testing::Run one = Cli({"status", "--data", data(), "--batch", "rush", "--json"});
  ASSERT_EQ(one.code, 0) << one.err;
  const Dashboard r2 = Parse(one.out).dashboard();
  ASSERT_EQ(r2.batches_size(), 1);
  EXPECT_EQ(r2.batches(0).name(), "rush");
  ASSERT_EQ(r2.tasks_size(), 1);
  EXPECT_EQ(r2.tasks(0).kind(), "geometry");
  EXPECT_EQ(r2.tasks(0).count(), 1u);
  EXPECT_EQ(r2.running_size(), 0);
  EXPECT_EQ(r2.dead_size(), 0);
  EXPECT_EQ(r2.retrying_total(), 0u) << "the noop task belongs to no batch";
}

// The coordinator answers STATUS with the same storage read: the same text
// (but for the source and its counters) and the same dashboard.
TEST_F(Status, ALiveCoordinatorPrintsWhatTheDatabasePrints) {
  const matscan::testing::Run direct = Cli({"status", "--data", data()});
  const matscan::testing::Run direct_json = Cli({"status", "--data", data(), "--json"});
  // Its liveness is long: nothing it recovers at start changes before both reads.
  CoordinatorProcess coordinator(data(), {"--liveness", "100"});
  const matscan::testing::Run live = Cli({"status", "--coordinator", coordinator.endpoint()});
  const matscan::testing::Run live_json = Cli({"status", "--coordinator", coordinator.endpoint(), "--json"});
  EXPECT_EQ(coordinator.Terminate(), 0);
  ASSERT_EQ(direct.code, 0) << direct.err;
  ASSERT_EQ(live.code, 0) << live.err;
  const auto body = [](const std::string& s) {
    std::string out = Masked(s);
    out = out.substr(out.find('\n'));  // the source differs
    const size_t counters = out.find("\ncoordinator counters:");
    return counters == std::string::npos ? out : out.substr(0, counters);
  };
  EXPECT_EQ(body(live.out), body(direct.out)) << live.out;
  EXPECT_NE(live.out.find("coordinator counters:"), std::string::npos) << live.out;
  EXPECT_NE(live.out.find("(coordinator " + coordinator.endpoint() + ")"), std::string::npos);

  StatusReply a = Parse(direct_json.out), b = Parse(live_json.out);
  EXPECT_GT(b.counters_size(), 0);
  for (Dashboard* d : {a.mutable_dashboard(), b.mutable_dashboard()}) {
    d->clear_now_ms();
    for (DashboardBatch& x : *d->mutable_batches()) x.clear_estimated_end_ms();
    d->mutable_overall()->clear_estimated_end_ms();
  }
  EXPECT_EQ(a.dashboard().SerializeAsString(), b.dashboard().SerializeAsString())
      << a.dashboard().DebugString() << "\n---\n" << b.dashboard().DebugString();
  EXPECT_EQ(a.dashboard().batches_size(), 2);
}

TEST_F(Status, BadInputIsOneLineWithTheExitCodeOfTheReadme) {
  matscan::testing::Run r = Cli({"status"});
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.err.find("--coordinator ENDPOINT or --data DIR is required"), std::string::npos) << r.err;
  r = Cli({"status", "--data", dir_.path() + "/nowhere"});
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.err.find(dir_.path() + "/nowhere/matscan.db: no such database"), std::string::npos) << r.err;
  EXPECT_FALSE(std::filesystem::exists(dir_.path() + "/nowhere/matscan.db"));
  r = Cli({"status", "--data", data(), "--batch", "morning"});
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.err.find("no batch 'morning'"), std::string::npos) << r.err;
  EXPECT_EQ(Lines(r.err), 1) << r.err;
  r = Cli({"status", "--data", data(), "--object", "1"});
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.err.find("--object and --wait need --coordinator"), std::string::npos) << r.err;
  r = Cli({"status", "--data", data(), "--coordinator", "tcp://127.0.0.1:1"});
  EXPECT_EQ(r.code, 2);
  r = Cli({"watch", "--data", data(), "--interval-ms", "5"});
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.err.find("--interval-ms must be in 100..3600000"), std::string::npos) << r.err;
  // An old database (before version 5) is named, and left alone.
  sqlite3* db = nullptr;
  const std::string old = dir_.path() + "/old.db";
  ASSERT_EQ(sqlite3_open(old.c_str(), &db), SQLITE_OK);
  sqlite3_exec(db, "PRAGMA user_version = 4", nullptr, nullptr, nullptr);
  sqlite3_close(db);
  r = Cli({"status", "--db", old});
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.err.find(old + ": schema version 4 has no dashboard"), std::string::npos) << r.err;
}

// Not a terminal: watch appends one line and ends at once when no object is
// ACTIVE (the rush batch), and keeps going while one is (evening).
TEST_F(Status, WatchOffATerminalPrintsLines) {
  const matscan::testing::Run ended = Cli({"watch", "--data", data(), "--batch", "rush", "--interval-ms", "100"});
  EXPECT_EQ(ended.code, 0) << ended.err;
  EXPECT_EQ(Masked(ended.out),
            "NN:NN:NN rush: 1/1 done, 0 running, 0 uploaded, 0 failed, 0 cancelled; 0 tasks in 5m00s; end ended; "
            "the batch ended\n")
      << ended.out;
}

}  // namespace
}  // namespace matscan::testing
