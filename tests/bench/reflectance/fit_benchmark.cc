// Fit time per region: FitRegion (variable projection, all starts) against the
// straightforward formulation (one AutoDiff block per observation, DENSE_QR,
// single start), on the same observations in the same run. Prints the table
// of ratios and final costs at the end. Both fits are held to the same lobe
// rule (MinLobeSupport), so "plain cost" is the straightforward fit's answer
// to FitRegion's problem; "raw cost" is where its solver first stopped, with
// any lobe the rule drops still in; "vs 1st solve" is the speed-up against
// that first solve alone.

#include <benchmark/benchmark.h>

#include <cmath>
#include <cstdio>
#include <map>
#include <string>

#include "tests/bench/reflectance/straightforward_fit.h"
#include "worker/reflectance/fit.h"
#include "worker/reflectance/synthetic.h"
#include "worker/training/training_set.h"

namespace matscan {
namespace {

// A region of about `n` usable observations of a measured three-lobe material
// (the default set's vinyl, from Lafortune et al.'s blue paint), 2% noise.
const Signature& Vinyl() {
  static const Signature vinyl = [] {
    for (const Material& m : DefaultTrainingSet().materials()) {
      if (m.name() == "vinyl") return m.samples(0).signature();
    }
    return Signature();
  }();
  return vinyl;
}

const RegionObservations& Region(int n) {
  static std::map<int, RegionObservations> cache;
  auto it = cache.find(n);
  if (it != cache.end()) return it->second;
  const Signature& vinyl = Vinyl();
  // Size the swatch so that about n observations survive the exclusions: a
  // pilot capture gives the usable share per point.
  SwatchCaptureOptions capture;
  capture.seed = 5;
  capture.points = 200;
  const FitResult pilot = FitRegion(SimulateSwatchCapture(vinyl, RADIOMETRIC, capture));
  const double per_point = static_cast<double>(pilot.report.observations_used()) / capture.points;
  capture.points = std::max(1, static_cast<int>(std::lround(n / per_point)));
  return cache[n] = SimulateSwatchCapture(vinyl, RADIOMETRIC, capture);
}

struct Outcome {
  double seconds = 0;
  double cost = 0;
  double truth_cost = 0;  // of the generating signature: the noise floor
  double raw_cost = 0;    // plain: before the lobe rule
  int pruned = 0;         // plain: lobes the rule dropped
  double first_solve_seconds = 0;  // plain: its first solve alone
  int iterations = 0;
  size_t observations = 0;
};
std::map<std::string, Outcome>& Outcomes() {
  static std::map<std::string, Outcome> outcomes;
  return outcomes;
}

void BM_FitRegion(benchmark::State& state) {
  const RegionObservations& obs = Region(static_cast<int>(state.range(0)));
  FitResult r;
  for (auto _ : state) {
    r = FitRegion(obs);
    benchmark::DoNotOptimize(r);
  }
  const FitOptions options;
  Outcome& o = Outcomes()["fast/" + std::to_string(state.range(0))];
  o.cost = FitCost(obs, r.signature, options);
  o.truth_cost = FitCost(obs, Vinyl(), options);
  o.iterations = static_cast<int>(r.report.iterations());
  o.observations = r.report.observations_used();
  state.counters["observations"] = static_cast<double>(o.observations);
  state.counters["obs_per_s"] = benchmark::Counter(static_cast<double>(o.observations),
                                                   benchmark::Counter::kIsIterationInvariantRate);
  state.counters["final_cost"] = o.cost;
}

void BM_Straightforward(benchmark::State& state) {
  const RegionObservations& obs = Region(static_cast<int>(state.range(0)));
  bench::StraightforwardResult r;
  const FitOptions options;
  for (auto _ : state) {
    r = bench::FitStraightforward(obs, options);
    benchmark::DoNotOptimize(r);
  }
  Outcome& o = Outcomes()["plain/" + std::to_string(state.range(0))];
  o.cost = FitCost(obs, r.signature, options);
  o.raw_cost = FitCost(obs, r.unpruned, options);
  o.pruned = r.pruned_lobes;
  o.first_solve_seconds = r.first_solve_seconds;
  o.iterations = r.iterations;
  state.counters["obs_per_s"] = benchmark::Counter(static_cast<double>(obs.observations_size()),
                                                   benchmark::Counter::kIsIterationInvariantRate);
  state.counters["final_cost"] = o.cost;
}

BENCHMARK(BM_FitRegion)->Arg(1000)->Arg(10000)->Arg(100000)->Unit(benchmark::kMillisecond)->MinTime(0.5);
BENCHMARK(BM_Straightforward)->Arg(1000)->Arg(10000)->Arg(100000)->Unit(benchmark::kMillisecond)->Iterations(1);

// Records each benchmark's real time per iteration for the closing table.
class Reporter : public benchmark::ConsoleReporter {
 public:
  void ReportRuns(const std::vector<Run>& runs) override {
    for (const Run& run : runs) {
      const std::string name = run.benchmark_name();
      const size_t a = name.find('/') + 1;
      const std::string n = name.substr(a, name.find('/', a) - a);
      const std::string key = (name.rfind("BM_FitRegion", 0) == 0 ? "fast/" : "plain/") + n;
      Outcomes()[key].seconds = run.GetAdjustedRealTime() / 1e3;  // ms -> s
    }
    ConsoleReporter::ReportRuns(runs);
  }
};

}  // namespace
}  // namespace matscan

int main(int argc, char** argv) {
  benchmark::Initialize(&argc, argv);
  matscan::Reporter reporter;
  benchmark::RunSpecifiedBenchmarks(&reporter);
  auto& out = matscan::Outcomes();
  std::printf("\nfit of one region, one core: variable projection (all starts) vs straightforward\n");
  std::printf("%10s %12s %14s %12s %10s %14s %14s %14s %14s %22s\n", "obs", "fast ms", "fast obs/s", "plain ms",
              "speedup", "vs 1st solve", "fast cost", "plain cost", "truth cost", "plain raw cost (lobes)");
  for (int n : {1000, 10000, 100000}) {
    const std::string k = std::to_string(n);
    if (!out.count("fast/" + k) || !out.count("plain/" + k)) continue;
    const auto& f = out["fast/" + k];
    const auto& p = out["plain/" + k];
    std::printf("%10zu %12.1f %14.0f %12.1f %9.1fx %13.1fx %14.6g %14.6g %14.6g %14.6g (-%d)%s\n", f.observations,
                1e3 * f.seconds, f.observations / f.seconds, 1e3 * p.seconds, p.seconds / f.seconds,
                p.first_solve_seconds / f.seconds, f.cost, p.cost, f.truth_cost, p.raw_cost, p.pruned,
                f.cost <= p.cost * (1 + 1e-6) ? "" : "  (fast cost higher)");
  }
  benchmark::Shutdown();
  return 0;
}
