// Issue 5's goals on the real programs:
//  - geometry (matscan dataset) of one 8-view 1280x960 object: seconds on
//    this machine's cores, and the Dataset's size;
//  - its accuracy against the renderer's ground truth (noise-free renders);
//  - capture overhead beyond the rig's own motion, settle and camera time,
//    at time-scale 1 on a short plan.
// Captures are made once per run (the renders take most of the time).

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
  const int rc = testing::Run({MATSCAN_RIG_AGENT_PATH, "--rig", sim.modbus_host() + ":" + std::to_string(sim.modbus_port()),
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

int main(int argc, char** argv) {
  benchmark::Initialize(&argc, argv);
  benchmark::RunSpecifiedBenchmarks();
  matscan::MeasureOverhead();
  const auto& r = matscan::results;
  std::printf("\nshoe, 8 views at 1280x960: %zu points, Dataset %.1f MB\n", r.points, r.dataset_bytes / 1e6);
  std::printf("geometry stages (last run): views (read PNGs, gray code, triangulation) %.2f s, of which reading "
              "%.2f thread-s; fusion + normals + mesh %.2f s; visibility + colours %.2f s; total %.2f s (goal <= 10 s)\n",
              r.report.decode_seconds, r.report.read_seconds, r.report.surface_seconds,
              r.report.visibility_seconds, r.report.total_seconds);
  std::printf("accuracy (noise-free renders): RMS depth error %.3f mm = %.3f%% of the object's %.0f mm "
              "(goal <= 0.5%%), mean normal error %.2f deg (goal <= 3), occluded mappings %zu of %zu, coverage %.1f%%\n",
              1000 * r.quality.rms_depth, 100 * r.quality.rms_depth / r.quality.object_size,
              1000 * r.quality.object_size, r.quality.mean_normal_error, r.quality.occluded, r.quality.mappings,
              100 * r.quality.coverage);
  std::printf("capture overhead at time-scale 1 (2 angles, 2 lights): %.1f%% (goal <= 5%%)\n  %s\n",
              100 * r.overhead, r.overhead_line.c_str());
  benchmark::Shutdown();
  for (const std::string& d : matscan::Dirs()) std::filesystem::remove_all(d);
  return 0;
}
