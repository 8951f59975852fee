// matscan-rig-agent --coordinator: a capture on the simulated rig goes to the
// coordinator, and its spool copy is deleted only after the acknowledgement.
// All three are real processes on loopback with ephemeral ports.

#include <gtest/gtest.h>
#include <sqlite3.h>

#include <fstream>

#include "capture.pb.h"
#include "dataset.pb.h"
#include "proto/message_io.h"
#include "tests/child_process.h"
#include "tests/coordinator/coordinator_process.h"
#include "tests/rig_sim/sim_process.h"

namespace matscan::testing {
namespace {

namespace fs = std::filesystem;

const char kPlan[] =
    "skip_structured_light: true\nangles_deg: [0, 180]\n"
    "lights { light: 0 level: 1000 }\nlights { light: 2 level: 600 }\n";

std::vector<std::string> SimArgs(const TempDir& dir) {
  return {"--scene",
          std::string(MATSCAN_SOURCE_DIR) + "/rig_agent/sim/scenes/swatch_cotton.txtpb",
          "--size",
          "96x72",
          "--time-scale",
          "0.02",
          "--write-calibration",
          dir.path() + "/cal.txtpb"};
}

std::vector<std::string> AgentArgv(const SimProcess& sim, const TempDir& dir,
                                   const std::string& coordinator) {
  std::ofstream(dir.path() + "/plan.txtpb") << kPlan;
  return {MATSCAN_RIG_AGENT_PATH,
          "--rig",
          sim.modbus_host() + ":" + std::to_string(sim.modbus_port()),
          "--camera",
          sim.camera(),
          "--plan",
          dir.path() + "/plan.txtpb",
          "--calibration",
          dir.path() + "/cal.txtpb",
          "--object",
          "swatch-1",
          "--spool",
          dir.path() + "/spool",
          "--coordinator",
          coordinator,
          "--batch",
          "rig",
          "--upload-timeout-ms",
          "3000"};
}

TEST(AgentUpload, SpoolCopyIsDeletedOnlyAfterTheAcknowledgement) {
  TempDir dir;
  SimProcess sim(SimArgs(dir));
  const std::string log = dir.path() + "/agent.log";
  // No coordinator listening: the capture completes, the upload fails, the spool copy stays.
  {
    const std::string nobody = "tcp://127.0.0.1:1";
    EXPECT_EQ(RunToExit(AgentArgv(sim, dir, nobody), log), 1) << ReadFileToString(log);
    EXPECT_NE(ReadFileToString(log).find("stays in"), std::string::npos) << ReadFileToString(log);
    CaptureManifest m;
    ReadMessage(dir.path() + "/spool/swatch-1/capture.txtpb", &m);
    EXPECT_EQ(m.state(), CaptureManifest::COMPLETE);
    EXPECT_EQ(m.frames_size(), 4);
  }
  // With the coordinator up, running again uploads the spooled capture and removes it.
  CoordinatorProcess coordinator(dir.path() + "/data", {});
  std::filesystem::remove(log);
  ASSERT_EQ(RunToExit(AgentArgv(sim, dir, coordinator.endpoint()), log), 0)
      << ReadFileToString(log);
  EXPECT_NE(ReadFileToString(log).find("uploaded swatch-1"), std::string::npos)
      << ReadFileToString(log);
  EXPECT_FALSE(fs::exists(dir.path() + "/spool/swatch-1")) << "the spool copy was kept";
  Peer client(coordinator.endpoint());
  Envelope e;
  e.mutable_status()->set_request_id(1);
  e.mutable_status()->set_object_id(1);
  std::optional<Envelope> r = client.Request(e, 1);
  ASSERT_TRUE(r && r->has_status_reply()) << (r ? r->DebugString() : "nothing");
  EXPECT_EQ(r->status_reply().object_state(), "ACTIVE");
  ASSERT_EQ(r->status_reply().tasks_size(), 1);
  EXPECT_EQ(r->status_reply().tasks(0).kind(), "geometry");
  EXPECT_EQ(coordinator.Terminate(), 0);
}

// The whole path of a capture through the job system: the rig agent captures
// on the simulated rig and uploads, the coordinator plans the geometry task,
// a worker fetches the frames into its cache, builds the Dataset and stores
// it; it is the Dataset `matscan dataset` builds from the same capture.
TEST(Pipeline, GeometryTaskOnAWorkerMatchesMatscanDataset) {
  TempDir dir;
  SimProcess sim({"--scene", std::string(MATSCAN_SOURCE_DIR) + "/rig_agent/sim/scenes/orange.txtpb",
                  "--size", "128x96", "--time-scale", "0.02", "--write-calibration",
                  dir.path() + "/cal.txtpb"});
  CoordinatorProcess coordinator(dir.path() + "/data", {"--heartbeat-ms", "100"});
  std::ofstream(dir.path() + "/plan.txtpb") << "lights { light: 2 level: 1000 }\n";
  const std::string log = dir.path() + "/agent.log";
  ASSERT_EQ(
      RunToExit({MATSCAN_RIG_AGENT_PATH, "--rig",
                 sim.modbus_host() + ":" + std::to_string(sim.modbus_port()), "--camera",
                 sim.camera(), "--plan", dir.path() + "/plan.txtpb", "--calibration",
                 dir.path() + "/cal.txtpb", "--object", "orange", "--spool", dir.path() + "/spool",
                 "--out", dir.path() + "/capture", "--coordinator", coordinator.endpoint()},
                log),
      0)
      << ReadFileToString(log);
  ChildIo io;
  io.stdout_path = io.stderr_path = dir.path() + "/worker.log";
  Child worker({MATSCAN_WORKER_PATH, "--coordinator", coordinator.endpoint(), "--heartbeat-ms",
                "100", "--cache-dir", dir.path() + "/cache", "--cache-mb", "64"},
               io);
  Peer client(coordinator.endpoint());
  std::optional<StatusReply> status;
  // The whole task graph on one worker, on a loaded 2-core machine: a hang
  // guard, not a timing bound.
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(600);
  uint64_t request = 1;
  while (std::chrono::steady_clock::now() < deadline) {
    Envelope e;
    e.mutable_status()->set_request_id(request);
    e.mutable_status()->set_object_id(1);
    std::optional<Envelope> r = client.Request(e, request++);
    ASSERT_TRUE(r && r->has_status_reply());
    if (r->status_reply().object_state() != "ACTIVE") {
      status = r->status_reply();
      break;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  ASSERT_TRUE(status) << "the object's tasks did not finish: "
                      << ReadFileToString(dir.path() + "/worker.log");
  ASSERT_EQ(status->object_state(), "DONE")
      << status->DebugString() << ReadFileToString(dir.path() + "/worker.log");
  // The whole task graph ran (no training set: every region unknown); the
  // geometry, the first, once.
  ASSERT_GT(status->tasks_size(), 1);
  EXPECT_EQ(status->tasks(0).kind(), "geometry");
  EXPECT_EQ(status->tasks(0).attempt(), 1u);
  EXPECT_EQ(worker.Terminate(std::chrono::seconds(10)), 0);
  EXPECT_EQ(coordinator.Terminate(), 0);

  // The task's output names the Dataset blob; compare it with a local build.
  const std::string db = dir.path() + "/data/matscan.db";
  sqlite3* handle = nullptr;
  ASSERT_EQ(sqlite3_open_v2(db.c_str(), &handle, SQLITE_OPEN_READONLY, nullptr), SQLITE_OK);
  sqlite3_stmt* s = nullptr;
  ASSERT_EQ(sqlite3_prepare_v2(handle, "SELECT output FROM tasks WHERE kind = 'geometry'", -1, &s,
                               nullptr),
            SQLITE_OK);
  ASSERT_EQ(sqlite3_step(s), SQLITE_ROW);
  GeometryOutput out;
  ASSERT_TRUE(out.ParseFromArray(sqlite3_column_blob(s, 0), sqlite3_column_bytes(s, 0)));
  sqlite3_finalize(s);
  sqlite3_close(handle);
  const std::string sha = out.dataset_sha256();
  Dataset distributed;
  ASSERT_TRUE(distributed.ParseFromString(
      ReadFileToString(dir.path() + "/data/blobs/" + sha.substr(0, 2) + "/" + sha)));
  ASSERT_EQ(RunToExit({MATSCAN_CLI_PATH, "dataset", "--capture", dir.path() + "/capture", "--out",
                       dir.path() + "/local.pb"},
                      log),
            0)
      << ReadFileToString(log);
  Dataset local;
  ReadMessage(dir.path() + "/local.pb", &local);
  EXPECT_GT(out.points(), 1000u);
  EXPECT_EQ(out.views(), 8u);
  EXPECT_EQ(distributed.points_size(), local.points_size());
  EXPECT_EQ(distributed.views_size(), local.views_size());
  EXPECT_EQ(distributed.SerializeAsString(), local.SerializeAsString())
      << "the distributed Dataset differs";
}

}  // namespace
}  // namespace matscan::testing
