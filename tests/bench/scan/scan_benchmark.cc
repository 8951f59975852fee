// Issue 5's goals on the real programs:
//  - geometry (matscan dataset) of one 8-view 1280x960 object: seconds on
//    this machine's cores, and the Dataset's size;
//  - its accuracy against the renderer's ground truth (noise-free renders);
//  - capture overhead beyond the rig's own motion, settle and camera time,
//    at time-scale 1 on a short plan.
// Captures are made once per run (the renders take most of the time).
// With --library, also every object scene of the library at 1280x960 (the
// goals hold for each; several minutes of rendering).

#include <benchmark/benchmark.h>

#include <cstdio>
#include <filesystem>
#include <string>
#include <vector>

#include "tests/rig_agent/scan_fixture.h"

namespace matscan {
namespace {
namespace fs = std::filesystem;

std::vector<std::string>& Dirs() {  // removed at the end of the run
  static std::vector<std::string> dirs;
  return dirs;
}

std::string Dir(const std::string& name) {
  const std::string d = (fs::temp_directory_path() / ("matscan_scan_bench_" + std::to_string(::getpid()) + "_" + name)).string();
  fs::remove_all(d);
  fs::create_directories(d);
  Dirs().push_back(d);
  return d;
}

struct Results {
  testing::ScanQuality quality;
  size_t dataset_bytes = 0, points = 0;
  geometry::DatasetReport report;  // of the last timed run
  double overhead = -1;
  std::string overhead_line;
} results;

// Geometry of the shoe, 8 views at 1280x960 (captured once, then timed).
void BM_GeometryShoe1280(benchmark::State& state) {
  static const std::string dir = [] {
    const std::string d = Dir("shoe");
    results.quality = testing::Scan("shoe.txtpb", 1280, 960, d, true);
    return d;
  }();
  geometry::DatasetOptions options;
  Dataset dataset;
  for (auto _ : state) {
    dataset = geometry::BuildDataset(dir + "/capture", options, &results.report);
    benchmark::DoNotOptimize(dataset);
  }
  results.dataset_bytes = dataset.ByteSizeLong();
  results.points = dataset.points_size() / 3;
  state.counters["points"] = static_cast<double>(results.points);
  state.counters["MB"] = results.dataset_bytes / 1e6;
}
BENCHMARK(BM_GeometryShoe1280)->Unit(benchmark::kSecond)->Iterations(3)->UseRealTime();

// Capture overhead at time-scale 1: two angles 90 degrees apart, two lights.
void MeasureOverhead() {
  const std::string dir = Dir("overhead");
  const std::string source = std::string(MATSCAN_SOURCE_DIR) + "/rig_agent/sim/scenes/swatch_wood.txtpb";
  testing::SimProcess sim({"--scene", source, "--size", "320x240", "--time-scale", "1", "--write-calibration",
                           dir + "/cal.txtpb"});
  std::ofstream(dir + "/plan.txtpb") << "skip_structured_light: true\nangles_deg: [0, 90]\n"
                                        "lights { light: 0 level: 1000 }\nlights { light: 3 level: 800 }\n";
  const std::string log = dir + "/log.txt";
  const int rc = testing::RunToExit({MATSCAN_RIG_AGENT_PATH, "--rig", sim.modbus_host() + ":" + std::to_string(sim.modbus_port()),
                               "--camera", sim.camera(), "--plan", dir + "/plan.txtpb", "--calibration", dir + "/cal.txtpb",
                               "--object", "wood", "--out", dir + "/capture", "--spool", dir + "/spool", "--json"},
                              log);
  const std::string out = ReadFileToString(log);
  results.overhead_line = out.substr(0, out.find('\n'));
  const size_t at = out.find("\"overhead\": ");
  if (rc == 0 && at != std::string::npos) results.overhead = std::strtod(out.c_str() + at + 12, nullptr);
}

}  // namespace
}  // namespace matscan

namespace matscan {
namespace {

// Every object scene of the library (not the swatches) at 1280x960: the
// accuracy of each, one table.
void ScanLibrary() {
  std::printf("\n== every object scene at 1280x960, noise-free (goals: RMS <= 0.5%% of the size, mean normal <= 3 deg)\n");
  std::printf("%-30s %8s %9s %9s %10s %10s %9s %10s\n", "scene", "size mm", "RMS mm", "RMS %", "normal deg",
              "median deg", "coverage", "occluded");
  for (const char* scene : {"shoe.txtpb", "bowl_and_pepper_shaker.txtpb", "hemisphere_on_sphere.txtpb", "orange.txtpb",
                            "starfruit.txtpb", "robot_toy.txtpb"}) {
    const std::string d = Dir(std::string("library_") + scene);
    try {
      const testing::ScanQuality q = testing::Scan(scene, 1280, 960, d, true);
      std::vector<double> e = q.normal_errors;
      std::nth_element(e.begin(), e.begin() + static_cast<long>(e.size() / 2), e.end());
      std::printf("%-30s %8.0f %9.3f %8.3f%% %10.2f %10.2f %8.1f%% %5zu/%zu\n", scene, 1000 * q.object_size,
                  1000 * q.rms_depth, 100 * q.rms_depth / q.object_size, q.mean_normal_error,
                  e.empty() ? 0.0 : e[e.size() / 2], 100 * q.coverage, q.occluded, q.mappings);
    } catch (const std::exception& ex) {
      std::printf("%-30s failed: %s\n", scene, ex.what());
    }
    std::fflush(stdout);
    std::filesystem::remove_all(d);
  }
}

}  // namespace
}  // namespace matscan

int main(int argc, char** argv) {
  bool library = false;
  for (int i = 1; i < argc; ++i) {
    if (std::string(argv[i]) == "--library") {
      library = true;
      for (int j = i; j + 1 < argc; ++j) argv[j] = argv[j + 1];
      --argc;
      break;
    }
  }
  benchmark::Initialize(&argc, argv);
  benchmark::RunSpecifiedBenchmarks();
  matscan::MeasureOverhead();
  const auto& r = matscan::results;
  if (r.points > 0) {  // the geometry benchmark ran (not filtered out)
    std::printf("\nshoe, 8 views at 1280x960: %zu points, Dataset %.1f MB\n", r.points, r.dataset_bytes / 1e6);
    std::printf("geometry stages (last run): views (read PNGs, gray code, triangulation) %.2f s wall, frame reading "
                "%.2f thread-s; fusion + normals + mesh %.2f s; visibility + colours %.2f s; total %.2f s (goal <= 10 s)\n",
                r.report.decode_seconds, r.report.read_seconds, r.report.surface_seconds,
                r.report.visibility_seconds, r.report.total_seconds);
    std::printf("accuracy (noise-free renders): RMS depth error %.3f mm = %.3f%% of the object's %.0f mm "
                "(goal <= 0.5%%), mean normal error %.2f deg (goal <= 3), occluded mappings %zu of %zu, coverage %.1f%%\n",
                1000 * r.quality.rms_depth, 100 * r.quality.rms_depth / r.quality.object_size,
                1000 * r.quality.object_size, r.quality.mean_normal_error, r.quality.occluded, r.quality.mappings,
                100 * r.quality.coverage);
  }
  std::printf("capture overhead at time-scale 1 (2 angles, 2 lights): %.1f%% (goal <= 5%%)\n  %s\n",
              100 * r.overhead, r.overhead_line.c_str());
  if (library) matscan::ScanLibrary();
  benchmark::Shutdown();
  for (const std::string& d : matscan::Dirs()) std::filesystem::remove_all(d);
  return 0;
}
