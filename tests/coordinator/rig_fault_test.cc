// The fault suite's rig part (issue 13): a simulated rig (matscan-rig-sim)
// and a real matscan-rig-agent --coordinator uploading into a coordinator;
// in the middle of each capture the rig fails - its emergency stop pressed,
// its controller hung (the Modbus server answers nothing for a while), every
// Modbus connection dropped. The agent resumes (after an emergency stop,
// released, the operator runs it again and it captures afresh: an aborted
// capture is never uploaded), and every capture arrives once, complete,
// with its first task planned. Ends with one line: rounds, faults, captures
// lost, duplicates.
//
// MATSCAN_FAULT_RIG_ROUNDS (3) and MATSCAN_FAULT_SEED (1) bound and reproduce it.

#include <gtest/gtest.h>

#include <algorithm>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <random>
#include <thread>

#include "proto/message_io.h"
#include "storage/blob_store.h"
#include "storage/checksum.h"
#include "tests/child_process.h"
#include "tests/coordinator/coordinator_process.h"
#include "tests/coordinator/database_query.h"
#include "tests/coordinator/fault_checks.h"
#include "tests/rig_sim/sim_process.h"

namespace matscan::testing {
namespace {

using Clock = std::chrono::steady_clock;
using std::chrono::milliseconds;


// 4 angles x 2 lights: 8 frames, each at least --camera-delay-ms apart, so
// that a fault drawn after k frames comes in the middle of the capture.
constexpr int kFrames = 8;
const char kPlan[] =
    "skip_structured_light: true\nangles_deg: [0, 90, 180, 270]\n"
    "lights { light: 0 level: 1000 }\nlights { light: 2 level: 600 }\n";

// The camera's captures so far, from the console's status line.
int64_t Captures(SimProcess& sim) {
  const std::string s = sim.Console("status");
  const size_t at = s.rfind("captures ");
  return at == std::string::npos ? -1 : std::atoll(s.c_str() + at + 9);
}

struct Tally {
  int rounds = 0, faults = 0, estops = 0, hangs = 0, drops = 0, reruns = 0;
  int64_t captures = 0, captures_lost = 0, duplicates = 0, reconnects = 0;
};

TEST(Faults, RigFaultsMidCaptureAndTheAgentResumes) {
  const int rounds = EnvInt("MATSCAN_FAULT_RIG_ROUNDS", 3);
  const uint32_t seed = static_cast<uint32_t>(EnvInt("MATSCAN_FAULT_SEED", 1));
  Tally t;
  for (int r = 0; r < rounds; ++r) {
    SCOPED_TRACE("rig round " + std::to_string(r) + " (MATSCAN_FAULT_SEED=" + std::to_string(seed) +
                 ")");
    std::mt19937 rng(seed * 1000 + 900 + r);
    TempDir dir;
    std::ofstream(dir.path() + "/plan.txtpb") << kPlan;
    CoordinatorProcess coordinator(dir.path() + "/data", {"--heartbeat-ms", "200"});
    SimProcess sim({"--scene",
                    std::string(MATSCAN_SOURCE_DIR) + "/rig_agent/sim/scenes/swatch_cotton.txtpb",
                    "--size", "96x72", "--time-scale", "0.02", "--camera-delay-ms", "100",
                    "--write-calibration", dir.path() + "/cal.txtpb"});
    std::vector<std::string> kinds = {"estop", "hang", "drop"};
    std::shuffle(kinds.begin(), kinds.end(), rng);
    std::vector<std::string> objects;
    for (const std::string& kind : kinds) {
      const std::string object = "rig-" + std::to_string(r) + "-" + kind;
      objects.push_back(object);
      const std::string log = dir.path() + "/agent-" + object + ".log";
      const std::vector<std::string> argv = {
          MATSCAN_RIG_AGENT_PATH,
          "--rig",
          sim.modbus_host() + ":" + std::to_string(sim.modbus_port()),
          "--camera",
          sim.camera(),
          "--plan",
          dir.path() + "/plan.txtpb",
          "--calibration",
          dir.path() + "/cal.txtpb",
          "--object",
          object,
          "--spool",
          dir.path() + "/spool",
          "--coordinator",
          coordinator.endpoint(),
          "--batch",
          "rig",
          "--upload-timeout-ms",
          "60000",
          "--json"};
      const int64_t before = Captures(sim);
      ASSERT_GE(before, 0);
      const int after =
          1 + static_cast<int>(rng() % (kFrames - 4));  // 1..4 frames in, 4 or more to go
      ChildIo io;
      io.stdout_path = io.stderr_path = log;
      Child agent(argv, io);
      // Mid-capture: the camera has taken `after` of the 8 frames (a hang
      // guard of 60 s on a loaded machine).
      const auto deadline = Clock::now() + std::chrono::seconds(60);
      bool mid = false;
      while (Clock::now() < deadline && agent.Alive()) {
        if (Captures(sim) >= before + after) {
          mid = true;
          break;
        }
        std::this_thread::sleep_for(milliseconds(2));
      }
      ASSERT_TRUE(mid) << kind << ": the capture ended before the fault: " << ReadFileToString(log);
      if (kind == "estop") {
        ASSERT_EQ(sim.Console("estop on"), "ok estop on");
        EXPECT_EQ(agent.Wait(), 1) << ReadFileToString(log);
        EXPECT_NE(ReadFileToString(log).find("emergency stop"), std::string::npos)
            << ReadFileToString(log);
        ++t.estops;
        // Released; the operator runs the agent again: an aborted capture
        // is set aside and the object captured afresh.
        ASSERT_EQ(sim.Console("estop off"), "ok estop off");
        std::filesystem::remove(log);
        EXPECT_EQ(RunToExit(argv, log), 0) << ReadFileToString(log);
        ++t.reruns;
      } else {
        if (kind == "hang") {
          // Past the agent's 0.5 s response timeout, within its watchdog (3 s).
          ASSERT_EQ(sim.Console("pause 1500"), "ok pause 1500");
          ++t.hangs;
        } else {
          ASSERT_EQ(sim.Console("drop"), "ok drop");
          ++t.drops;
        }
        EXPECT_EQ(agent.Wait(), 0) << kind << ": " << ReadFileToString(log);
        const std::string out = ReadFileToString(log);
        const size_t at = out.find("\"reconnects\": ");
        ASSERT_NE(at, std::string::npos) << out;
        const int64_t reconnects = std::atoll(out.c_str() + at + 14);
        EXPECT_GE(reconnects, 1) << kind << ": the agent did not see the fault: " << out;
        t.reconnects += reconnects;
      }
      ++t.faults;
      EXPECT_FALSE(std::filesystem::exists(dir.path() + "/spool/" + object))
          << "the spool copy was kept";
    }
    const std::string db = dir.path() + "/data/matscan.db";
    for (const std::string& object : objects) {
      // Once, complete (every frame of the plan, each blob's bytes hashing
      // to its name) and planned (its geometry task).
      const CaptureCheck c = CheckCaptureStoredOnce(db, dir.path() + "/data", object, kFrames);
      t.captures_lost += c.lost;
      t.duplicates += c.duplicates;
      EXPECT_EQ(
          QueryInt(
              db,
              "SELECT count(*) FROM tasks t JOIN objects o ON o.id = t.object_id WHERE o.name = '" +
                  object + "' AND t.kind = 'geometry'"),
          1)
          << object << ": its geometry task is not planned once";
      ++t.captures;
    }
    EXPECT_EQ(QueryInt(db, "SELECT count(*) FROM objects"), static_cast<int64_t>(objects.size()));
    EXPECT_EQ(coordinator.Terminate(), 0);
    EXPECT_EQ(sim.Stop(), 0);
    ++t.rounds;
  }
  std::printf(
      "faults (rig): %d rounds, %d faults injected mid-capture (%d emergency stops, %d controller "
      "hangs of "
      "1.5 s, %d dropped connections; %d captures run again after the stop, %lld reconnects); %lld "
      "captures "
      "acknowledged; captures lost %lld, duplicates %lld\n",
      t.rounds, t.faults, t.estops, t.hangs, t.drops, t.reruns,
      static_cast<long long>(t.reconnects), static_cast<long long>(t.captures),
      static_cast<long long>(t.captures_lost), static_cast<long long>(t.duplicates));
  EXPECT_EQ(t.captures_lost, 0);
  EXPECT_EQ(t.duplicates, 0);
}

}  // namespace
}  // namespace matscan::testing
