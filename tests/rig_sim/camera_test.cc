// The simulated camera against the real matscan-rig-sim: what a trigger
// renders is what the rig physically shows at that instant.

#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <thread>
#include <zmq.hpp>

#include "camera.pb.h"
#include "proto/message_io.h"
#include "rig_agent/sim/image_io.h"
#include "rig_agent/sim/render.h"
#include "rig_agent/sim/scene.h"
#include "tests/rig_sim/sim_fixtures.h"
#include "tests/rig_sim/sim_process.h"

namespace matscan {
namespace {

namespace fs = std::filesystem;
using testing::RigClient;
using testing::SimProcess;

constexpr uint16_t kMoving = 4, kInPosition = 8, kLightsSettled = 32, kProjectorSettled = 64;

struct World {
  std::string dir, scene;
};

// An off-centre box on a floor: any turn of the table moves it in the image.
const World& TheWorld() {
  static const World world = [] {
    Scene s = testing::MakeScene(96, 72);
    s.mutable_sensor()->set_bit_depth(8);
    s.mutable_sensor()->set_noise_free(false);
    s.mutable_sensor()->set_full_well(20000);
    s.mutable_sensor()->set_read_noise(0.002);
    *s.add_materials() = testing::DefaultMaterial("wood");
    *s.add_materials() = testing::DefaultMaterial("cotton");
    testing::AddPart(&s, "floor", "plane", "cotton")->mutable_disc()->set_radius(0.25);
    Part* box = testing::AddPart(&s, "box", "box", "wood");
    testing::SetVec(box->mutable_box()->mutable_size(), {0.1, 0.03, 0.06});
    testing::SetVec(box->mutable_placement()->mutable_translation(), {0.04, 0.0, 0.03});
    s.mutable_calibration()->mutable_lights(0)->set_intensity(1.0);
    s.mutable_projector_light()->set_intensity(1.5);
    World w;
    w.dir = (fs::temp_directory_path() / ("matscan_camera_test_" + std::to_string(::getpid()))).string();
    fs::create_directories(w.dir);
    w.scene = w.dir + "/scene.txtpb";
    WriteMessage(w.scene, s);
    return w;
  }();
  return world;
}

class Camera {
 public:
  explicit Camera(const std::string& endpoint) : socket_(context_, zmq::socket_type::req) {
    socket_.set(zmq::sockopt::linger, 0);
    socket_.set(zmq::sockopt::rcvtimeo, 20000);
    socket_.connect(endpoint);
  }
  CaptureReply Capture(uint64_t id, double exposure_ms = 0) {
    CaptureRequest request;
    request.set_request_id(id);
    request.set_exposure_ms(exposure_ms);
    return SendRaw(request.SerializeAsString());
  }
  CaptureReply SendRaw(const std::string& bytes) {
    socket_.send(zmq::buffer(bytes), zmq::send_flags::none);
    zmq::message_t reply;
    EXPECT_TRUE(socket_.recv(reply, zmq::recv_flags::none));
    CaptureReply r;
    EXPECT_TRUE(r.ParseFromString(reply.to_string()));
    return r;
  }

 private:
  zmq::context_t context_{1};
  zmq::socket_t socket_;
};

// The last line of the frame log, one field.
double LoggedNumber(const std::string& log, const std::string& field, int line_from_end = 0) {
  std::ifstream in(log);
  std::vector<std::string> lines;
  for (std::string l; std::getline(in, l);) lines.push_back(l);
  EXPECT_GT(lines.size(), static_cast<size_t>(line_from_end));
  const std::string& line = lines.at(lines.size() - 1 - line_from_end);
  const size_t at = line.find("\"" + field + "\": ");
  EXPECT_NE(at, std::string::npos) << field;
  return std::stod(line.substr(at + field.size() + 4));
}

// RMS difference (in 8-bit levels) between a captured PNG and a frame.
double Rms(const image::Image& a, const Frame& b) {
  double sum = 0;
  for (size_t i = 0; i < a.rgb.size(); ++i) {
    const double d = a.rgb[i] - b.pixels[i];
    sum += d * d;
  }
  return std::sqrt(sum / a.rgb.size());
}

Frame Local(double angle, std::vector<double> levels, std::vector<ProjectorShowing> projector = {}) {
  static Renderer renderer(LoadScene(TheWorld().scene), {.threads = 2});
  RigView v;
  v.table_angle_deg = angle;
  v.light_levels = std::move(levels);
  v.projector = std::move(projector);
  v.noise_free = true;
  return renderer.Render(v);
}

// Waits (30 s, a hang guard) until `reached` holds for what `read` returns;
// the last value read.
template <typename Read, typename Pred>
auto WaitFor(Read read, Pred reached) {
  const auto guard = std::chrono::steady_clock::now() + std::chrono::seconds(30);
  auto v = read();
  while (!reached(v) && std::chrono::steady_clock::now() < guard) {
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
    v = read();
  }
  EXPECT_TRUE(reached(v)) << "never reached; last " << v;
  return v;
}

// The move is slow (SPEED 100: 10 deg/s, 9 s for 90 degrees at time scale 1)
// and the trigger comes once POSITION is past 15 degrees: the rendered angle
// is bracketed by POSITION read before and after the trigger, whenever it
// ran, and it is far from both ends unless this test stalled for 7 s.
TEST(CameraTest, ATriggerMidMoveRendersTheIntermediateAngle) {
  const std::string log = TheWorld().dir + "/mid_move.jsonl";
  SimProcess sim({"--scene", TheWorld().scene, "--time-scale", "1", "--initial-angle", "0", "--frame-log", log,
                  "--threads", "2"});
  RigClient rig(sim.modbus_host(), sim.modbus_port());
  Camera camera(sim.camera());
  ASSERT_TRUE(rig.Home());
  ASSERT_EQ(rig.Write(24, 0), 1);  // LIGHT_RAMP_MS 0
  ASSERT_EQ(rig.Write(16, 1000), 1);
  ASSERT_EQ(rig.Coil(0, true), 1);
  ASSERT_TRUE(rig.WaitStatus(kLightsSettled, kLightsSettled));
  const CaptureReply still = camera.Capture(1);
  ASSERT_EQ(still.error(), "");
  ASSERT_EQ(rig.Write(3, 100), 1);
  ASSERT_EQ(rig.Move(9000, 1), 1);
  const int32_t before = WaitFor([&] { return rig.Position(); }, [](int32_t p) { return p >= 1500; });
  const CaptureReply moving = camera.Capture(2);
  const int32_t after = rig.Position();
  ASSERT_EQ(moving.error(), "");
  EXPECT_GT(moving.timestamp_us(), still.timestamp_us());
  const double angle = LoggedNumber(log, "angle_deg");
  // The rendered angle is the one the table was at, between our two readings.
  EXPECT_GT(angle * 100, before - 1);
  EXPECT_LT(angle * 100, after + 1);
  // Short of the goal after the trigger: the table was moving when it came.
  if (after < 8500) {
    EXPECT_NE(LoggedNumber(log, "velocity_deg_s"), 0);
    const image::Image image = image::DecodePng(moving.png(), "PNG");
    EXPECT_EQ(image.width, 96);
    // It shows that angle: within noise of a local render there, far from the ends.
    const double here = Rms(image, Local(angle, {1.0}));
    const double at_start = Rms(image, Local(0, {1.0}));
    const double at_end = Rms(image, Local(90, {1.0}));
    EXPECT_LT(here, 2.5);
    EXPECT_GT(at_start, 3 * here);
    EXPECT_GT(at_end, 3 * here);
  } else {
    ADD_FAILURE() << "hang guard: the trigger came 7 s late, at the move's end";
  }
  // Once in position (full speed again for the rest), the frame is the target's.
  ASSERT_EQ(rig.Write(0, 3), 1);
  ASSERT_TRUE(rig.WaitStatus(kMoving, 0));
  ASSERT_EQ(rig.WriteMany(3, {3600, 720}), 2);  // SPEED and ACCEL at their maximum
  ASSERT_EQ(rig.Move(9000, 2), 1);
  ASSERT_TRUE(rig.WaitStatus(kInPosition, kInPosition));
  const CaptureReply done = camera.Capture(3);
  EXPECT_LT(Rms(image::DecodePng(done.png(), "PNG"), Local(90, {1.0})), 2.5);
  EXPECT_NEAR(LoggedNumber(log, "angle_deg"), 90, 1e-9);
}

// A light ramping over 10 s, triggered once LIGHT_ACTUAL is past 200: the
// level the frame shows is bracketed by LIGHT_ACTUAL read before and after
// the trigger, whenever it ran, and is far from full unless this test
// stalled for 7 s.
TEST(CameraTest, LightsAtTheirRampedLevelsAndTheProjectorsPattern) {
  const std::string log = TheWorld().dir + "/levels.jsonl";
  SimProcess sim({"--scene", TheWorld().scene, "--time-scale", "1", "--frame-log", log, "--threads", "2"});
  RigClient rig(sim.modbus_host(), sim.modbus_port());
  Camera camera(sim.camera());
  // Dark: nothing on.
  CaptureReply r = camera.Capture(10);
  ASSERT_EQ(r.error(), "");
  EXPECT_LT(Rms(image::DecodePng(r.png(), "PNG"), Local(30, {})), 1.5);  // at its power-up angle
  // Mid-ramp: the frame shows the light at the level it has reached.
  ASSERT_EQ(rig.Write(24, 10000), 1);
  ASSERT_EQ(rig.Write(16, 1000), 1);
  ASSERT_EQ(rig.Coil(0, true), 1);
  const uint16_t before = WaitFor([&] { return rig.Input(16); }, [](uint16_t l) { return l >= 200; });
  r = camera.Capture(11);
  const uint16_t after = rig.Input(16);
  std::ifstream in(log);
  std::string line, last;
  while (std::getline(in, line)) last = line;
  const size_t at = last.find("\"light_levels\": [");
  ASSERT_NE(at, std::string::npos);
  const double actual = std::stod(last.substr(at + 17));
  EXPECT_GE(actual * 1000, before - 0.5);  // LIGHT_ACTUAL is the level rounded
  EXPECT_LE(actual * 1000, after + 0.5);
  EXPECT_LT(Rms(image::DecodePng(r.png(), "PNG"), Local(30, {actual})), 2.0);
  if (actual < 0.9) {
    EXPECT_GT(Rms(image::DecodePng(r.png(), "PNG"), Local(30, {1.0})), 4.0);
  } else {
    ADD_FAILURE() << "hang guard: the trigger came 7 s late, at the ramp's end";
  }
  // The projector's pattern, once settled.
  ASSERT_EQ(rig.Write(24, 0), 1);
  ASSERT_EQ(rig.Coil(0, false), 1);
  ASSERT_EQ(rig.Write(32, 9), 1);
  ASSERT_EQ(rig.Coil(8, true), 1);
  ASSERT_TRUE(rig.WaitStatus(kProjectorSettled | kLightsSettled, kProjectorSettled | kLightsSettled));
  r = camera.Capture(12);
  EXPECT_LT(Rms(image::DecodePng(r.png(), "PNG"), Local(30, {}, {{9, 1.0}})), 2.0);
  EXPECT_GT(Rms(image::DecodePng(r.png(), "PNG"), Local(30, {}, {{10, 1.0}})), 3.0);
}

TEST(CameraTest, ExposureScalesTheFrame) {
  SimProcess sim({"--scene", TheWorld().scene, "--time-scale", "1", "--threads", "2"});
  RigClient rig(sim.modbus_host(), sim.modbus_port());
  Camera camera(sim.camera());
  ASSERT_EQ(rig.Write(24, 0), 1);
  ASSERT_EQ(rig.Write(16, 300), 1);
  ASSERT_EQ(rig.Coil(0, true), 1);
  const image::Image normal = image::DecodePng(camera.Capture(1).png(), "PNG");
  const image::Image longer = image::DecodePng(camera.Capture(2, 20).png(), "PNG");  // twice the reference
  double a = 0, b = 0;
  for (size_t i = 0; i < normal.rgb.size(); ++i) {
    if (longer.rgb[i] >= 250) continue;
    a += normal.rgb[i];
    b += longer.rgb[i];
  }
  EXPECT_NEAR(b / a, 2.0, 0.05);
}

// --camera-delay-ms: the reply comes that long after the trigger (a lower
// bound, which load cannot break), and shows the trigger's instant.
TEST(CameraTest, ASlowCameraRepliesLate) {
  const std::string log = TheWorld().dir + "/slow.jsonl";
  SimProcess sim({"--scene", TheWorld().scene, "--camera-delay-ms", "500", "--frame-log", log, "--threads", "1"});
  Camera camera(sim.camera());
  const auto sent = std::chrono::steady_clock::now();
  const CaptureReply r = camera.Capture(4);
  EXPECT_GE(std::chrono::duration<double>(std::chrono::steady_clock::now() - sent).count(), 0.5);
  EXPECT_EQ(r.error(), "");
  EXPECT_EQ(r.request_id(), 4u);
  EXPECT_LT(Rms(image::DecodePng(r.png(), "PNG"), Local(30, {})), 1.5);
  EXPECT_EQ(LoggedNumber(log, "request_id"), 4);
}

TEST(CameraTest, BadRequestsGetAnErrorReplyAndServingGoesOn) {
  SimProcess sim({"--scene", TheWorld().scene, "--time-scale", "1", "--threads", "1"});
  Camera camera(sim.camera());
  CaptureReply r = camera.SendRaw(std::string("\xff\xff\xff garbage", 12));
  EXPECT_EQ(r.error(), "malformed CaptureRequest");
  EXPECT_TRUE(r.png().empty());
  r = camera.Capture(5, -1);
  EXPECT_NE(r.error().find("exposure_ms"), std::string::npos);
  EXPECT_EQ(r.request_id(), 5u);
  r = camera.Capture(6, NAN);
  EXPECT_NE(r.error(), "");
  r = camera.Capture(7);
  EXPECT_EQ(r.error(), "");
  EXPECT_EQ(r.request_id(), 7u);
  EXPECT_GT(r.png().size(), 100u);
  EXPECT_EQ(image::DecodePng(r.png(), "PNG").channels, 3);
}

}  // namespace
}  // namespace matscan
