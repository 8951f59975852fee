#pragma once
// The rig controller of ARCHITECTURE.md ("Rig controller"), as physics and
// registers without any I/O: the Modbus server and the camera endpoint both
// drive one RigModel. Thread safe (one mutex inside).
//
// Time. The model runs on one axis, real seconds from its clock. Every
// physical duration of the rig (motion, MOVING's start delay, the 150 ms
// settle, light ramps, projector settling) is multiplied by time_scale on
// that axis; the watchdog is a communication timeout and stays in real
// milliseconds, so a client polling at its usual rate keeps it fed at any
// time scale. Events (move complete, settle, watchdog, stall) are computed
// exactly from the time they fall due, whenever the model is next looked at.
//
// Behaviour beyond the contract's letter (documented in ops/README-rig-sim.md):
// - a move goes the shorter way round; homing turns backwards to the switch at
//   true angle 0, then zeroes POSITION there; MOVE_SEQ is copied for homing too;
// - COMMAND 1 or 2 while a move is pending (before MOVING rises) or under way
//   answers busy (0x06); COMMAND 3 and 4 are always taken;
// - a move or homing refused because of a latched fault keeps the fault;
// - in one write request COMMAND takes effect after the request's other registers;
// - a stall loses steps: the table stops, HOMED clears and POSITION slips;
// - the watchdog and the emergency stop also switch the projector off;
// - addresses outside the map answer 0x02, values out of range 0x03 (TARGET
//   outside 0..35999, SPEED 0 or > 3600, ACCEL 0 or > 720, LIGHT_LEVEL > 1000,
//   PROJECTOR_PATTERN past the sequence, COMMAND > 4) and nothing is written.

#include <cstdint>
#include <functional>
#include <mutex>
#include <random>
#include <string>
#include <vector>

#include "rig_agent/sim/render.h"

namespace matscan {

// Register and bit addresses of the contract.
namespace rig {
inline constexpr uint16_t kCommand = 0, kTarget = 1, kSpeed = 3, kAccel = 4, kMoveSeq = 5, kWatchdogMs = 6;
inline constexpr uint16_t kLightLevel = 16, kLightRampMs = 24, kProjectorPattern = 32;
inline constexpr uint16_t kHoldingCount = 33;
inline constexpr uint16_t kStatus = 0, kPosition = 1, kFaultCode = 3, kLastDoneSeq = 4, kLightCount = 5,
                          kProtocolVersion = 6, kLightActual = 16;
inline constexpr uint16_t kInputCount = 24;
inline constexpr uint16_t kLightOnCoil = 0, kProjectorOnCoil = 8, kCoilCount = 9;
inline constexpr uint16_t kEmergencyStopInput = 0, kDiscreteCount = 1;
inline constexpr int kMaxLights = 8;

enum StatusBit : uint16_t {
  kReady = 1 << 0,
  kHomed = 1 << 1,
  kMoving = 1 << 2,
  kInPosition = 1 << 3,
  kFault = 1 << 4,
  kLightsSettled = 1 << 5,
  kProjectorSettled = 1 << 6,
};
enum Command : uint16_t { kMove = 1, kHome = 2, kStop = 3, kClearFault = 4 };
enum FaultCode : uint16_t {
  kNoFault = 0,
  kStall = 0x10,
  kNotHomed = 0x30,
  kTargetOutOfRange = 0x31,
  kWatchdog = 0x40,
  kEmergencyStop = 0x50,
};
// Modbus exception codes the controller answers.
enum Exception : uint8_t {
  kOk = 0,
  kIllegalFunction = 0x01,
  kIllegalDataAddress = 0x02,
  kIllegalDataValue = 0x03,
  kServerDeviceFailure = 0x04,
  kServerDeviceBusy = 0x06,
};
inline constexpr uint16_t kProtocolVersionValue = 1;
inline constexpr uint16_t kDefaultSpeed = 300;  // tenths of a degree per second
inline constexpr uint16_t kDefaultAccel = 60;   // degrees per second^2
inline constexpr double kInPositionDelayS = 0.150;
inline constexpr double kMovingDelayMinS = 0.020, kMovingDelayMaxS = 0.050;
}  // namespace rig

struct RigModelOptions {
  // Lights installed (LIGHT_COUNT), 1..8.
  int lights = 6;
  // PROJECTOR_PATTERN values the projector takes (2 + gray-code images), >= 2.
  int patterns = 42;
  // Physical durations are multiplied by this (0.01 = a hundred times faster).
  double time_scale = 1.0;
  // Physical, not scaled by anything but time_scale:
  double projector_settle_ms = 40;
  double initial_angle_deg = 30;   // where the table stands at power-up (true angle)
  uint16_t light_ramp_ms = 200;    // LIGHT_RAMP_MS at power-up
  // Fault injection: each move (and homing) stalls part way with this probability.
  double stall_probability = 0;
  // A slow controller: CLEAR_FAULT takes effect this long after the command
  // (physical ms; 0 = at once), FAULT staying up meanwhile.
  double fault_clear_ms = 0;
  uint64_t seed = 1;

  // Empty when valid; else one line naming the field.
  std::string Check() const;
};

// What the rig physically shows at one instant (for the camera and tests).
struct RigSnapshot {
  double time_s = 0;           // the model's clock
  double angle_deg = 0;        // the table's true angle, [0, 360)
  double velocity_deg_s = 0;   // physical, signed
  uint16_t status = 0;
  uint16_t fault_code = 0;
  int32_t position = 0;        // the POSITION register (hundredths, encoder)
  uint16_t last_done_seq = 0;
  std::vector<double> light_levels;  // LIGHT_ACTUAL / 1000 per installed light, exact (unrounded)
  std::vector<bool> light_on;
  bool projector_on = false;
  int projector_pattern = 0;
  std::vector<ProjectorShowing> projector;  // what it casts now (two while settling)
  bool emergency_stop = false;
};

class RigModel {
 public:
  // `clock` returns real seconds on a monotonic axis (tests pass a manual one).
  // Throws std::invalid_argument when options.Check() fails.
  RigModel(const RigModelOptions& options, std::function<double()> clock);

  // Modbus access; each returns rig::kOk or an exception code, and on an
  // exception changes nothing. Bits travel as 0/1 in `values`.
  uint8_t ReadHolding(uint16_t address, uint16_t count, std::vector<uint16_t>* values);
  uint8_t ReadInput(uint16_t address, uint16_t count, std::vector<uint16_t>* values);
  uint8_t ReadCoils(uint16_t address, uint16_t count, std::vector<uint16_t>* values);
  uint8_t ReadDiscrete(uint16_t address, uint16_t count, std::vector<uint16_t>* values);
  uint8_t WriteHolding(uint16_t address, const std::vector<uint16_t>& values);
  uint8_t WriteCoils(uint16_t address, const std::vector<uint16_t>& values);
  // A request reached the controller (feeds the watchdog).
  void Touch();

  // The emergency stop button (discrete input 0).
  void SetEmergencyStop(bool pressed);
  // Makes the move under way stall now (fault injection from the console).
  void StallNow();

  RigSnapshot Snapshot();
  const RigModelOptions& options() const { return options_; }

 private:
  // Motion as pieces of constant acceleration on the real time axis.
  struct Segment {
    double t0, duration, p0, v0, a;
  };
  struct Ramp {
    double t0 = 0, from = 0, to = 0, duration = 0;
    double At(double t) const;
    bool Done(double t) const { return t >= t0 + duration; }
  };

  void Advance(double now);
  void FinishMotionUpTo(double t);
  double PositionAt(double t) const;  // true angle, unbounded
  double VelocityAt(double t) const;  // real-axis degrees per second
  double MotionEnd() const;
  bool Moving(double t) const;
  bool Pending(double t) const;
  void StartMove(double t, double distance_signed, bool homing);
  void StopSmoothly(double t);
  void StopDead(double t);
  void Fault(uint16_t code);
  void ClearFault();  // FAULT down, unless the emergency stop is engaged
  void LightsOff(double t);
  void ProjectorOff(double t);
  void RetargetLight(int i, double t);
  void ProjectorChanged(double t, int before);
  int ShownPattern() const;
  uint16_t Status(double t) const;
  int32_t PositionRegister(double t) const;
  uint16_t ReadInputRegister(uint16_t address, double t) const;
  uint8_t ApplyCommand(uint16_t command, double t);

  RigModelOptions options_;
  std::function<double()> clock_;
  std::mutex mutex_;
  std::mt19937_64 rng_;

  uint16_t holding_[rig::kHoldingCount] = {};
  bool coils_[rig::kCoilCount] = {};
  bool emergency_stop_ = false;

  // Motion.
  std::vector<Segment> segments_;
  double motion_start_ = 0;   // when the pending move's motion begins (after the start delay)
  bool move_active_ = false;  // a move or homing not yet finished or abandoned
  bool move_homing_ = false;
  bool move_interrupted_ = false;
  uint16_t move_seq_ = 0;
  double goal_ = 0;              // true angle the move ends at
  double stall_at_ = -1;         // real time of an injected stall, < 0: none
  double rest_position_ = 0;     // true angle when no segments apply
  double stopped_at_ = 0;        // when the table last came to rest
  bool at_goal_ = false;         // rest position is the last move's goal
  bool homed_ = false;
  double encoder_zero_ = 0;      // POSITION = true angle - encoder_zero_
  uint16_t last_done_seq_ = 0;
  uint16_t fault_ = 0;
  double fault_clear_at_ = -1;   // real time a pending CLEAR_FAULT takes effect, < 0: none

  double last_request_ = 0;
  bool watchdog_fired_ = false;

  Ramp lights_[rig::kMaxLights];
  int projector_from_ = 0, projector_to_ = 0;
  double projector_changed_ = -1e9;
};

}  // namespace matscan
