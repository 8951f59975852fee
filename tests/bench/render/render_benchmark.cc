// The simulated rig's render budget: Mpixel/s for the shoe scene at 1280x960
// on 2 threads (a cold frame: every ray cast and every shadow ray; a frame of
// a view already cast: only the sum and the sensor), and the time of a full
// 8-view capture at 640x480 - 8 x (dark + white + 40 gray-code images + 6
// lights) = 384 frames, rendered and PNG-encoded as the camera endpoint does.
// Goal: the capture in under 30 s on 2 cores.

#include <benchmark/benchmark.h>

#include <string>

#include "rig_agent/sim/image_io.h"
#include "rig_agent/sim/render.h"
#include "rig_agent/sim/scene.h"

namespace matscan {
namespace {

const std::string kShoe = std::string(MATSCAN_SOURCE_DIR) + "/rig_agent/sim/scenes/shoe.txtpb";

void SetMpixels(benchmark::State& state, double pixels_per_frame) {
  state.counters["Mpixel/s"] =
      benchmark::Counter(pixels_per_frame * 1e-6 * state.iterations(), benchmark::Counter::kIsRate);
}

// Every frame at a new angle: the full ray cast, one light's shadow rays.
void BM_ShoeColdFrameOneLight(benchmark::State& state) {
  Renderer renderer(LoadScene(kShoe, 1280, 960), {.threads = 2, .keep_linear = false});
  RigView view;
  view.light_levels = {0, 0, 1.0};
  double angle = 0;
  for (auto _ : state) {
    view.table_angle_deg = angle += 1;
    benchmark::DoNotOptimize(renderer.Render(view).pixels.data());
  }
  SetMpixels(state, 1280.0 * 960);
}
BENCHMARK(BM_ShoeColdFrameOneLight)->Unit(benchmark::kMillisecond)->UseRealTime();

// A new angle with all six lights and the projector on: seven shadow rays a pixel.
void BM_ShoeColdFrameEverySource(benchmark::State& state) {
  Renderer renderer(LoadScene(kShoe, 1280, 960), {.threads = 2, .keep_linear = false});
  RigView view;
  view.light_levels.assign(6, 0.5);
  view.projector = {{1, 1.0}};
  double angle = 0;
  for (auto _ : state) {
    view.table_angle_deg = angle += 1;
    benchmark::DoNotOptimize(renderer.Render(view).pixels.data());
  }
  SetMpixels(state, 1280.0 * 960);
}
BENCHMARK(BM_ShoeColdFrameEverySource)->Unit(benchmark::kMillisecond)->UseRealTime();

// The same angle, the next gray-code pattern: what most frames of a capture cost.
void BM_ShoeFrameOfACastView(benchmark::State& state) {
  Renderer renderer(LoadScene(kShoe, 1280, 960), {.threads = 2, .keep_linear = false});
  RigView view;
  view.projector = {{2, 1.0}};
  renderer.Render(view);
  int pattern = 2;
  for (auto _ : state) {
    view.projector = {{pattern, 1.0}};
    pattern = pattern == renderer.pattern_count() - 1 ? 2 : pattern + 1;
    view.noise_seed++;
    benchmark::DoNotOptimize(renderer.Render(view).pixels.data());
  }
  SetMpixels(state, 1280.0 * 960);
}
BENCHMARK(BM_ShoeFrameOfACastView)->Unit(benchmark::kMillisecond)->UseRealTime();

// The whole capture the rig agent takes of one object, as the camera serves it.
void BM_ShoeCapture8Views640x480(benchmark::State& state) {
  const Scene scene = LoadScene(kShoe, 640, 480);
  int frames = 0;
  size_t png_bytes = 0;
  for (auto _ : state) {
    Renderer renderer(scene, {.threads = 2, .keep_linear = false});
    for (int view_index = 0; view_index < 8; ++view_index) {
      RigView view;
      view.table_angle_deg = 45.0 * view_index;
      for (int pattern = 0; pattern < renderer.pattern_count(); ++pattern) {
        view.projector = {{pattern, 1.0}};
        view.noise_seed = ++frames;
        png_bytes += EncodePng(renderer.Render(view), 1).size();
      }
      view.projector.clear();
      for (int light = 0; light < 6; ++light) {
        view.light_levels.assign(6, 0.0);
        view.light_levels[light] = 1.0;
        view.noise_seed = ++frames;
        png_bytes += EncodePng(renderer.Render(view), 1).size();
      }
    }
  }
  state.counters["frames"] = frames / static_cast<double>(state.iterations());
  state.counters["frames/s"] = benchmark::Counter(frames, benchmark::Counter::kIsRate);
  state.counters["MB/capture"] = png_bytes / 1e6 / static_cast<double>(state.iterations());
}
BENCHMARK(BM_ShoeCapture8Views640x480)->Unit(benchmark::kSecond)->UseRealTime()->Iterations(1);

}  // namespace
}  // namespace matscan

BENCHMARK_MAIN();
