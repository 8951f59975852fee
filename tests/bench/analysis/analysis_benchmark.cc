// Issue 10's goals over the catalogue of scenes: every scene captured by the
// real matscan-rig-sim and matscan-rig-agent at the sim's default noise,
// its Dataset built (matscan dataset), then analysed with `matscan analyze`
// by Method 1 and Method 2 against a training set scanned as ops/demo does:
// a ball of each default material captured by the same rig and added with
// `matscan analyze --train` (or, with --training demo, the synthetic
// swatches of `matscan demo --db`), and judged against the
// renderer's truth: per-point accuracy, over-merged regions, regions,
// whether every material outside the training set is `unknown`, time per
// stage; and the segmentations of Method 1, Method 2 and a peer on the same
// clouds - PCL's RegionGrowingRGB - by adjusted Rand index with the truth
// and by time.
//
// Usage: matscan_analysis_benchmark [--size WxH] [--scenes a,b,...] [--keep DIR] [--training balls|demo]
// (default 640x480, the eight scenes below; Google Benchmark flags are
// accepted and ignored). --keep DIR keeps the captures and outputs there and
// uses the captures already there again (same size assumed). Renders take most of the time: minutes per scene
// at 1280x960.

#include <pcl/point_cloud.h>
#include <pcl/point_types.h>
#include <pcl/search/kdtree.h>
#include <pcl/segmentation/region_growing_rgb.h>
// Debian's PCL has no precompiled RegionGrowingRGB for PointXYZRGB: this
// translation unit instantiates it.
#include <pcl/segmentation/impl/region_growing.hpp>
#include <pcl/segmentation/impl/region_growing_rgb.hpp>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <map>
#include <regex>
#include <sstream>
#include <string>
#include <vector>

#include "analysis.pb.h"
#include "proto/message_io.h"
#include "rig_agent/sim/dataset_truth.h"
#include "tests/bench/goal.h"
#include "tests/rig_agent/scan_fixture.h"
#include "worker/analysis/evaluation.h"
#include "worker/geometry/dataset_views.h"
#include "worker/training/training_set.h"

namespace matscan {
namespace {
namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;
double Since(Clock::time_point t) { return std::chrono::duration<double>(Clock::now() - t).count(); }

const std::vector<std::string> kCatalogue = {"shoe",    "bowl_and_pepper_shaker", "robot_toy",  "orange",
                                             "handbag", "mug",                    "wooden_toy", "cushion"};

void Run(const std::vector<std::string>& argv, const std::string& log, const std::string& what) {
  if (matscan::testing::RunToExit(argv, log) != 0) throw std::runtime_error(what + " failed: " + ReadFileToString(log));
}

// Per-stage seconds of `matscan analyze --json`.
std::map<std::string, double> StageSeconds(const std::string& json) {
  std::map<std::string, double> out;
  const size_t at = json.find("\"seconds\": {");
  if (at == std::string::npos) return out;
  const std::string part = json.substr(at, json.find('}', at) - at);
  const std::regex entry("\"([a-z ]+)\": ([0-9.]+)");
  for (auto it = std::sregex_iterator(part.begin(), part.end(), entry); it != std::sregex_iterator(); ++it) {
    out[(*it)[1]] = std::stod((*it)[2]);
  }
  return out;
}

// PCL's RegionGrowingRGB on the Dataset's points with their mean observed
// colours (display-encoded, as PCL's colour thresholds expect 8-bit values).
std::vector<uint32_t> RegionGrowingRgb(const Dataset& d, double* seconds) {
  const geometry::PlyCloud cloud = geometry::CloudOfDataset(d);
  pcl::PointCloud<pcl::PointXYZRGB>::Ptr points(new pcl::PointCloud<pcl::PointXYZRGB>);
  for (const geometry::PlyVertex& v : cloud.vertices) {
    pcl::PointXYZRGB p;
    p.x = v.x, p.y = v.y, p.z = v.z;
    p.r = v.red, p.g = v.green, p.b = v.blue;
    points->push_back(p);
  }
  const auto t0 = Clock::now();
  pcl::search::Search<pcl::PointXYZRGB>::Ptr tree(new pcl::search::KdTree<pcl::PointXYZRGB>);
  pcl::RegionGrowingRGB<pcl::PointXYZRGB> reg;
  reg.setInputCloud(points);
  reg.setSearchMethod(tree);
  reg.setDistanceThreshold(0.003f);  // 3 voxels of 1 mm
  reg.setPointColorThreshold(6);
  reg.setRegionColorThreshold(5);
  reg.setMinClusterSize(20);
  std::vector<pcl::PointIndices> clusters;
  reg.extract(clusters);
  *seconds = Since(t0);
  // Points in no cluster are each their own.
  std::vector<uint32_t> label(points->size(), 0);
  uint32_t next = static_cast<uint32_t>(clusters.size()) + 1;
  std::vector<char> done(points->size(), 0);
  for (size_t c = 0; c < clusters.size(); ++c) {
    for (int i : clusters[c].indices) label[i] = static_cast<uint32_t>(c + 1), done[i] = 1;
  }
  for (size_t i = 0; i < label.size(); ++i) {
    if (!done[i]) label[i] = next++;
  }
  return label;
}

struct SceneResult {
  std::string scene;
  size_t points = 0, truth_points = 0, correct = 0, over_merged = 0, regions = 0, segments_before = 0;
  bool outside_unknown = true;
  std::string outside;
  double ari1 = 0, ari2 = 0, ari_pcl = 0, accuracy2 = 0;
  double geometry_s = 0, m1_s = 0, m2_s = 0, pcl_s = 0;
  std::map<std::string, double> stages;
};

}  // namespace
}  // namespace matscan

int main(int argc, char** argv) {
  using namespace matscan;
  int width = 640, height = 480;
  std::vector<std::string> scenes = kCatalogue;
  std::string keep, training = "balls";
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--size" && i + 1 < argc) {
      if (std::sscanf(argv[++i], "%dx%d", &width, &height) != 2) return 2;
    } else if (a == "--scenes" && i + 1 < argc) {
      scenes.clear();
      std::stringstream s(argv[++i]);
      for (std::string item; std::getline(s, item, ',');) scenes.push_back(item);
    } else if (a == "--keep" && i + 1 < argc) {
      keep = argv[++i];
    } else if (a == "--training" && i + 1 < argc && (std::string(argv[i + 1]) == "balls" || std::string(argv[i + 1]) == "demo")) {
      training = argv[++i];
    } else if (a.rfind("--benchmark", 0) != 0) {
      std::fprintf(stderr, "usage: %s [--size WxH] [--scenes a,b,...] [--keep DIR] [--training balls|demo]\n", argv[0]);
      return 2;
    }
  }
  const std::string root =
      keep.empty() ? (fs::temp_directory_path() / ("matscan_analysis_bench_" + std::to_string(::getpid()))).string() : keep;
  fs::create_directories(root);
  const std::string log = root + "/log.txt";
  std::vector<SceneResult> results;
  // With --keep, a capture already in DIR is used again (the renders are
  // most of the time). Returns the scene's path.
  auto capture = [&](const std::string& scene, const std::string& dir) {
    fs::create_directories(dir);
    std::string scene_path = dir + "/scene.txtpb";
    if (keep.empty() || !fs::exists(dir + "/capture/capture.txtpb") || !fs::exists(scene_path)) {
      std::fprintf(stderr, "%s: capturing at %dx%d...\n", scene.c_str(), width, height);
      scene_path = matscan::testing::Capture(scene + ".txtpb", width, height, dir, false, /*noise_free=*/false);
    }
    return scene_path;
  };
  const std::string db = root + "/training.db";
  try {
    for (const char* suffix : {"", "-wal", "-shm"}) fs::remove(db + suffix);
    if (training == "demo") {
      Run({MATSCAN_CLI_PATH, "demo", "--db", db}, log, "the training set (matscan demo)");
    } else {
      // A ball per default material (rig_agent/sim/scenes/ball_<name>, spaces as _).
      for (const Material& m : DefaultTrainingSet().materials()) {
        const std::string material = m.name();
        std::string ball = material;
        std::replace(ball.begin(), ball.end(), ' ', '_');
        const std::string dir = root + "/ball_" + ball;
        capture("ball_" + ball, dir);
        Run({MATSCAN_CLI_PATH, "analyze", "--capture", dir + "/capture", "--db", db, "--out", dir + "/scan", "--train",
             material},
            log, "the training scan of ball_" + ball);
      }
    }
    for (const std::string& scene : scenes) {
      const std::string dir = root + "/" + scene;
      const std::string scene_path = capture(scene, dir);
      SceneResult r;
      r.scene = scene;
      auto t0 = Clock::now();
      Run({MATSCAN_CLI_PATH, "dataset", "--capture", dir + "/capture", "--out", dir + "/dataset.pb"}, log,
          scene + ": matscan dataset");
      r.geometry_s = Since(t0);
      Dataset d;
      ReadMessage(dir + "/dataset.pb", &d);
      r.points = d.points_size() / 3;
      const std::vector<std::string> truth = MaterialTruthOfPoints(d, scene_path);
      for (int method : {1, 2}) {
        const std::string out = dir + "/m" + std::to_string(method);
        const std::string json = dir + "/m" + std::to_string(method) + ".json";
        t0 = Clock::now();
        matscan::testing::ChildIo io;
        io.stdout_path = json;
        io.stderr_path = log;
        io.append = false;
        if (matscan::testing::Child({MATSCAN_CLI_PATH, "analyze", "--capture", dir + "/capture", "--dataset", dir + "/dataset.pb",
                            "--db", db, "--out", out, "--method", std::to_string(method), "--json"},
                           io)
                .Wait() != 0) {
          throw std::runtime_error(scene + ": matscan analyze failed: " + ReadFileToString(log));
        }
        const double s = Since(t0);
        MaterialMap map;
        ReadMessage(out + "/material_map.pb", &map);
        const analysis::MapEvaluation e = analysis::EvaluateMap(map, truth);
        const std::vector<uint32_t> labels(map.point_region().begin(), map.point_region().end());
        if (method == 1) {
          r.m1_s = s;
          r.stages = StageSeconds(ReadFileToString(json));
          r.truth_points = e.points;
          r.correct = e.correct;
          r.over_merged = e.over_merged.size();
          r.regions = map.regions_size();
          r.segments_before = map.segments_before_hac();
          r.outside_unknown = e.outside_all_unknown;
          for (const std::string& o : e.outside_training) r.outside += (r.outside.empty() ? "" : ",") + o;
          r.ari1 = analysis::AdjustedRandIndex(labels, truth);
        } else {
          r.m2_s = s;
          r.accuracy2 = e.accuracy();
          r.ari2 = analysis::AdjustedRandIndex(labels, truth);
        }
      }
      r.ari_pcl = analysis::AdjustedRandIndex(RegionGrowingRgb(d, &r.pcl_s), truth);
      results.push_back(r);
      std::fprintf(stderr, "%s: accuracy %.1f%%\n", scene.c_str(), 100.0 * r.correct / std::max<size_t>(1, r.truth_points));
    }
  } catch (const std::exception& e) {
    std::fprintf(stderr, "analysis benchmark: %s\n", e.what());
    return 1;
  }
  std::printf("analysis over the catalogue at %dx%d, sim default noise, training set %s\n\n", width, height,
              training == "demo" ? "of matscan demo (synthetic swatches)" : "scanned from the 13 balls");
  std::printf("%-24s %7s %8s %6s %7s %6s %8s  %-22s %6s %6s %6s %7s %7s %7s %7s\n", "scene", "points", "accuracy",
              "m2 acc", "regions", "overm", "out=unk", "outside the set", "ARI m1", "ARI m2", "ARIpcl", "geom s",
              "m1 s", "m2 s", "pcl s");
  size_t points = 0, correct = 0, over = 0;
  bool outside_unknown = true;
  for (const SceneResult& r : results) {
    std::printf("%-24s %7zu %7.1f%% %5.1f%% %7zu %6zu %8s  %-22s %6.3f %6.3f %6.3f %7.2f %7.2f %7.2f %7.2f\n",
                r.scene.c_str(), r.points, 100.0 * r.correct / std::max<size_t>(1, r.truth_points), 100 * r.accuracy2,
                r.regions, r.over_merged, r.outside_unknown ? "yes" : "NO", r.outside.empty() ? "-" : r.outside.c_str(),
                r.ari1, r.ari2, r.ari_pcl, r.geometry_s, r.m1_s, r.m2_s, r.pcl_s);
    points += r.truth_points;
    correct += r.correct;
    over += r.over_merged;
    outside_unknown &= r.outside_unknown;
  }
  std::printf("\nmethod 1 stages (s):\n");
  for (const SceneResult& r : results) {
    std::printf("  %-24s", r.scene.c_str());
    for (const auto& [stage, s] : r.stages) std::printf(" %s %.2f;", stage.c_str(), s);
    std::printf("\n");
  }
  std::printf("\ntotal: per-point accuracy %.1f%% (goal >= 95%%), over-merged regions %zu (goal 0), every material "
              "outside the training set unknown: %s\n",
              100.0 * correct / std::max<size_t>(1, points), over, outside_unknown ? "yes" : "no");
  const double accuracy = 100.0 * correct / std::max<size_t>(1, points);
  matscan::bench::Goal("analysis", "per-point accuracy over the catalogue", matscan::bench::Fmt("%.1f%%", accuracy),
                       "-", "-", ">= 95%", accuracy >= 95);
  matscan::bench::Goal("analysis", "over-merged regions", std::to_string(over), "-", "-", "0", over == 0);
  matscan::bench::Goal("analysis", "every material outside the training set unknown", outside_unknown ? "yes" : "no",
                       "-", "-", "yes", outside_unknown);
  if (keep.empty()) fs::remove_all(root);
  return 0;
}
