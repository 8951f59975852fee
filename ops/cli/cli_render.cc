// matscan render: one frame of a simulated-rig scene, without a server.

#include <cmath>
#include <cstdio>
#include <stdexcept>

#include "ops/cli/cli.h"
#include "proto/message_io.h"
#include "rig_agent/sim/image_io.h"
#include "rig_agent/sim/render.h"
#include "rig_agent/sim/scene.h"

namespace matscan::cli {
namespace {

const char kHelp[] =
    "usage: matscan render --scene F --angle A [--light I... [--level L...]] [--pattern P]\n"
    "                      --out img.png [--gt DIR] [flags]\n\n"
    "Renders what the simulated rig's camera sees with the turntable at angle A\n"
    "(degrees) and the given lights and projector pattern on: the physically based\n"
    "renderer of matscan-rig-sim, without the server. With neither --light nor\n"
    "--pattern every light is on at full level.\n\n"
    "  --scene F        a matscan.Scene (.txtpb, .json or .pb; rig_agent/sim/scenes/)\n"
    "  --angle A        turntable angle, degrees (default 0)\n"
    "  --light I...     lights to switch on, 0-based calibration indices\n"
    "  --level L...     their levels in per mille, 0..1000, one for all or one each (default 1000)\n"
    "  --pattern P      projector on with PROJECTOR_PATTERN P: 0 dark, 1 white, 2+k gray-code image k\n"
    "  --out F          the PNG to write (RGB, the scene sensor's bit depth)\n"
    "  --gt DIR         also write the ground truth: material.png part.png depth.png normal.png\n"
    "                   (16-bit ids, depth in 0.1 mm) and ground_truth.pb\n"
    "  --calibration F  also write the calibration the frame was rendered with (.txtpb/.json/.pb)\n"
    "  --exposure MS    exposure in ms (default: the calibration's reference exposure)\n"
    "  --size WxH       render at another size (intrinsics scaled), e.g. 640x480\n"
    "  --seed N         noise seed (default 0)\n"
    "  --noise-free     no shot or read noise\n"
    "  --samples N      rays per pixel along each axis, 1..4 (default 1; 2 anti-aliases)\n"
    "  --threads N      worker threads (default: all cores)\n"
    "  --json           print what was rendered as JSON\n\n"
    "examples:\n"
    "  matscan render --scene rig_agent/sim/scenes/shoe.txtpb --angle 45 --out shoe.png\n"
    "  matscan render --scene rig_agent/sim/scenes/shoe.txtpb --angle 0 --light 2 --level 800 \\\n"
    "      --out shoe_l2.png --gt shoe_gt\n"
    "  matscan render --scene rig_agent/sim/scenes/bowl_and_pepper_shaker.txtpb --pattern 7 --out gc.png\n\n"
    "exit status: 0 rendered, 1 bad scene or unwritable output, 2 bad usage\n";

long long ParseIndex(const std::string& text, const std::string& flag) {
  char* end = nullptr;
  const long long v = std::strtoll(text.c_str(), &end, 10);
  if (text.empty() || *end != '\0') throw UsageError(flag + ": '" + text + "' is not an integer");
  return v;
}

}  // namespace

int RunRender(const std::vector<std::string>& argv) {
  if (PrintHelpIfAsked(argv, kHelp)) return 0;
  Args args(argv);
  const std::string scene_path = args.Require("--scene");
  const double angle = args.Double("--angle", 0);
  const std::vector<std::string> light_words = args.Has("--light") ? args.Values("--light") : std::vector<std::string>{};
  const std::vector<std::string> level_words = args.Has("--level") ? args.Values("--level") : std::vector<std::string>{};
  const long long pattern = args.Int("--pattern", -1);
  const std::string out = args.Require("--out");
  const std::optional<std::string> gt_dir = args.Value("--gt");
  const std::optional<std::string> calibration_out = args.Value("--calibration");
  const double exposure = args.Double("--exposure", 0);
  const std::optional<std::string> size = args.Value("--size");
  const long long seed = args.Int("--seed", 0);
  const bool noise_free = args.Flag("--noise-free");
  const long long samples = args.Int("--samples", 1);
  const long long threads = args.Int("--threads", 0);
  const bool json = args.Flag("--json");
  args.Finish();

  if (!std::isfinite(angle)) throw UsageError("--angle must be finite");
  if (!(exposure >= 0) || !std::isfinite(exposure)) throw UsageError("--exposure must be >= 0");
  if (samples < 1 || samples > 4) throw UsageError("--samples must be in 1..4");
  if (threads < 0 || threads > 256) throw UsageError("--threads must be in 0..256");
  if (!level_words.empty() && light_words.empty()) throw UsageError("--level needs --light");
  if (level_words.size() > 1 && level_words.size() != light_words.size()) {
    throw UsageError("--level: give one level for all lights or one per --light");
  }
  if (seed < 0) throw UsageError("--seed must be >= 0");

  uint32_t width = 0, height = 0;
  if (size) ParseSize("--size", *size, &width, &height);
  const Scene scene = LoadScene(scene_path, width, height);  // SceneError: exit 1

  RigView view;
  view.table_angle_deg = angle;
  view.exposure_ms = exposure;
  view.noise_seed = static_cast<uint64_t>(seed);
  view.noise_free = noise_free;
  const int lights = scene.calibration().lights_size();
  view.light_levels.assign(lights, 0.0);
  if (light_words.empty() && pattern < 0) {
    view.light_levels.assign(lights, 1.0);
  }
  for (size_t i = 0; i < light_words.size(); ++i) {
    const long long index = ParseIndex(light_words[i], "--light");
    if (index < 0 || index >= lights) {
      throw UsageError("--light " + light_words[i] + ": the scene has lights 0.." + std::to_string(lights - 1));
    }
    long long level = 1000;
    if (!level_words.empty()) level = ParseIndex(level_words[level_words.size() == 1 ? 0 : i], "--level");
    if (level < 0 || level > 1000) throw UsageError("--level must be in 0..1000 per mille");
    view.light_levels[index] = level / 1000.0;
  }

  RenderOptions options;
  options.threads = static_cast<int>(threads);
  options.samples_per_axis = static_cast<int>(samples);
  Renderer renderer(scene, options);
  if (pattern >= 0) {
    if (pattern >= renderer.pattern_count()) {
      throw UsageError("--pattern: the projector takes 0.." + std::to_string(renderer.pattern_count() - 1));
    }
    view.projector.push_back({static_cast<int>(pattern), 1.0});
  }
  const Frame frame = renderer.Render(view, gt_dir.has_value());
  WriteFramePng(out, frame);
  if (gt_dir) WriteGroundTruth(*gt_dir, renderer.TruthMessage(view, frame.truth));
  if (calibration_out) WriteMessage(*calibration_out, scene.calibration());

  size_t hit = 0, saturated = 0;
  const uint16_t white = static_cast<uint16_t>((1u << frame.bit_depth) - 1);
  for (size_t i = 0; i < frame.pixels.size(); i += 3) {
    if (frame.pixels[i] == white || frame.pixels[i + 1] == white || frame.pixels[i + 2] == white) ++saturated;
  }
  for (size_t i = 0; i < frame.linear.size(); i += 3) hit += frame.linear[i] + frame.linear[i + 1] + frame.linear[i + 2] > 0;
  const double pixels = static_cast<double>(frame.width) * frame.height;
  if (json) {
    std::printf("{\"out\": \"%s\", \"width\": %d, \"height\": %d, \"bit_depth\": %d, \"angle_deg\": %.6g, "
                "\"lit_fraction\": %.6f, \"saturated_fraction\": %.6f}\n",
                out.c_str(), frame.width, frame.height, frame.bit_depth, angle, hit / pixels, saturated / pixels);
  } else {
    std::printf("%s: %dx%d %d-bit, angle %.6g deg, %.1f%% of pixels lit, %.2f%% saturated\n", out.c_str(),
                frame.width, frame.height, frame.bit_depth, angle, 100 * hit / pixels, 100 * saturated / pixels);
  }
  return 0;
}

}  // namespace matscan::cli
