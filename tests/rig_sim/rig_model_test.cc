// The controller's physics and registers on a manual clock: every timing
// rule of the contract checked to the millisecond, without waiting.

#include "rig_agent/sim/rig_model.h"

#include <gtest/gtest.h>

#include <cmath>

namespace matscan {
namespace {

using namespace rig;

class RigModelTest : public ::testing::Test {
 protected:
  void Make(RigModelOptions options = {}) {
    model_ = std::make_unique<RigModel>(options, [this] { return now_; });
  }
  void SetUp() override { Make(); }

  uint16_t Input(uint16_t address) {
    std::vector<uint16_t> v;
    EXPECT_EQ(model_->ReadInput(address, 1, &v), kOk);
    return v.at(0);
  }
  uint16_t Holding(uint16_t address) {
    std::vector<uint16_t> v;
    EXPECT_EQ(model_->ReadHolding(address, 1, &v), kOk);
    return v.at(0);
  }
  uint16_t Status() { return Input(kStatus); }
  int32_t Position() {
    std::vector<uint16_t> v;
    EXPECT_EQ(model_->ReadInput(kPosition, 2, &v), kOk);
    return static_cast<int32_t>((static_cast<uint32_t>(v[0]) << 16) | v[1]);
  }
  uint8_t Write(uint16_t address, std::vector<uint16_t> values) { return model_->WriteHolding(address, values); }
  uint8_t Command(uint16_t c) { return Write(kCommand, {c}); }
  uint8_t MoveTo(int32_t hundredths, uint16_t seq) {
    const uint32_t u = static_cast<uint32_t>(hundredths);
    EXPECT_EQ(Write(kTarget, {static_cast<uint16_t>(u >> 16), static_cast<uint16_t>(u & 0xffff)}), kOk);
    EXPECT_EQ(Write(kMoveSeq, {seq}), kOk);
    return Command(kMove);
  }
  // Steps the clock by `dt` until `bit` of STATUS is `value`; returns the time.
  double Until(uint16_t bit, bool value, double dt = 0.0005, double limit = 100) {
    const double start = now_;
    while (((Status() & bit) != 0) != value) {
      now_ += dt;
      if (now_ - start > limit) {
        ADD_FAILURE() << "status bit " << bit << " never became " << value;
        return now_;
      }
    }
    return now_;
  }
  void Home() {
    ASSERT_EQ(Command(kHome), kOk);
    Until(kHomed, true, 0.01);
    Until(kInPosition, true, 0.01);
  }

  double now_ = 0;
  std::unique_ptr<RigModel> model_;
};

TEST_F(RigModelTest, PowersUpReadyUnhomedWithTheContractsDefaults) {
  EXPECT_EQ(Input(kProtocolVersion), 1);
  EXPECT_EQ(Input(kLightCount), 6);
  EXPECT_EQ(Holding(kSpeed), 300);
  EXPECT_EQ(Holding(kAccel), 60);
  EXPECT_EQ(Holding(kCommand), 0);
  EXPECT_EQ(Holding(kWatchdogMs), 0);
  const uint16_t s = Status();
  EXPECT_TRUE(s & kReady);
  EXPECT_FALSE(s & (kHomed | kMoving | kInPosition | kFault));
  EXPECT_TRUE(s & kLightsSettled);
  EXPECT_TRUE(s & kProjectorSettled);
  EXPECT_EQ(Position(), 0);  // the encoder counts from power-up...
  EXPECT_NEAR(model_->Snapshot().angle_deg, 30, 1e-12);  // ...the table stands at 30 degrees
}

TEST_F(RigModelTest, MovingBeforeHomingFaults0x30) {
  EXPECT_EQ(MoveTo(9000, 1), kOk);
  EXPECT_EQ(Holding(kCommand), 0);  // taken
  EXPECT_TRUE(Status() & kFault);
  EXPECT_FALSE(Status() & kReady);
  EXPECT_EQ(Input(kFaultCode), kNotHomed);
  now_ += 1;
  EXPECT_FALSE(Status() & kMoving);
  EXPECT_NEAR(model_->Snapshot().angle_deg, 30, 1e-12);
  EXPECT_EQ(Command(kClearFault), kOk);
  EXPECT_EQ(Input(kFaultCode), 0);
  EXPECT_TRUE(Status() & kReady);
}

// A slow controller (fault_clear_ms): FAULT stays up for that long after
// CLEAR_FAULT, scaled like every physical duration; a second CLEAR_FAULT
// meanwhile does not restart the wait, and a rig without a fault clears at once.
TEST_F(RigModelTest, ASlowControllerClearsAFaultLater) {
  RigModelOptions o;
  o.fault_clear_ms = 500;
  o.time_scale = 0.5;
  Make(o);
  EXPECT_EQ(Command(kClearFault), kOk);  // nothing to clear
  EXPECT_EQ(Input(kFaultCode), 0);
  EXPECT_EQ(MoveTo(9000, 1), kOk);  // not homed: fault 0x30
  ASSERT_EQ(Input(kFaultCode), kNotHomed);
  EXPECT_EQ(Command(kClearFault), kOk);
  now_ += 0.2;
  EXPECT_EQ(Command(kClearFault), kOk);
  now_ += 0.0499;
  EXPECT_EQ(Input(kFaultCode), kNotHomed);
  EXPECT_TRUE(Status() & kFault);
  now_ += 0.0002;  // 0.25 s after the first CLEAR_FAULT
  EXPECT_EQ(Input(kFaultCode), 0);
  EXPECT_TRUE(Status() & kReady);
  // A new fault while a clear is pending stands: the watchdog (100 real ms)
  // fires 0.1 s into a 0.25 s clear.
  EXPECT_EQ(MoveTo(9000, 2), kOk);
  ASSERT_EQ(Input(kFaultCode), kNotHomed);
  Write(kWatchdogMs, {100});
  EXPECT_EQ(Command(kClearFault), kOk);
  now_ += 0.4;
  EXPECT_EQ(Input(kFaultCode), kWatchdog);
}

TEST_F(RigModelTest, HomingTurnsBackToTheSwitchAndZeroesPosition) {
  Write(kMoveSeq, {7});
  ASSERT_EQ(Command(kHome), kOk);
  const double rise = Until(kMoving, true);
  EXPECT_GE(rise, kMovingDelayMinS - 1e-9);
  EXPECT_LE(rise, kMovingDelayMaxS + 1e-3);
  EXPECT_LT(model_->Snapshot().velocity_deg_s, 0);  // backwards
  const double stop = Until(kMoving, false, 0.001);
  // 30 degrees at 30 deg/s with 60 deg/s^2: 0.5 s up, 0.5 s cruise, 0.5 s down.
  EXPECT_NEAR(stop - rise, 1.5, 0.002);
  EXPECT_TRUE(Status() & kHomed);
  EXPECT_EQ(Position(), 0);
  EXPECT_NEAR(model_->Snapshot().angle_deg, 0, 1e-9);
  EXPECT_EQ(Input(kLastDoneSeq), 7);
  const double in_position = Until(kInPosition, true);
  EXPECT_NEAR(in_position - stop, kInPositionDelayS, 0.0015);
}

TEST_F(RigModelTest, MovesFollowTheTrapezoidAndReportCompletion) {
  Home();
  const double t0 = now_;
  ASSERT_EQ(MoveTo(9000, 42), kOk);
  EXPECT_FALSE(Status() & kInPosition);  // cleared at once
  EXPECT_FALSE(Status() & kMoving);      // ...but MOVING rises late
  const double start = Until(kMoving, true, 1e-6);
  EXPECT_GE(start - t0, 0.020 - 1e-9);
  EXPECT_LE(start - t0, 0.050 + 1e-6);
  EXPECT_NE(Input(kLastDoneSeq), 42);
  // 90 degrees: 0.5 s accelerating to 30 deg/s (7.5 deg), 2.5 s cruising, 0.5 s braking.
  auto expected = [](double t) {
    if (t < 0.5) return 0.5 * 60 * t * t;
    if (t < 3.0) return 7.5 + 30 * (t - 0.5);
    const double u = std::min(t, 3.5) - 3.0;
    return 82.5 + 30 * u - 0.5 * 60 * u * u;
  };
  for (double t : {0.1, 0.5, 1.7, 3.0, 3.2, 3.49}) {
    now_ = start + t;
    EXPECT_NEAR(model_->Snapshot().angle_deg, expected(t), 1e-4) << t;  // the rise is found to 1 us
    EXPECT_NEAR(Position() / 100.0, expected(t), 0.006) << t;
    EXPECT_TRUE(Status() & kMoving);
  }
  now_ = start + 3.5 + 1e-6;
  EXPECT_FALSE(Status() & kMoving);
  EXPECT_EQ(Position(), 9000);
  EXPECT_EQ(Input(kLastDoneSeq), 42);
  EXPECT_FALSE(Status() & kInPosition);
  now_ = start + 3.5 + 0.149;
  EXPECT_FALSE(Status() & kInPosition);
  now_ = start + 3.5 + 0.1501;
  EXPECT_TRUE(Status() & kInPosition);
}

TEST_F(RigModelTest, ShortMovesAreTriangularAndGoTheShorterWay) {
  Home();
  ASSERT_EQ(MoveTo(35000, 1), kOk);  // 10 degrees backwards, not 350 forwards
  const double start = Until(kMoving, true, 0.0001);
  const double stop = Until(kMoving, false, 0.0001);
  // 10 degrees never reach 30 deg/s: 2 sqrt(5/60) s.
  EXPECT_NEAR(stop - start, 2 * std::sqrt(10.0 / 60), 0.0002);
  EXPECT_EQ(Position(), 35000);
  EXPECT_NEAR(model_->Snapshot().angle_deg, 350, 1e-9);
}

TEST_F(RigModelTest, TimeScaleMultipliesEveryPhysicalDuration) {
  RigModelOptions o;
  o.time_scale = 0.01;
  Make(o);
  Home();
  const double t0 = now_;
  ASSERT_EQ(MoveTo(9000, 1), kOk);
  const double start = Until(kMoving, true, 0.000001);
  EXPECT_GE(start - t0, 0.00020 - 1e-9);
  EXPECT_LE(start - t0, 0.00050 + 1e-6);
  const double stop = Until(kMoving, false, 0.00001);
  EXPECT_NEAR(stop - start, 0.035, 0.00002);
  const double settled = Until(kInPosition, true, 0.000001);
  EXPECT_NEAR(settled - stop, 0.0015, 0.00001);
  EXPECT_NEAR(model_->Snapshot().velocity_deg_s, 0, 1e-12);
}

TEST_F(RigModelTest, MoveWhileMovingOrPendingIsBusy) {
  Home();
  ASSERT_EQ(MoveTo(9000, 1), kOk);
  EXPECT_EQ(Command(kMove), kServerDeviceBusy);  // pending, MOVING not yet up
  EXPECT_EQ(Command(kHome), kServerDeviceBusy);
  Until(kMoving, true);
  EXPECT_EQ(Command(kMove), kServerDeviceBusy);
  // A busy write changes nothing, not even the request's other registers.
  EXPECT_EQ(Write(kCommand, {kMove, 0, 100}), kServerDeviceBusy);
  EXPECT_EQ(Holding(kTarget + 1), 9000);
  Until(kMoving, false, 0.01);
  EXPECT_EQ(Input(kLastDoneSeq), 1);
}

TEST_F(RigModelTest, StopBrakesAtAccelAndLeavesTheMoveIncomplete) {
  Home();
  ASSERT_EQ(MoveTo(18000, 5), kOk);
  const double start = Until(kMoving, true, 1e-6);
  now_ = start + 2.0;  // cruising at 30 deg/s, at 7.5 + 45 = 52.5 degrees
  ASSERT_EQ(Command(kStop), kOk);
  const double stop = Until(kMoving, false, 0.0001);
  EXPECT_NEAR(stop - now_, 0, 0.0002);
  EXPECT_NEAR(stop - (start + 2.0), 0.5, 0.0002);      // 30 / 60 s to brake
  EXPECT_NEAR(model_->Snapshot().angle_deg, 60, 1e-4);  // 52.5 + 7.5
  EXPECT_NE(Input(kLastDoneSeq), 5);
  now_ += 1;
  EXPECT_FALSE(Status() & kInPosition);  // not at its target
  EXPECT_FALSE(Status() & kFault);
}

TEST_F(RigModelTest, OneRequestAppliesCommandAfterItsOtherRegisters) {
  Home();
  // COMMAND first in address order, yet it moves to the TARGET of the same request.
  ASSERT_EQ(Write(kCommand, {kMove, 0, 4500, 300, 60, 9}), kOk);
  Until(kMoving, true);
  Until(kMoving, false, 0.001);
  EXPECT_EQ(Position(), 4500);
  EXPECT_EQ(Input(kLastDoneSeq), 9);
}

TEST_F(RigModelTest, ValuesOutOfRangeAnswerIllegalValueAndChangeNothing) {
  Write(kTarget, {0, 1234});
  EXPECT_EQ(Write(kTarget, {0, 36000}), kIllegalDataValue);
  EXPECT_EQ(Write(kTarget + 1, {36000}), kIllegalDataValue);  // one word of the pair
  EXPECT_EQ(Write(kTarget, {0xffff, 0xffff}), kIllegalDataValue);  // -1
  EXPECT_EQ(Write(kTarget, {1}), kIllegalDataValue);               // high word: 65536 + 1234
  EXPECT_EQ(Holding(kTarget), 0);
  EXPECT_EQ(Holding(kTarget + 1), 1234);
  EXPECT_EQ(Write(kSpeed, {0}), kIllegalDataValue);
  EXPECT_EQ(Write(kSpeed, {3601}), kIllegalDataValue);
  EXPECT_EQ(Write(kAccel, {0}), kIllegalDataValue);
  EXPECT_EQ(Write(kLightLevel + 3, {1001}), kIllegalDataValue);
  EXPECT_EQ(Write(kProjectorPattern, {42}), kIllegalDataValue);  // 0..41
  EXPECT_EQ(Write(kProjectorPattern, {41}), kOk);
  EXPECT_EQ(Command(5), kIllegalDataValue);
  // In a multi-register write one bad value refuses the whole request.
  EXPECT_EQ(Write(kSpeed, {100, 0}), kIllegalDataValue);
  EXPECT_EQ(Holding(kSpeed), 300);
  EXPECT_EQ(Input(kFaultCode), 0);
}

TEST_F(RigModelTest, AddressesOutsideTheMapAnswerIllegalAddress) {
  std::vector<uint16_t> v;
  EXPECT_EQ(model_->ReadHolding(7, 1, &v), kIllegalDataAddress);
  EXPECT_EQ(model_->ReadHolding(0, 8, &v), kIllegalDataAddress);  // runs into the gap
  EXPECT_EQ(model_->ReadHolding(16, 9, &v), kOk);                 // levels and ramp
  EXPECT_EQ(model_->ReadHolding(32, 1, &v), kOk);
  EXPECT_EQ(model_->ReadHolding(33, 1, &v), kIllegalDataAddress);
  EXPECT_EQ(model_->ReadHolding(0xffff, 1, &v), kIllegalDataAddress);
  EXPECT_EQ(model_->ReadInput(7, 1, &v), kIllegalDataAddress);
  EXPECT_EQ(model_->ReadInput(16, 8, &v), kOk);
  EXPECT_EQ(model_->ReadInput(24, 1, &v), kIllegalDataAddress);
  EXPECT_EQ(model_->ReadCoils(0, 9, &v), kOk);
  EXPECT_EQ(model_->ReadCoils(0, 10, &v), kIllegalDataAddress);
  EXPECT_EQ(model_->ReadDiscrete(0, 1, &v), kOk);
  EXPECT_EQ(model_->ReadDiscrete(1, 1, &v), kIllegalDataAddress);
  EXPECT_EQ(model_->WriteHolding(10, {1}), kIllegalDataAddress);
  EXPECT_EQ(model_->WriteCoils(9, {1}), kIllegalDataAddress);
}

TEST_F(RigModelTest, LightsRampOverLightRampMs) {
  Write(kLightRampMs, {400});
  Write(kLightLevel + 2, {800});
  EXPECT_TRUE(Status() & kLightsSettled);  // level alone: the light is off
  ASSERT_EQ(model_->WriteCoils(kLightOnCoil + 2, {1}), kOk);
  EXPECT_FALSE(Status() & kLightsSettled);
  now_ += 0.1;
  EXPECT_EQ(Input(kLightActual + 2), 200);
  EXPECT_NEAR(model_->Snapshot().light_levels[2], 0.2, 1e-9);
  now_ += 0.2;
  EXPECT_EQ(Input(kLightActual + 2), 600);
  // A new level mid-ramp ramps from where the light is, over a full ramp time.
  Write(kLightLevel + 2, {200});
  now_ += 0.2;
  EXPECT_EQ(Input(kLightActual + 2), 400);
  EXPECT_FALSE(Status() & kLightsSettled);
  now_ += 0.2 + 1e-9;
  EXPECT_EQ(Input(kLightActual + 2), 200);
  EXPECT_TRUE(Status() & kLightsSettled);
  ASSERT_EQ(model_->WriteCoils(kLightOnCoil + 2, {0}), kOk);
  now_ += 0.2;
  EXPECT_EQ(Input(kLightActual + 2), 100);
  now_ += 0.2 + 1e-9;
  EXPECT_EQ(Input(kLightActual + 2), 0);
  EXPECT_TRUE(Status() & kLightsSettled);
  // Lights beyond LIGHT_COUNT do nothing.
  Write(kLightLevel + 7, {1000});
  model_->WriteCoils(kLightOnCoil + 7, {1});
  EXPECT_TRUE(Status() & kLightsSettled);
  EXPECT_EQ(Input(kLightActual + 7), 0);
}

TEST_F(RigModelTest, ProjectorSettlesAfterEachChangeAndBlendsMeanwhile) {
  Write(kProjectorPattern, {7});
  EXPECT_TRUE(Status() & kProjectorSettled);  // still off: nothing changed on the wall
  model_->WriteCoils(kProjectorOnCoil, {1});
  EXPECT_FALSE(Status() & kProjectorSettled);
  now_ += 0.039;
  EXPECT_FALSE(Status() & kProjectorSettled);
  now_ += 0.0011;
  EXPECT_TRUE(Status() & kProjectorSettled);
  RigSnapshot s = model_->Snapshot();
  ASSERT_EQ(s.projector.size(), 1u);
  EXPECT_EQ(s.projector[0].pattern, 7);
  EXPECT_EQ(s.projector[0].weight, 1.0);
  Write(kProjectorPattern, {8});
  now_ += 0.010;
  s = model_->Snapshot();
  ASSERT_EQ(s.projector.size(), 2u);
  EXPECT_EQ(s.projector[0].pattern, 7);
  EXPECT_NEAR(s.projector[0].weight, 0.75, 1e-9);
  EXPECT_EQ(s.projector[1].pattern, 8);
  EXPECT_NEAR(s.projector[1].weight, 0.25, 1e-9);
  EXPECT_FALSE(Status() & kProjectorSettled);
}

TEST_F(RigModelTest, WatchdogStopsTheTableAndSwitchesEverythingOff) {
  RigModelOptions o;
  o.time_scale = 0.1;  // the watchdog stays in real milliseconds
  Make(o);
  Home();
  Write(kLightLevel, {500});
  model_->WriteCoils(kLightOnCoil, {1});
  model_->WriteCoils(kProjectorOnCoil, {1});
  Write(kWatchdogMs, {200});
  // Requests keep it fed.
  for (int i = 0; i < 10; ++i) {
    now_ += 0.15;
    model_->Touch();
  }
  EXPECT_FALSE(Status() & kFault);
  // Silence: it fires 200 ms after the last request, mid-move (the move takes 0.65 s).
  ASSERT_EQ(MoveTo(18000, 3), kOk);
  model_->Touch();
  const double last = now_;
  now_ = last + 0.1999;
  RigSnapshot s = model_->Snapshot();
  EXPECT_EQ(s.fault_code, 0);
  EXPECT_TRUE(s.status & kMoving);
  now_ = last + 0.2001;
  s = model_->Snapshot();
  EXPECT_EQ(s.fault_code, kWatchdog);
  EXPECT_FALSE(s.light_on[0]);
  EXPECT_FALSE(s.projector_on);
  EXPECT_TRUE(s.status & kMoving);  // braking
  now_ += 0.1;
  EXPECT_FALSE(Status() & kMoving);
  EXPECT_NE(Input(kLastDoneSeq), 3);
  EXPECT_EQ(Input(kLightActual), 0);
  EXPECT_EQ(Command(kClearFault), kOk);
  EXPECT_TRUE(Status() & kReady);
  // Off (0) never fires.
  Write(kWatchdogMs, {0});
  now_ += 100;
  EXPECT_EQ(Input(kFaultCode), 0);
}

TEST_F(RigModelTest, EmergencyStopHaltsAtOnceAndHoldsEverythingOff) {
  Home();
  ASSERT_EQ(MoveTo(18000, 4), kOk);
  const double start = Until(kMoving, true, 1e-6);
  now_ = start + 1.0;  // at 7.5 + 15 = 22.5 degrees
  model_->WriteCoils(kLightOnCoil + 1, {1});
  Write(kLightLevel + 1, {900});
  model_->SetEmergencyStop(true);
  RigSnapshot s = model_->Snapshot();
  EXPECT_NEAR(s.angle_deg, 22.5, 1e-4);
  EXPECT_EQ(s.fault_code, kEmergencyStop);
  EXPECT_FALSE(Status() & kMoving);
  EXPECT_FALSE(Status() & kReady);
  std::vector<uint16_t> v;
  ASSERT_EQ(model_->ReadDiscrete(kEmergencyStopInput, 1, &v), kOk);
  EXPECT_EQ(v[0], 1);
  // Nothing comes back on while it is pressed.
  model_->WriteCoils(kLightOnCoil + 1, {1});
  model_->WriteCoils(kProjectorOnCoil, {1});
  ASSERT_EQ(model_->ReadCoils(0, 9, &v), kOk);
  for (uint16_t c : v) EXPECT_EQ(c, 0);
  EXPECT_EQ(Command(kClearFault), kOk);
  EXPECT_EQ(Input(kFaultCode), kEmergencyStop);
  EXPECT_EQ(MoveTo(0, 5), kOk);
  now_ += 1;
  EXPECT_NEAR(model_->Snapshot().angle_deg, 22.5, 1e-4);
  model_->SetEmergencyStop(false);
  EXPECT_EQ(Input(kFaultCode), kEmergencyStop);  // latched until cleared
  EXPECT_EQ(Command(kClearFault), kOk);
  EXPECT_EQ(Input(kFaultCode), 0);
  EXPECT_TRUE(Status() & kHomed);  // a controlled stop keeps the reference
}

TEST_F(RigModelTest, StallLosesStepsAndTheReference) {
  RigModelOptions o;
  o.stall_probability = 1;
  Make(o);
  // Homing stalls too.
  ASSERT_EQ(Command(kHome), kOk);
  now_ += 3;
  EXPECT_EQ(Input(kFaultCode), kStall);
  EXPECT_FALSE(Status() & kHomed);
  const RigSnapshot s = model_->Snapshot();
  EXPECT_GT(s.angle_deg, 0.001);
  EXPECT_LT(s.angle_deg, 30);
  // POSITION no longer tells where the table is.
  const double encoder = Position() / 100.0;
  const double truth_from_power_up = s.angle_deg - 30;
  EXPECT_GT(std::abs(std::remainder(encoder - truth_from_power_up, 360.0)), 0.1);
}

TEST_F(RigModelTest, StallNowStopsTheMoveUnderWay) {
  Home();
  ASSERT_EQ(MoveTo(9000, 8), kOk);
  Until(kMoving, true);
  now_ += 1;
  model_->StallNow();
  EXPECT_EQ(Input(kFaultCode), kStall);
  EXPECT_FALSE(Status() & kMoving);
  now_ += 5;
  EXPECT_NE(Input(kLastDoneSeq), 8);
  EXPECT_FALSE(Status() & kInPosition);
}

TEST(RigModelOptionsTest, CheckNamesTheField) {
  RigModelOptions o;
  EXPECT_EQ(o.Check(), "");
  o.lights = 9;
  EXPECT_NE(o.Check().find("lights"), std::string::npos);
  o = {};
  o.time_scale = 0;
  EXPECT_NE(o.Check().find("time_scale"), std::string::npos);
  o = {};
  o.stall_probability = 2;
  EXPECT_NE(o.Check().find("stall_probability"), std::string::npos);
  EXPECT_THROW(RigModel(o, [] { return 0.0; }), std::invalid_argument);
}

}  // namespace
}  // namespace matscan
