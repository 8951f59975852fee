#include "rig_agent/capture_plan.h"

#include <cmath>
#include <cstdio>
#include <stdexcept>

namespace matscan::rig {
namespace {

int CeilLog2(int v) {
  int bits = 0;
  while ((1 << bits) < v) ++bits;
  return bits;
}

}  // namespace

int GrayCodeImageCount(int w, int h) {
  if (w < 2 || h < 2) throw std::invalid_argument("projector size must be at least 2 x 2");
  return 2 * (CeilLog2(w) + CeilLog2(h));
}

CapturePlan CompletePlan(const CapturePlan& in, const RigCalibration& calibration) {
  CapturePlan p = in;
  if (p.mode() == RIG_MODE_UNSPECIFIED) p.set_mode(calibration.mode() == LIGHT_SPIN ? LIGHT_SPIN : TURNTABLE);
  if (p.exposure_ms() == 0) {
    p.set_exposure_ms(calibration.reference_exposure_ms() > 0 ? calibration.reference_exposure_ms() : 10);
  }
  if (!(p.exposure_ms() > 0)) throw std::invalid_argument("plan: exposure_ms must be > 0");
  if (p.lights_size() == 0) {
    for (uint32_t i = 0; i < 6; ++i) {
      PlannedLight* l = p.add_lights();
      l->set_light(i);
      l->set_level(1000);
    }
  }
  for (int i = 0; i < p.lights_size(); ++i) {
    const PlannedLight& l = p.lights(i);
    const std::string name = "plan: lights[" + std::to_string(i) + "]";
    if (l.light() > 7) throw std::invalid_argument(name + ".light must be 0..7");
    if (l.level() < 1 || l.level() > 1000) throw std::invalid_argument(name + ".level must be 1..1000");
    // A frame's file name is its identity in the spool (one per light and
    // view): a light planned twice would be skipped as already taken.
    for (int j = 0; j < i; ++j) {
      if (p.lights(j).light() == l.light()) {
        throw std::invalid_argument(name + ".light " + std::to_string(l.light()) +
                                    " is planned twice (lights[" + std::to_string(j) + "])");
      }
    }
  }
  if (p.mode() == LIGHT_SPIN) {
    if (p.frames_per_revolution() == 0) p.set_frames_per_revolution(16);
    if (p.frames_per_revolution() > kMaxFramesPerRevolution) {
      throw std::invalid_argument("plan: frames_per_revolution must be at most " +
                                  std::to_string(kMaxFramesPerRevolution));
    }
    p.clear_angles_deg();
    for (uint32_t k = 0; k < p.frames_per_revolution(); ++k) p.add_angles_deg(360.0 * k / p.frames_per_revolution());
    p.set_skip_structured_light(true);
    p.set_gray_code_images(0);
    return p;
  }
  if (p.angles_deg_size() == 0) {
    for (int k = 0; k < 8; ++k) p.add_angles_deg(45.0 * k);
  }
  for (int i = 0; i < p.angles_deg_size(); ++i) {
    const double a = p.angles_deg(i);
    if (!(a >= 0 && a < 360)) throw std::invalid_argument("plan: angles_deg[" + std::to_string(i) + "] must be in [0, 360)");
  }
  if (!p.skip_structured_light()) {
    const int w = static_cast<int>(calibration.projector().width()), h = static_cast<int>(calibration.projector().height());
    if (w < 2 || h < 2) throw std::invalid_argument("plan: structured light needs the projector's size in the calibration");
    const int full = GrayCodeImageCount(w, h);
    if (p.gray_code_images() == 0) p.set_gray_code_images(static_cast<uint32_t>(full));
    if (p.gray_code_images() != static_cast<uint32_t>(full)) {
      throw std::invalid_argument("plan: gray_code_images is " + std::to_string(p.gray_code_images()) +
                                  ", the projector's sequence has " + std::to_string(full));
    }
  }
  return p;
}

std::string PlannedFrame::file() const {
  char name[64];
  if (kind == CapturedFrame::PATTERN) {
    std::snprintf(name, sizeof name, "v%02u_pattern%02u.png", view, pattern);
  } else {
    std::snprintf(name, sizeof name, "v%02u_light%u.png", view, light);
  }
  return name;
}

std::vector<PlannedFrame> FrameSequence(const CapturePlan& p) {
  std::vector<PlannedFrame> out;
  for (int v = 0; v < p.angles_deg_size(); ++v) {
    PlannedFrame f;
    f.view = static_cast<uint32_t>(v);
    f.angle_deg = p.angles_deg(v);
    if (p.mode() != LIGHT_SPIN && !p.skip_structured_light()) {
      f.kind = CapturedFrame::PATTERN;
      for (uint32_t k = 0; k < 2 + p.gray_code_images(); ++k) {
        f.pattern = k;
        out.push_back(f);
      }
    }
    f.kind = CapturedFrame::LIGHT;
    f.pattern = 0;
    for (const PlannedLight& l : p.lights()) {
      f.light = l.light();
      f.level = l.level();
      out.push_back(f);
    }
  }
  return out;
}

}  // namespace matscan::rig
