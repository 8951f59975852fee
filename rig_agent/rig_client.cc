#include "rig_agent/rig_client.h"

#include <modbus/modbus.h>

#include <cerrno>
#include <cstring>
#include <thread>

namespace matscan::rig {

struct RigClient::Impl {
  modbus_t* ctx = nullptr;
  void Close() {
    if (ctx) {
      modbus_close(ctx);
      modbus_free(ctx);
      ctx = nullptr;
    }
  }
};

namespace {

bool IsException(int e) { return e > MODBUS_ENOBASE && e < MODBUS_ENOBASE + 32; }

}  // namespace

std::string FaultName(uint16_t code) {
  switch (code) {
    case 0x00: return "no fault";
    case 0x10: return "stall";
    case 0x30: return "not homed";
    case 0x31: return "target out of range";
    case 0x40: return "watchdog";
    case 0x50: return "emergency stop";
  }
  char buffer[32];
  std::snprintf(buffer, sizeof buffer, "fault 0x%02x", code);
  return buffer;
}

std::string RigClientOptions::Check() const {
  if (host.empty()) return "host is empty";
  if (port <= 0 || port > 65535) return "port must be 1..65535";
  if (unit_id < 0 || unit_id > 247) return "unit_id must be 0..247";
  if (response_timeout.count() <= 0) return "response_timeout must be > 0";
  if (reconnect_attempts < 0 || busy_retries < 0) return "retry counts must be >= 0";
  return "";
}

RigClient::RigClient(RigClientOptions options) : options_(std::move(options)), impl_(new Impl) {
  if (std::string e = options_.Check(); !e.empty()) throw std::invalid_argument("rig client options: " + e);
}

RigClient::~RigClient() { impl_->Close(); }

void RigClient::Connect() {
  Reconnect("connect");
  reconnects_ = 0;  // the first connection is not a reconnect
}

void RigClient::Reconnect(const char* what) {
  impl_->Close();
  auto backoff = options_.backoff_initial;
  std::string last = "never tried";
  for (int attempt = 0; attempt <= options_.reconnect_attempts; ++attempt) {
    if (attempt > 0) {
      std::this_thread::sleep_for(backoff);
      backoff = std::min(backoff * 2, options_.backoff_max);
    }
    modbus_t* ctx = modbus_new_tcp_pi(options_.host.c_str(), std::to_string(options_.port).c_str());
    if (!ctx) throw RigConnectionError(std::string("rig: cannot create a Modbus context: ") + std::strerror(errno));
    const auto t = options_.response_timeout.count();
    modbus_set_response_timeout(ctx, static_cast<uint32_t>(t / 1000), static_cast<uint32_t>((t % 1000) * 1000));
    modbus_set_byte_timeout(ctx, static_cast<uint32_t>(t / 1000), static_cast<uint32_t>((t % 1000) * 1000));
    modbus_set_error_recovery(ctx, MODBUS_ERROR_RECOVERY_NONE);
    modbus_set_slave(ctx, options_.unit_id);
    const int connected = options_.connect_socket ? modbus_set_socket(ctx, options_.connect_socket())
                                                  : modbus_connect(ctx);
    if (connected == 0 && modbus_get_socket(ctx) >= 0) {
      impl_->ctx = ctx;
      ++reconnects_;
      return;
    }
    if (connected == 0) errno = ECONNREFUSED;  // connect_socket gave no socket
    last = modbus_strerror(errno);
    modbus_free(ctx);
  }
  throw RigConnectionError("rig " + options_.host + ":" + std::to_string(options_.port) + ": cannot connect (" +
                           last + ") during " + what);
}

template <typename F>
void RigClient::Request(const char* what, F&& call) {
  int busy = 0, reconnects = 0;
  for (;;) {
    if (!impl_->ctx) Reconnect(what);
    ++requests_;
    if (call(impl_->ctx) != -1) return;
    const int e = errno;
    if (e == EMBXSBUSY && busy++ < options_.busy_retries) {
      std::this_thread::sleep_for(options_.busy_wait);
      continue;
    }
    if (IsException(e)) {
      throw RigFaultError(std::string("rig refused ") + what + ": " + modbus_strerror(e));
    }
    // Transport failure: timeout, reset, a garbled reply. Start afresh.
    if (reconnects++ >= options_.reconnect_attempts) {
      throw RigConnectionError(std::string("rig: ") + what + " failed: " + modbus_strerror(e));
    }
    Reconnect(what);
  }
}

RigStatus RigClient::ReadStatus() {
  uint16_t r[7];
  Request("read STATUS", [&](modbus_t* c) { return modbus_read_input_registers(c, reg::kStatus, 7, r); });
  RigStatus s;
  s.homed = r[0] & 2;
  s.moving = r[0] & 4;
  s.in_position = r[0] & 8;
  s.fault = r[0] & 16;
  s.lights_settled = r[0] & 32;
  s.projector_settled = r[0] & 64;
  // High word first; the int32 is reassembled by hand (libmodbus's macro is
  // wrong for negative values).
  s.position = static_cast<int32_t>((static_cast<uint32_t>(r[1]) << 16) | r[2]);
  s.fault_code = r[3];
  s.last_done_seq = r[4];
  s.light_count = r[5];
  s.protocol_version = r[6];
  return s;
}

void RigClient::ReadMotion(uint16_t* speed, uint16_t* accel) {
  uint16_t r[2];
  Request("read SPEED", [&](modbus_t* c) { return modbus_read_registers(c, reg::kSpeed, 2, r); });
  *speed = r[0];
  *accel = r[1];
}

bool RigClient::EmergencyStop() {
  uint8_t bit = 0;
  Request("read EMERGENCY_STOP", [&](modbus_t* c) { return modbus_read_input_bits(c, reg::kInputEmergencyStop, 1, &bit); });
  return bit != 0;
}

uint16_t RigClient::LightActual(int light) {
  uint16_t v = 0;
  Request("read LIGHT_ACTUAL", [&](modbus_t* c) { return modbus_read_input_registers(c, reg::kLightActual + light, 1, &v); });
  return v;
}

void RigClient::WriteTarget(int32_t centidegrees) {
  const uint16_t words[2] = {static_cast<uint16_t>(static_cast<uint32_t>(centidegrees) >> 16),
                             static_cast<uint16_t>(static_cast<uint32_t>(centidegrees) & 0xffff)};
  Request("write TARGET", [&](modbus_t* c) { return modbus_write_registers(c, reg::kTarget, 2, words); });
}

void RigClient::WriteMoveSeq(uint16_t seq) {
  Request("write MOVE_SEQ", [&](modbus_t* c) { return modbus_write_register(c, reg::kMoveSeq, seq); });
}

void RigClient::Command(uint16_t command) {
  Request("write COMMAND", [&](modbus_t* c) { return modbus_write_register(c, reg::kCommand, command); });
}

void RigClient::SetWatchdog(uint16_t ms) {
  Request("write WATCHDOG_MS", [&](modbus_t* c) { return modbus_write_register(c, reg::kWatchdogMs, ms); });
}
void RigClient::SetLightLevel(int light, uint16_t level) {
  Request("write LIGHT_LEVEL", [&](modbus_t* c) { return modbus_write_register(c, reg::kLightLevel + light, level); });
}
void RigClient::SetLights(uint8_t mask) {
  uint8_t bits[8];
  for (int i = 0; i < 8; ++i) bits[i] = (mask >> i) & 1;
  Request("write LIGHT_ON", [&](modbus_t* c) { return modbus_write_bits(c, 0, 8, bits); });
}
void RigClient::SetProjectorOn(bool on) {
  Request("write PROJECTOR_ON", [&](modbus_t* c) { return modbus_write_bit(c, reg::kCoilProjectorOn, on ? 1 : 0); });
}
void RigClient::SetProjectorPattern(uint16_t pattern) {
  Request("write PROJECTOR_PATTERN", [&](modbus_t* c) { return modbus_write_register(c, reg::kProjectorPattern, pattern); });
}

bool RigClient::SafeOff() noexcept {
  try {
    uint8_t off[9] = {0, 0, 0, 0, 0, 0, 0, 0, 0};
    Request("switch everything off", [&](modbus_t* c) { return modbus_write_bits(c, 0, 9, off); });
    Request("write PROJECTOR_PATTERN", [&](modbus_t* c) { return modbus_write_register(c, reg::kProjectorPattern, 0); });
    return true;
  } catch (...) {
    return false;
  }
}

}  // namespace matscan::rig
