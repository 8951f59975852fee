// Image-stack segmentation and HAC against their peers, in one run.
//
// Single image: ours vs cv::ximgproc::segmentation::GraphSegmentation with
// the same sigma, k and min_size (OpenCV is 4-connected and blurs with
// cv::GaussianBlur, so the partitions differ a little; the work is the same
// kind). Stacks: 6 and 100 images of 1 Mpixel against one image of the same
// size. HAC: against scipy.cluster.hierarchy.linkage on the same vectors,
// run by Debian's python3 in a child process that reports its own time.
//
// Every comparison prints Mpixel/s (or seconds) of both and the ratio. Times
// are the thread's CPU time (scipy: its process's), so that other work on a
// shared machine does not count; both sides run on one core.

#include <benchmark/benchmark.h>

#include <chrono>
#include <ctime>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <random>
#include <sstream>
#include <string>
#include <unistd.h>

#include <opencv2/core.hpp>
#include <opencv2/ximgproc/segmentation.hpp>

#include "tests/bench/goal.h"
#include "worker/segmentation/hac.h"
#include "worker/segmentation/image_segmentation.h"
#include "worker/segmentation/synthetic.h"

namespace matscan::segmentation {
namespace {

double CpuSeconds() {
  timespec t;
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);
  return t.tv_sec + 1e-9 * t.tv_nsec;
}

constexpr double kSigma = 0.8;
constexpr double kK = 300;  // OpenCV's default k; scale-free for speed
constexpr int kMinSize = 50;

// The images are synthetic facet scenes with camera noise: a realistic mix
// of flat regions (many tied weights) and noise (many distinct ones).
const std::vector<RgbImage>& Stack(int width, int height, int images) {
  static std::map<std::tuple<int, int, int>, std::vector<RgbImage>> cache;
  auto key = std::make_tuple(width, height, images);
  auto it = cache.find(key);
  if (it != cache.end()) return it->second;
  SyntheticStackOptions o;
  o.width = width;
  o.height = height;
  o.images = images;
  o.facets = std::max(40, width * height / 4000);
  return cache.emplace(key, RenderSyntheticStack(o).images).first->second;
}

std::map<std::string, double> g_seconds;  // per-iteration time by label

void Record(benchmark::State& state, const std::string& label, double pixels) {
  state.counters["Mpix/s"] = benchmark::Counter(pixels / 1e6, benchmark::Counter::kIsIterationInvariantRate);
  state.SetLabel(label);
}

void BM_Ours(benchmark::State& state, int w, int h, int n, StackMetric metric, std::string label,
             bool reuse_workspace) {
  const std::vector<RgbImage>& stack = Stack(w, h, n);
  StackSegmentationOptions o;
  o.sigma = kSigma;
  o.k = kK;
  o.min_size = kMinSize;
  o.metric = metric;
  double total = 0;
  uint32_t regions = 0;
  // One untimed run first, for both programs: the first touch of fresh
  // memory (page faults, huge-page clearing) is not the algorithm. Ours
  // keeps its scratch memory in a workspace, as a worker segmenting view
  // after view does; OpenCV's has no such option (it allocates per call).
  // Without reuse, ours allocates per call too (the "fresh" rows).
  SegmentationWorkspace kept;
  SegmentationWorkspace* workspace = reuse_workspace ? &kept : nullptr;
  SegmentImageStack(stack, nullptr, o, workspace);
  for (auto _ : state) {
    const double t0 = CpuSeconds();
    StackSegmentation s = SegmentImageStack(stack, nullptr, o, workspace);
    total += CpuSeconds() - t0;
    regions = s.num_regions();
    benchmark::DoNotOptimize(s.labels.labels.data());
  }
  g_seconds[label] = total / state.iterations();
  state.counters["regions"] = regions;
  Record(state, label, double(w) * h);
}

void BM_OpenCv(benchmark::State& state, int w, int h, std::string label) {
  const RgbImage& im = Stack(w, h, 1)[0];
  cv::Mat bgr(h, w, CV_8UC3, const_cast<uint8_t*>(im.rgb.data()));
  auto gs = cv::ximgproc::segmentation::createGraphSegmentation(kSigma, static_cast<float>(kK), kMinSize);
  cv::Mat labels;
  double total = 0;
  gs->processImage(bgr, labels);  // untimed, as for ours
  for (auto _ : state) {
    const double t0 = CpuSeconds();
    gs->processImage(bgr, labels);
    total += CpuSeconds() - t0;
    benchmark::DoNotOptimize(labels.data);
  }
  double max_label = 0;
  cv::minMaxLoc(labels, nullptr, &max_label);
  state.counters["regions"] = max_label + 1;
  g_seconds[label] = total / state.iterations();
  Record(state, label, double(w) * h);
}

// HAC input like a segmentation's: regions of a few materials (cluster
// centres) with per-region variation, unit sizes (so that average linkage is
// scipy's UPGMA).
HacInput HacData(int n, int dims, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(0, 1);
  const int centres = std::max(3, n / 30);
  std::vector<double> c(size_t(centres) * dims);
  for (double& v : c) v = 0.1 + 0.8 * u(rng);
  HacInput in;
  in.num_regions = n;
  in.dims = dims;
  in.channels = 3;
  for (int r = 0; r < n; ++r) {
    const int k = static_cast<int>(rng() % centres);
    for (int j = 0; j < dims; ++j) in.strips.push_back(std::clamp(c[size_t(k) * dims + j] + 0.4 * (u(rng) - 0.5), 0.0, 1.0));
    in.sizes.push_back(1);
  }
  return in;
}

struct HacCase {
  int n, dims;
  Linkage linkage;
  StripDistance distance;
  std::string name() const {
    return std::to_string(n) + "x" + std::to_string(dims) + " " + LinkageName(linkage) + " " + StripDistanceName(distance);
  }
};
struct HacOutcome {
  double ours = 0, scipy = -1;
  uint32_t clusters = 0;
  std::string agreement = "not run";
};
std::map<std::string, HacOutcome> g_hac;
constexpr double kHacThreshold = 0.9;

std::vector<uint32_t> Canonical(const std::vector<uint32_t>& labels) {
  std::map<uint32_t, uint32_t> id;
  std::vector<uint32_t> out;
  for (uint32_t l : labels) out.push_back(id.emplace(l, static_cast<uint32_t>(id.size())).first->second);
  return out;
}

// Runs scipy on the same vectors in a child process; fills scipy seconds and
// compares its flat clusters with ours.
void RunScipy(const HacCase& c, const HacInput& in, const std::vector<uint32_t>& ours, HacOutcome* outcome) {
  const std::string path = (std::filesystem::temp_directory_path() /
                            ("matscan_hac_" + std::to_string(::getpid()) + ".f64")).string();
  {
    std::ofstream f(path, std::ios::binary);
    f.write(reinterpret_cast<const char*>(in.strips.data()), std::streamsize(in.strips.size() * sizeof(double)));
  }
  char t_d[64];
  std::snprintf(t_d, sizeof t_d, "%.17g", DistanceThreshold(kHacThreshold, 3, c.distance));
  const std::string cmd = std::string("/usr/bin/python3 ") + MATSCAN_SCIPY_SCRIPT + " " + path + " " +
                          std::to_string(c.n) + " " + std::to_string(c.dims) + " " + LinkageName(c.linkage) + " " +
                          StripDistanceName(c.distance) + " " + t_d + " 2>/dev/null";
  FILE* p = popen(cmd.c_str(), "r");
  std::string text;
  if (p) {
    char buf[1 << 16];
    size_t got;
    while ((got = fread(buf, 1, sizeof buf, p)) > 0) text.append(buf, got);
    pclose(p);
  }
  std::filesystem::remove(path);
  std::istringstream ss(text);
  std::string word;
  if (!(ss >> word) || word != "seconds" || !(ss >> outcome->scipy)) {
    outcome->agreement = "scipy unavailable (install python3-scipy)";
    outcome->scipy = -1;
    return;
  }
  std::vector<uint32_t> theirs;
  for (uint32_t l; ss >> l;) theirs.push_back(l);
  outcome->agreement = Canonical(theirs) == Canonical(ours) ? "same clusters" : "CLUSTERS DIFFER";
}

void BM_Hac(benchmark::State& state, HacCase c) {
  const HacInput in = HacData(c.n, c.dims, 42 + c.n + c.dims);
  HacOptions o;
  o.linkage = c.linkage;
  o.distance = c.distance;
  o.threshold = kHacThreshold;
  HacResult r;
  double total = 0;
  for (auto _ : state) {
    const double t0 = CpuSeconds();
    r = ClusterRegions(in, o);
    total += CpuSeconds() - t0;
  }
  HacOutcome& out = g_hac[c.name()];
  out.ours = total / state.iterations();
  out.clusters = r.num_clusters;
  state.counters["clusters"] = r.num_clusters;
  RunScipy(c, in, r.cluster_of_region, &out);
  state.SetLabel(out.agreement);
}

void PrintRatio(const char* what, const std::string& ours, const std::string& peer, double pixels) {
  if (!g_seconds.count(ours) || !g_seconds.count(peer)) return;
  const double a = g_seconds[ours], b = g_seconds[peer];
  std::printf("%-44s ours %8.2f Mpix/s  %-22s %8.2f Mpix/s  ratio %.2fx\n", what, pixels / a / 1e6,
              peer.c_str(), pixels / b / 1e6, b / a);
}

}  // namespace
}  // namespace matscan::segmentation

int main(int argc, char** argv) {
  using namespace matscan::segmentation;
  cv::setNumThreads(1);  // one core each: the goal is per-core speed
  struct Size {
    int w, h;
    const char* name;
  };
  const Size sizes[] = {{481, 321, "481x321"}, {1732, 1155, "2Mpix"}};
  for (const Size& s : sizes) {
    benchmark::RegisterBenchmark((std::string("single/ours/") + s.name).c_str(), BM_Ours, s.w, s.h, 1,
                                 StackMetric::kMax, std::string("ours ") + s.name, true)
        ->Unit(benchmark::kMillisecond)->MinTime(0.5);
    benchmark::RegisterBenchmark((std::string("single/ours-fresh/") + s.name).c_str(), BM_Ours, s.w, s.h, 1,
                                 StackMetric::kMax, std::string("ours fresh ") + s.name, false)
        ->Unit(benchmark::kMillisecond)->MinTime(0.5);
    benchmark::RegisterBenchmark((std::string("single/opencv/") + s.name).c_str(), BM_OpenCv, s.w, s.h,
                                 std::string("opencv ") + s.name)
        ->Unit(benchmark::kMillisecond)->MinTime(0.5);
  }
  const StackMetric metrics[] = {StackMetric::kMax, StackMetric::kMean, StackMetric::kMedian};
  for (int n : {1, 6, 100}) {
    for (StackMetric m : metrics) {
      if (n == 1 && m != StackMetric::kMax) continue;
      const std::string label = "stack " + std::to_string(n) + " " + StackMetricName(m);
      benchmark::RegisterBenchmark(("stack/1Mpix/" + std::to_string(n) + "/" + StackMetricName(m)).c_str(),
                                   BM_Ours, 1224, 817, n, m, label, true)
          ->Unit(benchmark::kMillisecond)->MinTime(n == 100 ? 0.1 : 0.5);
    }
  }
  std::vector<HacCase> hac_cases;
  for (int n : {300, 3000, 10000}) {
    for (int dims : {18, 300}) {
      for (Linkage l : {Linkage::kComplete, Linkage::kAverage}) {
        for (StripDistance d : {StripDistance::kSsd, StripDistance::kCosine}) {
          hac_cases.push_back({n, dims, l, d});
          benchmark::RegisterBenchmark(("hac/" + hac_cases.back().name()).c_str(), BM_Hac, hac_cases.back())
              ->Unit(benchmark::kMillisecond)
              ->Iterations(n >= 3000 ? 1 : 5);
        }
      }
    }
  }
  benchmark::Initialize(&argc, argv);
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();

  std::printf("\n== segmentation: ours vs OpenCV GraphSegmentation (sigma %.1f, k %.0f, min_size %d, one core)\n",
              0.8, 300.0, 50);
  PrintRatio("single image 481x321", "ours 481x321", "opencv 481x321", 481.0 * 321);
  PrintRatio("single image 1732x1155 (2 Mpixel)", "ours 2Mpix", "opencv 2Mpix", 1732.0 * 1155);
  PrintRatio("481x321, ours allocating per call", "ours fresh 481x321", "opencv 481x321", 481.0 * 321);
  PrintRatio("2 Mpixel, ours allocating per call", "ours fresh 2Mpix", "opencv 2Mpix", 1732.0 * 1155);
  std::printf("\n== stacks of 1224x817 (1 Mpixel): cost relative to one image (goal: 6 images <= 2x)\n");
  const double one = g_seconds.count("stack 1 max") ? g_seconds["stack 1 max"] : 0;
  for (int n : {6, 100}) {
    for (const char* m : {"max", "mean", "median"}) {
      const std::string label = "stack " + std::to_string(n) + " " + m;
      if (!g_seconds.count(label) || one == 0) continue;
      std::printf("%3d images, %-6s  %8.1f ms  = %5.2fx one image (%.1f ms)\n", n, m, g_seconds[label] * 1e3,
                  g_seconds[label] / one, one * 1e3);
      if (n == 6) {
        matscan::bench::Goal("segmentation", std::string("stack of 6 images, ") + m + ", vs one image",
                             matscan::bench::Fmt("%.1f ms", g_seconds[label] * 1e3),
                             "one image " + matscan::bench::Fmt("%.1f ms", one * 1e3),
                             matscan::bench::Fmt("%.2fx", g_seconds[label] / one), "<= 2x", g_seconds[label] / one <= 2);
      }
    }
  }
  std::printf("\n== HAC: ours vs scipy.cluster.hierarchy.linkage (pdist + linkage + fcluster), similarity %.2f\n",
              kHacThreshold);
  std::printf("%-34s %10s %10s %8s %9s  %s\n", "regions x dims, linkage, distance", "ours s", "scipy s", "ratio",
              "clusters", "agreement");
  for (const HacCase& c : hac_cases) {
    if (!g_hac.count(c.name())) continue;
    const HacOutcome& h = g_hac[c.name()];
    if (h.scipy < 0) {
      std::printf("%-34s %10.3f %10s %8s %9u  %s\n", c.name().c_str(), h.ours, "-", "-", h.clusters,
                  h.agreement.c_str());
    } else {
      std::printf("%-34s %10.3f %10.3f %7.2fx %9u  %s\n", c.name().c_str(), h.ours, h.scipy, h.scipy / h.ours,
                  h.clusters, h.agreement.c_str());
      matscan::bench::Goal("segmentation", "HAC " + c.name(), matscan::bench::Fmt("%.3f s", h.ours),
                           "scipy " + matscan::bench::Fmt("%.3f s", h.scipy), matscan::bench::Fmt("%.2fx", h.scipy / h.ours),
                           ">= 2x", h.scipy / h.ours >= 2);
    }
  }
  return 0;
}
