// Classification measured on rendered captures (issue 15): scenes of the
// library captured by the real simulator and agent at the default sensor
// noise, turned into Datasets, each material's points picked by the
// renderer's truth (perfect segmentation), classified against the default
// training set by the observations metric ("after") and by the fitted
// signature in BRDF space ("before", the peer). Then the time per region of
// 10,000 observations against 13 materials.
//
// Usage: matscan_classify_benchmark [--size WxH] [--scenes a.txtpb,b.txtpb] [--points N]

#include <unistd.h>

#include <time.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <sstream>
#include <string>
#include <vector>

#include "tests/bench/goal.h"
#include "tests/rig_agent/rendered_regions.h"
#include "worker/geometry/dataset_views.h"
#include "worker/reflectance/classify.h"
#include "worker/reflectance/synthetic.h"
#include "worker/training/training_set.h"

namespace {
using namespace matscan;
namespace fs = std::filesystem;

double Ms(std::chrono::steady_clock::duration d) { return std::chrono::duration<double, std::milli>(d).count(); }

struct Tally {
  int known_right = 0, known_total = 0, strangers_unknown = 0, strangers_total = 0;
};

bool Right(const Classification& c, const std::string& truth, bool in_set) {
  return in_set ? c.status() == "known" && c.material() == truth : c.status() == "unknown";
}

std::string Answer(const Classification& c) {
  char line[128];
  const std::string second = c.nearest_size() > 1 ? c.nearest(1).material() : "-";
  const double second_d = c.nearest_size() > 1 ? c.nearest(1).distance() : 0;
  std::snprintf(line, sizeof line, "%-9s %-11s %.3f | %-11s %.3f", c.status().c_str(),
                c.material().empty() ? "-" : c.material().c_str(), c.distance(), second.c_str(), second_d);
  return line;
}

}  // namespace

int main(int argc, char** argv) {
  int width = 320, height = 240;
  size_t max_points = 1500;
  std::vector<std::string> scenes = {
      "swatch_polyester.txtpb", "swatch_wool.txtpb",  "swatch_leather.txtpb",   "swatch_cotton.txtpb",
      "swatch_faux_suede.txtpb", "swatch_velvet.txtpb", "swatch_glass.txtpb",   "swatch_slate.txtpb",
      "swatch_vinyl.txtpb",     "swatch_sandstone.txtpb", "swatch_metal.txtpb", "swatch_wood.txtpb",
      "swatch_ceramic.txtpb",   "shoe.txtpb",          "bowl_and_pepper_shaker.txtpb", "robot_toy.txtpb"};
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--size" && i + 1 < argc) {
      if (std::sscanf(argv[++i], "%dx%d", &width, &height) != 2 || width < 16 || height < 16) {
        std::fprintf(stderr, "--size: '%s' is not WxH (at least 16x16)\n", argv[i]);
        return 2;
      }
    } else if (a == "--scenes" && i + 1 < argc) {
      scenes.clear();
      std::stringstream s(argv[++i]);
      for (std::string item; std::getline(s, item, ',');) scenes.push_back(item);
    } else if (a == "--points" && i + 1 < argc) {
      char* end = nullptr;
      max_points = std::strtoul(argv[++i], &end, 10);
      if (*end != '\0' || max_points < 1) {
        std::fprintf(stderr, "--points: '%s' is not a positive count\n", argv[i]);
        return 2;
      }
    } else if (a.rfind("--benchmark", 0) == 0) {
      // ops/bench passes Google Benchmark's flags to every benchmark.
    } else {
      std::fprintf(stderr, "usage: matscan_classify_benchmark [--size WxH] [--scenes a,b] [--points N]\n");
      return 2;
    }
  }
  const TrainingSet& set = DefaultTrainingSet();
  std::set<std::string> names;
  for (const Material& m : set.materials()) names.insert(m.name());
  const TrainingIndex index(set);
  ClassifyOptions after;  // the observations metric
  ClassifyOptions before = after;
  before.metric = ClassifyOptions::Metric::kBrdf;

  const std::string root = (fs::temp_directory_path() / ("matscan_classify_bench_" + std::to_string(::getpid()))).string();
  std::printf("## Classification on rendered captures (%dx%d, 8 views, 6 lights, default sensor noise; regions from the "
              "renderer's truth, at most %zu points)\n\n",
              width, height, max_points);
  std::printf("| scene | true material | points | observations | after: status, nearest, error, runner-up | own fit | right | "
              "before (brdf): status, nearest, distance, runner-up | right | coverage |\n|---|---|---|---|---|---|---|---|---|---|\n");
  Tally tally_after, tally_before;
  for (const std::string& scene : scenes) {
    const std::string dir = root + "/" + scene.substr(0, scene.find('.'));
    fs::create_directories(dir);
    std::vector<matscan::testing::TruthRegion> regions;
    Dataset d;
    try {
      const std::string scene_path = matscan::testing::Capture(scene, width, height, dir, false, false);
      d = geometry::BuildDataset(dir + "/capture", geometry::DatasetOptions{});
      regions = matscan::testing::TruthRegions(d, scene_path, width, height, max_points);
    } catch (const std::exception& e) {
      std::fprintf(stderr, "%s: %s\n", scene.c_str(), e.what());
      return 1;
    }
    for (const matscan::testing::TruthRegion& r : regions) {
      if (r.fixture || r.points.size() < 50) continue;
      const bool in_set = names.count(r.material) > 0;
      const RegionObservations obs = geometry::ObservationsOfPoints(d, r.points);
      const long long points = static_cast<long long>(r.points.size());
      const RegionAnswer a = ClassifyRegion(index, obs, FitOptions{}, after, points);
      const Classification b = ClassifyFitted(index, obs, a.fit, points, before);
      const bool ra = Right(a.classification, r.material, in_set), rb = Right(b, r.material, in_set);
      for (auto [tally, right] : {std::pair{&tally_after, ra}, {&tally_before, rb}}) {
        if (in_set) {
          ++tally->known_total;
          tally->known_right += right;
        } else {
          ++tally->strangers_total;
          tally->strangers_unknown += right;
        }
      }
      std::printf("| %s | %s%s | %zu | %d | %s | %.3f | %s | %s | %s | %.0f%% |\n", scene.c_str(), r.material.c_str(),
                  in_set ? "" : " (stranger)", r.points.size(), obs.observations_size(),
                  Answer(a.classification).c_str(), a.classification.own_fit_error(), ra ? "yes" : "**no**",
                  Answer(b).c_str(), rb ? "yes" : "no",
                  100 * a.classification.coverage());
      std::fflush(stdout);
    }
    fs::remove_all(dir);
  }
  fs::remove_all(root);
  auto print = [](const char* what, const Tally& t) {
    std::printf("%s: %d/%d materials of the set right (%.0f%%), %d/%d strangers unknown\n", what, t.known_right,
                t.known_total, t.known_total ? 100.0 * t.known_right / t.known_total : 0.0, t.strangers_unknown,
                t.strangers_total);
  };
  std::printf("\n");
  print("after (observations metric)", tally_after);
  print("before (brdf metric, the peer)", tally_before);

  // Time per region: 10,000 observations against the 13 materials.
  SwatchCaptureOptions capture;
  capture.points = 400;
  capture.include_shadowed = false;
  RegionObservations obs = SimulateSwatchCapture(set.materials(2).samples(0).signature(), RADIOMETRIC, capture);
  if (obs.observations_size() < 10000) {
    std::fprintf(stderr, "the timing region has %d observations, fewer than 10,000\n", obs.observations_size());
    return 1;
  }
  obs.mutable_observations()->DeleteSubrange(10000, obs.observations_size() - 10000);  // exactly 10,000
  const FitResult fit = FitRegion(obs);
  const RegionEvidence evidence{static_cast<long long>(fit.report.observations_used()), -1};
  // Thread CPU time, the fastest of 15 runs: the machine is shared, and a
  // wall clock on a loaded machine measures the others.
  auto cpu_ms = [] {
    timespec t;
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);
    return t.tv_sec * 1e3 + t.tv_nsec / 1e6;
  };
  std::vector<double> t_obs, t_brdf, w_obs;
  for (int rep = 0; rep < 15; ++rep) {
    const auto w0 = std::chrono::steady_clock::now();
    const double c0 = cpu_ms();
    const Classification c = index.ClassifyObservations(obs, &fit.signature, RADIOMETRIC, evidence, after);
    const double c1 = cpu_ms();
    w_obs.push_back(Ms(std::chrono::steady_clock::now() - w0));
    const Classification c2 = index.Classify(fit.signature, RADIOMETRIC, evidence, before);
    const double c2t = cpu_ms();
    t_obs.push_back(c1 - c0);
    t_brdf.push_back(c2t - c1);
    if (c.material().empty() || c2.material().empty()) return 1;
  }
  const double mo = *std::min_element(t_obs.begin(), t_obs.end());
  const double mb = *std::min_element(t_brdf.begin(), t_brdf.end());
  const double wo = *std::min_element(w_obs.begin(), w_obs.end());
  std::printf("\n| classification of one region | observations | CPU ms (fastest of 15) | goal |\n|---|---|---|---|\n");
  std::printf("| observations metric, 13 materials | %d | %.2f (wall %.2f) | <= 5 ms %s |\n", obs.observations_size(), mo,
              wo, mo <= 5 ? "" : "**missed**");
  std::printf("| brdf metric (peer), 13 materials | - | %.2f | ratio %.1fx |\n", mb, mo / std::max(mb, 1e-6));
  std::printf("| the region's fit (for scale, wall) | %d | %.1f | |\n", obs.observations_size(), fit.report.seconds() * 1000);
  matscan::bench::Goal("classify", "one region by the observations metric, 13 materials (CPU)",
                       matscan::bench::Fmt("%.2f ms", mo), "brdf metric " + matscan::bench::Fmt("%.2f ms", mb),
                       matscan::bench::Fmt("%.1fx", mo / std::max(mb, 1e-6)), "<= 5 ms", mo <= 5);
  return 0;
}
