// The analysis as a job: a capture of the simulated rig submitted to the real
// matscan-coordinator, two real matscan-workers running its task graph
// (geometry, segment-view per view, segment-cloud, fit-region per region,
// material-map), the results stored in SQLite - and they are the material
// map `matscan analyze` makes of the same capture in one process. And a
// training scan, whose swatch becomes a sample of the training set.

#include <gtest/gtest.h>

#include <csignal>
#include <filesystem>
#include <thread>
#include <map>
#include <set>
#include <sstream>

#include "analysis.pb.h"
#include "jobs.pb.h"
#include "proto/message_io.h"
#include "tests/child_process.h"
#include "storage/blob_store.h"
#include "tests/coordinator/coordinator_process.h"
#include "tests/coordinator/database_query.h"
#include "tests/rig_agent/scan_fixture.h"
#include "worker/image/png.h"

namespace matscan::testing {
namespace {

namespace fs = std::filesystem;

std::string BlobPath(const std::string& data, const std::string& sha) { return storage::BlobStore::PathIn(data, sha); }

// Polls the object's state until it leaves ACTIVE (or the deadline).
StatusReply WaitForObject(const std::string& endpoint, uint64_t object_id, std::chrono::seconds limit) {
  Peer client(endpoint);
  uint64_t request = 1;
  const auto deadline = std::chrono::steady_clock::now() + limit;
  StatusReply last;
  while (std::chrono::steady_clock::now() < deadline) {
    Envelope e;
    e.mutable_status()->set_request_id(request);
    e.mutable_status()->set_object_id(object_id);
    std::optional<Envelope> r = client.Request(e, request++);
    if (r && r->has_status_reply()) {
      last = r->status_reply();
      if (last.object_state() != "ACTIVE") return last;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  return last;
}

class AnalysisJob : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new std::string((fs::temp_directory_path() / ("matscan_analysis_job_" + std::to_string(::getpid()))).string());
    fs::remove_all(*dir_);
  }
  static void TearDownTestSuite() {
    fs::remove_all(*dir_);
    delete dir_;
  }
  static std::string* dir_;
};
std::string* AnalysisJob::dir_ = nullptr;

TEST_F(AnalysisJob, TwoWorkersMakeTheMapOfMatscanAnalyze) {
  const std::string d = *dir_ + "/job";
  fs::create_directories(d);
  const std::string data = d + "/data";
  const std::string db = data + "/matscan.db";
  const std::string log = d + "/log.txt";
  fs::create_directories(data);
  // The sandstone ball with a black rubber cap of the `matscan analyze` test.
  fs::create_directories(*dir_ + "/ball");
  Capture("hemisphere_on_sphere.txtpb", 320, 240, *dir_ + "/ball", false);
  ASSERT_EQ(RunToExit({MATSCAN_CLI_PATH, "train", "import", "--default", "--db", db}, log), 0) << ReadFileToString(log);
  fs::copy_file(db, d + "/train.db");  // the same training set for matscan analyze
  CoordinatorProcess coordinator(data, {"--heartbeat-ms", "200"});
  std::vector<std::unique_ptr<Child>> workers;
  for (int w = 0; w < 2; ++w) {
    ChildIo io;
    io.stdout_path = io.stderr_path = d + "/worker" + std::to_string(w) + ".log";
    workers.push_back(std::make_unique<Child>(
        std::vector<std::string>{MATSCAN_WORKER_PATH, "--coordinator", coordinator.endpoint(), "--heartbeat-ms", "200",
                                 "--cache-dir", d + "/cache" + std::to_string(w), "--cache-mb", "256"},
        io));
  }
  ASSERT_EQ(RunToExit({MATSCAN_CLI_PATH, "submit", "--coordinator", coordinator.endpoint(), "--batch", "evening",
                 *dir_ + "/ball/capture"},
                log),
            0)
      << ReadFileToString(log);
  const StatusReply status = WaitForObject(coordinator.endpoint(), 1, std::chrono::seconds(600));
  ASSERT_EQ(status.object_state(), "DONE") << status.DebugString() << ReadFileToString(d + "/worker0.log");
  std::map<std::string, int> kinds;
  for (const TaskStatus& t : status.tasks()) {
    ++kinds[t.kind()];
    EXPECT_EQ(t.state(), "DONE") << t.DebugString();
  }
  EXPECT_EQ(kinds["geometry"], 1);
  EXPECT_EQ(kinds["segment-view"], 8);
  EXPECT_EQ(kinds["segment-cloud"], 1);
  EXPECT_GE(kinds["fit-region"], 2);  // the ball and its cap at least
  EXPECT_EQ(kinds["material-map"], 1);
  for (auto& w : workers) EXPECT_EQ(w->Terminate(std::chrono::seconds(20)), 0);
  EXPECT_EQ(coordinator.Terminate(), 0);
  EXPECT_EQ(QueryRows(db, "SELECT count(*) FROM workers")[0][0], "2");

  // The same capture in one process.
  ASSERT_EQ(RunToExit({MATSCAN_CLI_PATH, "analyze", "--capture", *dir_ + "/ball/capture", "--db", d + "/train.db", "--out",
                 d + "/local"},
                log),
            0)
      << ReadFileToString(log);
  MaterialMap local;
  ReadMessage(d + "/local/material_map.pb", &local);
  const auto result = QueryRows(db, "SELECT map_sha256, points, regions, dataset_sha256 FROM object_results WHERE object_id = 1");
  ASSERT_EQ(result.size(), 1u);
  MaterialMap distributed;
  ASSERT_TRUE(distributed.ParseFromString(ReadFileToString(BlobPath(data, result[0][0]))));
  Dataset local_dataset, distributed_dataset;
  ReadMessage(d + "/local/dataset.pb", &local_dataset);
  ASSERT_TRUE(distributed_dataset.ParseFromString(ReadFileToString(BlobPath(data, result[0][3]))));
  ASSERT_EQ(distributed_dataset.SerializeAsString(), local_dataset.SerializeAsString());

  // Same regions, same materials: the stages are the same functions on the
  // same inputs, every fit single-threaded, so only the timings differ.
  ASSERT_EQ(distributed.point_region_size(), local.point_region_size());
  EXPECT_TRUE(std::equal(distributed.point_region().begin(), distributed.point_region().end(),
                         local.point_region().begin()))
      << "the regions differ";
  ASSERT_EQ(distributed.regions_size(), local.regions_size());
  EXPECT_EQ(result[0][2], std::to_string(local.regions_size()));
  auto untimed = [](MapRegion r) {
    r.set_fit_ms(0);
    r.mutable_fit_report()->set_seconds(0);
    return r.SerializeAsString();
  };
  for (int r = 0; r < local.regions_size(); ++r) {
    EXPECT_EQ(untimed(distributed.regions(r)), untimed(local.regions(r)))
        << "region " << r + 1 << ":\n distributed " << distributed.regions(r).classification().ShortDebugString()
        << "\n local " << local.regions(r).classification().ShortDebugString();
  }
  EXPECT_EQ(distributed.segments_before_hac(), local.segments_before_hac());
  EXPECT_EQ(distributed.segments_after_hac(), local.segments_after_hac());
  EXPECT_EQ(distributed.method(), local.method());
  ASSERT_EQ(distributed.materials_size(), local.materials_size());

  // The regions as rows, the shares as a view, a picture per view.
  const auto regions = QueryRows(db, "SELECT region, points, material, status FROM regions WHERE object_id = 1 ORDER BY region");
  ASSERT_EQ(regions.size(), static_cast<size_t>(local.regions_size()));
  for (int r = 0; r < local.regions_size(); ++r) {
    const Classification& c = local.regions(r).classification();
    EXPECT_EQ(regions[r][1], std::to_string(local.regions(r).points()));
    EXPECT_EQ(regions[r][2], c.status() == "unknown" ? "unknown" : c.material());
    EXPECT_EQ(regions[r][3], c.status());
  }
  const auto shares = QueryRows(db, "SELECT sum(share), sum(points) FROM material_shares WHERE object_id = 1");
  EXPECT_NEAR(std::stod(shares[0][0]), 1.0, 1e-3);
  EXPECT_EQ(shares[0][1], std::to_string(local.point_region_size()));
  const auto pictures = QueryRows(db, "SELECT view, sha256 FROM object_pictures WHERE object_id = 1 ORDER BY view");
  ASSERT_EQ(pictures.size(), 8u);
  for (const auto& p : pictures) {
    const image::Image picture = image::ReadPng(BlobPath(data, p[1]));
    EXPECT_GT(picture.width, 320);  // the view and its legend
  }
  const auto timings = QueryRows(db, "SELECT kind, tasks FROM stage_timings WHERE object_id = 1 ORDER BY kind");
  EXPECT_EQ(timings.size(), 5u);
}

TEST_F(AnalysisJob, TrainingScanAddsTheSwatchAsASample) {
  const std::string d = *dir_ + "/train";
  fs::create_directories(d + "/data");
  const std::string data = d + "/data";
  const std::string db = data + "/matscan.db";
  const std::string log = d + "/log.txt";
  fs::create_directories(*dir_ + "/swatch");
  Capture("swatch_cotton.txtpb", 160, 120, *dir_ + "/swatch", false);
  CoordinatorProcess coordinator(data, {"--heartbeat-ms", "200"});
  ChildIo io;
  io.stdout_path = io.stderr_path = d + "/worker.log";
  Child worker({MATSCAN_WORKER_PATH, "--coordinator", coordinator.endpoint(), "--heartbeat-ms", "200", "--cache-dir",
                d + "/cache", "--cache-mb", "64", "--slots", "2"},
               io);
  ASSERT_EQ(RunToExit({MATSCAN_CLI_PATH, "submit", "--coordinator", coordinator.endpoint(), "--batch", "swatches", "--train",
                 "test cotton", "--family", "fabric", *dir_ + "/swatch/capture"},
                log),
            0)
      << ReadFileToString(log);
  const StatusReply status = WaitForObject(coordinator.endpoint(), 1, std::chrono::seconds(300));
  ASSERT_EQ(status.object_state(), "DONE") << status.DebugString() << ReadFileToString(d + "/worker.log");
  int fits = 0, maps = 0;
  for (const TaskStatus& t : status.tasks()) {
    fits += t.kind() == "fit-region";
    maps += t.kind() == "material-map";
  }
  EXPECT_EQ(fits, 1);  // the swatch, the largest region
  EXPECT_EQ(maps, 0);  // a training scan is not classified
  // Sent again as the same training scan: the duplicate is answered; as a
  // catalogue scan: refused, naming what it already is.
  const std::vector<std::string> again = {MATSCAN_CLI_PATH, "submit", "--coordinator", coordinator.endpoint(),
                                          "--batch", "swatches", "--train", "test cotton", "--family", "fabric",
                                          *dir_ + "/swatch/capture"};
  ASSERT_EQ(RunToExit(again, log), 0) << ReadFileToString(log);
  EXPECT_NE(ReadFileToString(log).find("duplicate"), std::string::npos) << ReadFileToString(log);
  EXPECT_EQ(RunToExit({MATSCAN_CLI_PATH, "submit", "--coordinator", coordinator.endpoint(), *dir_ + "/swatch/capture"},
                      log),
            1);
  EXPECT_NE(ReadFileToString(log).find("already stored as object 1 (a training scan of test cotton)"),
            std::string::npos)
      << ReadFileToString(log);
  EXPECT_EQ(worker.Terminate(std::chrono::seconds(20)), 0);
  EXPECT_EQ(coordinator.Terminate(), 0);
  const auto samples = QueryRows(db,
                            "SELECT m.family, s.observations, s.observed IS NOT NULL, s.source FROM materials m "
                            "JOIN material_samples s ON s.material_id = m.id WHERE m.name = 'test cotton'");
  ASSERT_EQ(samples.size(), 1u);
  EXPECT_EQ(samples[0][0], "fabric");
  EXPECT_GT(std::stoll(samples[0][1]), 1000);
  EXPECT_EQ(samples[0][2], "1");  // what the swatch's capture saw, for classification
  EXPECT_NE(samples[0][3].find("thing"), std::string::npos) << samples[0][3];
  EXPECT_TRUE(QueryRows(db, "SELECT 1 FROM object_results").empty());
}

// An object's task graph under way on one worker: a small capture (8 views)
// submitted to a real coordinator, three of its views segmented.
struct GraphUnderWay {
  std::string dir, data, db, log;
  std::unique_ptr<CoordinatorProcess> coordinator;
  std::string endpoint;
  std::unique_ptr<Child> worker;
  std::string worker_log() const { return ReadFileToString(dir + "/worker.log"); }
};

void StartGraph(const std::string& root, const std::string& name, GraphUnderWay* g) {
  g->dir = root + "/" + name;
  g->data = g->dir + "/data";
  g->db = g->data + "/matscan.db";
  g->log = g->dir + "/log.txt";
  fs::create_directories(g->data);
  if (!fs::exists(root + "/small/capture")) {
    fs::create_directories(root + "/small");
    Capture("hemisphere_on_sphere.txtpb", 160, 120, root + "/small", false);
  }
  ASSERT_EQ(RunToExit({MATSCAN_CLI_PATH, "train", "import", "--default", "--db", g->db}, g->log), 0)
      << ReadFileToString(g->log);
  g->coordinator = std::make_unique<CoordinatorProcess>(g->data, std::vector<std::string>{"--heartbeat-ms", "200"});
  g->endpoint = g->coordinator->endpoint();
  ChildIo io;
  io.stdout_path = io.stderr_path = g->dir + "/worker.log";
  g->worker = std::make_unique<Child>(std::vector<std::string>{MATSCAN_WORKER_PATH, "--coordinator", g->endpoint,
                                                               "--heartbeat-ms", "200", "--cache-dir",
                                                               g->dir + "/cache", "--cache-mb", "256"},
                                      io);
  ASSERT_EQ(RunToExit({MATSCAN_CLI_PATH, "submit", "--coordinator", g->endpoint, root + "/small/capture"}, g->log), 0)
      << ReadFileToString(g->log);
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(300);
  while (QueryInt(g->db, "SELECT count(*) FROM tasks WHERE kind = 'segment-view' AND state = 'DONE'") < 3 &&
         std::chrono::steady_clock::now() < deadline) {
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  ASSERT_GE(QueryInt(g->db, "SELECT count(*) FROM tasks WHERE kind = 'segment-view' AND state = 'DONE'"), 3)
      << "three views never got segmented (hang guard): " << g->worker_log();
}

// The DONE tasks, oldest first, with their attempts.
const char kDoneSql[] =
    "SELECT group_concat(id || ':' || kind || ':' || attempt) FROM (SELECT id, kind, attempt FROM tasks "
    "WHERE state = 'DONE' ORDER BY id)";

// Every task of `before` (kDoneSql) is DONE in `now` with the same attempt: none ran again.
void ExpectStillDone(const std::string& before, const std::string& now) {
  std::set<std::string> done;
  std::stringstream in(now);
  for (std::string t; std::getline(in, t, ',');) done.insert(t);
  std::stringstream was(before);
  for (std::string t; std::getline(was, t, ',');) EXPECT_EQ(done.count(t), 1u) << t << " ran again or is not DONE";
}

// The graph of a finished object: each stage planned once, one result.
void ExpectEachStageOnce(const std::string& db) {
  EXPECT_EQ(QueryText(db, "PRAGMA integrity_check"), "ok");
  EXPECT_EQ(QueryInt(db, "SELECT count(*) FROM tasks WHERE kind = 'geometry'"), 1);
  EXPECT_EQ(QueryInt(db, "SELECT count(*) FROM tasks WHERE kind = 'segment-view'"), 8);
  EXPECT_EQ(QueryInt(db, "SELECT count(*) FROM tasks WHERE kind = 'segment-cloud'"), 1);
  EXPECT_EQ(QueryInt(db, "SELECT count(*) FROM tasks WHERE kind = 'material-map'"), 1);
  EXPECT_EQ(QueryInt(db, "SELECT count(*) FROM object_results WHERE object_id = 1"), 1);
}

// The coordinator SIGKILLed in the middle of an object's task graph (after
// some views are segmented) and restarted on the same endpoint: the graph
// goes on from where the database says it was - no DONE task runs again,
// the stage being planned is planned once - and the map is stored.
TEST_F(AnalysisJob, CoordinatorKilledMidGraphResumesWithoutRerunningDoneTasks) {
  GraphUnderWay g;
  ASSERT_NO_FATAL_FAILURE(StartGraph(*dir_, "kill", &g));
  ASSERT_EQ(g.coordinator->Kill(), 128 + SIGKILL);
  const std::string done_at_kill = QueryText(g.db, kDoneSql);
  ASSERT_FALSE(done_at_kill.empty());
  if (QueryText(g.db, "SELECT state FROM objects WHERE id = 1") == "DONE") {
    GTEST_SKIP() << "the whole graph was DONE before the kill";
  }
  g.coordinator =
      std::make_unique<CoordinatorProcess>(g.data, std::vector<std::string>{"--heartbeat-ms", "200"}, g.endpoint);
  const StatusReply status = WaitForObject(g.endpoint, 1, std::chrono::seconds(600));
  ASSERT_EQ(status.object_state(), "DONE") << status.DebugString() << g.worker_log();
  EXPECT_EQ(g.worker->Terminate(std::chrono::seconds(20)), 0);
  EXPECT_EQ(g.coordinator->Terminate(), 0);
  ExpectStillDone(done_at_kill, QueryText(g.db, kDoneSql));
  ExpectEachStageOnce(g.db);
}

// Cancel in the middle of the graph: nothing of the object runs or is planned
// any more (a running task's result is ignored); retry: the cancelled tasks
// run again, the DONE ones are kept, and the graph goes on to the end.
TEST_F(AnalysisJob, CancelledMidGraphStopsAndRetryFinishesWithoutRerunningDoneTasks) {
  GraphUnderWay g;
  ASSERT_NO_FATAL_FAILURE(StartGraph(*dir_, "cancel", &g));
  ASSERT_EQ(RunToExit({MATSCAN_CLI_PATH, "cancel", "--coordinator", g.endpoint, "--object", "1"}, g.log), 0)
      << ReadFileToString(g.log);
  if (QueryText(g.db, "SELECT state FROM objects WHERE id = 1") == "DONE") {
    GTEST_SKIP() << "the whole graph was DONE before the cancel";
  }
  EXPECT_EQ(QueryText(g.db, "SELECT state FROM objects WHERE id = 1"), "CANCELLED");
  const std::string done_at_cancel = QueryText(g.db, kDoneSql);
  const int64_t tasks_at_cancel = QueryInt(g.db, "SELECT count(*) FROM tasks");
  // Longer than any view's segmentation here: a task running at the cancel ends meanwhile.
  std::this_thread::sleep_for(std::chrono::seconds(3));
  EXPECT_EQ(QueryText(g.db, kDoneSql), done_at_cancel) << "a cancelled task's result was taken";
  EXPECT_EQ(QueryInt(g.db, "SELECT count(*) FROM tasks"), tasks_at_cancel) << "a stage was planned after the cancel";
  EXPECT_EQ(QueryInt(g.db, "SELECT count(*) FROM tasks WHERE state IN ('PENDING', 'LEASED')"), 0);
  const int64_t cancelled = QueryInt(g.db, "SELECT count(*) FROM tasks WHERE state = 'CANCELLED'");
  EXPECT_GT(cancelled, 0);

  ASSERT_EQ(RunToExit({MATSCAN_CLI_PATH, "retry", "--coordinator", g.endpoint, "--object", "1"}, g.log), 0)
      << ReadFileToString(g.log);
  EXPECT_NE(ReadFileToString(g.log).find(std::to_string(cancelled) + " tasks back to PENDING"), std::string::npos)
      << ReadFileToString(g.log);
  const StatusReply status = WaitForObject(g.endpoint, 1, std::chrono::seconds(600));
  ASSERT_EQ(status.object_state(), "DONE") << status.DebugString() << g.worker_log();
  EXPECT_EQ(g.worker->Terminate(std::chrono::seconds(20)), 0);
  EXPECT_EQ(g.coordinator->Terminate(), 0);
  ExpectStillDone(done_at_cancel, QueryText(g.db, kDoneSql));
  ExpectEachStageOnce(g.db);
}

}  // namespace
}  // namespace matscan::testing
