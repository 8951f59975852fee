#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>

#include "proto/message_io.h"
#include "rig_agent/capture_plan.h"
#include "rig_agent/spool.h"
#include "storage/checksum.h"
#include "worker/geometry/structured_light.h"

namespace matscan::rig {
namespace {
namespace fs = std::filesystem;

RigCalibration Calibration() {
  RigCalibration c;
  c.mutable_projector()->set_width(1024);
  c.mutable_projector()->set_height(768);
  return c;
}

TEST(Plan, DefaultsAreTheThesisCapture) {
  const CapturePlan p = CompletePlan(CapturePlan(), Calibration());
  EXPECT_EQ(p.angles_deg_size(), 8);
  EXPECT_EQ(p.angles_deg(1), 45);
  EXPECT_EQ(p.lights_size(), 6);
  EXPECT_EQ(p.lights(5).level(), 1000u);
  EXPECT_EQ(p.mode(), TURNTABLE);
  EXPECT_EQ(p.gray_code_images(), 40u);  // 2 (10 + 10) for 1024 x 768
  const std::vector<PlannedFrame> frames = FrameSequence(p);
  EXPECT_EQ(frames.size(), 8u * (2 + 40 + 6));
  EXPECT_EQ(frames[0].kind, CapturedFrame::PATTERN);
  EXPECT_EQ(frames[0].pattern, 0u);
  EXPECT_EQ(frames[42].kind, CapturedFrame::LIGHT);
  EXPECT_EQ(frames[42].file(), "v00_light0.png");
  EXPECT_EQ(frames[1].file(), "v00_pattern01.png");
}

TEST(Plan, GrayCodeCountMatchesOpenCv) {
  for (auto [w, h] : {std::pair{1024, 768}, std::pair{640, 480}, std::pair{256, 128}, std::pair{1280, 800}, std::pair{3, 2}}) {
    EXPECT_EQ(GrayCodeImageCount(w, h), geometry::GrayCodeImageCount(w, h)) << w << "x" << h;
  }
}

TEST(Plan, LightSpinAndValidation) {
  CapturePlan spin;
  spin.set_mode(LIGHT_SPIN);
  spin.set_frames_per_revolution(4);
  const CapturePlan p = CompletePlan(spin, RigCalibration());
  EXPECT_EQ(p.angles_deg_size(), 4);
  EXPECT_EQ(FrameSequence(p).size(), 4u * 6);
  auto error = [](const CapturePlan& plan, const RigCalibration& cal) {
    try {
      CompletePlan(plan, cal);
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string();
  };
  CapturePlan bad;
  bad.add_angles_deg(360);
  EXPECT_NE(error(bad, Calibration()).find("angles_deg[0]"), std::string::npos);
  bad.Clear();
  bad.add_lights()->set_light(8);
  bad.mutable_lights(0)->set_level(10);
  EXPECT_NE(error(bad, Calibration()).find("lights[0].light"), std::string::npos);
  bad.mutable_lights(0)->set_light(1);
  bad.mutable_lights(0)->set_level(1001);
  EXPECT_NE(error(bad, Calibration()).find("lights[0].level"), std::string::npos);
  EXPECT_NE(error(CapturePlan(), RigCalibration()).find("projector"), std::string::npos);
  CapturePlan wrong_codes;
  wrong_codes.set_gray_code_images(12);
  EXPECT_NE(error(wrong_codes, Calibration()).find("gray_code_images"), std::string::npos);
}

// tests/fuzz/regressions/plan/: a light planned twice gave two frames of one
// file name, the second skipped by the spool as taken (fuzz_plan found it in
// seconds); a light-spin plan of 2^32 - 1 frames per revolution allocated
// every angle (seen reading the code; a timeout in fuzz_plan).
TEST(Plan, ALightTwiceAndEndlessSpinsAreRefused) {
  CapturePlan twice;
  twice.set_skip_structured_light(true);
  for (uint32_t light : {0u, 3u, 0u}) {
    PlannedLight* l = twice.add_lights();
    l->set_light(light);
    l->set_level(1000);
  }
  try {
    CompletePlan(twice, Calibration());
    ADD_FAILURE() << "a light planned twice was accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_STREQ(e.what(), "plan: lights[2].light 0 is planned twice (lights[0])");
  }
  CapturePlan spin;
  spin.set_mode(LIGHT_SPIN);
  spin.set_frames_per_revolution(kMaxFramesPerRevolution);
  EXPECT_EQ(CompletePlan(spin, RigCalibration()).angles_deg_size(), 3600);
  spin.set_frames_per_revolution(0xffffffffu);
  EXPECT_THROW(CompletePlan(spin, RigCalibration()), std::invalid_argument);
}

class SpoolTest : public ::testing::Test {
 protected:
  void SetUp() override {
    root_ = "/tmp/matscan_spool_test_" + std::to_string(::getpid());
    fs::remove_all(root_);
    header_.set_object("shoe-1");
    CapturePlan plan;
    plan.set_skip_structured_light(true);
    plan.add_angles_deg(0);
    plan.add_angles_deg(90);
    *header_.mutable_plan() = CompletePlan(plan, RigCalibration());
  }
  void TearDown() override { fs::remove_all(root_); }
  std::string root_;
  CaptureManifest header_;
};

TEST_F(SpoolTest, FramesAreDurableAndTheCaptureResumes) {
  const std::vector<PlannedFrame> frames = FrameSequence(header_.plan());
  ASSERT_EQ(frames.size(), 12u);
  {
    Spool spool(root_, header_, false);
    EXPECT_EQ(spool.start(), Spool::Start::kFresh);
    for (int i = 0; i < 5; ++i) spool.Add(frames[i], "png bytes " + std::to_string(i), 0.0, i, i);
    // The agent dies here: no Complete().
  }
  CaptureManifest on_disk;
  ReadMessage(root_ + "/shoe-1/capture.txtpb", &on_disk);
  EXPECT_EQ(on_disk.state(), CaptureManifest::IN_PROGRESS);
  EXPECT_EQ(on_disk.frames_size(), 5);
  EXPECT_EQ(on_disk.frames(2).sha256(), Sha256Hex("png bytes 2"));
  // One frame altered on disk while the agent was down: dropped on resume.
  std::ofstream(root_ + "/shoe-1/" + frames[3].file()) << "tampered";
  Spool resumed(root_, header_, false);
  EXPECT_EQ(resumed.start(), Spool::Start::kResumed);
  EXPECT_TRUE(resumed.Has(frames[2]));
  EXPECT_FALSE(resumed.Has(frames[3]));
  EXPECT_FALSE(resumed.Has(frames[5]));
  // An incomplete capture is never exported.
  EXPECT_THROW(resumed.Export(root_ + "/out"), SpoolError);
  for (size_t i = 0; i < frames.size(); ++i) {
    if (!resumed.Has(frames[i])) resumed.Add(frames[i], "png bytes " + std::to_string(i), 0.0, 0, 0);
  }
  resumed.Complete();
  resumed.Export(root_ + "/out");
  CaptureManifest exported;
  ReadMessage(root_ + "/out/capture.txtpb", &exported);
  EXPECT_EQ(exported.state(), CaptureManifest::COMPLETE);
  EXPECT_EQ(exported.frames_size(), 12);
  EXPECT_FALSE(fs::exists(root_ + "/out.partial"));
  EXPECT_EQ(ReadFileToString(root_ + "/out/" + frames[3].file()), "png bytes 3");
  EXPECT_THROW(resumed.Export(root_ + "/out"), SpoolError);  // never overwrites
  // Opening again finds it complete.
  EXPECT_EQ(Spool(root_, header_, false).start(), Spool::Start::kAlreadyComplete);
}

TEST_F(SpoolTest, AnotherPlanOrAnAbortedCaptureStartsAfresh) {
  const std::vector<PlannedFrame> frames = FrameSequence(header_.plan());
  {
    Spool spool(root_, header_, false);
    spool.Add(frames[0], "a", 0, 0, 0);
    spool.Abort("rig fault during frame v00_light1.png: stall");
  }
  CaptureManifest aborted;
  ReadMessage(root_ + "/shoe-1/capture.txtpb", &aborted);
  EXPECT_EQ(aborted.state(), CaptureManifest::ABORTED);
  EXPECT_NE(aborted.abort_reason().find("stall"), std::string::npos);
  Spool fresh(root_, header_, false);
  EXPECT_EQ(fresh.start(), Spool::Start::kFresh);
  EXPECT_FALSE(fresh.Has(frames[0]));
  int aside = 0;
  for (const auto& e : fs::directory_iterator(root_)) aside += e.path().filename().string().rfind("shoe-1.old-", 0) == 0;
  EXPECT_EQ(aside, 1);  // the aborted capture is kept, moved aside
  fresh.Add(frames[0], "a", 0, 0, 0);
  CaptureManifest other = header_;
  other.mutable_plan()->set_exposure_ms(99);
  EXPECT_EQ(Spool(root_, other, false).start(), Spool::Start::kFresh);
  EXPECT_THROW(Spool(root_, [] { CaptureManifest m; m.set_object("../escape"); return m; }(), false), SpoolError);
}

}  // namespace
}  // namespace matscan::rig
