#pragma once
// The simulated rig's camera: a CPU ray caster over a resolved Scene.
//
// Each pixel's colour is the reflectance model of ARCHITECTURE.md
// (worker/reflectance/brdf.h, the project's one implementation) evaluated in
// the local frame of the surface point for every source that is on: the
// point lights (inverse-square falloff, shadow rays) and the projector, an
// inverse pinhole camera casting its pattern (OpenCV's gray-code sequence)
// with shadows of its own. Then the sensor: exposure, shot and read noise,
// clipping at white, 8- or 16-bit quantisation. Beside each image the ground
// truth of what every pixel sees.
//
// Light transport is linear in the sources, so the renderer keeps, for the
// last table angle it rendered, every pixel's surface point and each source's
// contribution at full power: the ~48 frames of one view (gray code plus one
// image per light) then cost one ray cast, and each further frame only a sum
// and the sensor. The result does not depend on the cache, the thread count
// or the order of calls: a frame is a function of (scene, RigView).
//
// Deterministic: the noise of a pixel is a hash of (noise_seed, pixel,
// channel).

#include <array>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "scene.pb.h"

namespace matscan {

struct RenderOptions {
  // Worker threads; 0 = the hardware's concurrency.
  int threads = 0;
  // Rays per pixel along each axis (1 = through the centre; 2 = 4 rays on a
  // 2x2 grid ...): anti-aliasing. 1..4.
  int samples_per_axis = 1;
  // Keep the last angle's surface points and light transport (see above).
  bool cache = true;
  // Fill Frame::linear (the camera endpoint does without it).
  bool keep_linear = true;

  // Empty when valid; else one line naming the field.
  std::string Check() const;
};

// One projector image on show and its share of the projector's light; a
// settling projector shows the old pattern fading into the new one.
struct ProjectorShowing {
  int pattern = 0;      // PROJECTOR_PATTERN: 0 dark, 1 white, 2 + k gray-code image k
  double weight = 1.0;  // 0..1
};

// What the rig shows at one instant.
struct RigView {
  // The table's actual angle, degrees.
  double table_angle_deg = 0;
  // Per calibration light, the fraction of its full intensity (LIGHT_ACTUAL /
  // 1000); missing entries are off.
  std::vector<double> light_levels;
  // Empty: the projector is off.
  std::vector<ProjectorShowing> projector;
  // 0 = the calibration's reference exposure.
  double exposure_ms = 0;
  uint64_t noise_seed = 0;
  // No shot or read noise (the scene's sensor.noise_free also turns it off).
  bool noise_free = false;
};

struct GroundTruthMaps {
  int width = 0, height = 0;
  // Row-major, one entry per pixel, from the ray through the pixel's centre.
  std::vector<uint16_t> material_id;  // 1 + index into scene.materials; 0 = nothing hit
  std::vector<uint16_t> part_id;      // 1 + index into PartNames(); 0 = nothing hit
  std::vector<float> depth;           // camera z, metres; 0 = nothing hit
  std::vector<float> normal;          // unit, rig frame, facing the camera; 3 per pixel
};

struct Frame {
  int width = 0, height = 0;
  int bit_depth = 8;
  // RGB interleaved, row-major, 0 .. 2^bit_depth - 1.
  std::vector<uint16_t> pixels;
  // The same before noise and quantisation, in sensor units (1 = white), not
  // clipped: what the model predicts the sensor sees. Empty unless
  // RenderOptions::keep_linear.
  std::vector<float> linear;
  GroundTruthMaps truth;  // filled when asked for
};

class Renderer {
 public:
  // Compiles a resolved scene (LoadScene / ResolveScene): materials, placed
  // shapes, mesh hierarchies, the projector's pattern images. Throws
  // SceneError on a scene ValidateScene rejects, std::invalid_argument on bad
  // options.
  Renderer(const Scene& resolved, const RenderOptions& options = {});
  ~Renderer();
  Renderer(const Renderer&) = delete;
  Renderer& operator=(const Renderer&) = delete;

  // Renders one frame. Throws std::invalid_argument for a view the scene
  // cannot show (a pattern out of range, a non-finite angle, a negative
  // level or exposure). Not safe to call from two threads at once; the
  // renderer uses its own worker threads inside.
  Frame Render(const RigView& view, bool with_truth = false);

  // The GroundTruth message of a frame rendered from `view` (maps, names,
  // rig state, calibration).
  GroundTruth TruthMessage(const RigView& view, const GroundTruthMaps& maps) const;

  const Scene& scene() const;
  // PROJECTOR_PATTERN values the projector takes (2 + gray-code images).
  int pattern_count() const;
  // One name per part, "object/part", in part-id order.
  std::vector<std::string> PartNames() const;
  // The light positions (rig frame) at a table angle: fixed, or turned with
  // the table in LIGHT_SPIN mode.
  std::vector<std::array<double, 3>> LightPositions(double table_angle_deg) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace matscan
