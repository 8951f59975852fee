#pragma once
// Starts the real matscan-coordinator on loopback (port 0 unless told),
// reads the endpoint it prints, stops it by its own pid. And a DEALER peer
// that speaks the protocol (or anything else) to it.

#include <fcntl.h>
#include <poll.h>
#include <stdlib.h>
#include <unistd.h>

#include <chrono>
#include <cstring>
#include <filesystem>
#include <functional>
#include <memory>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>
#include <zmq.hpp>

#include "coordinator/client_connection.h"
#include "coordinator/wire.h"
#include "jobs.pb.h"
#include "tests/child_process.h"

namespace matscan::testing {

class TempDir {
 public:
  TempDir() {
    char name[] = "/tmp/matscan_coord_test_XXXXXX";
    path_ = ::mkdtemp(name);
  }
  ~TempDir() { std::filesystem::remove_all(path_); }
  const std::string& path() const { return path_; }

 private:
  std::string path_;
};

class CoordinatorProcess {
 public:
  CoordinatorProcess(const std::string& data_dir, std::vector<std::string> extra,
                     const std::string& bind = "tcp://127.0.0.1:0") {
    int out[2];
    if (::pipe2(out, O_CLOEXEC) != 0) throw std::runtime_error("pipe failed");
    std::vector<std::string> argv = {MATSCAN_COORDINATOR_PATH, "--data", data_dir, "--bind", bind};
    argv.insert(argv.end(), extra.begin(), extra.end());
    ChildIo io;
    io.stdout_fd = out[1];
    io.stderr_path = data_dir + ".stderr";
    io.append = true;
    child_ = std::make_unique<Child>(argv, io);
    ::close(out[1]);
    stdout_ = out[0];
    const std::string line = ReadLine(std::chrono::steady_clock::now() + std::chrono::seconds(30));
    if (line.rfind("coordinator ", 0) != 0) {
      child_->Kill();
      throw std::runtime_error("matscan-coordinator did not print its endpoint (got '" + line +
                               "')");
    }
    endpoint_ = line.substr(12);
  }
  ~CoordinatorProcess() {
    if (stdout_ >= 0) ::close(stdout_);
  }
  const std::string& endpoint() const { return endpoint_; }
  int Terminate() { return child_->Terminate(std::chrono::seconds(20)); }
  int Kill() { return child_->Kill(); }
  bool Alive() { return child_->Alive(); }
  // Its pid while it runs, else -1.
  pid_t pid() const { return child_->pid(); }

 private:
  std::string ReadLine(std::chrono::steady_clock::time_point deadline) {
    std::string line;
    for (;;) {
      const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(
          deadline - std::chrono::steady_clock::now());
      if (left.count() <= 0) return line;
      pollfd p{stdout_, POLLIN, 0};
      if (::poll(&p, 1, static_cast<int>(left.count())) <= 0) return line;
      char c;
      if (::read(stdout_, &c, 1) != 1) return line;
      if (c == '\n') return line;
      line += c;
    }
  }

  std::unique_ptr<Child> child_;
  int stdout_ = -1;
  std::string endpoint_;
};

// A DEALER connected to the coordinator.
class Peer {
 public:
  // With `curve` enabled, a CURVE client (coordinator/curve.h).
  explicit Peer(const std::string& endpoint, const jobs::CurveKeys& curve = {})
      : socket_(jobs::ConnectDealer(context_, endpoint, curve)) {}

  void Send(const Envelope& e) { jobs::Send(socket_, e); }
  void SendRaw(const std::vector<std::string>& frames) {
    for (size_t i = 0; i < frames.size(); ++i) {
      socket_.send(zmq::buffer(frames[i]),
                   i + 1 < frames.size() ? zmq::send_flags::sndmore : zmq::send_flags::none);
    }
  }
  // The next message within `timeout`, or nothing.
  std::optional<Envelope> Receive(std::chrono::milliseconds timeout = std::chrono::seconds(10)) {
    Envelope e;
    jobs::Refusal refusal;
    if (!jobs::Receive(socket_, timeout, &e, &refusal)) return std::nullopt;
    if (refusal != jobs::Refusal::kNone)
      throw std::runtime_error("the coordinator sent a refused message");
    return e;
  }
  // Receives until `want` holds (heartbeats etc. skipped), within `timeout`.
  std::optional<Envelope> ReceiveUntil(
      const std::function<bool(const Envelope&)>& want,
      std::chrono::milliseconds timeout = std::chrono::seconds(20)) {
    const auto deadline = std::chrono::steady_clock::now() + timeout;
    while (std::chrono::steady_clock::now() < deadline) {
      const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(
          deadline - std::chrono::steady_clock::now());
      std::optional<Envelope> e = Receive(left);
      if (!e) return std::nullopt;
      if (want(*e)) return e;
    }
    return std::nullopt;
  }
  // A request and its reply (one with the same request id), skipping the rest.
  std::optional<Envelope> Request(const Envelope& e, uint64_t request_id) {
    Send(e);
    return ReceiveUntil([&](const Envelope& r) { return jobs::RequestIdOf(r) == request_id; });
  }
  zmq::socket_t& socket() { return socket_; }

 private:
  zmq::context_t context_{1};
  zmq::socket_t socket_;
};

}  // namespace matscan::testing
