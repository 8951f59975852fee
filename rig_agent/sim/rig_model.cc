#include "rig_agent/sim/rig_model.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>

namespace matscan {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();
// POSITION resolves hundredths of a degree: a table this close is at its goal.
constexpr double kAtGoalDeg = 0.005;

bool InRange(uint16_t address, uint16_t count, uint16_t lo, uint16_t hi_exclusive) {
  return address >= lo && static_cast<uint32_t>(address) + count <= hi_exclusive;
}

bool HoldingMapped(uint16_t a) {
  return a <= rig::kWatchdogMs || (a >= rig::kLightLevel && a <= rig::kLightRampMs) || a == rig::kProjectorPattern;
}
bool InputMapped(uint16_t a) {
  return a <= rig::kProtocolVersion || (a >= rig::kLightActual && a < rig::kLightActual + rig::kMaxLights);
}

bool AllMapped(uint16_t address, uint16_t count, bool (*mapped)(uint16_t)) {
  for (uint32_t a = address; a < static_cast<uint32_t>(address) + count; ++a) {
    if (a > 0xffff || !mapped(static_cast<uint16_t>(a))) return false;
  }
  return true;
}

int32_t Int32(uint16_t high, uint16_t low) {
  return static_cast<int32_t>((static_cast<uint32_t>(high) << 16) | low);
}

}  // namespace

std::string RigModelOptions::Check() const {
  if (lights < 1 || lights > rig::kMaxLights) return "lights must be in 1..8";
  if (patterns < 2 || patterns > 65535) return "patterns must be in 2..65535";
  if (!(time_scale > 0 && time_scale <= 1000)) return "time_scale must be in (0, 1000]";
  if (!(projector_settle_ms >= 0 && projector_settle_ms <= 10000)) return "projector_settle_ms must be in 0..10000";
  if (!(initial_angle_deg >= 0 && initial_angle_deg < 360)) return "initial_angle_deg must be in [0, 360)";
  if (!(stall_probability >= 0 && stall_probability <= 1)) return "stall_probability must be in 0..1";
  if (!(fault_clear_ms >= 0 && fault_clear_ms <= 60000)) return "fault_clear_ms must be in 0..60000";
  return "";
}

double RigModel::Ramp::At(double t) const {
  if (duration <= 0 || t >= t0 + duration) return to;
  if (t <= t0) return from;
  return from + (to - from) * (t - t0) / duration;
}

RigModel::RigModel(const RigModelOptions& options, std::function<double()> clock)
    : options_(options), clock_(std::move(clock)), rng_(options.seed) {
  if (std::string e = options.Check(); !e.empty()) throw std::invalid_argument("RigModelOptions." + e);
  holding_[rig::kSpeed] = rig::kDefaultSpeed;
  holding_[rig::kAccel] = rig::kDefaultAccel;
  holding_[rig::kLightRampMs] = options.light_ramp_ms;
  rest_position_ = options.initial_angle_deg;
  // The encoder counts from where the table stood at power-up.
  encoder_zero_ = options.initial_angle_deg;
  const double now = clock_();
  last_request_ = now;
  stopped_at_ = now;
}

// ---------------------------------------------------------------- motion

double RigModel::MotionEnd() const {
  if (segments_.empty()) return motion_start_;
  const Segment& s = segments_.back();
  return s.t0 + s.duration;
}

double RigModel::PositionAt(double t) const {
  if (segments_.empty()) return rest_position_;
  if (t <= segments_.front().t0) return segments_.front().p0;
  for (const Segment& s : segments_) {
    const double dt = std::min(t - s.t0, s.duration);
    if (t < s.t0 + s.duration || &s == &segments_.back()) return s.p0 + s.v0 * dt + 0.5 * s.a * dt * dt;
  }
  return rest_position_;
}

double RigModel::VelocityAt(double t) const {
  for (const Segment& s : segments_) {
    if (t >= s.t0 && t < s.t0 + s.duration) return s.v0 + s.a * (t - s.t0);
  }
  return 0;
}

bool RigModel::Moving(double t) const {
  return move_active_ && !segments_.empty() && t >= segments_.front().t0 && t < MotionEnd();
}

bool RigModel::Pending(double t) const { return move_active_ && t < motion_start_; }

void RigModel::StartMove(double t, double distance, bool homing) {
  const double scale = options_.time_scale;
  std::uniform_real_distribution<double> delay(rig::kMovingDelayMinS, rig::kMovingDelayMaxS);
  motion_start_ = t + delay(rng_) * scale;
  const double start = rest_position_;
  goal_ = start + distance;
  move_active_ = true;
  move_homing_ = homing;
  move_interrupted_ = false;
  move_seq_ = holding_[rig::kMoveSeq];
  at_goal_ = false;
  segments_.clear();
  stall_at_ = -1;
  const double d = std::abs(distance);
  if (d == 0) return;  // completes when the start delay is over; MOVING never rises
  // Trapezoid on the real axis: v and a of the physical rig, time scaled.
  const double v = holding_[rig::kSpeed] / 10.0 / scale;
  const double a = holding_[rig::kAccel] / (scale * scale);
  const double sign = distance > 0 ? 1 : -1;
  double t_acc = v / a, d_acc = 0.5 * a * t_acc * t_acc;
  double t_cruise = 0;
  if (2 * d_acc >= d) {  // triangular: never reaches SPEED
    t_acc = std::sqrt(d / a);
    d_acc = d / 2;
  } else {
    t_cruise = (d - 2 * d_acc) / v;
  }
  const double peak = a * t_acc;
  double t0 = motion_start_, p = start;
  segments_.push_back({t0, t_acc, p, 0, sign * a});
  t0 += t_acc;
  p += sign * d_acc;
  if (t_cruise > 0) {
    segments_.push_back({t0, t_cruise, p, sign * peak, 0});
    t0 += t_cruise;
    p += sign * peak * t_cruise;
  }
  segments_.push_back({t0, t_acc, p, sign * peak, -sign * a});
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  if (options_.stall_probability > 0 && unit(rng_) < options_.stall_probability) {
    stall_at_ = motion_start_ + unit(rng_) * (MotionEnd() - motion_start_);
  }
}

void RigModel::StopSmoothly(double t) {
  if (!move_active_) return;
  stall_at_ = -1;
  move_interrupted_ = true;
  if (Pending(t) || segments_.empty() || t < segments_.front().t0) {
    StopDead(t);
    return;
  }
  const double p = PositionAt(t), v = VelocityAt(t);
  if (v == 0) {
    StopDead(t);
    return;
  }
  const double a = holding_[rig::kAccel] / (options_.time_scale * options_.time_scale);
  segments_ = {{t, std::abs(v) / a, p, v, v > 0 ? -a : a}};
}

void RigModel::StopDead(double t) {
  rest_position_ = PositionAt(t);
  segments_.clear();
  stall_at_ = -1;
  move_active_ = false;
  move_interrupted_ = true;
  stopped_at_ = t;
  at_goal_ = std::abs(rest_position_ - goal_) < kAtGoalDeg;
}

void RigModel::FinishMotionUpTo(double t) {
  if (!move_active_ || MotionEnd() > t) return;
  const double end = MotionEnd();
  if (move_interrupted_) {
    rest_position_ = PositionAt(end);
    at_goal_ = std::abs(rest_position_ - goal_) < kAtGoalDeg;
  } else {
    rest_position_ = goal_;  // exactly, not the sum of the segments
    at_goal_ = true;
    last_done_seq_ = move_seq_;
    if (move_homing_) {
      homed_ = true;
      encoder_zero_ = goal_;
    }
  }
  segments_.clear();
  move_active_ = false;
  stopped_at_ = end;
}

void RigModel::Fault(uint16_t code) {
  // A fault while a slow CLEAR_FAULT is pending is a new one: it stands, and
  // the pending clear (of the old one) is void.
  if (code == rig::kEmergencyStop || fault_ == rig::kNoFault || fault_clear_at_ >= 0) {
    fault_ = code;
    fault_clear_at_ = -1;
  }
}

void RigModel::ClearFault() { fault_ = emergency_stop_ ? rig::kEmergencyStop : rig::kNoFault; }

// ---------------------------------------------------------------- lights, projector

void RigModel::RetargetLight(int i, double t) {
  const double target =
      (i < options_.lights && coils_[rig::kLightOnCoil + i] && !emergency_stop_) ? holding_[rig::kLightLevel + i] : 0;
  Ramp& r = lights_[i];
  if (r.to == target) return;
  r = {t, r.At(t), target, holding_[rig::kLightRampMs] / 1000.0 * options_.time_scale};
}

void RigModel::LightsOff(double t) {
  for (int i = 0; i < rig::kMaxLights; ++i) {
    coils_[rig::kLightOnCoil + i] = false;
    RetargetLight(i, t);
  }
}

int RigModel::ShownPattern() const {
  return coils_[rig::kProjectorOnCoil] && !emergency_stop_ ? holding_[rig::kProjectorPattern] : 0;
}

void RigModel::ProjectorChanged(double t, int before) {
  if (ShownPattern() == before) return;
  projector_from_ = before;
  projector_to_ = ShownPattern();
  projector_changed_ = t;
}

void RigModel::ProjectorOff(double t) {
  const int before = ShownPattern();
  coils_[rig::kProjectorOnCoil] = false;
  ProjectorChanged(t, before);
}

// ---------------------------------------------------------------- time

void RigModel::Advance(double now) {
  for (;;) {
    const uint16_t watchdog_ms = holding_[rig::kWatchdogMs];
    const double t_watchdog = watchdog_ms != 0 && !watchdog_fired_ ? last_request_ + watchdog_ms / 1000.0 : kInf;
    const double t_stall = stall_at_ >= 0 && move_active_ ? stall_at_ : kInf;
    const double t_clear = fault_clear_at_ >= 0 ? fault_clear_at_ : kInf;
    const double t = std::min({t_watchdog, t_stall, t_clear});
    if (t > now) break;
    FinishMotionUpTo(t);
    if (t == t_clear) {
      fault_clear_at_ = -1;
      ClearFault();
    } else if (t == t_stall) {
      // Lost steps: the table stops where it is; the count no longer matches it.
      StopDead(t);
      homed_ = false;
      std::uniform_real_distribution<double> slip(0.2, 2.0);
      encoder_zero_ += (rng_() & 1 ? 1 : -1) * slip(rng_);
      Fault(rig::kStall);
    } else {
      watchdog_fired_ = true;
      StopSmoothly(t);
      LightsOff(t);
      ProjectorOff(t);
      Fault(rig::kWatchdog);
    }
  }
  FinishMotionUpTo(now);
}

void RigModel::Touch() {
  std::lock_guard<std::mutex> lock(mutex_);
  const double now = clock_();
  Advance(now);  // a watchdog that expired before this request fires first
  last_request_ = now;
  watchdog_fired_ = false;
}

// ---------------------------------------------------------------- registers

uint16_t RigModel::Status(double t) const {
  uint16_t s = 0;
  if (fault_ == rig::kNoFault && !emergency_stop_) s |= rig::kReady;
  if (homed_) s |= rig::kHomed;
  if (Moving(t)) s |= rig::kMoving;
  if (!move_active_ && homed_ && at_goal_ && t >= stopped_at_ + rig::kInPositionDelayS * options_.time_scale) {
    s |= rig::kInPosition;
  }
  if (fault_ != rig::kNoFault) s |= rig::kFault;
  bool settled = true;
  for (const Ramp& r : lights_) settled &= r.Done(t);
  if (settled) s |= rig::kLightsSettled;
  if (t >= projector_changed_ + options_.projector_settle_ms / 1000.0 * options_.time_scale) {
    s |= rig::kProjectorSettled;
  }
  return s;
}

int32_t RigModel::PositionRegister(double t) const {
  const long long hundredths = std::llround((PositionAt(t) - encoder_zero_) * 100.0);
  long long wrapped = hundredths % 36000;
  if (wrapped < 0) wrapped += 36000;
  return static_cast<int32_t>(wrapped);
}

uint16_t RigModel::ReadInputRegister(uint16_t a, double t) const {
  switch (a) {
    case rig::kStatus:
      return Status(t);
    case rig::kPosition:
      return static_cast<uint16_t>(static_cast<uint32_t>(PositionRegister(t)) >> 16);
    case rig::kPosition + 1:
      return static_cast<uint16_t>(static_cast<uint32_t>(PositionRegister(t)) & 0xffff);
    case rig::kFaultCode:
      return fault_;
    case rig::kLastDoneSeq:
      return last_done_seq_;
    case rig::kLightCount:
      return static_cast<uint16_t>(options_.lights);
    case rig::kProtocolVersion:
      return rig::kProtocolVersionValue;
    default:
      break;
  }
  const int i = a - rig::kLightActual;
  if (i >= 0 && i < options_.lights) return static_cast<uint16_t>(std::lround(lights_[i].At(t)));
  return 0;
}

uint8_t RigModel::ReadHolding(uint16_t address, uint16_t count, std::vector<uint16_t>* values) {
  if (count == 0 || !AllMapped(address, count, HoldingMapped)) return rig::kIllegalDataAddress;
  std::lock_guard<std::mutex> lock(mutex_);
  Advance(clock_());
  // COMMAND is taken as it is written, so it always reads 0.
  values->assign(holding_ + address, holding_ + address + count);
  return rig::kOk;
}

uint8_t RigModel::ReadInput(uint16_t address, uint16_t count, std::vector<uint16_t>* values) {
  if (count == 0 || !AllMapped(address, count, InputMapped)) return rig::kIllegalDataAddress;
  std::lock_guard<std::mutex> lock(mutex_);
  const double now = clock_();
  Advance(now);
  values->resize(count);
  for (uint16_t i = 0; i < count; ++i) (*values)[i] = ReadInputRegister(address + i, now);
  return rig::kOk;
}

uint8_t RigModel::ReadCoils(uint16_t address, uint16_t count, std::vector<uint16_t>* values) {
  if (count == 0 || !InRange(address, count, 0, rig::kCoilCount)) return rig::kIllegalDataAddress;
  std::lock_guard<std::mutex> lock(mutex_);
  Advance(clock_());
  values->resize(count);
  for (uint16_t i = 0; i < count; ++i) (*values)[i] = coils_[address + i] ? 1 : 0;
  return rig::kOk;
}

uint8_t RigModel::ReadDiscrete(uint16_t address, uint16_t count, std::vector<uint16_t>* values) {
  if (count == 0 || !InRange(address, count, 0, rig::kDiscreteCount)) return rig::kIllegalDataAddress;
  std::lock_guard<std::mutex> lock(mutex_);
  values->assign(count, emergency_stop_ ? 1 : 0);
  return rig::kOk;
}

uint8_t RigModel::WriteHolding(uint16_t address, const std::vector<uint16_t>& values) {
  const uint16_t count = static_cast<uint16_t>(values.size());
  if (values.empty() || values.size() > 0xffff || !AllMapped(address, count, HoldingMapped)) {
    return rig::kIllegalDataAddress;
  }
  std::lock_guard<std::mutex> lock(mutex_);
  const double now = clock_();
  Advance(now);
  // Validate the whole request against the registers as they would be.
  uint16_t next[rig::kHoldingCount];
  std::copy(holding_, holding_ + rig::kHoldingCount, next);
  for (uint16_t i = 0; i < count; ++i) next[address + i] = values[i];
  auto written = [&](uint16_t reg) { return reg >= address && reg < address + count; };
  if (written(rig::kCommand) && next[rig::kCommand] > rig::kClearFault) return rig::kIllegalDataValue;
  if (written(rig::kTarget) || written(rig::kTarget + 1)) {
    const int32_t target = Int32(next[rig::kTarget], next[rig::kTarget + 1]);
    if (target < 0 || target > 35999) return rig::kIllegalDataValue;
  }
  if (written(rig::kSpeed) && (next[rig::kSpeed] == 0 || next[rig::kSpeed] > 3600)) return rig::kIllegalDataValue;
  if (written(rig::kAccel) && (next[rig::kAccel] == 0 || next[rig::kAccel] > 720)) return rig::kIllegalDataValue;
  for (int i = 0; i < rig::kMaxLights; ++i) {
    if (written(rig::kLightLevel + i) && next[rig::kLightLevel + i] > 1000) return rig::kIllegalDataValue;
  }
  if (written(rig::kProjectorPattern) && next[rig::kProjectorPattern] >= options_.patterns) {
    return rig::kIllegalDataValue;
  }
  const uint16_t command = written(rig::kCommand) ? next[rig::kCommand] : 0;
  if ((command == rig::kMove || command == rig::kHome) && move_active_) return rig::kServerDeviceBusy;

  // Apply: everything but COMMAND, then COMMAND. Setting the watchdog starts
  // its count now (as a request to this controller always does).
  if (written(rig::kWatchdogMs)) {
    last_request_ = now;
    watchdog_fired_ = false;
  }
  const int before = ShownPattern();
  next[rig::kCommand] = 0;
  std::copy(next, next + rig::kHoldingCount, holding_);
  for (int i = 0; i < rig::kMaxLights; ++i) RetargetLight(i, now);
  ProjectorChanged(now, before);
  if (command != 0) return ApplyCommand(command, now);
  return rig::kOk;
}

uint8_t RigModel::ApplyCommand(uint16_t command, double t) {
  switch (command) {
    case rig::kMove: {
      if (fault_ != rig::kNoFault || emergency_stop_) return rig::kOk;  // refused; the fault says why
      if (!homed_) {
        Fault(rig::kNotHomed);
        return rig::kOk;
      }
      const int32_t target = Int32(holding_[rig::kTarget], holding_[rig::kTarget + 1]);
      if (target < 0 || target > 35999) {  // unreachable through WriteHolding's checks
        Fault(rig::kTargetOutOfRange);
        return rig::kOk;
      }
      const double encoder = rest_position_ - encoder_zero_;
      double delta = std::fmod(target / 100.0 - encoder, 360.0);
      if (delta > 180) delta -= 360;
      if (delta <= -180) delta += 360;
      StartMove(t, delta, false);
      return rig::kOk;
    }
    case rig::kHome: {
      if (fault_ != rig::kNoFault || emergency_stop_) return rig::kOk;
      // Backwards to the switch at true angle 0.
      double back = std::fmod(rest_position_, 360.0);
      if (back < 0) back += 360;
      StartMove(t, -back, true);
      return rig::kOk;
    }
    case rig::kStop:
      StopSmoothly(t);
      return rig::kOk;
    case rig::kClearFault:
      if (options_.fault_clear_ms > 0 && fault_ != rig::kNoFault) {
        if (fault_clear_at_ < 0) fault_clear_at_ = t + options_.fault_clear_ms / 1000.0 * options_.time_scale;
      } else {
        ClearFault();
      }
      return rig::kOk;
    default:
      return rig::kOk;
  }
}

uint8_t RigModel::WriteCoils(uint16_t address, const std::vector<uint16_t>& values) {
  const uint16_t count = static_cast<uint16_t>(values.size());
  if (values.empty() || values.size() > 0xffff || !InRange(address, count, 0, rig::kCoilCount)) {
    return rig::kIllegalDataAddress;
  }
  std::lock_guard<std::mutex> lock(mutex_);
  const double now = clock_();
  Advance(now);
  const int before = ShownPattern();
  for (uint16_t i = 0; i < count; ++i) {
    // The emergency stop holds every output off.
    coils_[address + i] = values[i] != 0 && !emergency_stop_;
  }
  for (int i = 0; i < rig::kMaxLights; ++i) RetargetLight(i, now);
  ProjectorChanged(now, before);
  return rig::kOk;
}

void RigModel::SetEmergencyStop(bool pressed) {
  std::lock_guard<std::mutex> lock(mutex_);
  const double now = clock_();
  Advance(now);
  if (pressed == emergency_stop_) return;
  if (pressed) {
    if (move_active_) StopDead(now);
    LightsOff(now);
    ProjectorOff(now);
    emergency_stop_ = true;
    Fault(rig::kEmergencyStop);
  } else {
    emergency_stop_ = false;  // the fault stays until COMMAND 4
  }
}

void RigModel::StallNow() {
  std::lock_guard<std::mutex> lock(mutex_);
  const double now = clock_();
  Advance(now);
  if (!Moving(now)) return;
  stall_at_ = now;
  Advance(now);
}

RigSnapshot RigModel::Snapshot() {
  std::lock_guard<std::mutex> lock(mutex_);
  const double now = clock_();
  Advance(now);
  RigSnapshot s;
  s.time_s = now;
  double angle = std::fmod(PositionAt(now), 360.0);
  if (angle < 0) angle += 360;
  s.angle_deg = angle;
  s.velocity_deg_s = VelocityAt(now) * options_.time_scale;
  s.status = Status(now);
  s.fault_code = fault_;
  s.position = PositionRegister(now);
  s.last_done_seq = last_done_seq_;
  for (int i = 0; i < options_.lights; ++i) {
    s.light_levels.push_back(lights_[i].At(now) / 1000.0);
    s.light_on.push_back(coils_[rig::kLightOnCoil + i]);
  }
  s.projector_on = coils_[rig::kProjectorOnCoil];
  s.projector_pattern = holding_[rig::kProjectorPattern];
  const double settle = options_.projector_settle_ms / 1000.0 * options_.time_scale;
  const double f = settle <= 0 ? 1.0 : std::clamp((now - projector_changed_) / settle, 0.0, 1.0);
  if (f < 1 && projector_from_ != 0) s.projector.push_back({projector_from_, 1 - f});
  if (f > 0 && projector_to_ != 0) s.projector.push_back({projector_to_, f});
  s.emergency_stop = emergency_stop_;
  return s;
}

}  // namespace matscan
