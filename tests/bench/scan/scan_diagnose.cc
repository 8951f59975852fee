// Where the normal error of a scan is: captures one library scene once (kept
// in --dir, reused on later runs), builds its Dataset in process with the
// given surface options, and breaks the normal error against the ground truth
// down by size, by part, and by the distance (camera pixels) to the nearest
// crease (the true normal turns by more than 20 degrees) and to the nearest
// depth edge or silhouette.
//
//   matscan_scan_diagnose --scene starfruit.txtpb --dir /tmp/star [--size 1280x960]
//       [--normal-neighbours K] [--crease-reach R] [--crease-sigma S] [--crease-iterations N]

#include <array>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <map>
#include <string>
#include <vector>

#include "tests/rig_agent/scan_fixture.h"

namespace matscan {
namespace {

// Distance in pixels (Chebyshev, up to `reach`; reach + 1 = none nearer) from
// pixel k to the nearest pixel where `differs(k, other)` holds.
template <typename F>
int Nearest(const GroundTruthMaps& gt, size_t k, int reach, F differs) {
  const int x = static_cast<int>(k % gt.width), y = static_cast<int>(k / gt.width);
  for (int r = 1; r <= reach; ++r) {
    for (int dy = -r; dy <= r; ++dy) {
      for (int dx = -r; dx <= r; ++dx) {
        if (std::max(std::abs(dx), std::abs(dy)) != r) continue;
        const int u = x + dx, v = y + dy;
        if (u < 0 || v < 0 || u >= gt.width || v >= gt.height) return r;
        if (differs(k, static_cast<size_t>(v) * gt.width + u)) return r;
      }
    }
  }
  return reach + 1;
}

struct Bin {
  size_t n = 0;
  double sum = 0;
  void Add(double e) {
    ++n;
    sum += e;
  }
};

void Print(const char* title, const std::map<std::string, Bin>& bins, size_t total, double total_sum) {
  std::printf("\n%s\n  %-22s %9s %7s %9s %9s\n", title, "", "mappings", "share", "mean deg", "of error");
  for (const auto& [name, b] : bins) {
    std::printf("  %-22s %9zu %6.1f%% %9.2f %8.1f%%\n", name.c_str(), b.n, 100.0 * b.n / total,
                b.n ? b.sum / b.n : 0.0, 100 * b.sum / total_sum);
  }
}

std::string Option(int argc, char** argv, const std::string& name, const std::string& fallback) {
  for (int i = 1; i + 1 < argc; ++i) {
    if (argv[i] == name) return argv[i + 1];
  }
  return fallback;
}

int Main(int argc, char** argv) {
  const std::string scene = Option(argc, argv, "--scene", "starfruit.txtpb");
  const std::string dir = Option(argc, argv, "--dir", "");
  const std::string size = Option(argc, argv, "--size", "1280x960");
  if (dir.empty()) {
    std::fprintf(stderr, "usage: %s --scene NAME.txtpb --dir DIR [--size WxH] [surface options]\n", argv[0]);
    return 2;
  }
  const int width = std::atoi(size.c_str()), height = std::atoi(size.c_str() + size.find('x') + 1);
  std::filesystem::create_directories(dir);
  const std::string scene_path = dir + "/scene.txtpb";
  if (!std::filesystem::exists(dir + "/capture/capture.txtpb")) {
    std::printf("capturing %s at %dx%d into %s\n", scene.c_str(), width, height, dir.c_str());
    testing::Capture(scene, width, height, dir, true);
  }
  geometry::DatasetOptions options;
  geometry::SurfaceOptions& s = options.surface;
  s.normal_neighbours = std::atoi(Option(argc, argv, "--normal-neighbours", std::to_string(s.normal_neighbours)).c_str());
  s.crease_reach = std::atof(Option(argc, argv, "--crease-reach", std::to_string(s.crease_reach)).c_str());
  s.crease_sigma = std::atof(Option(argc, argv, "--crease-sigma", std::to_string(s.crease_sigma)).c_str());
  s.crease_iterations = std::atoi(Option(argc, argv, "--crease-iterations", std::to_string(s.crease_iterations)).c_str());
  s.quadric_f = std::atof(Option(argc, argv, "--quadric-f", std::to_string(s.quadric_f)).c_str());
  options.triangulation.subpixel_window =
      std::atoi(Option(argc, argv, "--subpixel-window", std::to_string(options.triangulation.subpixel_window)).c_str());
  geometry::DatasetReport report;
  const Dataset d = geometry::BuildDataset(dir + "/capture", options, &report);
  std::printf("per view: points");
  for (const auto& v : report.views) std::printf(" %zu", v.points);
  std::printf(", visible");
  for (const auto& v : report.views) std::printf(" %zu", v.visible);
  std::printf("; %zu triangles, %zu outliers\n", report.triangles, report.outliers);
  std::printf("%s: %zu fused points; views %.2f s, fusion + normals + mesh %.2f s, visibility %.2f s, total %.2f s\n",
              scene.c_str(), report.fused_points, report.decode_seconds, report.surface_seconds,
              report.visibility_seconds, report.total_seconds);

  const Scene resolved = LoadScene(scene_path, static_cast<uint32_t>(width), static_cast<uint32_t>(height));
  const std::vector<std::string> parts = Renderer(resolved).PartNames();
  std::map<std::string, Bin> by_size, by_part, by_crease, by_edge, far_by_part;
  const std::array<double, 9> edges{1, 2, 3, 5, 10, 20, 45, 90, 181};
  constexpr int kReach = 8;
  auto label = [](int r) {
    char b[32];
    std::snprintf(b, sizeof b, r > kReach ? "> %d px" : "%d px", r > kReach ? kReach : r);
    return std::string(b);
  };
  const testing::ScanQuality q = testing::Evaluate(
      d, scene_path, width, height,
      [&](size_t, const GroundTruthMaps& gt, size_t k, uint32_t, double e) {
        size_t b = 0;
        while (e >= edges[b] && b + 1 < edges.size()) ++b;
        char name[32];
        std::snprintf(name, sizeof name, "%3.0f .. %3.0f deg", b ? edges[b - 1] : 0.0, edges[b]);
        by_size[name].Add(e);
        by_part[gt.part_id[k] ? parts[gt.part_id[k] - 1] : "?"].Add(e);
        const float* n = &gt.normal[3 * k];
        const int crease = Nearest(gt, k, kReach, [&](size_t, size_t o) {
          const float* m = &gt.normal[3 * o];
          return gt.depth[o] > 0 && n[0] * m[0] + n[1] * m[1] + n[2] * m[2] < std::cos(20 * M_PI / 180);
        });
        const int edge = Nearest(gt, k, kReach, [&](size_t, size_t o) {
          return gt.depth[o] <= 0 || std::abs(gt.depth[o] - gt.depth[k]) > 0.003;
        });
        by_crease[label(crease)].Add(e);
        by_edge[label(edge)].Add(e);
        if (crease > kReach && edge > kReach) far_by_part[gt.part_id[k] ? parts[gt.part_id[k] - 1] : "?"].Add(e);
      });
  double sum = 0;
  for (double e : q.normal_errors) sum += e;
  const size_t n = q.normal_errors.size();
  std::printf("RMS %.3f%% of %.0f mm, mean normal %.3f deg over %zu mappings, coverage %.1f%%, occluded %zu\n",
              100 * q.rms_depth / q.object_size, 1000 * q.object_size, q.mean_normal_error, n, 100 * q.coverage,
              q.occluded);
  std::printf("|depth error| median %.3f mm, 90%% %.3f mm\n", 1000 * q.Percentile(0.5), 1000 * q.Percentile(0.9));
  std::printf("mappings off by > 30 deg, by part:");
  for (const auto& [part, count] : q.bad_normals) std::printf(" %s %zu;", part.c_str(), count);
  std::printf("\n");
  Print("by error", by_size, n, sum);
  Print("by part", by_part, n, sum);
  Print("by part, farther than 8 px from creases and edges", far_by_part, n, sum);
  Print("by distance to a crease (true normal turns > 20 deg)", by_crease, n, sum);
  Print("by distance to a depth edge (> 3 mm) or the silhouette", by_edge, n, sum);
  return 0;
}

}  // namespace
}  // namespace matscan

int main(int argc, char** argv) { return matscan::Main(argc, argv); }
