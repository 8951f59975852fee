// Whole scans of the scene library: matscan-rig-sim and matscan-rig-agent
// capture an object, matscan dataset turns it into the Dataset, and its
// geometry is compared with the renderer's ground truth of every view (depth
// and normal maps: points on the surface, normals right, nothing occluded
// mapped, the visible surface covered).

#include <gtest/gtest.h>

#include <filesystem>

#include "tests/rig_agent/scan_fixture.h"

namespace matscan {
namespace {
namespace fs = std::filesystem;
using testing::Scan;
using testing::ScanQuality;

class ScanTest : public ::testing::TestWithParam<std::string> {
 protected:
  void SetUp() override {
    dir_ = (fs::temp_directory_path() / ("matscan_scan_" + std::to_string(::getpid()))).string();
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override {
    if (!HasFailure()) fs::remove_all(dir_);
  }
  std::string dir_;
};

// The thesis-like objects at 320x240: the geometry is right.
TEST_F(ScanTest, HemisphereOnSphereMatchesTheGroundTruth) {
  const ScanQuality q = Scan("hemisphere_on_sphere.txtpb", 320, 240, dir_, true);
  RecordProperty("rms_depth_mm", std::to_string(1000 * q.rms_depth));
  EXPECT_GT(q.mappings, 5000u);
  EXPECT_EQ(q.occluded, 0u) << "the visibility mapping maps occluded points";
  // At 320x240 a camera pixel is 0.7 mm on the object; the goals (0.5% RMS,
  // 3 degrees) are for 1280x960 and measured there (matscan_scan_benchmark).
  EXPECT_LT(q.rms_depth, 0.01 * q.object_size) << "RMS " << q.rms_depth << " m of " << q.object_size;
  // 2.2 degrees (2.6 before the sub-pixel triangulation and the quadric
  // refinement of the normals).
  EXPECT_LT(q.mean_normal_error, 3.0);
  EXPECT_GT(q.coverage, 0.75);
}

// Every turntable scene of the library captures unattended and turns into a
// Dataset with sane geometry (small renders: a smoke test of the whole path).
TEST_P(ScanTest, LibrarySceneScansUnattended) {
  const ScanQuality q = Scan(GetParam(), 160, 120, dir_, true);
  EXPECT_GT(q.mappings, 200u) << GetParam();
  if (GetParam() == "swatch_metal.txtpb") {
    // A mirror-like surface sends the projector's light away from the camera
    // (and its reflections decode as codes from elsewhere): structured light
    // sees little of it, on a real rig as here.
    EXPECT_LE(q.occluded, q.mappings / 50) << GetParam();
    return;
  }
  // Shiny parts (the robot's metal) leave a few false decodes.
  EXPECT_LE(q.occluded, q.mappings / 200) << GetParam();
  // At 160x120 a camera pixel spans 1-2 mm of a 10 cm swatch: the RMS is
  // about 1% of its size here, quantisation; the 0.5% goal is measured at
  // 1280x960 (matscan_scan_benchmark --library).
  EXPECT_LT(q.rms_depth, 0.015 * q.object_size) << GetParam();
  EXPECT_GT(q.coverage, 0.6) << GetParam();
}

INSTANTIATE_TEST_SUITE_P(
    Library, ScanTest,
    ::testing::Values("shoe.txtpb", "bowl_and_pepper_shaker.txtpb", "hemisphere_on_sphere.txtpb", "orange.txtpb",
                      "starfruit.txtpb", "robot_toy.txtpb", "swatch_ceramic.txtpb", "swatch_cotton.txtpb",
                      "swatch_faux_suede.txtpb", "swatch_glass.txtpb", "swatch_leather.txtpb", "swatch_metal.txtpb",
                      "swatch_polyester.txtpb", "swatch_sandstone.txtpb", "swatch_slate.txtpb",
                      "swatch_velvet.txtpb", "swatch_vinyl.txtpb", "swatch_wood.txtpb", "swatch_wool.txtpb"),
    [](const ::testing::TestParamInfo<std::string>& info) {
      return info.param.substr(0, info.param.find('.'));
    });

}  // namespace
}  // namespace matscan
