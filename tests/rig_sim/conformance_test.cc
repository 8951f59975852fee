// The rig controller contract (ARCHITECTURE.md, "Rig controller"), clause by
// clause, against the real matscan-rig-sim process through a libmodbus
// client: every register, coil and input, the exceptions, the timing rules.

#include <gtest/gtest.h>
#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <functional>
#include <thread>

#include "tests/rig_sim/sim_fixtures.h"
#include "tests/rig_sim/sim_process.h"
#include "tests/rig_sim/timeline.h"

namespace matscan {
namespace {

using testing::Admits;
using testing::Difference;
using testing::Interval;
using testing::Now;
using testing::RigClient;
using testing::SimProcess;
using testing::Timeline;
using Clock = std::chrono::steady_clock;

constexpr uint16_t kReady = 1, kHomed = 2, kMoving = 4, kInPosition = 8, kFault = 16, kLightsSettled = 32,
                   kProjectorSettled = 64;

// A small scene with six lights, written once for every test.
std::string ScenePath() {
  static const std::string path = [] {
    Scene s = testing::MakeScene(64, 48);
    for (int i = 1; i < 6; ++i) {
      LightSource* l = s.mutable_calibration()->add_lights();
      testing::SetVec(l->mutable_position(), {0.1 * i - 0.3, -0.3, 0.5});
      l->set_intensity(0.5);
    }
    *s.add_materials() = testing::DefaultMaterial("cotton");
    testing::AddPart(&s, "floor", "plane", "cotton")->mutable_disc()->set_radius(0.2);
    return testing::WriteSceneFile(s, "conformance");
  }();
  return path;
}

std::vector<std::string> Args(std::vector<std::string> extra) {
  std::vector<std::string> args = {"--scene", ScenePath(), "--threads", "1"};
  args.insert(args.end(), extra.begin(), extra.end());
  return args;
}

// Slack for the simulator's arithmetic on its clock (doubles of seconds):
// far below any duration the contract states.
constexpr double kClockSlackS = 0.0005;

// A move traced poll by poll. Each poll reads STATUS..LAST_DONE_SEQ in one
// request (one instant) and is put in a stage: 0 before MOVING rose, 1
// moving, 2 stopped with LAST_DONE_SEQ = seq, 3 IN_POSITION; any other
// combination (IN_POSITION before the move is done, MOVING with it done...)
// is a state the contract does not allow.
struct MoveTrace {
  Interval command;  // the COMMAND write was carried out in here
  Timeline timeline;
  int32_t position = -1;  // POSITION at the last poll
};

int MoveStage(uint16_t status, uint16_t last_done_seq, uint16_t seq) {
  const bool done = last_done_seq == seq, moving = status & kMoving, in_position = status & kInPosition;
  if (!done && !in_position) return moving ? 1 : 0;
  if (done && !moving) return in_position ? 3 : 2;
  return -1;
}

// Writes TARGET and MOVE_SEQ, then COMMAND 1, and polls until IN_POSITION
// with LAST_DONE_SEQ = seq (30 s: a hang guard, reported as a state).
MoveTrace TraceMove(RigClient& c, int32_t target, uint16_t seq) {
  MoveTrace t;
  const uint32_t u = static_cast<uint32_t>(target);
  EXPECT_EQ(c.WriteMany(1, {static_cast<uint16_t>(u >> 16), static_cast<uint16_t>(u & 0xffff)}), 2);
  EXPECT_EQ(c.Write(5, seq), 1);
  t.command.lo = Now();
  EXPECT_EQ(c.Write(0, 1), 1);
  t.command.hi = Now();
  const double guard = t.command.hi + RigClient::kHangGuardS;
  for (;;) {
    uint16_t r[5];
    const double sent = Now();
    if (c.ReadInput(0, 5, r) != 5) {
      ADD_FAILURE() << "read STATUS: " << modbus_strerror(errno);
      return t;
    }
    const double answered = Now();
    t.position = static_cast<int32_t>((static_cast<uint32_t>(r[1]) << 16) | r[2]);
    const int stage = MoveStage(r[0], r[4], seq);
    t.timeline.Add(sent, answered, stage,
                   "STATUS " + std::to_string(r[0]) + " LAST_DONE_SEQ " + std::to_string(r[4]));
    if (stage == 3 || stage < 0) return t;
    if (sent > guard) {
      ADD_FAILURE() << "the move to " << target << " never came IN_POSITION (stage " << stage << ")";
      return t;
    }
    std::this_thread::sleep_for(std::chrono::microseconds(500));
  }
}

// The contract's timing for one traced move at `scale`: MOVING 20-50 ms
// after the command, motion lasting the trapezoid's `duration_s` (physical),
// IN_POSITION 150 ms after motion stops - each checked on the intervals the
// polls bracket, so the check holds however late a poll ran, and is as tight
// as the polls were prompt.
void ExpectMoveTiming(const MoveTrace& t, double scale, double duration_s, int32_t target) {
  ASSERT_TRUE(t.timeline.Monotone());
  ASSERT_EQ(t.timeline.last_stage(), 3);
  EXPECT_EQ(t.position, target);
  const Interval rose = t.timeline.Entered(1, t.command.lo), stopped = t.timeline.Entered(2, t.command.lo),
                 in_position = t.timeline.Entered(3, t.command.lo);
  EXPECT_TRUE(Admits(Difference(rose, t.command), 0.020 * scale, 0.050 * scale)) << "MOVING's delay";
  EXPECT_TRUE(Admits(Difference(stopped, rose), duration_s * scale - kClockSlackS, duration_s * scale + kClockSlackS))
      << "the motion's duration";
  EXPECT_TRUE(Admits(Difference(in_position, stopped), 0.150 * scale - kClockSlackS, 0.150 * scale + kClockSlackS))
      << "IN_POSITION's delay";
}

TEST(ConformanceTest, IdentityAndPowerUpState) {
  SimProcess sim(Args({"--time-scale", "0.01"}));
  RigClient c(sim.modbus_host(), sim.modbus_port());
  EXPECT_EQ(c.Input(6), 1);  // PROTOCOL_VERSION
  EXPECT_EQ(c.Input(5), 6);  // LIGHT_COUNT
  uint16_t h[7];
  ASSERT_EQ(c.ReadHolding(0, 7, h), 7);
  EXPECT_EQ(h[0], 0);
  EXPECT_EQ(h[3], 300);  // SPEED default
  EXPECT_EQ(h[4], 60);   // ACCEL default
  EXPECT_EQ(h[6], 0);    // WATCHDOG_MS off
  EXPECT_EQ(c.Status(), kReady | kLightsSettled | kProjectorSettled);
  EXPECT_EQ(c.Position(), 0);
  EXPECT_EQ(c.Input(3), 0);  // FAULT_CODE
  uint8_t estop = 1;
  ASSERT_EQ(modbus_read_input_bits(c.ctx(), 0, 1, &estop), 1);
  EXPECT_EQ(estop, 0);
  EXPECT_EQ(sim.Stop(), 0);  // SIGTERM is a clean exit
}

TEST(ConformanceTest, EveryHoldingRegisterReadsBackWhatWasWritten) {
  SimProcess sim(Args({"--time-scale", "0.01"}));
  RigClient c(sim.modbus_host(), sim.modbus_port());
  ASSERT_EQ(c.WriteMany(1, {0, 12345}), 2);  // TARGET, high word first
  ASSERT_EQ(c.Write(3, 450), 1);             // SPEED
  ASSERT_EQ(c.Write(4, 90), 1);              // ACCEL
  ASSERT_EQ(c.Write(5, 65535), 1);           // MOVE_SEQ
  ASSERT_EQ(c.Write(6, 5000), 1);            // WATCHDOG_MS
  for (int i = 0; i < 8; ++i) ASSERT_EQ(c.Write(16 + i, 100 * i + 7), 1);  // LIGHT_LEVEL[i]
  ASSERT_EQ(c.Write(24, 321), 1);  // LIGHT_RAMP_MS
  ASSERT_EQ(c.Write(32, 17), 1);   // PROJECTOR_PATTERN
  uint16_t h[7], l[9], p;
  ASSERT_EQ(c.ReadHolding(0, 7, h), 7);
  EXPECT_EQ(h[1], 0);
  EXPECT_EQ(h[2], 12345);
  EXPECT_EQ(h[3], 450);
  EXPECT_EQ(h[4], 90);
  EXPECT_EQ(h[5], 65535);
  EXPECT_EQ(h[6], 5000);
  ASSERT_EQ(c.ReadHolding(16, 9, l), 9);
  for (int i = 0; i < 8; ++i) EXPECT_EQ(l[i], 100 * i + 7);
  EXPECT_EQ(l[8], 321);
  ASSERT_EQ(c.ReadHolding(32, 1, &p), 1);
  EXPECT_EQ(p, 17);
  ASSERT_EQ(c.Write(0, 4), 1);  // COMMAND: clear fault, taken at once...
  ASSERT_EQ(c.ReadHolding(0, 1, h), 1);
  EXPECT_EQ(h[0], 0);  // ...reads 0
}

TEST(ConformanceTest, CoilsAndDiscreteInput) {
  SimProcess sim(Args({"--time-scale", "0.01"}));
  RigClient c(sim.modbus_host(), sim.modbus_port());
  ASSERT_EQ(c.Coil(3, true), 1);  // FC05
  const uint8_t pattern[9] = {1, 0, 1, 1, 0, 0, 1, 0, 1};
  ASSERT_EQ(modbus_write_bits(c.ctx(), 0, 9, pattern), 9);  // FC15
  uint8_t back[9];
  ASSERT_EQ(modbus_read_bits(c.ctx(), 0, 9, back), 9);  // FC01
  for (int i = 0; i < 9; ++i) EXPECT_EQ(back[i], pattern[i]) << i;
  uint8_t estop;
  ASSERT_EQ(modbus_read_input_bits(c.ctx(), 0, 1, &estop), 1);  // FC02
  EXPECT_EQ(modbus_read_bits(c.ctx(), 0, 10, back), -1);
  EXPECT_EQ(errno, EMBXILADD);
  EXPECT_EQ(modbus_read_input_bits(c.ctx(), 1, 1, &estop), -1);
  EXPECT_EQ(errno, EMBXILADD);
}

TEST(ConformanceTest, ExceptionsOverTheWire) {
  SimProcess sim(Args({"--time-scale", "0.01"}));
  RigClient c(sim.modbus_host(), sim.modbus_port());
  uint16_t v[8];
  // 0x02: outside the map, or a read running into a gap.
  EXPECT_EQ(c.ReadHolding(7, 1, v), -1);
  EXPECT_EQ(errno, EMBXILADD);
  EXPECT_EQ(c.ReadHolding(0, 8, v), -1);
  EXPECT_EQ(errno, EMBXILADD);
  EXPECT_EQ(c.ReadInput(24, 1, v), -1);
  EXPECT_EQ(errno, EMBXILADD);
  EXPECT_EQ(c.Write(40, 1), -1);
  EXPECT_EQ(errno, EMBXILADD);
  // 0x03: a TARGET outside 0..35999 (as a pair or one word), a bad level.
  EXPECT_EQ(c.WriteMany(1, {0, 36000}), -1);
  EXPECT_EQ(errno, EMBXILVAL);
  EXPECT_EQ(c.Write(2, 40000), -1);
  EXPECT_EQ(errno, EMBXILVAL);
  EXPECT_EQ(c.WriteMany(1, {0xffff, 0xff00}), -1);  // negative
  EXPECT_EQ(errno, EMBXILVAL);
  EXPECT_EQ(c.Write(16, 1001), -1);
  EXPECT_EQ(errno, EMBXILVAL);
  EXPECT_EQ(c.Write(0, 9), -1);
  EXPECT_EQ(errno, EMBXILVAL);
  ASSERT_EQ(c.ReadHolding(1, 2, v), 2);
  EXPECT_EQ(v[0], 0);
  EXPECT_EQ(v[1], 0);  // nothing was written
  // 0x01: functions the controller does not implement.
  uint8_t id[64];
  EXPECT_EQ(modbus_report_slave_id(c.ctx(), sizeof(id), id), -1);
  EXPECT_EQ(errno, EMBXILFUN);
  EXPECT_EQ(modbus_mask_write_register(c.ctx(), 3, 0xff, 0), -1);
  EXPECT_EQ(errno, EMBXILFUN);
  // 0x03 for a count of zero (libmodbus would not send one: raw frame).
  const uint8_t raw[] = {1, 0x03, 0, 0, 0, 0};
  ASSERT_GT(modbus_send_raw_request(c.ctx(), const_cast<uint8_t*>(raw), sizeof(raw)), 0);
  uint8_t rsp[MODBUS_TCP_MAX_ADU_LENGTH];
  const int n = modbus_receive_confirmation(c.ctx(), rsp);
  ASSERT_EQ(n, 9);
  EXPECT_EQ(rsp[7], 0x83);
  EXPECT_EQ(rsp[8], 0x03);
  // The connection is still good.
  EXPECT_EQ(c.Input(6), 1);
}

TEST(ConformanceTest, MovingBeforeHomingFaults0x30AndClearFaultClearsIt) {
  SimProcess sim(Args({"--time-scale", "0.01"}));
  RigClient c(sim.modbus_host(), sim.modbus_port());
  ASSERT_EQ(c.Move(9000, 1), 1);
  EXPECT_EQ(c.Input(3), 0x30);
  EXPECT_EQ(c.Status() & (kFault | kReady | kMoving), kFault);
  ASSERT_EQ(c.Write(0, 4), 1);
  EXPECT_EQ(c.Input(3), 0);
  EXPECT_TRUE(c.Status() & kReady);
}

TEST(ConformanceTest, HomingThenMovesReportPositionAndLastDoneSeq) {
  SimProcess sim(Args({"--time-scale", "0.05"}));
  RigClient c(sim.modbus_host(), sim.modbus_port());
  ASSERT_EQ(c.Write(5, 100), 1);
  ASSERT_TRUE(c.Home());
  EXPECT_EQ(c.Position(), 0);
  EXPECT_EQ(c.Input(4), 100);  // homing completes MOVE_SEQ too
  for (auto [target, seq] : {std::pair{4500, 1}, {35950, 2}, {18000, 3}, {17999, 4}}) {
    ASSERT_EQ(c.Move(target, static_cast<uint16_t>(seq)), 1);
    // The agent's rule: LAST_DONE_SEQ = MOVE_SEQ with IN_POSITION.
    const auto deadline = Clock::now() + std::chrono::seconds(30);  // a hang guard
    while (Clock::now() < deadline && !(c.Input(4) == seq && (c.Status() & kInPosition))) {
      std::this_thread::sleep_for(std::chrono::milliseconds(1));
    }
    EXPECT_EQ(c.Input(4), seq);
    EXPECT_EQ(c.Position(), target);
    EXPECT_FALSE(c.Status() & kMoving);
  }
}

// Timing at time scale 1: MOVING 20-50 ms after the command, IN_POSITION
// 150 ms after motion stops, the trapezoid's duration - for every move, on
// the intervals its polls bracket (see timeline.h), so no interleaving of
// this test and the simulator can break a bound a right controller keeps.
TEST(ConformanceTest, TimingBoundsAtRealSpeed) {
  SimProcess sim(Args({"--time-scale", "1", "--initial-angle", "0"}));
  RigClient c(sim.modbus_host(), sim.modbus_port());
  ASSERT_TRUE(c.Home());
  const double triangle_s = 2 * std::sqrt(10.0 / 60);  // 10 degrees at 60 deg/s^2, never reaching 30 deg/s
  for (int move = 0; move < 4; ++move) {
    SCOPED_TRACE("move " + std::to_string(move));
    const int32_t target = move % 2 == 0 ? 1000 : 0;
    ExpectMoveTiming(TraceMove(c, target, static_cast<uint16_t>(10 + move)), 1.0, triangle_s, target);
  }
}

TEST(ConformanceTest, SpeedAndAccelShapeTheMove) {
  SimProcess sim(Args({"--time-scale", "0.25", "--initial-angle", "0"}));
  RigClient c(sim.modbus_host(), sim.modbus_port());
  ASSERT_TRUE(c.Home());
  ASSERT_EQ(c.Write(3, 600), 1);  // SPEED 60 deg/s
  ASSERT_EQ(c.Write(4, 120), 1);  // ACCEL 120 deg/s^2
  // 90 degrees: 0.5 s up to speed (15 deg), 1 s cruising, 0.5 s braking = 2 s physical.
  uint16_t seq = 1;
  for (int32_t target : {9000, 0, 9000}) {
    SCOPED_TRACE("to " + std::to_string(target));
    ExpectMoveTiming(TraceMove(c, target, seq++), 0.25, 2.0, target);
  }
}

// SPEED 1 (0.1 deg/s) makes the move half an hour long: every request below
// reaches the controller while it is under way, however late it is sent.
TEST(ConformanceTest, CommandMoveWhileMovingIsBusy) {
  SimProcess sim(Args({"--time-scale", "1", "--initial-angle", "0"}));
  RigClient c(sim.modbus_host(), sim.modbus_port());
  ASSERT_TRUE(c.Home());
  ASSERT_EQ(c.Write(3, 1), 1);
  ASSERT_EQ(c.Move(18000, 1), 1);
  ASSERT_TRUE(c.WaitStatus(kMoving, kMoving));
  EXPECT_EQ(c.Write(0, 1), -1);
  EXPECT_EQ(errno, EMBXSBUSY);
  EXPECT_EQ(c.Write(0, 2), -1);
  EXPECT_EQ(errno, EMBXSBUSY);
  // Stop is always taken, and the stopped move never completes: once the
  // table has moved (a state, waited for), stop it.
  const auto guard = Clock::now() + std::chrono::seconds(30);
  while (c.Position() == 0 && Clock::now() < guard) std::this_thread::sleep_for(std::chrono::milliseconds(1));
  EXPECT_EQ(c.Write(0, 3), 1);
  ASSERT_TRUE(c.WaitStatus(kMoving, 0));
  const int32_t stopped = c.Position();
  // IN_POSITION would rise 150 ms after motion stopped if the stop counted as
  // the move's end; a sleep never returns early.
  std::this_thread::sleep_for(std::chrono::milliseconds(200));
  EXPECT_NE(c.Input(4), 1);
  EXPECT_FALSE(c.Status() & kInPosition);
  EXPECT_EQ(c.Position(), stopped);  // at rest
  EXPECT_GT(stopped, 0);
  EXPECT_LT(stopped, 18000);
}

// A light ramp traced poll by poll: every LIGHT_ACTUAL read lies between the
// levels the linear ramp had at the earliest and the latest instant the read
// can have been carried out at, and LIGHTS_SETTLED rises LIGHT_RAMP_MS after
// the change (on the intervals the polls bracket, see timeline.h).
void ExpectRamp(RigClient& c, int light, double from, double to, double ramp_s, const std::function<void()>& change) {
  Interval command;
  command.lo = Now();
  change();
  command.hi = Now();
  Timeline settled;  // stage 0 ramping, 1 settled
  auto level_at = [&](double since) {  // the ramp's level `since` seconds after the change
    return from + (to - from) * std::clamp(since / ramp_s, 0.0, 1.0);
  };
  const double guard = command.hi + RigClient::kHangGuardS;
  int reads_after_settled = 0;
  while (reads_after_settled < 2) {
    double sent = Now();
    const uint16_t status = c.Status();
    settled.Add(sent, Now(), (status & kLightsSettled) ? 1 : 0, "STATUS " + std::to_string(status));
    sent = Now();
    const uint16_t level = c.Input(16 + light);
    const double answered = Now();
    const double a = level_at(sent - command.hi), b = level_at(answered - command.lo);
    EXPECT_GE(level, std::min(a, b) - 1) << "LIGHT_ACTUAL " << light << " read in " << sent - command.hi << ".."
                                         << answered - command.lo << " s after the change";
    EXPECT_LE(level, std::max(a, b) + 1) << "LIGHT_ACTUAL " << light << " read in " << sent - command.hi << ".."
                                         << answered - command.lo << " s after the change";
    if (settled.last_stage() == 1) {
      ++reads_after_settled;
      EXPECT_EQ(level, to);
    }
    if (sent > guard) {
      ADD_FAILURE() << "the lights never settled";
      return;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(2));
  }
  EXPECT_TRUE(settled.Monotone());
  EXPECT_TRUE(Admits(Difference(settled.Entered(1, command.lo), command), ramp_s - kClockSlackS,
                     ramp_s + kClockSlackS))
      << "LIGHTS_SETTLED's delay";
}

TEST(ConformanceTest, LightsRampAndSettle) {
  SimProcess sim(Args({"--time-scale", "5"}));  // LIGHT_RAMP_MS 200 takes a real second
  RigClient c(sim.modbus_host(), sim.modbus_port());
  ASSERT_EQ(c.Write(24, 200), 1);  // LIGHT_RAMP_MS
  ASSERT_EQ(c.Write(16 + 4, 1000), 1);
  // On, a level change while on, and off: each ramps.
  ExpectRamp(c, 4, 0, 1000, 1.0, [&] { ASSERT_EQ(c.Coil(4, true), 1); });
  ExpectRamp(c, 4, 1000, 500, 1.0, [&] { ASSERT_EQ(c.Write(16 + 4, 500), 1); });
  ExpectRamp(c, 4, 500, 0, 1.0, [&] { ASSERT_EQ(c.Coil(4, false), 1); });
}

// PROJECTOR_SETTLED falls with the change and rises the scene's settle time
// (40 ms, 0.4 s at time scale 10) later, on the intervals the polls bracket.
void ExpectProjectorSettle(RigClient& c, double settle_s, const std::function<void()>& change) {
  Interval command;
  command.lo = Now();
  change();
  command.hi = Now();
  Timeline settled;
  for (;;) {
    const double sent = Now();
    const uint16_t status = c.Status();
    settled.Add(sent, Now(), (status & kProjectorSettled) ? 1 : 0, "STATUS " + std::to_string(status));
    if (settled.last_stage() == 1) break;
    if (sent > command.hi + RigClient::kHangGuardS) {
      ADD_FAILURE() << "the projector never settled";
      return;
    }
    std::this_thread::sleep_for(std::chrono::microseconds(500));
  }
  EXPECT_TRUE(settled.Monotone());
  EXPECT_TRUE(Admits(Difference(settled.Entered(1, command.lo), command), settle_s - kClockSlackS,
                     settle_s + kClockSlackS))
      << "PROJECTOR_SETTLED's delay";
}

TEST(ConformanceTest, ProjectorSettlesAfterAPatternChange) {
  SimProcess sim(Args({"--time-scale", "10"}));
  RigClient c(sim.modbus_host(), sim.modbus_port());
  ASSERT_EQ(c.Write(32, 3), 1);
  EXPECT_TRUE(c.Status() & kProjectorSettled);  // off: nothing changed
  ExpectProjectorSettle(c, 0.400, [&] { ASSERT_EQ(c.Coil(8, true), 1); });
  ExpectProjectorSettle(c, 0.400, [&] { ASSERT_EQ(c.Write(32, 4), 1); });
  // Past the gray-code sequence: 2 + 2 * (8 + 7) patterns for a 256x128 projector.
  EXPECT_EQ(c.Write(32, 32), -1);
  EXPECT_EQ(errno, EMBXILVAL);
  EXPECT_EQ(c.Write(32, 31), 1);
}

// The watchdog fires when no request came for WATCHDOG_MS. While it is fed,
// each read checks "no fault" only if it is provably less than a second
// after the request before it (sent of that one to answered of this one);
// a longer gap - a loaded machine - may rightly have fired it, and then
// the rest of the feeding proves nothing. After a silence (a sleep, which
// never returns early) longer than a second it must have fired.
TEST(ConformanceTest, WatchdogInRealMillisecondsAtAnyTimeScale) {
  SimProcess sim(Args({"--time-scale", "0.01"}));
  RigClient c(sim.modbus_host(), sim.modbus_port());
  ASSERT_TRUE(c.Home());
  ASSERT_EQ(c.Write(16, 700), 1);
  ASSERT_EQ(c.Coil(0, true), 1);
  ASSERT_EQ(c.Coil(8, true), 1);
  double previous_sent = Now();
  ASSERT_EQ(c.Write(6, 1000), 1);  // WATCHDOG_MS: a second, real, at a hundred times the speed
  int fed = 0;
  for (int i = 0; i < 10; ++i) {  // fed every 100 ms
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
    const double sent = Now();
    const uint16_t fault = c.Input(3);
    if (Now() - previous_sent >= 1.0) break;
    EXPECT_EQ(fault, 0) << "feed " << i;
    previous_sent = sent;
    ++fed;
  }
  RecordProperty("feeds_checked", fed);
  std::this_thread::sleep_for(std::chrono::milliseconds(1300));
  EXPECT_EQ(c.Input(3), 0x40);
  EXPECT_TRUE(c.Status() & kFault);
  uint8_t coils[9];
  ASSERT_EQ(modbus_read_bits(c.ctx(), 0, 9, coils), 9);
  EXPECT_EQ(coils[0], 0);
  EXPECT_EQ(coils[8], 0);
  ASSERT_EQ(c.Write(6, 0), 1);
  ASSERT_EQ(c.Write(0, 4), 1);
  EXPECT_EQ(c.Input(3), 0);
}

// SPEED 10 (1 deg/s): the move takes three minutes, so the emergency stop
// comes while it is under way however late it is sent.
TEST(ConformanceTest, EmergencyStopFromTheConsole) {
  SimProcess sim(Args({"--time-scale", "1", "--initial-angle", "0"}));
  RigClient c(sim.modbus_host(), sim.modbus_port());
  ASSERT_TRUE(c.Home());
  ASSERT_EQ(c.Write(3, 10), 1);
  ASSERT_EQ(c.Coil(2, true), 1);
  ASSERT_EQ(c.Move(18000, 1), 1);
  ASSERT_TRUE(c.WaitStatus(kMoving, kMoving));
  EXPECT_EQ(sim.Console("estop on"), "ok estop on");
  uint8_t pressed = 0;
  ASSERT_EQ(modbus_read_input_bits(c.ctx(), 0, 1, &pressed), 1);
  EXPECT_EQ(pressed, 1);
  EXPECT_EQ(c.Input(3), 0x50);
  EXPECT_FALSE(c.Status() & (kMoving | kReady));
  const int32_t stopped = c.Position();
  EXPECT_LT(stopped, 18000);
  // Still moving, it would have gone 10 hundredths in 100 ms (a sleep never returns early).
  std::this_thread::sleep_for(std::chrono::milliseconds(100));
  EXPECT_EQ(c.Position(), stopped);
  uint8_t coil = 1;
  ASSERT_EQ(modbus_read_bits(c.ctx(), 2, 1, &coil), 1);
  EXPECT_EQ(coil, 0);
  ASSERT_EQ(c.Write(0, 4), 1);
  EXPECT_EQ(c.Input(3), 0x50);  // still pressed
  EXPECT_EQ(sim.Console("estop off"), "ok estop off");
  ASSERT_EQ(c.Write(0, 4), 1);
  EXPECT_EQ(c.Input(3), 0);
}

TEST(ConformanceTest, SeveralClientsAtOnce) {
  SimProcess sim(Args({"--time-scale", "0.05"}));
  RigClient mover(sim.modbus_host(), sim.modbus_port());
  ASSERT_TRUE(mover.Home());
  std::atomic<int> failures{0}, reads{0};
  std::vector<std::thread> pollers;
  for (int k = 0; k < 3; ++k) {
    pollers.emplace_back([&] {
      RigClient c(sim.modbus_host(), sim.modbus_port());
      for (int i = 0; i < 150; ++i) {
        uint16_t v[7];
        if (c.ReadInput(0, 7, v) != 7 || v[6] != 1) ++failures;
        ++reads;
      }
    });
  }
  for (int target : {9000, 27000, 100}) {
    ASSERT_EQ(mover.Move(target, static_cast<uint16_t>(target)), 1);
    ASSERT_TRUE(mover.WaitStatus(kInPosition, kInPosition));
    EXPECT_EQ(mover.Position(), target);
  }
  for (auto& t : pollers) t.join();
  EXPECT_EQ(failures, 0);
  EXPECT_EQ(reads, 450);
}

TEST(ConformanceTest, RequestsForOtherUnitsAreIgnored) {
  SimProcess sim(Args({"--time-scale", "0.01"}));
  RigClient c(sim.modbus_host(), sim.modbus_port(), 0.3);  // never answered: the timeout is the test
  modbus_set_slave(c.ctx(), 2);
  uint16_t v;
  EXPECT_EQ(c.ReadInput(6, 1, &v), -1);
  EXPECT_EQ(errno, ETIMEDOUT);
  EXPECT_EQ(c.Write(3, 123), -1);  // not executed either
  c.SetTimeout(RigClient::kHangGuardS);  // answered from here on, however late
  modbus_set_slave(c.ctx(), 1);
  EXPECT_EQ(c.Input(6), 1);  // same connection, still in step
  ASSERT_EQ(c.ReadHolding(3, 1, &v), 1);
  EXPECT_EQ(v, 300);
}

TEST(ConformanceTest, ConsoleDropClosesConnectionsAndClientsReconnect) {
  SimProcess sim(Args({"--time-scale", "0.01"}));
  RigClient c(sim.modbus_host(), sim.modbus_port());
  EXPECT_EQ(c.Input(6), 1);
  EXPECT_EQ(sim.Console("drop"), "ok drop");  // the server has shut the connection down when it answers
  uint16_t v;
  EXPECT_EQ(c.ReadInput(6, 1, &v), -1);
  modbus_close(c.ctx());
  ASSERT_EQ(modbus_connect(c.ctx()), 0);
  EXPECT_EQ(c.Input(6), 1);
  const std::string status = sim.Console("status");
  EXPECT_EQ(status.rfind("ok angle", 0), 0u) << status;
}

// A raw TCP connection to the controller, for frames libmodbus would never send.
class RawConnection {
 public:
  explicit RawConnection(int port) {
    fd_ = ::socket(AF_INET, SOCK_STREAM, 0);
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_port = htons(static_cast<uint16_t>(port));
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    if (::connect(fd_, reinterpret_cast<sockaddr*>(&a), sizeof(a)) != 0) throw std::runtime_error("connect");
    timeval tv{static_cast<time_t>(RigClient::kHangGuardS), 0};  // a hang guard
    ::setsockopt(fd_, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof(tv));
  }
  ~RawConnection() { ::close(fd_); }
  void Send(const std::vector<uint8_t>& bytes) { ASSERT_EQ(::send(fd_, bytes.data(), bytes.size(), MSG_NOSIGNAL), (ssize_t)bytes.size()); }
  // One whole reply (MBAP header, then the length it announces, however the
  // bytes arrive), or what came before the server closed the connection or
  // the hang guard ran out.
  std::vector<uint8_t> Receive() {
    std::vector<uint8_t> reply;
    size_t want = 6;
    while (reply.size() < want) {
      uint8_t buf[300];
      const ssize_t n = ::recv(fd_, buf, std::min(sizeof(buf), want - reply.size()), 0);
      if (n <= 0) break;
      reply.insert(reply.end(), buf, buf + n);
      if (reply.size() == 6) want = 6 + ((reply[4] << 8) | reply[5]);
    }
    return reply;
  }
  bool Closed() {
    uint8_t b;
    return ::recv(fd_, &b, 1, 0) == 0;
  }

 private:
  int fd_ = -1;
};

std::vector<uint8_t> Frame(uint16_t tid, std::vector<uint8_t> pdu, uint8_t unit = 1, int length_delta = 0) {
  const int length = static_cast<int>(pdu.size()) + 1 + length_delta;
  std::vector<uint8_t> f = {static_cast<uint8_t>(tid >> 8), static_cast<uint8_t>(tid), 0, 0,
                            static_cast<uint8_t>(length >> 8), static_cast<uint8_t>(length), unit};
  for (uint8_t b : pdu) f.push_back(b);
  return f;
}

TEST(ConformanceTest, MalformedFramesAreAnsweredWithExceptionsOrDropped) {
  SimProcess sim(Args({"--time-scale", "0.01"}));
  {
    // Well framed but inconsistent: exceptions, and the connection stays in step.
    RawConnection raw(sim.modbus_port());
    raw.Send(Frame(7, {0x10, 0, 3, 0, 2, 3, 0, 1, 0, 2}));  // FC16, byte count 3 for 2 registers
    EXPECT_EQ(raw.Receive(), (std::vector<uint8_t>{0, 7, 0, 0, 0, 3, 1, 0x90, 0x03}));
    raw.Send(Frame(8, {0x03, 0, 0, 0, 1, 0xaa, 0xbb}));  // FC03 with trailing bytes
    EXPECT_EQ(raw.Receive(), (std::vector<uint8_t>{0, 8, 0, 0, 0, 3, 1, 0x83, 0x03}));
    raw.Send(Frame(9, {0x17, 0, 0, 0, 1, 0, 3, 0, 1, 2, 0, 5}));  // write-and-read: not implemented
    EXPECT_EQ(raw.Receive(), (std::vector<uint8_t>{0, 9, 0, 0, 0, 3, 1, 0x97, 0x01}));
    raw.Send(Frame(10, {0x05, 0, 1, 0x12, 0x34}));  // a coil value other than 0xFF00/0x0000
    EXPECT_EQ(raw.Receive(), (std::vector<uint8_t>{0, 10, 0, 0, 0, 3, 1, 0x85, 0x03}));
    raw.Send(Frame(11, {0x01, 0, 0, 0x07, 0xd1}));  // 2001 coils
    EXPECT_EQ(raw.Receive(), (std::vector<uint8_t>{0, 11, 0, 0, 0, 3, 1, 0x81, 0x03}));
    raw.Send(Frame(12, {0x04, 0, 6, 0, 1}));  // a good one
    EXPECT_EQ(raw.Receive(), (std::vector<uint8_t>{0, 12, 0, 0, 0, 5, 1, 0x04, 2, 0, 1}));
  }
  for (const std::vector<uint8_t>& bad : {
           std::vector<uint8_t>{0, 1, 0, 1, 0, 6, 1, 3, 0, 0, 0, 1},  // protocol id 1
           std::vector<uint8_t>{0, 1, 0, 0, 0, 0, 1},                 // length 0
           std::vector<uint8_t>{0, 1, 0, 0, 0x01, 0x2c, 1, 3},        // length 300
       }) {
    RawConnection raw(sim.modbus_port());
    raw.Send(bad);
    EXPECT_TRUE(raw.Closed());  // cannot be framed: dropped
  }
  {
    RawConnection raw(sim.modbus_port());
    raw.Send(Frame(1, {0x03, 0, 0}, 1, 2));  // announces 2 more bytes than it sends
  }  // ...and hangs up
  RigClient c(sim.modbus_host(), sim.modbus_port());
  EXPECT_EQ(c.Input(6), 1);
  EXPECT_TRUE(sim.Alive());
}

}  // namespace
}  // namespace matscan
