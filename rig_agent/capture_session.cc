#include "rig_agent/capture_session.h"

#include <algorithm>
#include <cmath>
#include <thread>

namespace matscan::rig {
namespace {

using Clock = std::chrono::steady_clock;
double Seconds(Clock::duration d) { return std::chrono::duration<double>(d).count(); }

double AngleGap(double a_deg, double b_deg) {
  double d = std::fmod(std::abs(a_deg - b_deg), 360.0);
  return std::min(d, 360.0 - d);
}

class Session {
 public:
  Session(RigClient& rig, CameraClient& camera, Spool& spool, const SessionOptions& options,
          const std::atomic<bool>& stop)
      : rig_(rig), camera_(camera), spool_(spool), o_(options), stop_(stop) {}

  SessionReport Run() {
    const auto t0 = Clock::now();
    const CapturePlan& plan = spool_.manifest().plan();
    Prepare(plan);
    for (const PlannedFrame& frame : FrameSequence(plan)) {
      CheckStop();
      if (spool_.Has(frame)) {
        ++report_.frames_resumed;
        continue;
      }
      Take(frame, plan.exposure_ms());
    }
    if (!rig_.SafeOff()) throw RigConnectionError("rig: could not switch the lights off at the end");
    if (o_.watchdog_ms > 0) rig_.SetWatchdog(0);
    spool_.Complete();
    report_.seconds = Seconds(Clock::now() - t0);
    report_.rig_requests = rig_.requests();
    report_.reconnects = rig_.reconnects();
    return report_;
  }

 private:
  void CheckStop() {
    if (stop_.load()) throw CaptureInterrupted("interrupted");
  }

  void Fault(const RigStatus& s, const std::string& during) {
    throw CaptureAborted("rig fault during " + during + ": " + FaultName(s.fault_code));
  }

  // Polls STATUS until `done` holds; a fault aborts (unless the wait is for
  // the fault itself to clear), a timeout aborts.
  template <typename Pred>
  RigStatus WaitFor(Pred done, std::chrono::milliseconds timeout, const std::string& what,
                    bool fault_aborts = true) {
    const auto deadline = Clock::now() + timeout;
    for (;;) {
      const RigStatus s = rig_.ReadStatus();
      if (fault_aborts && s.fault) Fault(s, what);
      if (done(s)) return s;
      if (Clock::now() > deadline) throw CaptureAborted("rig: timed out waiting for " + what);
      CheckStop();
      std::this_thread::sleep_for(o_.poll);
    }
  }

  void Prepare(const CapturePlan& plan) {
    RigStatus s = rig_.ReadStatus();
    if (s.protocol_version != 1) {
      throw CaptureAborted("rig speaks protocol version " + std::to_string(s.protocol_version) + ", not 1");
    }
    uint32_t needed = 0;
    for (const PlannedLight& l : plan.lights()) needed = std::max(needed, l.light() + 1);
    if (s.light_count < needed) {
      throw CaptureAborted("rig has " + std::to_string(s.light_count) + " lights, the plan uses " + std::to_string(needed));
    }
    if (rig_.EmergencyStop()) throw CaptureAborted("rig: emergency stop is engaged");
    // Our watchdog before the fault is cleared: one an earlier run left armed
    // (perhaps much shorter) would go on counting while a slow controller
    // clears, and a pause of ours past it would fault the rig again and void
    // the clear.
    if (o_.watchdog_ms > 0) rig_.SetWatchdog(o_.watchdog_ms);
    if (s.fault) {
      rig_.Command(reg::kClearFault);
      // A controller may take a few polls to clear it.
      s = WaitFor([](const RigStatus& st) { return !st.fault; }, o_.settle_timeout, "the fault to clear",
                  /*fault_aborts=*/false);
    }
    if (!rig_.SafeOff()) throw RigConnectionError("rig: could not switch lights and projector off");
    rig_.ReadMotion(&speed_, &accel_);
    // A move an earlier run left behind (killed mid-move, or its command
    // still before MOVING rises, which STATUS cannot show) would answer our
    // first command "busy" for as long as it lasts: the session takes the
    // table over by stopping it. STOP is always taken and leaves a table at
    // rest as it is; braking takes at most SPEED / ACCEL.
    rig_.Command(reg::kStop);
    s = WaitFor([](const RigStatus& st) { return !st.moving; }, MotionTimeout(0), "the table to stop");
    if (!s.homed) {
      const auto t = Clock::now();
      rig_.Command(reg::kHome);
      s = WaitFor([](const RigStatus& st) { return st.homed && !st.moving; }, o_.home_timeout, "homing");
      report_.motion_seconds += Seconds(Clock::now() - t);
    }
    seq_ = s.last_done_seq;
  }

  // How long a motion of `degrees` (and braking to rest) may take: its
  // trapezoid's time at the rig's SPEED and ACCEL, generously.
  std::chrono::milliseconds MotionTimeout(double degrees) const {
    const double v = std::max(1, static_cast<int>(speed_)) / 10.0, a = std::max(1, static_cast<int>(accel_));
    const double t_move = degrees / v + v / a;
    return std::chrono::milliseconds(static_cast<int64_t>(1000 * (o_.move_timeout_factor * t_move + 5)));
  }

  void MoveTo(double angle) {
    const int32_t target = static_cast<int32_t>(std::lround(angle * 100)) % 36000;
    if (have_target_ && target == target_ && in_position_) return;
    const auto t = Clock::now();
    seq_ = static_cast<uint16_t>(seq_ + 1);
    rig_.WriteTarget(target);
    rig_.WriteMoveSeq(seq_);
    try {
      rig_.Command(reg::kMove);
    } catch (const RigFaultError& e) {
      const RigStatus s = rig_.ReadStatus();
      if (s.fault) Fault(s, "the move to " + std::to_string(angle) + " deg");
      throw CaptureAborted(std::string("rig refused the move to ") + std::to_string(angle) + " deg: " + e.what());
    }
    const auto timeout = MotionTimeout(360.0);  // the longest way round
    const uint16_t seq = seq_;
    WaitFor([seq](const RigStatus& st) { return st.last_done_seq == seq && st.in_position; },
            timeout, "the move to " + std::to_string(angle) + " deg");
    report_.motion_seconds += Seconds(Clock::now() - t);
    ++report_.moves;
    target_ = target;
    have_target_ = true;
    in_position_ = true;
  }

  // The frame's light at its level, and exactly it on. With coils_known the
  // coils are written only if our record says they differ; without, always
  // (a stale write may have changed them behind our back).
  void WriteLight(const PlannedFrame& f, bool coils_known) {
    rig_.SetLightLevel(static_cast<int>(f.light), static_cast<uint16_t>(f.level));
    const uint8_t mask = static_cast<uint8_t>(1u << f.light);
    if (!coils_known || lights_ != mask) {
      rig_.SetLights(mask);
      lights_ = mask;
    }
  }

  void Illuminate(const PlannedFrame& f) {
    if (f.kind == CapturedFrame::PATTERN) {
      if (lights_ != 0) {
        rig_.SetLights(0);
        lights_ = 0;
      }
      if (!projector_on_) {
        rig_.SetProjectorOn(true);
        projector_on_ = true;
      }
      rig_.SetProjectorPattern(static_cast<uint16_t>(f.pattern));
    } else {
      if (projector_on_) {
        rig_.SetProjectorPattern(0);
        rig_.SetProjectorOn(false);
        projector_on_ = false;
      }
      WriteLight(f, /*coils_known=*/true);
    }
    const auto t = Clock::now();
    WaitFor([](const RigStatus& st) { return st.lights_settled && st.projector_settled; }, o_.settle_timeout,
            "the illumination to settle");
    if (f.kind == CapturedFrame::LIGHT) {
      // LIGHTS_SETTLED says the ramp is over; check it reached the planned
      // level. A request the network delayed past our timeout is still
      // carried out when it arrives, after the retry: a stale write can undo
      // this frame's. So the level and the coils are written again (both
      // are idempotent) whenever the light is found settled elsewhere.
      const auto deadline = Clock::now() + o_.settle_timeout;
      while (rig_.LightActual(static_cast<int>(f.light)) != f.level) {
        if (Clock::now() > deadline) throw CaptureAborted("rig: light " + std::to_string(f.light) + " does not reach its level");
        CheckStop();
        if (const RigStatus st = rig_.ReadStatus(); st.lights_settled) WriteLight(f, /*coils_known=*/false);
        std::this_thread::sleep_for(o_.poll);
      }
    }
    report_.settle_seconds += Seconds(Clock::now() - t);
  }

  void Take(const PlannedFrame& f, double exposure_ms) {
    for (int attempt = 0; attempt < o_.frame_attempts; ++attempt) {
      MoveTo(f.angle_deg);
      Illuminate(f);
      const RigStatus before = rig_.ReadStatus();
      if (before.fault) Fault(before, "frame " + f.file());
      const bool placed = AngleGap(before.position / 100.0, f.angle_deg) <= o_.position_tolerance_deg;
      if (!before.ValidForCapture() || !placed) {
        in_position_ = false;  // re-command the move
        ++report_.retakes;
        continue;
      }
      const auto t = Clock::now();
      // An exposure (or a slow camera) may outlast the watchdog: while the
      // camera works the controller is polled - fed - and a fault or the
      // operator's stop ends the wait at once.
      const auto every = std::chrono::milliseconds(
          o_.watchdog_ms > 0 ? std::clamp(o_.watchdog_ms / 4, 1, 50) : 50);
      const CapturedImage image = camera_.Capture(
          exposure_ms,
          [&] {
            CheckStop();
            if (const RigStatus during = rig_.ReadStatus(); during.fault) Fault(during, "frame " + f.file());
          },
          every);
      report_.camera_seconds += Seconds(Clock::now() - t);
      const RigStatus after = rig_.ReadStatus();
      if (after.fault) Fault(after, "frame " + f.file());
      if (!after.ValidForCapture() || after.position != before.position) {
        in_position_ = false;
        ++report_.retakes;
        continue;
      }
      spool_.Add(f, image.png, before.position / 100.0, image.timestamp_us, image.request_id);
      ++report_.frames_taken;
      return;
    }
    throw CaptureAborted("rig: frame " + f.file() + " could not be taken with the rig settled in " +
                         std::to_string(o_.frame_attempts) + " attempts");
  }

  RigClient& rig_;
  CameraClient& camera_;
  Spool& spool_;
  const SessionOptions& o_;
  const std::atomic<bool>& stop_;
  SessionReport report_;
  uint16_t seq_ = 0, speed_ = 300, accel_ = 60;
  int32_t target_ = 0;
  bool have_target_ = false, in_position_ = false, projector_on_ = false;
  uint8_t lights_ = 0;
};

}  // namespace

std::string SessionOptions::Check() const {
  if (poll.count() < 0) return "poll must be >= 0";
  if (settle_timeout.count() <= 0 || home_timeout.count() <= 0) return "timeouts must be > 0";
  if (!(move_timeout_factor >= 1)) return "move_timeout_factor must be >= 1";
  if (frame_attempts < 1) return "frame_attempts must be >= 1";
  if (!(position_tolerance_deg > 0)) return "position_tolerance_deg must be > 0";
  return "";
}

SessionReport RunCapture(RigClient& rig, CameraClient& camera, Spool& spool, const SessionOptions& options,
                         const std::atomic<bool>& stop) {
  if (std::string e = options.Check(); !e.empty()) throw std::invalid_argument("session options: " + e);
  Session session(rig, camera, spool, options, stop);
  try {
    return session.Run();
  } catch (const CaptureAborted& e) {
    rig.SafeOff();
    spool.Abort(e.what());
    throw;
  } catch (const RigFaultError& e) {
    // The controller refused a request the contract says it takes.
    rig.SafeOff();
    spool.Abort(e.what());
    throw CaptureAborted(e.what());
  } catch (...) {
    // Interrupted, connection lost, camera gone: everything off (if the rig
    // can still be reached; otherwise its watchdog does it) and the spool
    // left IN_PROGRESS for the next run to resume.
    rig.SafeOff();
    throw;
  }
}

}  // namespace matscan::rig
