#pragma once
// Starts the real matscan-rig-sim on loopback with ephemeral ports, reads
// the endpoints it prints, talks to its console, and stops it by its own pid.
// Plus a small libmodbus client of the contract for the tests.

#include <fcntl.h>
#include <gtest/gtest.h>
#include <modbus/modbus.h>
#include <poll.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cstring>
#include <memory>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "tests/child_process.h"

namespace matscan::testing {

class SimProcess {
 public:
  // Starts MATSCAN_RIG_SIM_PATH with `args` (plus --modbus/--camera on
  // ephemeral loopback ports unless given) and waits for both endpoints.
  explicit SimProcess(std::vector<std::string> args) {
    int out[2], in[2];
    if (::pipe2(out, O_CLOEXEC) != 0 || ::pipe2(in, O_CLOEXEC) != 0) throw std::runtime_error("pipe failed");
    std::vector<std::string> all = {MATSCAN_RIG_SIM_PATH};
    all.insert(all.end(), args.begin(), args.end());
    ChildIo io;
    io.stdin_fd = in[0];
    io.stdout_fd = out[1];
    try {
      child_ = std::make_unique<Child>(all, io);
    } catch (...) {
      for (int fd : {in[0], in[1], out[0], out[1]}) ::close(fd);
      throw;
    }
    ::close(in[0]);
    ::close(out[1]);
    stdin_ = in[1];
    stdout_ = out[0];
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(30);
    while ((modbus_port_ == 0 || camera_.empty()) && std::chrono::steady_clock::now() < deadline) {
      const std::string line = ReadLine(deadline);
      if (line.rfind("modbus ", 0) == 0) {
        const std::string endpoint = line.substr(7);
        modbus_host_ = endpoint.substr(0, endpoint.rfind(':'));
        modbus_port_ = std::stoi(endpoint.substr(endpoint.rfind(':') + 1));
      } else if (line.rfind("camera ", 0) == 0) {
        camera_ = line.substr(7);
      } else if (line.empty() && !Alive()) {
        break;
      }
    }
    if (modbus_port_ == 0 || camera_.empty()) {
      Stop();
      throw std::runtime_error("matscan-rig-sim did not print its endpoints");
    }
  }
  ~SimProcess() { Stop(); }

  // SIGTERM to our own child (SIGKILL after 30 s, a hang guard), then its
  // exit code (128 + the signal if one ended it).
  int Stop() {
    const int status = child_->Terminate(std::chrono::seconds(30));
    if (stdin_ >= 0) ::close(stdin_);
    if (stdout_ >= 0) ::close(stdout_);
    stdin_ = stdout_ = -1;
    return status;
  }

  bool Alive() { return child_->Alive(); }

  // Sends a console line and returns the answer line ("" if none came
  // within 30 s, a hang guard).
  std::string Console(const std::string& line) {
    const std::string text = line + "\n";
    if (::write(stdin_, text.data(), text.size()) != static_cast<ssize_t>(text.size())) return "";
    return ReadLine(std::chrono::steady_clock::now() + std::chrono::seconds(30));
  }

  const std::string& modbus_host() const { return modbus_host_; }
  int modbus_port() const { return modbus_port_; }
  const std::string& camera() const { return camera_; }

 private:
  std::string ReadLine(std::chrono::steady_clock::time_point deadline) {
    for (;;) {
      const size_t nl = buffer_.find('\n');
      if (nl != std::string::npos) {
        std::string line = buffer_.substr(0, nl);
        buffer_.erase(0, nl + 1);
        return line;
      }
      const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(deadline - std::chrono::steady_clock::now());
      if (left.count() <= 0) return "";
      pollfd p{stdout_, POLLIN, 0};
      const int ready = ::poll(&p, 1, static_cast<int>(left.count()));
      if (ready < 0 && errno == EINTR) continue;
      if (ready <= 0) return "";
      char buf[512];
      const ssize_t n = ::read(stdout_, buf, sizeof(buf));
      if (n <= 0) return "";
      buffer_.append(buf, static_cast<size_t>(n));
    }
  }

  std::unique_ptr<Child> child_;
  int stdin_ = -1, stdout_ = -1;
  std::string buffer_;
  std::string modbus_host_;
  int modbus_port_ = 0;
  std::string camera_;
};

// A libmodbus TCP client of the contract: unit 1, 32-bit values high word first.
// The response timeout is a hang guard (a loaded machine may answer late,
// and a late answer is still a right one); tests that time out on purpose
// set a short one around the request that is never answered.
class RigClient {
 public:
  static constexpr double kHangGuardS = 30;
  RigClient(const std::string& host, int port, double timeout_s = kHangGuardS) {
    ctx_ = modbus_new_tcp(host.c_str(), port);
    if (!ctx_) throw std::runtime_error("modbus_new_tcp failed");
    modbus_set_slave(ctx_, 1);
    SetTimeout(timeout_s);
    if (modbus_connect(ctx_) != 0) {
      modbus_free(ctx_);
      throw std::runtime_error(std::string("modbus_connect: ") + modbus_strerror(errno));
    }
  }
  ~RigClient() {
    modbus_close(ctx_);
    modbus_free(ctx_);
  }
  void SetTimeout(double s) {
    const auto sec = static_cast<uint32_t>(s);
    modbus_set_response_timeout(ctx_, sec, static_cast<uint32_t>((s - sec) * 1e6));
  }
  modbus_t* ctx() { return ctx_; }

  // -1 and errno on failure (exceptions are errno EMBX*).
  int ReadInput(int address, int count, uint16_t* out) { return modbus_read_input_registers(ctx_, address, count, out); }
  int ReadHolding(int address, int count, uint16_t* out) { return modbus_read_registers(ctx_, address, count, out); }
  int Write(int address, uint16_t value) { return modbus_write_register(ctx_, address, value); }
  int WriteMany(int address, std::vector<uint16_t> values) {
    return modbus_write_registers(ctx_, address, static_cast<int>(values.size()), values.data());
  }
  int Coil(int address, bool on) { return modbus_write_bit(ctx_, address, on ? 1 : 0); }

  uint16_t Input(int address) {
    uint16_t v = 0;
    EXPECT_EQ(ReadInput(address, 1, &v), 1) << modbus_strerror(errno);
    return v;
  }
  uint16_t Status() { return Input(0); }
  int32_t Position() {
    uint16_t v[2] = {0, 0};
    EXPECT_EQ(ReadInput(1, 2, v), 2) << modbus_strerror(errno);
    return static_cast<int32_t>((static_cast<uint32_t>(v[0]) << 16) | v[1]);
  }
  int Move(int32_t target, uint16_t seq) {
    const uint32_t u = static_cast<uint32_t>(target);
    if (WriteMany(1, {static_cast<uint16_t>(u >> 16), static_cast<uint16_t>(u & 0xffff)}) != 2) return -1;
    if (Write(5, seq) != 1) return -1;
    return Write(0, 1);
  }
  // Polls STATUS until (status & mask) == value. False only when a poll sent
  // after `hang_guard_s` still did not see it: a guard against a hang, not a
  // timing assertion. With `before`: when the last poll that did not match
  // was sent, so that the change happened in [*before, return time] however
  // late this thread was scheduled.
  bool WaitStatus(uint16_t mask, uint16_t value, double hang_guard_s = kHangGuardS,
                  std::chrono::steady_clock::time_point* before = nullptr) {
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::duration<double>(hang_guard_s);
    if (before) *before = std::chrono::steady_clock::now();
    for (;;) {
      const auto sent = std::chrono::steady_clock::now();
      uint16_t s = 0;
      if (ReadInput(0, 1, &s) == 1 && (s & mask) == value) return true;
      if (sent > deadline) return false;
      if (before) *before = sent;
      std::this_thread::sleep_for(std::chrono::microseconds(500));
    }
  }
  bool Home(double hang_guard_s = kHangGuardS) {
    if (Write(0, 2) != 1) return false;
    return WaitStatus(0x0a, 0x0a, hang_guard_s);  // HOMED and IN_POSITION
  }

 private:
  modbus_t* ctx_ = nullptr;
};

}  // namespace matscan::testing
