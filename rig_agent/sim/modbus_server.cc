#include "rig_agent/sim/modbus_server.h"

#include <arpa/inet.h>
#include <fcntl.h>
#include <modbus/modbus.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cstring>
#include <stdexcept>

namespace matscan {
namespace {

constexpr int kMbapLength = 7;  // transaction id, protocol id, length, unit id
constexpr uint8_t kUnitId = 1;
constexpr int kMaxAdu = 260;

using Clock = std::chrono::steady_clock;

// What reading a frame ended with.
enum class ReadResult { kOk, kClosed, kTimeout, kStopping };

// Reads exactly n bytes. Waits without limit (checking `stopping`) for the
// first byte when `first` is set, then at most `byte_timeout_s` between bytes.
ReadResult ReadExact(int fd, uint8_t* buf, int n, bool first, double byte_timeout_s,
                     const std::atomic<bool>& stopping) {
  int got = 0;
  auto deadline = Clock::now() + std::chrono::duration<double>(byte_timeout_s);
  while (got < n) {
    if (stopping) return ReadResult::kStopping;
    pollfd p{fd, POLLIN, 0};
    const int rc = ::poll(&p, 1, 100);
    if (rc < 0) {
      if (errno == EINTR) continue;
      return ReadResult::kClosed;
    }
    if (rc == 0) {
      if ((first && got == 0) || Clock::now() < deadline) continue;
      return ReadResult::kTimeout;
    }
    const ssize_t r = ::recv(fd, buf + got, n - got, 0);
    if (r == 0) return ReadResult::kClosed;
    if (r < 0) {
      if (errno == EINTR || errno == EAGAIN) continue;
      return ReadResult::kClosed;
    }
    got += static_cast<int>(r);
    deadline = Clock::now() + std::chrono::duration<double>(byte_timeout_s);
  }
  return ReadResult::kOk;
}

uint16_t Be16(const uint8_t* p) { return static_cast<uint16_t>((p[0] << 8) | p[1]); }

}  // namespace

std::string ModbusFaults::Check() const {
  for (auto [p, name] : {std::pair{drop_probability, "drop_probability"}, {delay_probability, "delay_probability"},
                         {busy_probability, "busy_probability"}}) {
    if (!(p >= 0 && p <= 1)) return std::string(name) + " must be in 0..1";
  }
  if (!(delay_ms >= 0 && delay_ms <= 600000)) return "delay_ms must be in 0..600000";
  return "";
}

std::string ModbusServerOptions::Check() const {
  in_addr addr{};
  if (::inet_pton(AF_INET, host.c_str(), &addr) != 1) return "host must be a dotted IPv4 address, not '" + host + "'";
  if (port < 0 || port > 65535) return "port must be in 0..65535";
  if (max_clients < 1 || max_clients > 1024) return "max_clients must be in 1..1024";
  if (!(byte_timeout_s > 0 && byte_timeout_s <= 60)) return "byte_timeout_s must be in (0, 60]";
  if (std::string e = faults.Check(); !e.empty()) return "faults." + e;
  return "";
}

struct ModbusServer::Connection {
  int fd = -1;
  uint64_t id = 0;
  std::atomic<bool> done{false};
  std::thread thread;
};

ModbusServer::ModbusServer(RigModel* model, const ModbusServerOptions& options)
    : model_(model), options_(options) {
  if (std::string e = options.Check(); !e.empty()) throw std::invalid_argument("ModbusServerOptions." + e);
  listen_fd_ = ::socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
  if (listen_fd_ < 0) throw std::runtime_error(std::string("modbus: socket: ") + std::strerror(errno));
  const int one = 1;
  ::setsockopt(listen_fd_, SOL_SOCKET, SO_REUSEADDR, &one, sizeof(one));
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_port = htons(static_cast<uint16_t>(options.port));
  ::inet_pton(AF_INET, options.host.c_str(), &addr.sin_addr);
  if (::bind(listen_fd_, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)) != 0 || ::listen(listen_fd_, 16) != 0) {
    const std::string reason = std::strerror(errno);
    ::close(listen_fd_);
    throw std::runtime_error("modbus: cannot listen on " + options.host + ":" + std::to_string(options.port) +
                             " (" + reason + ")");
  }
  socklen_t len = sizeof(addr);
  ::getsockname(listen_fd_, reinterpret_cast<sockaddr*>(&addr), &len);
  port_ = ntohs(addr.sin_port);
  acceptor_ = std::thread([this] { AcceptLoop(); });
}

ModbusServer::~ModbusServer() { Stop(); }

void ModbusServer::Stop() {
  if (stopping_.exchange(true)) return;
  if (acceptor_.joinable()) acceptor_.join();
  std::vector<std::shared_ptr<Connection>> connections;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    connections.swap(connections_);
  }
  for (auto& c : connections) {
    ::shutdown(c->fd, SHUT_RDWR);
    if (c->thread.joinable()) c->thread.join();
    ::close(c->fd);
  }
  if (listen_fd_ >= 0) ::close(listen_fd_);
  listen_fd_ = -1;
}

std::string ModbusServer::endpoint() const { return options_.host + ":" + std::to_string(port_); }

void ModbusServer::DropAllConnections() {
  std::lock_guard<std::mutex> lock(mutex_);
  for (auto& c : connections_) {
    if (!c->done) ::shutdown(c->fd, SHUT_RDWR);
  }
}

namespace {
int64_t SteadyUs() {
  return std::chrono::duration_cast<std::chrono::microseconds>(std::chrono::steady_clock::now().time_since_epoch())
      .count();
}
}  // namespace

void ModbusServer::PauseFor(double ms) { paused_until_us_ = SteadyUs() + static_cast<int64_t>(ms * 1000); }

ModbusServerStats ModbusServer::stats() const {
  ModbusServerStats s;
  s.connections = stats_.connections;
  s.requests = stats_.requests;
  s.exceptions = stats_.exceptions;
  s.other_unit = stats_.other_unit;
  s.malformed = stats_.malformed;
  s.dropped = stats_.dropped;
  s.delayed = stats_.delayed;
  s.busy_injected = stats_.busy_injected;
  s.refused_clients = stats_.refused_clients;
  return s;
}

bool ModbusServer::Roll(std::mt19937_64& rng, double probability) {
  if (probability <= 0) return false;
  return std::uniform_real_distribution<double>(0, 1)(rng) < probability;
}

void ModbusServer::ReapLocked() {
  for (auto it = connections_.begin(); it != connections_.end();) {
    if ((*it)->done) {
      if ((*it)->thread.joinable()) (*it)->thread.join();
      ::close((*it)->fd);
      it = connections_.erase(it);
    } else {
      ++it;
    }
  }
}

void ModbusServer::AcceptLoop() {
  while (!stopping_) {
    pollfd p{listen_fd_, POLLIN, 0};
    const int rc = ::poll(&p, 1, 100);
    if (rc <= 0) continue;
    const int fd = ::accept4(listen_fd_, nullptr, nullptr, SOCK_CLOEXEC);
    if (fd < 0) continue;
    const int one = 1;
    ::setsockopt(fd, IPPROTO_TCP, TCP_NODELAY, &one, sizeof(one));
    // At the limit, give connections whose peers hung up a moment to notice
    // (their threads may not have run yet on a busy machine) before refusing.
    bool full = true;
    for (int wait = 0; wait < 50 && full && !stopping_; ++wait) {
      {
        std::lock_guard<std::mutex> lock(mutex_);
        ReapLocked();
        full = static_cast<int>(connections_.size()) >= options_.max_clients;
      }
      if (full) std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
    std::lock_guard<std::mutex> lock(mutex_);
    if (full) {
      ++stats_.refused_clients;
      ::close(fd);
      continue;
    }
    auto c = std::make_shared<Connection>();
    c->fd = fd;
    c->id = next_connection_++;
    ++stats_.connections;
    connections_.push_back(c);
    c->thread = std::thread([this, c] { Serve(c); });
  }
}

void ModbusServer::Serve(std::shared_ptr<Connection> connection) {
  const int fd = connection->fd;
  std::mt19937_64 rng(options_.faults.seed * 0x9e3779b97f4a7c15ull + connection->id);
  int logged = 0;
  auto log = [&](const std::string& what) {
    if (!options_.verbose || logged >= 20) return;
    ++logged;
    std::fprintf(stderr, "matscan-rig-sim: modbus connection %llu: %s\n",
                 static_cast<unsigned long long>(connection->id), what.c_str());
  };
  // The libmodbus context only builds and sends replies on this socket.
  modbus_t* ctx = modbus_new_tcp("127.0.0.1", port_);
  modbus_mapping_t* map = modbus_mapping_new_start_address(0, rig::kCoilCount, 0, rig::kDiscreteCount, 0,
                                                           rig::kHoldingCount, 0, rig::kInputCount);
  if (!ctx || !map) {
    log("out of memory");
  } else {
    modbus_set_socket(ctx, fd);
    uint8_t adu[kMaxAdu];
    std::vector<uint16_t> values;
    for (;;) {
      // MBAP header, then exactly the PDU it announces.
      ReadResult r = ReadExact(fd, adu, kMbapLength, true, options_.byte_timeout_s, stopping_);
      if (r != ReadResult::kOk) {
        if (r == ReadResult::kTimeout) {
          ++stats_.malformed;
          log("truncated header");
        }
        break;
      }
      const uint16_t protocol = Be16(adu + 2), length = Be16(adu + 4);
      if (protocol != 0 || length < 2 || length > kMaxAdu - 6) {
        // Not Modbus, or a length no frame can have: the stream cannot be
        // resynchronised, so the connection goes.
        ++stats_.malformed;
        log("bad MBAP header (protocol " + std::to_string(protocol) + ", length " + std::to_string(length) + ")");
        break;
      }
      r = ReadExact(fd, adu + kMbapLength, length - 1, false, options_.byte_timeout_s, stopping_);
      if (r != ReadResult::kOk) {
        if (r == ReadResult::kTimeout) {
          ++stats_.malformed;
          log("truncated frame");
        }
        break;
      }
      const int adu_length = 6 + length;
      const uint8_t unit = adu[6];
      if (unit != kUnitId) {
        // libmodbus's TCP reply ignores the unit id; a device answers only its own.
        ++stats_.other_unit;
        log("request for unit " + std::to_string(unit) + " ignored");
        continue;
      }
      ++stats_.requests;
      while (!stopping_ && SteadyUs() < paused_until_us_.load()) {
        std::this_thread::sleep_for(std::chrono::milliseconds(5));
      }
      model_->Touch();
      if (Roll(rng, options_.faults.drop_probability)) {
        ++stats_.dropped;
        log("dropped (fault injection)");
        break;
      }
      if (Roll(rng, options_.faults.delay_probability)) {
        ++stats_.delayed;
        const auto until = Clock::now() + std::chrono::duration<double, std::milli>(options_.faults.delay_ms);
        while (!stopping_ && Clock::now() < until) std::this_thread::sleep_for(std::chrono::milliseconds(5));
        if (stopping_) break;
      }
      auto reply_exception = [&](uint8_t code) {
        ++stats_.exceptions;
        return modbus_reply_exception(ctx, adu, code);
      };
      int sent = 0;
      const uint8_t function = adu[7];
      const uint8_t* data = adu + 8;
      const int data_length = adu_length - 8;
      if (Roll(rng, options_.faults.busy_probability)) {
        ++stats_.busy_injected;
        sent = reply_exception(rig::kServerDeviceBusy);
      } else {
        switch (function) {
          case 0x01:
          case 0x02:
          case 0x03:
          case 0x04: {
            if (data_length != 4) {
              sent = reply_exception(rig::kIllegalDataValue);
              break;
            }
            const uint16_t address = Be16(data), count = Be16(data + 2);
            const int max = function <= 0x02 ? MODBUS_MAX_READ_BITS : MODBUS_MAX_READ_REGISTERS;
            if (count < 1 || count > max) {
              sent = reply_exception(rig::kIllegalDataValue);
              break;
            }
            uint8_t e = rig::kOk;
            switch (function) {
              case 0x01:
                e = model_->ReadCoils(address, count, &values);
                break;
              case 0x02:
                e = model_->ReadDiscrete(address, count, &values);
                break;
              case 0x03:
                e = model_->ReadHolding(address, count, &values);
                break;
              default:
                e = model_->ReadInput(address, count, &values);
                break;
            }
            if (e != rig::kOk) {
              sent = reply_exception(e);
              break;
            }
            // The model checked the range, so it lies inside the mapping.
            for (uint16_t i = 0; i < count; ++i) {
              switch (function) {
                case 0x01:
                  map->tab_bits[address + i] = static_cast<uint8_t>(values[i]);
                  break;
                case 0x02:
                  map->tab_input_bits[address + i] = static_cast<uint8_t>(values[i]);
                  break;
                case 0x03:
                  map->tab_registers[address + i] = values[i];
                  break;
                default:
                  map->tab_input_registers[address + i] = values[i];
                  break;
              }
            }
            sent = modbus_reply(ctx, adu, adu_length, map);
            break;
          }
          case 0x05:
          case 0x06: {
            if (data_length != 4) {
              sent = reply_exception(rig::kIllegalDataValue);
              break;
            }
            const uint16_t address = Be16(data), value = Be16(data + 2);
            uint8_t e;
            if (function == 0x05) {
              if (value != 0xFF00 && value != 0x0000) {
                sent = reply_exception(rig::kIllegalDataValue);
                break;
              }
              e = model_->WriteCoils(address, {static_cast<uint16_t>(value ? 1 : 0)});
            } else {
              e = model_->WriteHolding(address, {value});
            }
            sent = e != rig::kOk ? reply_exception(e) : modbus_reply(ctx, adu, adu_length, map);
            break;
          }
          case 0x0F:
          case 0x10: {
            if (data_length < 5) {
              sent = reply_exception(rig::kIllegalDataValue);
              break;
            }
            const uint16_t address = Be16(data), count = Be16(data + 2);
            const uint8_t bytes = data[4];
            const bool coils = function == 0x0F;
            const int max = coils ? MODBUS_MAX_WRITE_BITS : MODBUS_MAX_WRITE_REGISTERS;
            const int expected_bytes = coils ? (count + 7) / 8 : 2 * count;
            if (count < 1 || count > max || bytes != expected_bytes || data_length != 5 + bytes) {
              sent = reply_exception(rig::kIllegalDataValue);
              break;
            }
            values.resize(count);
            for (uint16_t i = 0; i < count; ++i) {
              values[i] = coils ? static_cast<uint16_t>((data[5 + i / 8] >> (i % 8)) & 1) : Be16(data + 5 + 2 * i);
            }
            const uint8_t e = coils ? model_->WriteCoils(address, values) : model_->WriteHolding(address, values);
            sent = e != rig::kOk ? reply_exception(e) : modbus_reply(ctx, adu, adu_length, map);
            break;
          }
          default:
            // Report server id, mask write, write-and-read, diagnostics...:
            // not implemented by this controller.
            sent = reply_exception(rig::kIllegalFunction);
            break;
        }
      }
      if (sent < 0) break;  // the peer went away
    }
  }
  logged = 0;
  log("closed");
  if (map) modbus_mapping_free(map);
  if (ctx) modbus_free(ctx);  // not modbus_close: the socket is ours
  // Closed when reaped, under the mutex, so no one shuts down a reused fd.
  ::shutdown(fd, SHUT_RDWR);
  connection->done = true;
}

}  // namespace matscan
