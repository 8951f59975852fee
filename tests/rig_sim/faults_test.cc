// Fault injection as flagged, and a fuzzed stream of frames that must not
// bring the controller down. Bounded rounds; label slow.

#include <arpa/inet.h>
#include <gtest/gtest.h>

#include <cstdlib>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>

#include <chrono>
#include <random>
#include <thread>

#include "tests/rig_sim/sim_fixtures.h"
#include "tests/rig_sim/sim_process.h"
#include "tests/rig_sim/timeline.h"

namespace matscan {
namespace {

using testing::Now;
using testing::RigClient;
using testing::SimProcess;

std::string ScenePath() {
  static const std::string path = [] {
    Scene s = testing::MakeScene(32, 24);
    *s.add_materials() = testing::DefaultMaterial("cotton");
    testing::AddPart(&s, "floor", "plane", "cotton")->mutable_disc()->set_radius(0.2);
    return testing::WriteSceneFile(s, "faults");
  }();
  return path;
}

std::vector<std::string> Args(std::vector<std::string> extra) {
  std::vector<std::string> args = {"--scene", ScenePath(), "--threads", "1", "--time-scale", "0.01"};
  args.insert(args.end(), extra.begin(), extra.end());
  return args;
}

TEST(FaultsTest, BusyProbabilityOneAnswersBusyToEverything) {
  SimProcess sim(Args({"--busy-probability", "1"}));
  RigClient c(sim.modbus_host(), sim.modbus_port());
  uint16_t v;
  for (int i = 0; i < 20; ++i) {
    EXPECT_EQ(c.ReadInput(6, 1, &v), -1);
    EXPECT_EQ(errno, EMBXSBUSY);
  }
  EXPECT_EQ(c.Write(3, 100), -1);
  EXPECT_EQ(errno, EMBXSBUSY);
}

TEST(FaultsTest, SpuriousBusyIsRareAndRetriesGetThrough) {
  SimProcess sim(Args({"--busy-probability", "0.3"}));
  RigClient c(sim.modbus_host(), sim.modbus_port());
  int busy = 0;
  for (int i = 0; i < 300; ++i) {
    uint16_t v = 0;
    if (c.ReadInput(6, 1, &v) == 1) {
      EXPECT_EQ(v, 1);
    } else {
      EXPECT_EQ(errno, EMBXSBUSY);
      ++busy;
    }
  }
  EXPECT_GT(busy, 45);
  EXPECT_LT(busy, 135);
  // A busy answer executed nothing: each attempt writes a new value, and
  // after a busy answer the register still holds the last value taken.
  auto read_back = [&] {
    uint16_t v = 0;
    for (int tries = 0; tries < 50; ++tries) {
      if (c.ReadHolding(5, 1, &v) == 1) return static_cast<int>(v);
    }
    ADD_FAILURE() << "MOVE_SEQ could not be read in 50 tries";
    return -1;
  };
  int taken = read_back(), refused = 0;
  for (int attempt = 1; attempt <= 40; ++attempt) {
    const uint16_t value = static_cast<uint16_t>(4200 + attempt);
    if (c.Write(5, value) == 1) {
      taken = value;
    } else {
      ++refused;
      EXPECT_EQ(read_back(), taken) << "a write answered busy changed the register";
    }
  }
  EXPECT_GT(refused, 0);
  uint16_t seq = 0;
  seq = static_cast<uint16_t>(read_back());
  EXPECT_EQ(seq, taken);
}

TEST(FaultsTest, DroppedConnectionsFailTheRequestAndTheNextConnectionWorks) {
  SimProcess sim(Args({"--drop-probability", "1"}));
  RigClient c(sim.modbus_host(), sim.modbus_port());
  uint16_t v;
  EXPECT_EQ(c.ReadInput(6, 1, &v), -1);
  EXPECT_NE(errno, ETIMEDOUT);  // closed, not silent (the timeout is only a hang guard)
  modbus_close(c.ctx());
  ASSERT_EQ(modbus_connect(c.ctx()), 0);  // the server still accepts
  EXPECT_EQ(c.ReadInput(6, 1, &v), -1);
}

// Every reply comes --delay-ms late: a client with a shorter timeout gives up
// (unless it was itself descheduled until the reply was there: then the reply
// it got must be the late one), the reply still arrives and must be flushed.
TEST(FaultsTest, DelayedRepliesArriveAfterTheClientsTimeout) {
  SimProcess sim(Args({"--delay-probability", "1", "--delay-ms", "700"}));
  RigClient c(sim.modbus_host(), sim.modbus_port(), 0.3);
  uint16_t v;
  double sent = Now();
  if (c.ReadInput(6, 1, &v) == -1) {
    EXPECT_EQ(errno, ETIMEDOUT);
    // The late reply still comes (waited for, not slept for); a client must
    // flush it before going on.
    pollfd p{modbus_get_socket(c.ctx()), POLLIN, 0};
    ASSERT_EQ(::poll(&p, 1, static_cast<int>(1000 * RigClient::kHangGuardS)), 1) << "the late reply never came";
    EXPECT_GE(Now() - sent, 0.7);
    modbus_flush(c.ctx());
  } else {
    EXPECT_EQ(v, 1);
    EXPECT_GE(Now() - sent, 0.7);
  }
  c.SetTimeout(RigClient::kHangGuardS);
  sent = Now();
  ASSERT_EQ(c.ReadInput(6, 1, &v), 1);
  EXPECT_EQ(v, 1);
  EXPECT_GE(Now() - sent, 0.7);  // the server sleeps at least that long: a lower bound holds under any load
}

TEST(FaultsTest, StallProbabilityOneStallsEveryMove) {
  SimProcess sim(Args({"--stall-probability", "1"}));
  RigClient c(sim.modbus_host(), sim.modbus_port());
  ASSERT_EQ(c.Write(0, 2), 1);  // homing stalls too
  ASSERT_TRUE(c.WaitStatus(16, 16));
  EXPECT_EQ(c.Input(3), 0x10);
  EXPECT_FALSE(c.Status() & 2);  // HOMED
  EXPECT_FALSE(c.Status() & 4);  // stopped
}

// --estop-after S presses the emergency stop S seconds after the simulator
// started - which is after we started it: no fault can show before
// spawn + S, and it shows eventually (waited for).
TEST(FaultsTest, EmergencyStopAfterAGivenTime) {
  const double spawned = Now();
  SimProcess sim(Args({"--estop-after", "2.0"}));
  RigClient c(sim.modbus_host(), sim.modbus_port());
  const uint16_t early = c.Input(3);
  if (Now() < spawned + 2.0) {
    EXPECT_EQ(early, 0) << "the emergency stop came early";
  }
  ASSERT_TRUE(c.WaitStatus(16, 16));
  EXPECT_GE(Now() - spawned, 2.0);
  EXPECT_EQ(c.Input(3), 0x50);
  uint8_t pressed = 0;
  ASSERT_EQ(modbus_read_input_bits(c.ctx(), 0, 1, &pressed), 1);
  EXPECT_EQ(pressed, 1);
}

int Connect(int port) {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_port = htons(static_cast<uint16_t>(port));
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  if (::connect(fd, reinterpret_cast<sockaddr*>(&a), sizeof(a)) != 0) {
    ::close(fd);
    return -1;
  }
  timeval tv{0, 20000};
  ::setsockopt(fd, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof(tv));
  return fd;
}

// Random frames of every kind: garbage, bad headers, every function code with
// random bodies, wrong counts and byte counts, other units, truncations,
// valid requests in between. The server may answer or hang up; it must keep
// serving.
TEST(FaultsTest, FuzzedFramesDoNotBringTheServerDown) {
  SimProcess sim(Args({}));
  std::mt19937 rng(20240607);
  auto byte = [&] { return static_cast<uint8_t>(rng() & 0xff); };
  int fd = Connect(sim.modbus_port());
  ASSERT_GE(fd, 0);
  int frames = 0, reconnects = 0;
  for (int round = 0; round < 3000; ++round) {
    std::vector<uint8_t> f;
    const int kind = static_cast<int>(rng() % 7);
    const uint8_t functions[] = {1, 2, 3, 4, 5, 6, 15, 16, 0x17, 0x16, 0x11, 0x2b, 0x08, 0, 0x80, 0xff};
    const uint8_t fc = kind == 6 ? byte() : functions[rng() % 16];
    std::vector<uint8_t> pdu = {fc};
    const int body = static_cast<int>(rng() % (kind == 3 ? 260 : 12));
    for (int i = 0; i < body; ++i) pdu.push_back(kind == 2 ? static_cast<uint8_t>(rng() % 3) : byte());
    if (kind == 4 && (fc == 15 || fc == 16) && pdu.size() >= 6) pdu[5] = byte();  // byte count lies
    int length = static_cast<int>(pdu.size()) + 1;
    if (kind == 5) length += static_cast<int>(rng() % 5) - 2;  // length lies
    if (kind == 0) {
      for (int i = 0, n = static_cast<int>(rng() % 40); i < n; ++i) f.push_back(byte());  // garbage
    } else {
      f = {byte(), byte(), 0, static_cast<uint8_t>(kind == 1 ? byte() : 0), static_cast<uint8_t>(length >> 8),
           static_cast<uint8_t>(length), static_cast<uint8_t>(rng() % 8 == 0 ? byte() : 1)};
      for (uint8_t b : pdu) f.push_back(b);
    }
    if (rng() % 10 == 0 && f.size() > 2) f.resize(rng() % f.size());  // truncated
    // Drawn every round, so the frames and hang-ups are the same whenever
    // the server closes a connection.
    const bool hang_up = rng() % 25 == 0;
    if (hang_up) {
      // Hang up (mid-frame, sometimes) and come back.
      ::close(fd);
      fd = Connect(sim.modbus_port());
      ++reconnects;
      ASSERT_GE(fd, 0) << "the server stopped accepting at round " << round;
      continue;
    }
    // A connection the server closed (as it may after any bad frame, sooner
    // or later) fails the send: this frame goes on a new one.
    for (int tries = 0; ::send(fd, f.data(), f.size(), MSG_NOSIGNAL) < 0; ++tries) {
      ASSERT_LT(tries, 100) << "no connection takes a frame at round " << round;
      ::close(fd);
      fd = Connect(sim.modbus_port());
      ASSERT_GE(fd, 0) << "the server stopped accepting at round " << round;
    }
    ++frames;
    uint8_t reply[512];
    while (::recv(fd, reply, sizeof(reply), MSG_DONTWAIT) > 0) {
    }
    if (round % 500 == 499) {
      RigClient c(sim.modbus_host(), sim.modbus_port());
      ASSERT_EQ(c.Input(6), 1) << "round " << round << ": " << sim.Console("status");
    }
  }
  if (fd >= 0) ::close(fd);
  EXPECT_GT(frames, 2000);
  EXPECT_GT(reconnects, 50);
  ASSERT_TRUE(sim.Alive());
  RigClient c(sim.modbus_host(), sim.modbus_port());
  EXPECT_EQ(c.Input(6), 1);
  EXPECT_EQ(c.Input(5), 1);  // LIGHT_COUNT of this scene
  const std::string status = sim.Console("status");
  EXPECT_NE(status.find("malformed"), std::string::npos) << status;
  // The server counted the garbage it refused (the line always names the counter).
  const size_t at = status.find("malformed ");
  ASSERT_NE(at, std::string::npos) << status;
  EXPECT_GT(std::strtoull(status.c_str() + at + 10, nullptr, 10), 0u) << status;
  EXPECT_EQ(sim.Stop(), 0);
}

}  // namespace
}  // namespace matscan
