#pragma once
// A TCP proxy for the fault suite, in the test process: peers connect to its
// ephemeral loopback port and each connection is forwarded to the upstream
// port (the coordinator). On command it pauses forwarding (both directions;
// the bytes wait in the kernel's buffers, as on a stalled link), drops every
// connection (closes both sides), or truncates: the next buffer read in
// either direction is forwarded in part, then both sides are closed, so the
// receiver sees a frame cut in the middle. One thread, poll(2).

#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <chrono>
#include <cstdint>
#include <mutex>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

namespace matscan::testing {

class FaultProxy {
 public:
  struct Stats {
    uint64_t connections = 0, refused_upstream = 0, bytes = 0, pauses = 0, drops = 0,
             truncations = 0;
  };

  explicit FaultProxy(int upstream_port) : upstream_port_(upstream_port) {
    listen_fd_ = ::socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
    if (listen_fd_ < 0) throw std::runtime_error("proxy: socket failed");
    const int one = 1;
    ::setsockopt(listen_fd_, SOL_SOCKET, SO_REUSEADDR, &one, sizeof(one));
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    a.sin_port = 0;
    socklen_t len = sizeof(a);
    if (::bind(listen_fd_, reinterpret_cast<sockaddr*>(&a), sizeof(a)) != 0 ||
        ::listen(listen_fd_, 64) != 0 ||
        ::getsockname(listen_fd_, reinterpret_cast<sockaddr*>(&a), &len) != 0) {
      ::close(listen_fd_);
      throw std::runtime_error("proxy: cannot listen on 127.0.0.1:0");
    }
    port_ = ntohs(a.sin_port);
    thread_ = std::thread([this] { Loop(); });
  }
  ~FaultProxy() {
    stop_ = true;
    thread_.join();
    for (Pair& p : pairs_) ClosePair(p);
    ::close(listen_fd_);
  }
  FaultProxy(const FaultProxy&) = delete;
  FaultProxy& operator=(const FaultProxy&) = delete;

  std::string endpoint() const { return "tcp://127.0.0.1:" + std::to_string(port_); }
  // Where new connections go (the coordinator restarted on another port).
  void SetUpstream(int port) { upstream_port_ = port; }

  // Nothing is forwarded for `d` from now (connections stay open).
  void Pause(std::chrono::milliseconds d) {
    std::lock_guard<std::mutex> l(mutex_);
    paused_until_ = std::chrono::steady_clock::now() + d;
    ++stats_.pauses;
  }
  bool Paused() {
    std::lock_guard<std::mutex> l(mutex_);
    return std::chrono::steady_clock::now() < paused_until_;
  }
  void DropAll() { drop_ = true; }
  void TruncateNext() { truncate_ = true; }
  Stats stats() {
    std::lock_guard<std::mutex> l(mutex_);
    return stats_;
  }

 private:
  struct Pair {
    int client = -1, upstream = -1;
  };

  static void ClosePair(Pair& p) {
    if (p.client >= 0) ::close(p.client);
    if (p.upstream >= 0) ::close(p.upstream);
    p.client = p.upstream = -1;
  }

  static bool WriteAll(int fd, const char* data, size_t n) {
    while (n > 0) {
      const ssize_t w = ::send(fd, data, n, MSG_NOSIGNAL);
      if (w < 0 && errno == EINTR) continue;
      if (w <= 0) return false;
      data += w;
      n -= static_cast<size_t>(w);
    }
    return true;
  }

  void Accept() {
    const int c = ::accept4(listen_fd_, nullptr, nullptr, SOCK_CLOEXEC);
    if (c < 0) return;
    const int u = ::socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    a.sin_port = htons(static_cast<uint16_t>(upstream_port_.load()));
    if (u < 0 || ::connect(u, reinterpret_cast<sockaddr*>(&a), sizeof(a)) != 0) {
      if (u >= 0) ::close(u);
      ::close(c);
      std::lock_guard<std::mutex> l(mutex_);
      ++stats_.refused_upstream;
      return;
    }
    const int one = 1;
    ::setsockopt(c, IPPROTO_TCP, TCP_NODELAY, &one, sizeof(one));
    ::setsockopt(u, IPPROTO_TCP, TCP_NODELAY, &one, sizeof(one));
    pairs_.push_back({c, u});
    std::lock_guard<std::mutex> l(mutex_);
    ++stats_.connections;
  }

  // Reads what `from` has and forwards it to `to`; false when the pair ends.
  bool Forward(int from, int to) {
    char buf[65536];
    const ssize_t n = ::recv(from, buf, sizeof(buf), 0);
    if (n < 0 && (errno == EINTR || errno == EAGAIN)) return true;
    if (n <= 0) return false;
    if (n >= 2 && truncate_.exchange(false)) {
      WriteAll(to, buf, static_cast<size_t>(n) / 2);
      std::lock_guard<std::mutex> l(mutex_);
      ++stats_.truncations;
      stats_.bytes += static_cast<uint64_t>(n) / 2;
      return false;
    }
    if (!WriteAll(to, buf, static_cast<size_t>(n))) return false;
    std::lock_guard<std::mutex> l(mutex_);
    stats_.bytes += static_cast<uint64_t>(n);
    return true;
  }

  void Loop() {
    while (!stop_) {
      if (drop_.exchange(false)) {
        for (Pair& p : pairs_) ClosePair(p);
        {
          std::lock_guard<std::mutex> l(mutex_);
          stats_.drops += pairs_.size();
        }
        pairs_.clear();
      }
      const bool paused = Paused();
      std::vector<pollfd> fds;
      fds.push_back({listen_fd_, POLLIN, 0});
      if (!paused) {
        for (const Pair& p : pairs_) {
          fds.push_back({p.client, POLLIN, 0});
          fds.push_back({p.upstream, POLLIN, 0});
        }
      }
      if (::poll(fds.data(), fds.size(), 10) <= 0) continue;
      if (fds[0].revents & POLLIN) Accept();
      if (paused) continue;
      std::vector<Pair> alive;
      for (size_t i = 0; i + 1 < fds.size(); i += 2) {
        Pair& p = pairs_[i / 2];
        bool ok = true;
        if (fds[i + 1].revents & (POLLIN | POLLHUP | POLLERR)) ok = Forward(p.client, p.upstream);
        if (ok && (fds[i + 2].revents & (POLLIN | POLLHUP | POLLERR)))
          ok = Forward(p.upstream, p.client);
        if (ok) {
          alive.push_back(p);
        } else {
          ClosePair(p);
        }
      }
      // Connections accepted in this pass come after those polled.
      for (size_t i = (fds.size() - 1) / 2; i < pairs_.size(); ++i) alive.push_back(pairs_[i]);
      pairs_ = std::move(alive);
    }
  }

  std::atomic<int> upstream_port_;
  int listen_fd_ = -1;
  int port_ = 0;
  std::atomic<bool> stop_{false}, drop_{false}, truncate_{false};
  std::mutex mutex_;
  std::chrono::steady_clock::time_point paused_until_{};
  Stats stats_;
  std::vector<Pair> pairs_;  // the loop's own
  std::thread thread_;
};

}  // namespace matscan::testing
