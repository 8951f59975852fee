// The Modbus replies the rig agent reads (rig_agent/rig_client.h): a real
// libmodbus client context in RigClient, whose "TCP connection" is one end
// of a socketpair; the fuzz input is what the controller answers. Input:
// frames as in frames.h, frame k = every byte the controller sends on the
// k-th connection (a reconnect takes the next; with none left, connecting
// fails). The server's end is shut for writing after them, so the client
// never waits for a reply that is not there. The client makes a fixed
// sequence of requests, the ones a capture makes (make_seeds.cc writes the
// well-formed replies to it).
// Checked: every request ends (a reply, RigFaultError or RigConnectionError)
// within the retry policy's bound of attempts.

#include <signal.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cerrno>
#include <functional>

#include "rig_agent/rig_client.h"
#include "tests/fuzz/frames.h"

using namespace matscan;

namespace {

constexpr size_t kMaxReplyBytes = 32 << 10;  // below any socket buffer: writing never blocks

struct Controller {
  std::vector<std::string> streams;
  size_t next = 0;
  std::vector<int> server_ends;

  int Connect() {
    if (next >= streams.size()) {
      errno = ECONNREFUSED;
      return -1;
    }
    int sv[2];
    if (::socketpair(AF_UNIX, SOCK_STREAM, 0, sv) != 0) __builtin_trap();
    const std::string& s = streams[next++];
    const size_t n = std::min(s.size(), kMaxReplyBytes);
    if (n > 0 && ::write(sv[1], s.data(), n) != static_cast<ssize_t>(n)) __builtin_trap();
    ::shutdown(sv[1], SHUT_WR);
    server_ends.push_back(sv[1]);  // kept open: the client's requests land here
    return sv[0];
  }
  ~Controller() {
    for (int fd : server_ends) ::close(fd);
  }
};

}  // namespace

extern "C" int LLVMFuzzerInitialize(int*, char***) {
  ::signal(SIGPIPE, SIG_IGN);
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  Controller controller;
  controller.streams = fuzz::SplitFrames(data, size);
  if (controller.streams.size() > 8) controller.streams.resize(8);
  rig::RigClientOptions o;
  o.response_timeout = std::chrono::milliseconds(200);
  o.reconnect_attempts = 2;
  o.backoff_initial = o.backoff_max = std::chrono::milliseconds(0);
  o.busy_retries = 2;
  o.busy_wait = std::chrono::milliseconds(0);
  o.connect_socket = [&controller] { return controller.Connect(); };
  rig::RigClient client(o);
  try {
    client.Connect();
  } catch (const rig::RigConnectionError&) {
    return 0;
  }
  const std::vector<std::function<void()>> requests = {
      [&] {
        const rig::RigStatus s = client.ReadStatus();
        (void)rig::FaultName(s.fault_code);
        (void)s.ValidForCapture();
      },
      [&] {
        uint16_t speed = 0, accel = 0;
        client.ReadMotion(&speed, &accel);
      },
      [&] { (void)client.EmergencyStop(); },
      [&] { (void)client.LightActual(3); },
      [&] { client.WriteTarget(12345); },
      [&] { client.WriteMoveSeq(7); },
      [&] { client.Command(rig::reg::kMove); },
      [&] { client.SetLightLevel(2, 500); },
      [&] { client.SetLights(0x05); },
      [&] { client.SetProjectorOn(true); },
      [&] { client.SetProjectorPattern(9); },
      [&] { client.SetWatchdog(1500); },
      [&] { (void)client.SafeOff(); },
  };
  for (const auto& request : requests) {
    try {
      request();
    } catch (const rig::RigConnectionError&) {
    } catch (const rig::RigFaultError&) {
    }
  }
  // Per request (SafeOff makes two): at most busy_retries busy answers and
  // reconnect_attempts transport failures before it ends.
  const uint64_t bound = (requests.size() + 1) * (o.busy_retries + o.reconnect_attempts + 1);
  if (client.requests() > bound) __builtin_trap();
  return 0;
}
