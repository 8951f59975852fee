#pragma once
// The rig controller's Modbus TCP server (libmodbus) around a RigModel.
//
// Attack surface: frames are read by MBAP length by the server itself and
// every field is validated (protocol id 0, length 2..254, unit id 1,
// function-specific lengths, counts and byte counts) before libmodbus's
// modbus_reply builds an answer; a frame that cannot be framed closes the
// connection, a well-framed bad request is answered with an exception, a
// request for another unit is ignored, and nothing a peer sends ends the
// server. One thread and one libmodbus context per connection (contexts are
// not thread safe), so several clients can work at once and a delayed reply
// delays only its own connection.

#include <atomic>
#include <cstdint>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "rig_agent/sim/rig_model.h"

namespace matscan {

// Faults a flaky link or controller shows, by probability per request.
struct ModbusFaults {
  double drop_probability = 0;   // close the connection instead of answering
  double delay_probability = 0;  // answer, but delay_ms late
  double delay_ms = 1500;        // past libmodbus's default 0.5 s response timeout
  double busy_probability = 0;   // answer exception 0x06 without executing the request
  uint64_t seed = 1;

  std::string Check() const;
};

struct ModbusServerOptions {
  // Dotted IPv4 to bind (libmodbus's TCP backend is IPv4); port 0 = ephemeral.
  std::string host = "127.0.0.1";
  int port = 0;
  // Connections beyond this are accepted and closed at once.
  int max_clients = 16;
  // The gap allowed between the bytes of one frame before it counts as truncated.
  double byte_timeout_s = 0.5;
  // Log every refused frame to stderr (at most 20 lines per connection).
  bool verbose = false;
  ModbusFaults faults;

  std::string Check() const;
};

struct ModbusServerStats {
  uint64_t connections = 0;
  uint64_t requests = 0;        // well-framed requests to unit 1
  uint64_t exceptions = 0;      // answered with an exception (faults included)
  uint64_t other_unit = 0;      // ignored: addressed to another unit id
  uint64_t malformed = 0;       // connections closed on an unframeable or truncated frame
  uint64_t dropped = 0;         // connections closed by fault injection
  uint64_t delayed = 0;
  uint64_t busy_injected = 0;
  uint64_t refused_clients = 0;
};

class ModbusServer {
 public:
  // Binds and starts serving. Throws std::runtime_error naming the address
  // when it cannot bind, std::invalid_argument on bad options.
  ModbusServer(RigModel* model, const ModbusServerOptions& options);
  // Stops: closes every connection and joins the threads.
  ~ModbusServer();
  ModbusServer(const ModbusServer&) = delete;
  ModbusServer& operator=(const ModbusServer&) = delete;

  // "HOST:PORT" as bound.
  std::string endpoint() const;
  int port() const { return port_; }
  // Closes every open connection (the console's "drop").
  void DropAllConnections();
  // The controller hangs for `ms` real ms from now (the console's "pause"):
  // requests are read but answered only when it is over, and they do not
  // feed the watchdog meanwhile.
  void PauseFor(double ms);
  ModbusServerStats stats() const;
  void Stop();

 private:
  struct Connection;
  void AcceptLoop();
  void ReapLocked();  // joins and closes the connections that ended; mutex_ held
  void Serve(std::shared_ptr<Connection> connection);
  bool Roll(std::mt19937_64& rng, double probability);

  RigModel* model_;
  ModbusServerOptions options_;
  int listen_fd_ = -1;
  int port_ = 0;
  std::atomic<bool> stopping_{false};
  std::atomic<int64_t> paused_until_us_{0};  // steady clock
  std::thread acceptor_;
  mutable std::mutex mutex_;
  std::vector<std::shared_ptr<Connection>> connections_;
  std::vector<std::thread> workers_;
  uint64_t next_connection_ = 0;

  struct AtomicStats {
    std::atomic<uint64_t> connections{0}, requests{0}, exceptions{0}, other_unit{0}, malformed{0}, dropped{0},
        delayed{0}, busy_injected{0}, refused_clients{0};
  } stats_;
};

}  // namespace matscan
