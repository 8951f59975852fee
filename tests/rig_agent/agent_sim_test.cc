// The rig agent against the simulated rig: real matscan-rig-sim and
// matscan-rig-agent processes on loopback, ephemeral ports, time-scaled
// physics. What each frame shows is read from the simulator's frame log (its
// ground truth), what the agent wrote from its manifest.

#include <gtest/gtest.h>
#include <signal.h>

#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <set>
#include <sstream>
#include <thread>

#include "capture.pb.h"
#include "proto/message_io.h"
#include "storage/checksum.h"
#include "tests/child_process.h"
#include "tests/rig_sim/sim_process.h"

namespace matscan {
namespace {
namespace fs = std::filesystem;
using testing::SimProcess;

// A matscan-rig-agent run: stdout and stderr to files, stopped by its pid.
class Agent {
 public:
  Agent(const std::vector<std::string>& args, const std::string& dir)
      : out_(dir + "/agent.out"), err_(dir + "/agent.err"), child_(Argv(args), Io(out_, err_)) {}
  void Signal(int sig) { child_.Signal(sig); }
  int Wait() { return child_.Wait(); }
  std::string out() const { return ReadFileToString(out_); }
  std::string err() const { return ReadFileToString(err_); }

 private:
  static std::vector<std::string> Argv(const std::vector<std::string>& args) {
    std::vector<std::string> all = {MATSCAN_RIG_AGENT_PATH};
    all.insert(all.end(), args.begin(), args.end());
    return all;
  }
  static testing::ChildIo Io(const std::string& out, const std::string& err) {
    testing::ChildIo io;
    io.stdout_path = out;
    io.stderr_path = err;
    return io;
  }
  std::string out_, err_;
  testing::Child child_;
};

std::string Scene(const std::string& name) { return std::string(MATSCAN_SOURCE_DIR) + "/rig_agent/sim/scenes/" + name; }

// A number from one line of the frame log (flat JSON).
double Field(const std::string& line, const std::string& key) {
  const size_t at = line.find("\"" + key + "\": ");
  if (at == std::string::npos) return std::nan("");
  return std::strtod(line.c_str() + at + key.size() + 4, nullptr);
}
std::vector<std::string> List(const std::string& line, const std::string& key) {
  const size_t at = line.find("\"" + key + "\": [");
  std::vector<std::string> out;
  if (at == std::string::npos) return out;
  const size_t start = at + key.size() + 5, end = line.find(']', start);
  std::stringstream s(line.substr(start, end - start));
  std::string item;
  while (std::getline(s, item, ',')) out.push_back(item.substr(item.find_first_not_of(' ')));
  return out;
}

class AgentSim : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("matscan_agent_sim_" + std::to_string(::getpid()) + "_" +
                                        ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override {
    if (!HasFailure()) fs::remove_all(dir_);
  }
  std::string Path(const std::string& name) const { return (fs::path(dir_) / name).string(); }
  std::string WritePlan(const std::string& text) {
    const std::string path = Path("plan.txtpb");
    std::ofstream(path) << text;
    return path;
  }
  std::vector<std::string> AgentArgs(const SimProcess& sim, const std::string& plan, const std::string& out,
                                     std::vector<std::string> extra = {}) {
    std::vector<std::string> a = {"--rig", sim.modbus_host() + ":" + std::to_string(sim.modbus_port()),
                                  "--camera", sim.camera(), "--plan", plan, "--calibration", Path("cal.txtpb"),
                                  "--object", "thing", "--out", out, "--spool", Path("spool")};
    a.insert(a.end(), extra.begin(), extra.end());
    return a;
  }
  CaptureManifest Spooled() {
    CaptureManifest m;
    ReadMessage(Path("spool/thing/capture.txtpb"), &m);
    return m;
  }
  // Waits for the agent to have spooled `n` frames (60 s: a hang guard).
  void WaitSpooled(int n) {
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(60);
    while (std::chrono::steady_clock::now() < deadline) {
      if (fs::exists(Path("spool/thing/capture.txtpb")) && Spooled().frames_size() >= n) return;
      std::this_thread::sleep_for(std::chrono::milliseconds(2));
    }
    ADD_FAILURE() << "the agent did not reach " << n << " frames";
  }
  // Waits until the simulator's console reports `what` (its state, read
  // without a Modbus request, so the watchdog is not fed; 60 s: a hang guard).
  void WaitConsole(SimProcess& sim, const std::string& what) {
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(60);
    std::string status;
    while (std::chrono::steady_clock::now() < deadline) {
      status = sim.Console("status");
      if (status.find(what) != std::string::npos) return;
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
    ADD_FAILURE() << "the simulator never showed '" << what << "': " << status;
  }
  // Waits until the table is moving (a state; 60 s: a hang guard).
  void WaitMoving(const SimProcess& sim) {
    testing::RigClient rig(sim.modbus_host(), sim.modbus_port());
    EXPECT_TRUE(rig.WaitStatus(4, 4, 60)) << "the table never moved";
  }
  // SPEED (tenths of a degree per second, physical) and ACCEL, read by the
  // agent when it starts. SPEED 1 makes every move of the plan take
  // minutes: an agent cannot get past its first move however the test and
  // the agent are scheduled, so the test can stop it exactly there.
  void SetMotion(const SimProcess& sim, uint16_t speed, uint16_t accel = 60) {
    testing::RigClient rig(sim.modbus_host(), sim.modbus_port());
    ASSERT_EQ(rig.WriteMany(3, {speed, accel}), 2);
  }
  // Stops the table (COMMAND 3, always taken) and waits for it to rest.
  void StopTable(const SimProcess& sim) {
    testing::RigClient rig(sim.modbus_host(), sim.modbus_port());
    ASSERT_EQ(rig.Write(0, 3), 1);
    ASSERT_TRUE(rig.WaitStatus(4, 0));
  }
  // Every light coil and the projector are off (read back over Modbus).
  void ExpectEverythingOff(const SimProcess& sim) {
    testing::RigClient rig(sim.modbus_host(), sim.modbus_port());
    uint8_t coils[9];
    ASSERT_EQ(modbus_read_bits(rig.ctx(), 0, 9, coils), 9);
    for (int i = 0; i < 9; ++i) EXPECT_EQ(coils[i], 0) << (i < 8 ? "light " + std::to_string(i) : "projector");
  }
  std::vector<std::string> SimArgs(const std::string& scene, const std::string& size, std::vector<std::string> extra = {}) {
    std::vector<std::string> a = {"--scene", Scene(scene), "--size", size, "--time-scale", "0.02",
                                  "--write-calibration", Path("cal.txtpb"), "--frame-log", Path("frames.jsonl")};
    a.insert(a.end(), extra.begin(), extra.end());
    return a;
  }
  std::string dir_;
};

// Every frame was taken at the planned angle (within 0.05 degrees),
// stationary, with exactly the planned light on at its level - or the planned
// pattern with every light off - and the rig was left dark.
TEST_F(AgentSim, EveryFrameShowsWhatThePlanSays) {
  SimProcess sim(SimArgs("swatch_wood.txtpb", "96x72"));
  const std::string plan = WritePlan(
      "angles_deg: [0, 135]\n"
      "lights { light: 1 level: 700 }\n"
      "lights { light: 3 level: 1000 }\n");
  Agent agent(AgentArgs(sim, plan, Path("capture")), dir_);
  ASSERT_EQ(agent.Wait(), 0) << agent.err();
  CaptureManifest m;
  ReadMessage(Path("capture/capture.txtpb"), &m);
  EXPECT_EQ(m.state(), CaptureManifest::COMPLETE);
  ASSERT_EQ(m.frames_size(), 2 * (2 + 40 + 2));
  std::map<uint64_t, std::string> log;
  std::ifstream in(Path("frames.jsonl"));
  for (std::string line; std::getline(in, line);) log[static_cast<uint64_t>(Field(line, "request_id"))] = line;
  for (const CapturedFrame& f : m.frames()) {
    ASSERT_TRUE(log.count(f.request_id())) << f.file();
    const std::string& shown = log[f.request_id()];
    const double planned = m.plan().angles_deg(static_cast<int>(f.view()));
    double gap = std::fmod(std::abs(Field(shown, "angle_deg") - planned), 360.0);
    gap = std::min(gap, 360 - gap);
    EXPECT_LE(gap, 0.05) << f.file();
    EXPECT_EQ(Field(shown, "velocity_deg_s"), 0) << f.file();
    EXPECT_EQ(static_cast<int>(Field(shown, "status")) & 8, 8) << f.file() << ": not IN_POSITION";
    EXPECT_EQ(Field(shown, "fault_code"), 0);
    const std::vector<std::string> on = List(shown, "light_on"), levels = List(shown, "light_levels");
    for (size_t i = 0; i < on.size(); ++i) {
      const bool want = f.kind() == CapturedFrame::LIGHT && i == f.light();
      EXPECT_EQ(on[i] == "true", want) << f.file() << " light " << i;
      EXPECT_NEAR(std::stod(levels[i]), want ? f.level() / 1000.0 : 0.0, 1e-9) << f.file() << " light " << i;
    }
    const bool projector = shown.find("\"projector_on\": true") != std::string::npos;
    if (f.kind() == CapturedFrame::PATTERN) {
      EXPECT_TRUE(projector) << f.file();
      EXPECT_EQ(Field(shown, "projector_pattern"), f.pattern()) << f.file();
      // Settled: the pattern shown alone at full weight (dark shows nothing).
      const std::string settled = f.pattern() == 0 ? "\"projector_shown\": []"
                                                   : "\"projector_shown\": [{\"pattern\": " + std::to_string(f.pattern()) +
                                                         ", \"weight\": 1}]";
      EXPECT_NE(shown.find(settled), std::string::npos) << shown;
    } else {
      EXPECT_FALSE(projector) << f.file();
    }
    EXPECT_EQ(Sha256Hex(ReadFileToString(Path("capture/" + f.file()))), f.sha256());
  }
  ExpectEverythingOff(sim);
}

std::string LightsOnlyPlan(int angles) {
  std::string plan = "skip_structured_light: true\nangles_deg: [";
  for (int i = 0; i < angles; ++i) plan += (i ? ", " : "") + std::to_string(360.0 * i / angles);
  return plan + "]\nlights { light: 0 level: 1000 }\nlights { light: 2 level: 600 }\nlights { light: 4 level: 1000 }\n";
}

// Faults the rig recovers from: the capture completes.
TEST_F(AgentSim, RecoversFromBusyDroppedAndDelayedReplies) {
  struct Case {
    std::vector<std::string> sim_flags;
    std::vector<std::string> agent_flags;
  };
  const std::vector<Case> cases = {
      {{"--busy-probability", "0.2"}, {}},
      {{"--drop-probability", "0.05"}, {}},
      {{"--delay-probability", "0.05", "--delay-ms", "700"}, {"--timeout-ms", "300"}},
  };
  int k = 0;
  for (const Case& c : cases) {
    SimProcess sim(SimArgs("swatch_cotton.txtpb", "96x72", c.sim_flags));
    const std::string plan = WritePlan(LightsOnlyPlan(3));
    const std::string out = Path("capture" + std::to_string(k++));
    Agent agent(AgentArgs(sim, plan, out, c.agent_flags), dir_);
    EXPECT_EQ(agent.Wait(), 0) << c.sim_flags[0] << ": " << agent.err();
    CaptureManifest m;
    ReadMessage(out + "/capture.txtpb", &m);
    EXPECT_EQ(m.state(), CaptureManifest::COMPLETE) << c.sim_flags[0];
    EXPECT_EQ(m.frames_size(), 9) << c.sim_flags[0];
    ExpectEverythingOff(sim);
    fs::remove_all(Path("spool"));
  }
}

// Faults that end the capture: stall and emergency stop. Lights off, the
// spool says ABORTED with the device's reason, nothing is written to --out.
// Every move stalls; the emergency stop comes (from the console) while the
// agent is stopped in the middle of its first, slow move, so it cannot have
// finished first.
TEST_F(AgentSim, StallAndEmergencyStopAbortSafely) {
  for (const std::string reason : {"stall", "emergency stop"}) {
    const bool stall = reason == "stall";
    SimProcess sim(SimArgs("swatch_cotton.txtpb", "96x72",
                           stall ? std::vector<std::string>{"--stall-probability", "1"}
                                 : std::vector<std::string>{"--initial-angle", "0"}));
    if (!stall) SetMotion(sim, 1);
    const std::string plan = WritePlan(LightsOnlyPlan(8));
    Agent agent(AgentArgs(sim, plan, Path("capture")), dir_);
    if (!stall) {
      WaitMoving(sim);
      EXPECT_EQ(sim.Console("estop on"), "ok estop on");
    }
    EXPECT_EQ(agent.Wait(), 1) << reason;
    const std::string err = agent.err();
    EXPECT_NE(err.find(reason), std::string::npos) << err;
    EXPECT_EQ(std::count(err.begin(), err.end(), '\n'), 1) << err;
    const CaptureManifest m = Spooled();
    EXPECT_EQ(m.state(), CaptureManifest::ABORTED);
    EXPECT_NE(m.abort_reason().find(reason), std::string::npos) << m.abort_reason();
    if (!stall) {
      EXPECT_EQ(m.frames_size(), 3);  // the first angle's, before the move
    }
    for (const CapturedFrame& f : m.frames()) {
      EXPECT_EQ(Sha256Hex(ReadFileToString(Path("spool/thing/" + f.file()))), f.sha256());
    }
    EXPECT_FALSE(fs::exists(Path("capture")));
    ExpectEverythingOff(sim);
    fs::remove_all(Path("spool"));
  }
}

// An agent that stops talking (here: stopped by SIGSTOP) trips the
// controller's watchdog: the rig switches the lights off by itself and the
// agent, when it wakes, aborts with the watchdog's reason. The agent is
// stopped in its first angle or its slow first move (SPEED 1), never after
// the capture's end; the test waits for the watchdog's fault, not a time.
TEST_F(AgentSim, WatchdogSwitchesTheRigOffWhenTheAgentHangs) {
  SimProcess sim(SimArgs("swatch_cotton.txtpb", "96x72", {"--initial-angle", "0"}));
  SetMotion(sim, 1);
  const std::string plan = WritePlan(LightsOnlyPlan(8));
  Agent agent(AgentArgs(sim, plan, Path("capture"), {"--watchdog-ms", "300"}), dir_);
  WaitSpooled(2);
  agent.Signal(SIGSTOP);
  WaitConsole(sim, "fault 0x40");
  ExpectEverythingOff(sim);  // the watchdog did it
  agent.Signal(SIGCONT);
  EXPECT_EQ(agent.Wait(), 1);
  EXPECT_NE(agent.err().find("watchdog"), std::string::npos) << agent.err();
  EXPECT_EQ(Spooled().state(), CaptureManifest::ABORTED);
}

// A controller that takes many polls to clear a fault: the agent left the
// rig faulted (its watchdog fired while it hung); the next agent's
// CLEAR_FAULT takes 100 ms real time to act (5 s physical at time scale
// 0.02, some 50 polls), and the agent waits for it instead of taking the
// FAULT still shown for a new one - then resumes and completes the capture.
TEST_F(AgentSim, WaitsForASlowControllerToClearAFault) {
  SimProcess sim(SimArgs("swatch_cotton.txtpb", "96x72", {"--fault-clear-ms", "5000", "--initial-angle", "0"}));
  const std::string plan = WritePlan(LightsOnlyPlan(2));
  {
    SetMotion(sim, 1);  // the first agent cannot get past its first move
    Agent agent(AgentArgs(sim, plan, Path("capture"), {"--watchdog-ms", "300"}), dir_);
    WaitSpooled(2);
    agent.Signal(SIGSTOP);
    WaitConsole(sim, "fault 0x40");
    agent.Signal(SIGCONT);
    EXPECT_EQ(agent.Wait(), 1);
  }
  const std::string status = sim.Console("status");
  EXPECT_EQ(status.find("fault 0x00"), std::string::npos) << "the watchdog did not fire: " << status;
  SetMotion(sim, 300);  // the contract's default: the next agent completes
  Agent agent(AgentArgs(sim, plan, Path("capture")), dir_);
  ASSERT_EQ(agent.Wait(), 0) << agent.err();
  CaptureManifest m;
  ReadMessage(Path("capture/capture.txtpb"), &m);
  EXPECT_EQ(m.state(), CaptureManifest::COMPLETE);
  EXPECT_EQ(m.frames_size(), 6);
  ExpectEverythingOff(sim);
}

// The first agent leaves the rig faulted by its 300 ms watchdog, still
// armed. The next one clears the fault on a slow controller (1.2 s real) and
// is paused (SIGSTOP, 600 ms) while the clear is pending: its own watchdog
// (60 s) is armed before the clear, so the old one cannot fire again, void
// the clear and leave it waiting for a fault that never clears.
TEST_F(AgentSim, ALeftoverShortWatchdogCannotVoidAPendingClear) {
  SimProcess sim(SimArgs("swatch_cotton.txtpb", "96x72", {"--fault-clear-ms", "60000", "--initial-angle", "0"}));
  const std::string plan = WritePlan(LightsOnlyPlan(2));
  {
    SetMotion(sim, 1);  // it cannot get past its first move
    Agent agent(AgentArgs(sim, plan, Path("capture"), {"--watchdog-ms", "300"}), dir_);
    WaitSpooled(2);
    agent.Signal(SIGSTOP);
    WaitConsole(sim, "fault 0x40");
    agent.Signal(SIGCONT);
    EXPECT_EQ(agent.Wait(), 1);
  }
  SetMotion(sim, 300);
  auto requests = [&] {
    const std::string status = sim.Console("status");
    const size_t at = status.find("requests ");
    return at == std::string::npos ? 0ull : std::strtoull(status.c_str() + at + 9, nullptr, 10);
  };
  const unsigned long long before = requests();
  Agent agent(AgentArgs(sim, plan, Path("capture"), {"--watchdog-ms", "60000"}), dir_);
  // Five requests in (STATUS, EMERGENCY_STOP, WATCHDOG_MS or not, CLEAR_FAULT,
  // polls) the clear is pending, for 1.2 s, the agent polling it.
  const auto guard = std::chrono::steady_clock::now() + std::chrono::seconds(60);
  while (requests() < before + 5 && std::chrono::steady_clock::now() < guard) {
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
  ASSERT_GE(requests(), before + 5) << "the agent never reached the pending clear (hang guard)";
  agent.Signal(SIGSTOP);
  std::this_thread::sleep_for(std::chrono::milliseconds(600));  // past the old 300 ms (a sleep never returns early)
  agent.Signal(SIGCONT);
  ASSERT_EQ(agent.Wait(), 0) << agent.err();
  CaptureManifest m;
  ReadMessage(Path("capture/capture.txtpb"), &m);
  EXPECT_EQ(m.state(), CaptureManifest::COMPLETE);
  EXPECT_EQ(m.frames_size(), 6);
  ExpectEverythingOff(sim);
}

// An agent killed mid-capture resumes where it stopped; an interrupted one
// (SIGINT) switches everything off and leaves the capture to resume. With
// SPEED 1 neither can get past the first move before it is killed or
// interrupted, however they are scheduled; the table is stopped after each
// (an agent that dies mid-move leaves the table moving).
TEST_F(AgentSim, KilledOrInterruptedCapturesResume) {
  SimProcess sim(SimArgs("swatch_cotton.txtpb", "96x72", {"--initial-angle", "0"}));
  SetMotion(sim, 1);
  const std::string plan = WritePlan(LightsOnlyPlan(8));
  {
    Agent agent(AgentArgs(sim, plan, Path("capture")), dir_);
    WaitSpooled(2);
    agent.Signal(SIGKILL);
    agent.Wait();
  }
  EXPECT_EQ(Spooled().state(), CaptureManifest::IN_PROGRESS);
  EXPECT_FALSE(fs::exists(Path("capture")));
  StopTable(sim);
  {
    Agent agent(AgentArgs(sim, plan, Path("capture")), dir_);
    WaitMoving(sim);  // it commanded a move: its signal handler is in place
    agent.Signal(SIGINT);
    EXPECT_EQ(agent.Wait(), 1);
    EXPECT_NE(agent.err().find("interrupted"), std::string::npos) << agent.err();
    ExpectEverythingOff(sim);
  }
  const int kept = Spooled().frames_size();
  EXPECT_EQ(Spooled().state(), CaptureManifest::IN_PROGRESS);
  EXPECT_GE(kept, 2);
  StopTable(sim);
  SetMotion(sim, 300);
  Agent agent(AgentArgs(sim, plan, Path("capture")), dir_);
  ASSERT_EQ(agent.Wait(), 0) << agent.err();
  EXPECT_NE(agent.out().find(std::to_string(kept) + " resumed"), std::string::npos) << agent.out();
  CaptureManifest m;
  ReadMessage(Path("capture/capture.txtpb"), &m);
  EXPECT_EQ(m.state(), CaptureManifest::COMPLETE);
  EXPECT_EQ(m.frames_size(), 24);
  for (const CapturedFrame& f : m.frames()) {
    EXPECT_EQ(Sha256Hex(ReadFileToString(Path("capture/" + f.file()))), f.sha256());
  }
}

// An agent killed in the middle of a move leaves the table moving; one run
// again at once takes it over (stops it: a move command would be answered
// busy for as long as the old move lasts, here half a minute at SPEED 1)
// and completes the capture at the rig's normal speed.
TEST_F(AgentSim, AnAgentRestartedMidMoveTakesTheTableOver) {
  SimProcess sim(SimArgs("swatch_cotton.txtpb", "96x72", {"--initial-angle", "0"}));
  SetMotion(sim, 1);
  const std::string plan = WritePlan(LightsOnlyPlan(2));
  {
    Agent agent(AgentArgs(sim, plan, Path("capture")), dir_);
    WaitMoving(sim);  // its move to 180 degrees: 36 s
    agent.Signal(SIGKILL);
    agent.Wait();
  }
  SetMotion(sim, 300);  // for the next moves; the one under way keeps its speed
  Agent agent(AgentArgs(sim, plan, Path("capture")), dir_);
  ASSERT_EQ(agent.Wait(), 0) << agent.err();
  EXPECT_NE(agent.out().find("3 resumed"), std::string::npos) << agent.out();
  CaptureManifest m;
  ReadMessage(Path("capture/capture.txtpb"), &m);
  EXPECT_EQ(m.state(), CaptureManifest::COMPLETE);
  EXPECT_EQ(m.frames_size(), 6);
  ExpectEverythingOff(sim);
}

// A slow camera (each reply 4 s after its trigger) outlasts the agent's
// watchdog (3 s, the default every capture test relies on): the agent keeps
// the controller fed while it waits, so the watchdog never fires.
TEST_F(AgentSim, ASlowCameraDoesNotStarveTheWatchdog) {
  SimProcess sim(SimArgs("swatch_cotton.txtpb", "96x72", {"--camera-delay-ms", "4000"}));
  const std::string plan = WritePlan("skip_structured_light: true\nangles_deg: [0]\nlights { light: 0 level: 1000 }\n");
  Agent agent(AgentArgs(sim, plan, Path("capture")), dir_);
  ASSERT_EQ(agent.Wait(), 0) << agent.err();
  CaptureManifest m;
  ReadMessage(Path("capture/capture.txtpb"), &m);
  EXPECT_EQ(m.frames_size(), 1);
  const std::string status = sim.Console("status");
  EXPECT_NE(status.find("fault 0x00"), std::string::npos) << status;
  ExpectEverythingOff(sim);
}

// SIGINT while the camera is exposing (its reply a minute away): the agent
// abandons the frame and stops cleanly at once - "interrupted", lights off,
// the capture left to resume - not with the signal's EINTR as an error.
TEST_F(AgentSim, AnInterruptDuringAnExposureStopsCleanly) {
  SimProcess sim(SimArgs("swatch_cotton.txtpb", "96x72", {"--camera-delay-ms", "60000"}));
  Agent agent(AgentArgs(sim, WritePlan(LightsOnlyPlan(1)), Path("capture")), dir_);
  WaitConsole(sim, "captures 1");  // the first frame is rendered, its reply held back
  agent.Signal(SIGINT);
  EXPECT_EQ(agent.Wait(), 1);
  const std::string err = agent.err();
  EXPECT_NE(err.find("interrupted"), std::string::npos) << err;
  EXPECT_EQ(std::count(err.begin(), err.end(), '\n'), 1) << err;
  EXPECT_EQ(Spooled().state(), CaptureManifest::IN_PROGRESS);
  EXPECT_EQ(Spooled().frames_size(), 0);  // abandoned, not waited for
  ExpectEverythingOff(sim);
}

// Light-spin (thesis §4.2): the object stays, the lights on the table's rim
// turn around it; every frame is one light at one table position, and the
// capture directory is the image stack matscan segment reads.
TEST_F(AgentSim, LightSpinCapturesAnImageStack) {
  SimProcess sim(SimArgs("light_spin_shoe.txtpb", "96x72"));
  const std::string plan = WritePlan("mode: LIGHT_SPIN\nframes_per_revolution: 4\n"
                                     "lights { light: 0 level: 1000 }\nlights { light: 1 level: 1000 }\n");
  Agent agent(AgentArgs(sim, plan, Path("stack")), dir_);
  ASSERT_EQ(agent.Wait(), 0) << agent.err();
  CaptureManifest m;
  ReadMessage(Path("stack/capture.txtpb"), &m);
  ASSERT_EQ(m.frames_size(), 8);
  std::map<uint64_t, std::string> log;
  std::ifstream in(Path("frames.jsonl"));
  for (std::string line; std::getline(in, line);) log[static_cast<uint64_t>(Field(line, "request_id"))] = line;
  std::set<std::string> images;
  for (const CapturedFrame& f : m.frames()) {
    EXPECT_EQ(f.kind(), CapturedFrame::LIGHT);
    const std::string& shown = log[f.request_id()];
    EXPECT_NEAR(Field(shown, "angle_deg"), 90.0 * f.view(), 0.05) << f.file();
    EXPECT_EQ(shown.find("\"projector_on\": true"), std::string::npos);
    images.insert(ReadFileToString(Path("stack/" + f.file())));
  }
  EXPECT_EQ(images.size(), 8u);  // the light moved: every frame differs
  const int rc = testing::RunToExit(
      {MATSCAN_CLI_PATH, "segment", "--dir", Path("stack"), "--out", Path("labels.png")}, Path("segment.log"));
  EXPECT_EQ(rc, 0) << ReadFileToString(Path("segment.log"));
  ExpectEverythingOff(sim);
}

TEST_F(AgentSim, RefusesAControllerItCannotReachAndBadPlans) {
  SimProcess sim(SimArgs("swatch_cotton.txtpb", "96x72"));
  {
    Agent agent({"--rig", "127.0.0.1:1", "--camera", sim.camera(), "--plan", WritePlan(LightsOnlyPlan(1)), "--object",
                 "thing", "--out", Path("capture"), "--spool", Path("spool"), "--timeout-ms", "100"},
                dir_);
    EXPECT_EQ(agent.Wait(), 1);
    EXPECT_NE(agent.err().find("cannot connect"), std::string::npos) << agent.err();
  }
  {
    Agent agent(AgentArgs(sim, WritePlan("lights { light: 9 level: 10 }\n"), Path("capture")), dir_);
    EXPECT_EQ(agent.Wait(), 1);
    EXPECT_NE(agent.err().find("lights[0].light"), std::string::npos) << agent.err();
  }
  {
    Agent agent(AgentArgs(sim, WritePlan(LightsOnlyPlan(1)), Path("capture"), {"--bogus"}), dir_);
    EXPECT_EQ(agent.Wait(), 2);
  }
}

}  // namespace
}  // namespace matscan
