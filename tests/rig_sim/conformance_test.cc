// The rig controller contract (ARCHITECTURE.md, "Rig controller"), clause by
// clause, against the real matscan-rig-sim process through a libmodbus
// client: every register, coil and input, the exceptions, the timing rules.

#include <gtest/gtest.h>
#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>

#include <atomic>
#include <chrono>
#include <thread>

#include "tests/rig_sim/sim_fixtures.h"
#include "tests/rig_sim/sim_process.h"

namespace matscan {
namespace {

using testing::RigClient;
using testing::SimProcess;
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

double Seconds(Clock::time_point a, Clock::time_point b) { return std::chrono::duration<double>(b - a).count(); }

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
    const auto deadline = Clock::now() + std::chrono::seconds(10);
    while (Clock::now() < deadline && !(c.Input(4) == seq && (c.Status() & kInPosition))) {
      std::this_thread::sleep_for(std::chrono::milliseconds(1));
    }
    EXPECT_EQ(c.Input(4), seq);
    EXPECT_EQ(c.Position(), target);
    EXPECT_FALSE(c.Status() & kMoving);
  }
}

// Timing bounds at time scale 1: MOVING 20-50 ms late, IN_POSITION 150 ms
// after motion stops, the trapezoid's duration. Lower bounds hold for every
// move, measured so that a late poll cannot break them (from the last poll
// that still saw the table moving); upper bounds for the best move of at
// least four, more (up to twelve) while a loaded machine keeps them out of
// reach.
TEST(ConformanceTest, TimingBoundsAtRealSpeed) {
  SimProcess sim(Args({"--time-scale", "1", "--initial-angle", "0"}));
  RigClient c(sim.modbus_host(), sim.modbus_port());
  ASSERT_TRUE(c.Home(5));
  constexpr double kMaxRise = 0.050 + 0.010, kMaxSettle = 0.150 + 0.010, kMaxDurationError = 0.010;
  double best_rise = 1e9, best_settle = 1e9, best_duration_error = 1e9;
  int seq = 10;
  for (int move = 0; move < 12; ++move) {
    const int target = move % 2 == 0 ? 1000 : 0;  // 10 degrees: a triangular 0.816 s move
    ASSERT_EQ(c.WriteMany(1, {0, static_cast<uint16_t>(target)}), 2);
    ASSERT_EQ(c.Write(5, static_cast<uint16_t>(++seq)), 1);
    const auto sent = Clock::now();
    ASSERT_EQ(c.Write(0, 1), 1);
    const auto answered = Clock::now();
    EXPECT_FALSE(c.Status() & kInPosition);  // cleared with the command
    ASSERT_TRUE(c.WaitStatus(kMoving, kMoving, 1.0));
    const auto rose = Clock::now();
    Clock::time_point still_moving;
    ASSERT_TRUE(c.WaitStatus(kMoving, 0, 3.0, &still_moving));
    const auto fell = Clock::now();
    EXPECT_EQ(c.Input(4), seq);  // LAST_DONE_SEQ as motion stops
    ASSERT_TRUE(c.WaitStatus(kInPosition, kInPosition, 1.0));
    const auto in_position = Clock::now();
    EXPECT_GE(Seconds(sent, rose), 0.020);
    EXPECT_GE(Seconds(still_moving, in_position), 0.150);
    best_rise = std::min(best_rise, Seconds(answered, rose));
    best_settle = std::min(best_settle, Seconds(fell, in_position));
    best_duration_error = std::min(best_duration_error, std::abs(Seconds(rose, fell) - 2 * std::sqrt(10.0 / 60)));
    if (move >= 3 && best_rise <= kMaxRise && best_settle <= kMaxSettle && best_duration_error <= kMaxDurationError) {
      break;
    }
  }
  EXPECT_LE(best_rise, kMaxRise);
  EXPECT_LE(best_settle, kMaxSettle);
  EXPECT_LE(best_duration_error, kMaxDurationError);
}

TEST(ConformanceTest, SpeedAndAccelShapeTheMove) {
  SimProcess sim(Args({"--time-scale", "0.25", "--initial-angle", "0"}));
  RigClient c(sim.modbus_host(), sim.modbus_port());
  ASSERT_TRUE(c.Home(5));
  ASSERT_EQ(c.Write(3, 600), 1);  // SPEED 60 deg/s
  ASSERT_EQ(c.Write(4, 120), 1);  // ACCEL 120 deg/s^2
  // 90 degrees: 0.5 s up to speed (15 deg), 1 s cruising, 0.5 s braking = 2 s, 0.5 s here.
  double best = 1e9;
  for (int target : {9000, 0, 9000}) {
    ASSERT_EQ(c.Move(target, static_cast<uint16_t>(target + 1)), 1);
    ASSERT_TRUE(c.WaitStatus(kMoving, kMoving, 1.0));
    const auto rose = Clock::now();
    ASSERT_TRUE(c.WaitStatus(kMoving, 0, 3.0));
    best = std::min(best, std::abs(Seconds(rose, Clock::now()) - 0.5));
    EXPECT_EQ(c.Position(), target);
  }
  EXPECT_LE(best, 0.010);
}

TEST(ConformanceTest, CommandMoveWhileMovingIsBusy) {
  SimProcess sim(Args({"--time-scale", "0.2"}));
  RigClient c(sim.modbus_host(), sim.modbus_port());
  ASSERT_TRUE(c.Home());
  ASSERT_EQ(c.Move(18000, 1), 1);  // 6.5 s physical, 1.3 s here
  ASSERT_TRUE(c.WaitStatus(kMoving, kMoving, 1.0));
  EXPECT_EQ(c.Write(0, 1), -1);
  EXPECT_EQ(errno, EMBXSBUSY);
  EXPECT_EQ(c.Write(0, 2), -1);
  EXPECT_EQ(errno, EMBXSBUSY);
  // Stop is always taken, and the stopped move never completes.
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  EXPECT_EQ(c.Write(0, 3), 1);
  ASSERT_TRUE(c.WaitStatus(kMoving, 0, 2.0));
  std::this_thread::sleep_for(std::chrono::milliseconds(100));
  EXPECT_NE(c.Input(4), 1);
  EXPECT_FALSE(c.Status() & kInPosition);
  EXPECT_GT(c.Position(), 0);
  EXPECT_LT(c.Position(), 18000);
}

TEST(ConformanceTest, LightsRampAndSettle) {
  // Time scale 5: LIGHT_RAMP_MS 200 takes a real second, so the checks below
  // are not at the mercy of a loaded machine's scheduling.
  SimProcess sim(Args({"--time-scale", "5"}));
  RigClient c(sim.modbus_host(), sim.modbus_port());
  ASSERT_EQ(c.Write(24, 200), 1);  // LIGHT_RAMP_MS
  ASSERT_EQ(c.Write(16 + 4, 1000), 1);
  const auto before_on = Clock::now();
  ASSERT_EQ(c.Coil(4, true), 1);
  const auto after_on = Clock::now();
  EXPECT_FALSE(c.Status() & kLightsSettled);
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  const auto read_start = Clock::now();
  const uint16_t mid = c.Input(16 + 4);
  const auto read_end = Clock::now();
  // Linear over one real second: the level lies between what the ramp
  // reached by the earliest and the latest instant the read can have seen.
  EXPECT_GE(mid, 1000 * Seconds(after_on, read_start) - 1);
  EXPECT_LE(mid, 1000 * Seconds(before_on, read_end) + 1);
  EXPECT_GT(mid, 0);
  EXPECT_LT(mid, 1000);
  ASSERT_TRUE(c.WaitStatus(kLightsSettled, kLightsSettled, 3.0));
  EXPECT_GE(Seconds(before_on, Clock::now()), 1.0);
  EXPECT_EQ(c.Input(16 + 4), 1000);
  // A level change while on ramps too, and so does switching off.
  ASSERT_EQ(c.Write(16 + 4, 500), 1);
  EXPECT_FALSE(c.Status() & kLightsSettled);
  ASSERT_TRUE(c.WaitStatus(kLightsSettled, kLightsSettled, 3.0));
  EXPECT_EQ(c.Input(16 + 4), 500);
  ASSERT_EQ(c.Coil(4, false), 1);
  EXPECT_FALSE(c.Status() & kLightsSettled);
  ASSERT_TRUE(c.WaitStatus(kLightsSettled, kLightsSettled, 3.0));
  EXPECT_EQ(c.Input(16 + 4), 0);
}

TEST(ConformanceTest, ProjectorSettlesAfterAPatternChange) {
  SimProcess sim(Args({"--time-scale", "10"}));  // the 40 ms settle takes 0.4 s
  RigClient c(sim.modbus_host(), sim.modbus_port());
  ASSERT_EQ(c.Write(32, 3), 1);
  EXPECT_TRUE(c.Status() & kProjectorSettled);  // off: nothing changed
  const auto on = Clock::now();
  ASSERT_EQ(c.Coil(8, true), 1);
  EXPECT_FALSE(c.Status() & kProjectorSettled);
  ASSERT_TRUE(c.WaitStatus(kProjectorSettled, kProjectorSettled, 3.0));
  EXPECT_GE(Seconds(on, Clock::now()), 0.400);  // the scene's default settle time
  ASSERT_EQ(c.Write(32, 4), 1);
  EXPECT_FALSE(c.Status() & kProjectorSettled);
  // Past the gray-code sequence: 2 + 2 * (8 + 7) patterns for a 256x128 projector.
  EXPECT_EQ(c.Write(32, 32), -1);
  EXPECT_EQ(errno, EMBXILVAL);
  EXPECT_EQ(c.Write(32, 31), 1);
}

TEST(ConformanceTest, WatchdogInRealMillisecondsAtAnyTimeScale) {
  SimProcess sim(Args({"--time-scale", "0.01"}));
  RigClient c(sim.modbus_host(), sim.modbus_port());
  ASSERT_TRUE(c.Home());
  ASSERT_EQ(c.Write(16, 700), 1);
  ASSERT_EQ(c.Coil(0, true), 1);
  ASSERT_EQ(c.Coil(8, true), 1);
  ASSERT_EQ(c.Write(6, 1000), 1);  // WATCHDOG_MS: a second, real, at a hundred times the speed
  for (int i = 0; i < 10; ++i) {   // fed every 100 ms
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
    EXPECT_EQ(c.Input(3), 0);
  }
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

TEST(ConformanceTest, EmergencyStopFromTheConsole) {
  SimProcess sim(Args({"--time-scale", "0.1"}));
  RigClient c(sim.modbus_host(), sim.modbus_port());
  ASSERT_TRUE(c.Home());
  ASSERT_EQ(c.Coil(2, true), 1);
  ASSERT_EQ(c.Move(18000, 1), 1);
  ASSERT_TRUE(c.WaitStatus(kMoving, kMoving, 1.0));
  EXPECT_EQ(sim.Console("estop on"), "ok estop on");
  uint8_t pressed = 0;
  ASSERT_EQ(modbus_read_input_bits(c.ctx(), 0, 1, &pressed), 1);
  EXPECT_EQ(pressed, 1);
  EXPECT_EQ(c.Input(3), 0x50);
  EXPECT_FALSE(c.Status() & (kMoving | kReady));
  const int32_t stopped = c.Position();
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
    ASSERT_TRUE(mover.WaitStatus(kInPosition, kInPosition, 10));
    EXPECT_EQ(mover.Position(), target);
  }
  for (auto& t : pollers) t.join();
  EXPECT_EQ(failures, 0);
  EXPECT_EQ(reads, 450);
}

TEST(ConformanceTest, RequestsForOtherUnitsAreIgnored) {
  SimProcess sim(Args({"--time-scale", "0.01"}));
  RigClient c(sim.modbus_host(), sim.modbus_port(), 0.3);
  modbus_set_slave(c.ctx(), 2);
  uint16_t v;
  EXPECT_EQ(c.ReadInput(6, 1, &v), -1);
  EXPECT_EQ(errno, ETIMEDOUT);
  EXPECT_EQ(c.Write(3, 123), -1);  // not executed either
  modbus_set_slave(c.ctx(), 1);
  EXPECT_EQ(c.Input(6), 1);  // same connection, still in step
  ASSERT_EQ(c.ReadHolding(3, 1, &v), 1);
  EXPECT_EQ(v, 300);
}

TEST(ConformanceTest, ConsoleDropClosesConnectionsAndClientsReconnect) {
  SimProcess sim(Args({"--time-scale", "0.01"}));
  RigClient c(sim.modbus_host(), sim.modbus_port(), 0.5);
  EXPECT_EQ(c.Input(6), 1);
  EXPECT_EQ(sim.Console("drop"), "ok drop");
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
    timeval tv{1, 0};
    ::setsockopt(fd_, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof(tv));
  }
  ~RawConnection() { ::close(fd_); }
  void Send(const std::vector<uint8_t>& bytes) { ASSERT_EQ(::send(fd_, bytes.data(), bytes.size(), MSG_NOSIGNAL), (ssize_t)bytes.size()); }
  // The reply, or empty when the server closed the connection (or said nothing for 1 s).
  std::vector<uint8_t> Receive() {
    uint8_t buf[300];
    const ssize_t n = ::recv(fd_, buf, sizeof(buf), 0);
    return n > 0 ? std::vector<uint8_t>(buf, buf + n) : std::vector<uint8_t>{};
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
