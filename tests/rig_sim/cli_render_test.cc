// `matscan render` end to end: the files it writes and its exit codes.

#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdlib>
#include <filesystem>

#include "proto/message_io.h"
#include "rig_agent/sim/image_io.h"
#include "scene.pb.h"

namespace matscan {
namespace {

namespace fs = std::filesystem;

int RunRender(const std::string& args) {
  const std::string command = std::string(MATSCAN_CLI_PATH) + " render " + args + " >/dev/null 2>&1";
  const int status = std::system(command.c_str());
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

class CliRenderTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("matscan_cli_render_" + std::to_string(::getpid()));
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }
  std::string File(const std::string& name) const { return (dir_ / name).string(); }
  const std::string scene_ = std::string(MATSCAN_SOURCE_DIR) + "/rig_agent/sim/scenes/robot_toy.txtpb";
  fs::path dir_;
};

TEST_F(CliRenderTest, WritesTheFrameGroundTruthAndCalibration) {
  ASSERT_EQ(RunRender("--scene " + scene_ + " --angle 30 --light 1 3 --level 600 --size 160x120 --out " +
                File("f.png") + " --gt " + File("gt") + " --calibration " + File("cal.json") + " --threads 2"),
            0);
  const image::Image image = image::DecodePng(ReadFileToString(File("f.png")), "PNG");
  EXPECT_EQ(image.width, 160);
  EXPECT_EQ(image.height, 120);
  EXPECT_EQ(image.channels, 3);
  GroundTruth gt;
  ReadMessage(File("gt/ground_truth.pb"), &gt);
  EXPECT_EQ(gt.width(), 160u);
  EXPECT_DOUBLE_EQ(gt.table_angle_deg(), 30);
  ASSERT_EQ(gt.light_levels_size(), 6);
  EXPECT_DOUBLE_EQ(gt.light_levels(1), 0.6);
  EXPECT_DOUBLE_EQ(gt.light_levels(0), 0.0);
  EXPECT_EQ(gt.material_id_size(), 160 * 120);
  for (const char* png : {"material.png", "part.png", "depth.png", "normal.png"}) {
    EXPECT_TRUE(fs::exists(File(std::string("gt/") + png))) << png;
  }
  RigCalibration cal;
  ReadMessage(File("cal.json"), &cal);
  EXPECT_EQ(cal.camera().width(), 160u);
  EXPECT_EQ(cal.camera().height(), 120u);
  EXPECT_EQ(RunRender("--scene " + scene_ + " --pattern 20 --size 160x120 --out " + File("p.png")), 0);
}

TEST_F(CliRenderTest, ExitCodesSayWhoseFaultItWas) {
  EXPECT_EQ(RunRender("--scene " + scene_ + " --out " + File("x.png") + " --light 6"), 2);     // no such light
  EXPECT_EQ(RunRender("--scene " + scene_ + " --out " + File("x.png") + " --pattern 42"), 2);  // 0..41
  EXPECT_EQ(RunRender("--scene " + scene_ + " --out " + File("x.png") + " --size 10"), 2);
  EXPECT_EQ(RunRender("--scene " + scene_ + " --out " + File("x.png") + " --frobnicate"), 2);
  EXPECT_EQ(RunRender("--out " + File("x.png")), 2);
  EXPECT_EQ(RunRender("--scene " + File("missing.txtpb") + " --out " + File("x.png")), 1);
  EXPECT_EQ(RunRender("--scene " + scene_ + " --size 64x48 --out " + File("no/such/dir/x.png")), 1);
  EXPECT_EQ(RunRender("--help"), 0);
}

}  // namespace
}  // namespace matscan
