// `matscan analyze` end to end: the simulated rig captures a sandstone ball
// with a black rubber cap (a material the training set does not have) with
// the real matscan-rig-sim and matscan-rig-agent, and the command turns the
// capture into its material map; then each bad input it must refuse.

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <regex>

#include "analysis.pb.h"
#include "proto/message_io.h"
#include "tests/child_process.h"
#include "tests/rig_agent/scan_fixture.h"
#include "worker/analysis/map_output.h"
#include "worker/geometry/ply.h"
#include "worker/image/png.h"

namespace matscan {
namespace {

namespace fs = std::filesystem;

struct CliRun {
  int code = -1;
  std::string out, err;
};

class AnalyzeTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new std::string((fs::temp_directory_path() / ("matscan_analyze_" + std::to_string(::getpid()))).string());
    fs::remove_all(*dir_);
    fs::create_directories(*dir_);
    testing::Capture("hemisphere_on_sphere.txtpb", 320, 240, *dir_, false);
    ASSERT_EQ(testing::RunToExit({MATSCAN_CLI_PATH, "train", "import", "--default", "--db", *dir_ + "/train.db"},
                                 *dir_ + "/log.txt"),
              0);
  }
  static void TearDownTestSuite() {
    fs::remove_all(*dir_);
    delete dir_;
  }
  static CliRun Analyze(std::vector<std::string> args) {
    args.insert(args.begin(), {MATSCAN_CLI_PATH, "analyze"});
    testing::ChildIo io;
    io.stdout_path = *dir_ + "/run.out";
    io.stderr_path = *dir_ + "/run.err";
    CliRun r;
    r.code = testing::Child(args, io).Wait();
    r.out = ReadFileToString(io.stdout_path);
    r.err = ReadFileToString(io.stderr_path);
    return r;
  }
  static std::string* dir_;
};
std::string* AnalyzeTest::dir_ = nullptr;

TEST_F(AnalyzeTest, MapsTheCaptureEndToEnd) {
  const std::string& d = *dir_;
  const CliRun r = Analyze({"--capture", d + "/capture", "--db", d + "/train.db", "--out", d + "/out"});
  ASSERT_EQ(r.code, 0) << r.err;
  Dataset dataset;
  ReadMessage(d + "/out/dataset.pb", &dataset);
  MaterialMap map;
  ReadMessage(d + "/out/material_map.pb", &map);
  const int n = dataset.points_size() / 3;
  ASSERT_GT(n, 5000);
  ASSERT_EQ(map.point_region_size(), n);
  EXPECT_LE(map.segments_after_hac(), map.segments_before_hac());
  EXPECT_EQ(static_cast<uint32_t>(map.regions_size()), map.segments_after_hac());
  // Every region: its points counted right; the material ids name materials.
  std::vector<uint32_t> count(map.regions_size() + 1, 0);
  for (uint32_t region : map.point_region()) {
    ASSERT_GE(region, 1u);
    ASSERT_LE(region, static_cast<uint32_t>(map.regions_size()));
    ++count[region];
  }
  size_t sandstone = 0, fitted_unknown = 0, known = 0;
  for (const MapRegion& region : map.regions()) {
    EXPECT_EQ(region.points(), count[region.id()]);
    EXPECT_EQ(region.fitted(), region.points() >= map.min_region_points());
    ASSERT_LT(region.material_id(), static_cast<uint32_t>(map.materials_size()));
    const std::string& status = region.classification().status();
    if (status == "known" || status == "ambiguous") {
      ++known;
      // The ball is sandstone; the rubber cap is not in the training set.
      EXPECT_EQ(region.classification().material(), "sandstone") << "region " << region.id();
      sandstone += region.points();
    } else if (region.fitted()) {
      ++fitted_unknown;
    }
  }
  EXPECT_GT(known, 0u);
  EXPECT_GT(sandstone, static_cast<size_t>(n) / 2) << "the ball is most of the object";
  EXPECT_GE(fitted_unknown, 1u) << "the black rubber cap must come out unknown";
  // One line per region on stdout, and the shares.
  const std::regex line(R"(^\s+\d+\s+\d+\s+\S+\s+(known|ambiguous|unknown)\s)");
  int lines = 0;
  std::istringstream out(r.out);
  for (std::string l; std::getline(out, l);) lines += std::regex_search(l, line);
  EXPECT_EQ(lines, map.regions_size());
  EXPECT_NE(r.out.find("sandstone"), std::string::npos);
  EXPECT_NE(r.err.find("analyze: HAC"), std::string::npos) << "progress per stage on stderr";
  // The PLY and a picture per view.
  const geometry::PlyCloud cloud = geometry::ReadPly(d + "/out/materials.ply");
  EXPECT_EQ(cloud.vertices.size(), static_cast<size_t>(n));
  EXPECT_EQ(cloud.materials.at(0), "unknown");
  // Each view's picture shows the materials in their colours: the colour of
  // the largest classified region is in every picture (its legend swatch at
  // least; the legend alone is 300 px wide, so a width says nothing).
  uint32_t shown = 0, most = 0;
  for (const MapRegion& region : map.regions()) {
    if (region.material_id() != 0 && region.points() > most) {
      most = region.points();
      shown = region.material_id();
    }
  }
  ASSERT_NE(shown, 0u) << "no region classified";
  const auto colour = analysis::MaterialColour(shown);
  for (int v = 0; v < dataset.views_size(); ++v) {
    const image::Image picture = image::ReadPng(d + "/out/view_" + std::to_string(v) + ".png");
    EXPECT_GT(picture.width, 300);
    size_t matching = 0;
    for (size_t k = 0; k < picture.pixels(); ++k) {
      const uint16_t* p = &picture.rgb[3 * k];
      matching += p[0] == colour[0] && p[1] == colour[1] && p[2] == colour[2];
    }
    EXPECT_GT(matching, 0u) << "view " << v << ": no pixel of material " << shown << "'s colour";
  }

  // Again from the Dataset, Method 2, JSON.
  const CliRun m2 = Analyze({"--capture", d + "/capture", "--dataset", d + "/out/dataset.pb", "--db", d + "/train.db",
                          "--out", d + "/out2", "--method", "2", "--json"});
  ASSERT_EQ(m2.code, 0) << m2.err;
  EXPECT_NE(m2.out.find("\"method\": \"mesh-graph\""), std::string::npos) << m2.out;
  EXPECT_NE(m2.out.find("\"shares\""), std::string::npos);
  MaterialMap map2;
  ReadMessage(d + "/out2/material_map.pb", &map2);
  EXPECT_EQ(map2.point_region_size(), n);
}

// Bad input: one line naming the file or field, exit 1.
TEST_F(AnalyzeTest, RefusesBadInputNamingIt) {
  const std::string& d = *dir_;
  // A Dataset to doctor: the real one.
  if (!fs::exists(d + "/base.pb")) {
    ASSERT_EQ(testing::RunToExit({MATSCAN_CLI_PATH, "dataset", "--capture", d + "/capture", "--out", d + "/base.pb"},
                                 d + "/log.txt"),
              0);
  }
  Dataset base;
  ReadMessage(d + "/base.pb", &base);
  auto expect_refusal = [&](const std::vector<std::string>& args, const std::string& what) {
    const CliRun r = Analyze(args);
    EXPECT_EQ(r.code, 1) << what << ": " << r.err;
    // Progress lines ("analyze: ...") may come first; the error is one
    // line of its own, the last.
    std::istringstream lines(r.err);
    std::vector<std::string> errors;
    for (std::string l; std::getline(lines, l);) {
      if (l.rfind("analyze: ", 0) != 0) errors.push_back(l);
    }
    ASSERT_EQ(errors.size(), 1u) << r.err;
    EXPECT_EQ(errors[0].rfind("matscan analyze: ", 0), 0u) << errors[0];
    EXPECT_NE(errors[0].find(what), std::string::npos) << r.err;
  };
  // A Dataset of another rig (its camera calibrated differently).
  Dataset other = base;
  other.mutable_calibration()->mutable_camera()->set_fx(base.calibration().camera().fx() * 1.1);
  WriteMessage(d + "/other.pb", other);
  expect_refusal({"--capture", d + "/capture", "--dataset", d + "/other.pb", "--db", d + "/train.db", "--out", d + "/x"},
                 "other.pb: calibration.camera differs");
  // An empty cloud.
  Dataset empty = base;
  empty.clear_points();
  empty.clear_normals();
  empty.clear_triangles();
  for (CameraView& v : *empty.mutable_views()) {
    v.clear_point_index();
    v.clear_pixel();
    for (ColorObservations& c : *v.mutable_color_observations()) c.clear_rgb();
  }
  WriteMessage(d + "/empty.pb", empty);
  expect_refusal({"--capture", d + "/capture", "--dataset", d + "/empty.pb", "--db", d + "/train.db", "--out", d + "/x"},
                 "empty.pb: the point cloud is empty");
  // A training database without materials.
  ASSERT_EQ(testing::RunToExit({MATSCAN_CLI_PATH, "train", "list", "--db", d + "/empty.db"}, d + "/log.txt"), 0);
  expect_refusal({"--capture", d + "/capture", "--dataset", d + "/base.pb", "--db", d + "/empty.db", "--out", d + "/x"},
                 "empty.db: the training set has no materials");
  expect_refusal({"--capture", d + "/capture", "--db", d + "/none.db", "--out", d + "/x"}, "none.db: no such training database");
  // A missing light frame.
  const std::string broken = d + "/broken";
  fs::remove_all(broken);
  fs::copy(d + "/capture", broken);
  CaptureManifest manifest;
  ReadMessage(broken + "/capture.txtpb", &manifest);
  std::string frame;
  for (const CapturedFrame& f : manifest.frames()) {
    if (f.kind() == CapturedFrame::LIGHT && f.view() == 3) frame = f.file();
  }
  ASSERT_FALSE(frame.empty());
  fs::remove(broken + "/" + frame);
  expect_refusal({"--capture", broken, "--dataset", d + "/base.pb", "--db", d + "/train.db", "--out", d + "/x"}, frame);
  expect_refusal({"--capture", broken, "--db", d + "/train.db", "--out", d + "/x"}, frame);
  // An unfinished capture.
  manifest.set_state(CaptureManifest::IN_PROGRESS);
  WriteMessage(broken + "/capture.txtpb", manifest);
  expect_refusal({"--capture", broken, "--db", d + "/train.db", "--out", d + "/x"}, "IN_PROGRESS");
  // A training scan of a capture whose largest region is below the size rule.
  expect_refusal({"--capture", d + "/capture", "--dataset", d + "/base.pb", "--db", d + "/never.db", "--out", d + "/x",
                  "--train", "wood", "--min-region-points", "1000000"},
                 "below the size rule (1000000): the capture does not show a sample");
  EXPECT_FALSE(fs::exists(d + "/never.db"));  // a failed training scan leaves no database behind
  // Bad usage: exit 2.
  EXPECT_EQ(Analyze({"--capture", d + "/capture", "--db", d + "/train.db", "--out", d + "/x", "--method", "3"}).code, 2);
  EXPECT_EQ(Analyze({"--capture", d + "/capture", "--db", d + "/train.db", "--out", d + "/x", "--family", "tile"}).code, 2);
}

// The single-process training scan (what `matscan submit --train` runs on
// the job system): a ball of wood, captured by the real rig programs, is
// added as the sample of wood to a training set whose wood was removed; a
// second capture of the ball (camera noise on, which the first has not) is
// then classified as wood against the other twelve default materials. The
// same capture again is refused; the second one becomes a second sample.
TEST_F(AnalyzeTest, ATrainingScanOfABallAddsItsSample) {
  const std::string d = *dir_ + "/ball";
  fs::create_directories(d + "/other");
  testing::Capture("ball_wood.txtpb", 160, 120, d, false);
  testing::Capture("ball_wood.txtpb", 160, 120, d + "/other", false, /*noise_free=*/false);
  const std::string db = d + "/train.db", log = d + "/log.txt";
  ASSERT_EQ(testing::RunToExit({MATSCAN_CLI_PATH, "train", "import", "--default", "--db", db}, log), 0);
  ASSERT_EQ(testing::RunToExit({MATSCAN_CLI_PATH, "train", "remove", "--name", "wood", "--db", db}, log), 0);
  CliRun r = Analyze({"--capture", d + "/capture", "--db", db, "--out", d + "/scan", "--train", "wood", "--family", "tile"});
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("a sample of 'wood' from the largest region"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("has 1 sample of it"), std::string::npos) << r.out;
  EXPECT_TRUE(fs::exists(d + "/scan/dataset.pb"));
  EXPECT_FALSE(fs::exists(d + "/scan/material_map.pb"));  // nothing is classified

  testing::ChildIo io;
  io.stdout_path = d + "/list.out";
  io.stderr_path = log;
  ASSERT_EQ(testing::Child({MATSCAN_CLI_PATH, "train", "list", "--db", db}, io).Wait(), 0);
  EXPECT_TRUE(std::regex_search(ReadFileToString(io.stdout_path), std::regex("wood +tile +1 +training scans")))
      << ReadFileToString(io.stdout_path);

  // The other capture of the ball is wood against the twelve other
  // materials: its largest region.
  r = Analyze({"--capture", d + "/other/capture", "--db", db, "--out", d + "/map"});
  ASSERT_EQ(r.code, 0) << r.err;
  MaterialMap map;
  ReadMessage(d + "/map/material_map.pb", &map);
  ASSERT_GT(map.regions_size(), 0);
  EXPECT_EQ(map.regions(0).classification().status(), "known") << map.regions(0).classification().reason();
  EXPECT_EQ(map.regions(0).classification().material(), "wood");

  // The same capture again: refused, the training set as it was.
  r = Analyze({"--capture", d + "/capture", "--dataset", d + "/scan/dataset.pb", "--db", db, "--out", d + "/again",
               "--train", "wood"});
  EXPECT_EQ(r.code, 1) << r.out;
  EXPECT_NE(r.err.find("already has the sample of this capture"), std::string::npos) << r.err;
  // The other capture: a second sample.
  r = Analyze({"--capture", d + "/other/capture", "--dataset", d + "/map/dataset.pb", "--db", db, "--out", d + "/scan2",
               "--train", "wood", "--json"});
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("\"material\": \"wood\""), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("\"samples\": 2"), std::string::npos) << r.out;
}

}  // namespace
}  // namespace matscan
