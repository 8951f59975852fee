#pragma once
// A Modbus TCP client of the rig controller contract (ARCHITECTURE.md, "Rig
// controller") and nothing but the contract: it works with any controller
// that implements it. libmodbus stays in rig_client.cc.
//
// Transport failures (timeouts, dropped connections) are retried: the
// connection is closed and reopened with exponential backoff (libmodbus's own
// link recovery loops forever and stays off). "Server busy" exceptions are
// retried after a short wait. What is left throws.

#include <chrono>
#include <cstdint>
#include <functional>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

namespace matscan::rig {

// The controller cannot be reached or keeps failing: after every retry.
class RigConnectionError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// The controller reports a fault or an emergency stop, or refused a request.
class RigFaultError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// Register map (0-based addresses).
namespace reg {
inline constexpr int kCommand = 0, kTarget = 1, kSpeed = 3, kAccel = 4, kMoveSeq = 5, kWatchdogMs = 6;
inline constexpr int kLightLevel = 16, kLightRampMs = 24, kProjectorPattern = 32;
inline constexpr int kStatus = 0, kPosition = 1, kFaultCode = 3, kLastDoneSeq = 4, kLightCount = 5,
                     kProtocolVersion = 6, kLightActual = 16;
inline constexpr int kCoilProjectorOn = 8, kInputEmergencyStop = 0;
inline constexpr uint16_t kMove = 1, kHome = 2, kStop = 3, kClearFault = 4;
}  // namespace reg

// STATUS bits.
struct RigStatus {
  bool homed = false, moving = false, in_position = false, fault = false,
       lights_settled = false, projector_settled = false;
  int32_t position = 0;  // hundredths of a degree
  uint16_t fault_code = 0;
  uint16_t last_done_seq = 0;
  uint16_t light_count = 0;
  uint16_t protocol_version = 0;
  // IN_POSITION, LIGHTS_SETTLED and PROJECTOR_SETTLED set, FAULT clear.
  bool ValidForCapture() const { return in_position && lights_settled && projector_settled && !fault; }
};

// "emergency stop", "stall", ... for a FAULT_CODE.
std::string FaultName(uint16_t code);

struct RigClientOptions {
  std::string host = "127.0.0.1";  // dotted IPv4 or a name
  int port = 502;
  int unit_id = 1;
  std::chrono::milliseconds response_timeout{500};
  // Reconnects per request before giving up, and their backoff.
  int reconnect_attempts = 6;
  std::chrono::milliseconds backoff_initial{50};
  std::chrono::milliseconds backoff_max{2000};
  // Retries of a request the controller answers "busy", and the wait between.
  int busy_retries = 50;
  std::chrono::milliseconds busy_wait{20};
  // Tests and fuzzers: instead of connecting to host:port, each (re)connect
  // takes a connected stream socket from here (the client owns and closes
  // it); a negative value is a failed connect.
  std::function<int()> connect_socket;
  std::string Check() const;
};

class RigClient {
 public:
  explicit RigClient(RigClientOptions options);
  ~RigClient();
  RigClient(const RigClient&) = delete;
  RigClient& operator=(const RigClient&) = delete;

  // Connects (with the reconnect policy). Throws RigConnectionError.
  void Connect();

  RigStatus ReadStatus();
  // SPEED (tenths of a degree per second) and ACCEL (degrees per second^2).
  void ReadMotion(uint16_t* speed, uint16_t* accel);
  bool EmergencyStop();
  uint16_t LightActual(int light);

  void WriteTarget(int32_t centidegrees);  // throws RigFaultError on exception 0x03
  void WriteMoveSeq(uint16_t seq);
  // Writes COMMAND; a busy answer is retried. Throws RigFaultError when refused.
  void Command(uint16_t command);
  void SetWatchdog(uint16_t ms);
  void SetLightLevel(int light, uint16_t per_mille);
  // All light coils at once (bit i = light i), one request.
  void SetLights(uint8_t mask);
  void SetProjectorOn(bool on);
  void SetProjectorPattern(uint16_t pattern);
  // Lights and projector off; never throws (the last act on every exit path).
  bool SafeOff() noexcept;

  // Requests made and reconnects done, for reports and tests.
  uint64_t requests() const { return requests_; }
  uint64_t reconnects() const { return reconnects_; }

 private:
  struct Impl;
  template <typename F>
  void Request(const char* what, F&& call);
  void Reconnect(const char* what);
  RigClientOptions options_;
  std::unique_ptr<Impl> impl_;
  uint64_t requests_ = 0, reconnects_ = 0;
};

}  // namespace matscan::rig
