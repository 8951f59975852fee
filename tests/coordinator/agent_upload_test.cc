// matscan-rig-agent --coordinator: a capture on the simulated rig goes to the
// coordinator, and its spool copy is deleted only after the acknowledgement.
// All three are real processes on loopback with ephemeral ports.

#include <gtest/gtest.h>

#include <fstream>

#include "capture.pb.h"
#include "proto/message_io.h"
#include "tests/coordinator/coordinator_process.h"
#include "tests/rig_sim/sim_process.h"

namespace matscan::testing {
namespace {

namespace fs = std::filesystem;

const char kPlan[] =
    "skip_structured_light: true\nangles_deg: [0, 180]\n"
    "lights { light: 0 level: 1000 }\nlights { light: 2 level: 600 }\n";

std::vector<std::string> SimArgs(const TempDir& dir) {
  return {"--scene", std::string(MATSCAN_SOURCE_DIR) + "/rig_agent/sim/scenes/swatch_cotton.txtpb", "--size", "96x72",
          "--time-scale", "0.02", "--write-calibration", dir.path() + "/cal.txtpb"};
}

std::vector<std::string> AgentArgv(const SimProcess& sim, const TempDir& dir, const std::string& coordinator) {
  std::ofstream(dir.path() + "/plan.txtpb") << kPlan;
  return {MATSCAN_RIG_AGENT_PATH, "--rig", sim.modbus_host() + ":" + std::to_string(sim.modbus_port()), "--camera",
          sim.camera(), "--plan", dir.path() + "/plan.txtpb", "--calibration", dir.path() + "/cal.txtpb", "--object",
          "swatch-1", "--spool", dir.path() + "/spool", "--coordinator", coordinator, "--batch", "rig",
          "--upload-timeout-ms", "3000"};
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
  ASSERT_EQ(RunToExit(AgentArgv(sim, dir, coordinator.endpoint()), log), 0) << ReadFileToString(log);
  EXPECT_NE(ReadFileToString(log).find("uploaded swatch-1"), std::string::npos) << ReadFileToString(log);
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

}  // namespace
}  // namespace matscan::testing
