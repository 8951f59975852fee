#pragma once
// Scenes of the simulated rig (proto/scene.proto): loading, resolving and
// validating. A resolved scene is self-contained: its calibration is inline
// and scaled to the image size, every material is in `materials` (the
// default library expanded), and mesh paths are absolute.

#include <stdexcept>
#include <string>

#include "scene.pb.h"

namespace matscan {

// One line: the file (when there is one), the field and what is wrong, e.g.
// "shoe.txtpb: objects[1].parts[2] (toe cap): material 'lether' is not in the library".
class SceneError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// Reads a Scene (.txtpb/.textproto/.pbtxt, .json or .pb), then resolves and
// validates it. Throws SceneError.
Scene LoadScene(const std::string& path);
// The same rendered at width x height (the intrinsics scaled); 0 x 0 keeps
// the scene's own size.
Scene LoadScene(const std::string& path, uint32_t width, uint32_t height);

// The resolution step of LoadScene for a scene built in code: relative paths
// (calibration_file, meshes) against `base_dir`. Throws SceneError naming the
// field (prefixed by `what` when not empty).
Scene ResolveScene(const Scene& scene, const std::string& base_dir, const std::string& what = "");

// Empty when a resolved scene is usable; else one line naming the field.
// Checks calibration (positive focal lengths and sizes, orthonormal
// rotations, unit-able turntable axis, 1..8 lights with finite positions and
// non-negative intensities), materials (unique names, valid signatures),
// objects and parts (one shape each, positive sizes, known materials in parts
// and clip planes, readable meshes), sensor and controller settings.
std::string ValidateScene(const Scene& resolved);

// Default values of the optional settings, applied where a scene leaves them 0.
struct SceneDefaults {
  static constexpr unsigned kBitDepth = 8;
  static constexpr double kReferenceExposureMs = 10;  // calibration.reference_exposure_ms, as the agent reads 0
  static constexpr double kFullWell = 20000;
  static constexpr double kReadNoise = 0.002;
  static constexpr double kProjectorIntensity = 4;
  static constexpr double kProjectorSettleMs = 40;
  static constexpr double kInitialAngleDeg = 30;
  static constexpr unsigned kLightRampMs = 200;
};

// The number of PROJECTOR_PATTERN values a resolved scene's projector takes:
// 2 (dark, white) + the gray-code sequence for its resolution.
int ProjectorPatternCount(const Scene& resolved);

}  // namespace matscan
