#include "rig_agent/sim/scene.h"

#include <cmath>
#include <fstream>
#include <filesystem>
#include <set>

#include "proto/message_io.h"
#include "rig_agent/sim/mesh.h"
#include "worker/reflectance/brdf.h"
#include "worker/training/training_set.h"

namespace matscan {
namespace {

namespace fs = std::filesystem;

bool Finite(double v) { return std::isfinite(v); }
bool FiniteVec(const Vec3& v) { return Finite(v.x()) && Finite(v.y()) && Finite(v.z()); }
double VecNorm(const Vec3& v) { return std::sqrt(v.x() * v.x() + v.y() * v.y() + v.z() * v.z()); }

std::string Absolute(const std::string& path, const std::string& base_dir) {
  if (path.empty() || fs::path(path).is_absolute()) return path;
  return (fs::path(base_dir.empty() ? "." : base_dir) / path).lexically_normal().string();
}

// Scales intrinsics to another image size; pixel centres sit at integer
// coordinates (OpenCV), so the principal point scales about -0.5.
void ScaleIntrinsics(Intrinsics* k, uint32_t width, uint32_t height) {
  const double sx = static_cast<double>(width) / k->width();
  const double sy = static_cast<double>(height) / k->height();
  k->set_fx(k->fx() * sx);
  k->set_fy(k->fy() * sy);
  k->set_cx((k->cx() + 0.5) * sx - 0.5);
  k->set_cy((k->cy() + 0.5) * sy - 0.5);
  k->set_width(width);
  k->set_height(height);
}

std::string CheckIntrinsics(const Intrinsics& k, const std::string& name, uint32_t max_size) {
  if (k.width() == 0 || k.height() == 0) return name + ": width and height must be > 0";
  if (k.width() > max_size || k.height() > max_size) {
    return name + ": width and height must be at most " + std::to_string(max_size);
  }
  if (!(Finite(k.fx()) && k.fx() > 0 && Finite(k.fy()) && k.fy() > 0)) return name + ": fx and fy must be > 0";
  if (!Finite(k.cx()) || !Finite(k.cy())) return name + ": cx, cy are not finite";
  const int d = k.distortion_size();
  if (d != 0 && d != 4 && d != 5) return name + ".distortion: expected 0, 4 or 5 coefficients (k1 k2 p1 p2 [k3])";
  for (double c : k.distortion()) {
    if (!Finite(c) || std::abs(c) > 10) return name + ".distortion: coefficients must be finite and |c| <= 10";
  }
  return "";
}

std::string CheckPose(const Pose& p, const std::string& name) {
  if (p.rotation_size() != 9) return name + ".rotation: expected 9 values (row-major 3x3)";
  double r[3][3];
  for (int i = 0; i < 9; ++i) {
    if (!Finite(p.rotation(i))) return name + ".rotation is not finite";
    r[i / 3][i % 3] = p.rotation(i);
  }
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) {
      double dot = 0;
      for (int k = 0; k < 3; ++k) dot += r[i][k] * r[j][k];
      if (std::abs(dot - (i == j ? 1.0 : 0.0)) > 1e-6) return name + ".rotation is not orthonormal";
    }
  }
  const double det = r[0][0] * (r[1][1] * r[2][2] - r[1][2] * r[2][1]) -
                     r[0][1] * (r[1][0] * r[2][2] - r[1][2] * r[2][0]) +
                     r[0][2] * (r[1][0] * r[2][1] - r[1][1] * r[2][0]);
  if (det < 0) return name + ".rotation is a reflection (determinant -1)";
  if (!p.has_translation() || !FiniteVec(p.translation())) return name + ".translation is missing or not finite";
  return "";
}

std::string CheckPlacement(const Placement& p, const std::string& name) {
  if (!FiniteVec(p.translation()) || !FiniteVec(p.rotation_axis()) || !Finite(p.rotation_deg())) {
    return name + ".placement is not finite";
  }
  if (p.rotation_deg() != 0 && VecNorm(p.rotation_axis()) == 0) {
    return name + ".placement: rotation_deg without a rotation_axis";
  }
  if (p.has_scale()) {
    const Vec3& s = p.scale();
    if (!FiniteVec(s) || !(s.x() > 0 && s.y() > 0 && s.z() > 0)) {
      return name + ".placement.scale: components must be > 0";
    }
  }
  return "";
}

std::string Positive(double v, const std::string& name) {
  if (!(Finite(v) && v > 0)) return name + " must be > 0";
  return "";
}

std::string CheckShape(const Part& part, const std::string& name) {
  switch (part.shape_case()) {
    case Part::kSphere:
      return Positive(part.sphere().radius(), name + ".sphere.radius");
    case Part::kBox: {
      const Vec3& s = part.box().size();
      if (!(FiniteVec(s) && s.x() > 0 && s.y() > 0 && s.z() > 0)) return name + ".box.size: components must be > 0";
      return "";
    }
    case Part::kCylinder:
      if (std::string e = Positive(part.cylinder().radius(), name + ".cylinder.radius"); !e.empty()) return e;
      return Positive(part.cylinder().height(), name + ".cylinder.height");
    case Part::kDisc:
      if (!(Finite(part.disc().radius()) && part.disc().radius() >= 0)) return name + ".disc.radius must be >= 0";
      return "";
    case Part::kMesh:
      if (part.mesh().ply().empty()) return name + ".mesh.ply is empty";
      // Only that it can be read: the renderer parses it, once, and names
      // the part if it is malformed.
      if (!std::ifstream(part.mesh().ply(), std::ios::binary)) {
        return name + ".mesh: cannot open " + part.mesh().ply();
      }
      return "";
    case Part::kRevolution:
      if (std::string e = ValidateRevolution(part.revolution()); !e.empty()) return name + ".revolution: " + e;
      return "";
    case Part::SHAPE_NOT_SET:
      break;
  }
  return name + ": no shape (one of sphere, box, cylinder, disc, mesh, revolution)";
}

}  // namespace

Scene ResolveScene(const Scene& in, const std::string& base_dir, const std::string& what) {
  const std::string prefix = what.empty() ? "" : what + ": ";
  Scene s = in;
  if (!s.calibration_file().empty()) {
    if (s.has_calibration()) throw SceneError(prefix + "both calibration and calibration_file are set");
    const std::string path = Absolute(s.calibration_file(), base_dir);
    try {
      ReadMessage(path, s.mutable_calibration());
    } catch (const MessageIoError& e) {
      throw SceneError(prefix + "calibration_file: " + e.what());
    }
    s.clear_calibration_file();
  }
  if (!s.has_calibration()) throw SceneError(prefix + "calibration: missing (inline or calibration_file)");
  RigCalibration* cal = s.mutable_calibration();
  if (cal->mode() == RIG_MODE_UNSPECIFIED) cal->set_mode(TURNTABLE);
  if (VecNorm(cal->turntable_axis()) > 0 && FiniteVec(cal->turntable_axis())) {
    const double n = VecNorm(cal->turntable_axis());
    Vec3* a = cal->mutable_turntable_axis();
    a->set_x(a->x() / n);
    a->set_y(a->y() / n);
    a->set_z(a->z() / n);
  }

  if ((s.width() == 0) != (s.height() == 0)) throw SceneError(prefix + "width and height: set both or neither");
  if (s.width() != 0) {
    if (cal->camera().width() == 0 || cal->camera().height() == 0) {
      throw SceneError(prefix + "calibration.camera: width and height must be > 0");
    }
    if (s.width() != cal->camera().width() || s.height() != cal->camera().height()) {
      ScaleIntrinsics(cal->mutable_camera(), s.width(), s.height());
    }
  } else {
    s.set_width(cal->camera().width());
    s.set_height(cal->camera().height());
  }

  if (s.use_default_materials()) {
    google::protobuf::RepeatedPtrField<SceneMaterial> own;
    own.Swap(s.mutable_materials());
    for (const Material& m : DefaultTrainingSet().materials()) {
      if (m.samples_size() == 0) continue;
      SceneMaterial* out = s.add_materials();
      out->set_name(m.name());
      *out->mutable_signature() = m.samples(0).signature();
      out->set_model(m.samples(0).model());
    }
    for (SceneMaterial& m : own) *s.add_materials() = std::move(m);
    s.set_use_default_materials(false);
  }
  for (SceneMaterial& m : *s.mutable_materials()) {
    if (m.model() == REFLECTANCE_MODEL_UNSPECIFIED) m.set_model(RADIOMETRIC);
  }

  for (SceneObject& object : *s.mutable_objects()) {
    for (Part& part : *object.mutable_parts()) {
      if (part.has_mesh()) part.mutable_mesh()->set_ply(Absolute(part.mesh().ply(), base_dir));
    }
  }

  // Defaults made explicit, so everything downstream reads one value.
  Sensor* sensor = s.mutable_sensor();
  if (sensor->bit_depth() == 0) sensor->set_bit_depth(SceneDefaults::kBitDepth);
  if (cal->reference_exposure_ms() == 0) cal->set_reference_exposure_ms(SceneDefaults::kReferenceExposureMs);
  if (!sensor->has_full_well()) sensor->set_full_well(SceneDefaults::kFullWell);
  if (!sensor->has_read_noise()) sensor->set_read_noise(SceneDefaults::kReadNoise);
  if (!s.projector_light().has_intensity()) {
    s.mutable_projector_light()->set_intensity(SceneDefaults::kProjectorIntensity);
  }
  ControllerTiming* timing = s.mutable_controller();
  if (!timing->has_projector_settle_ms()) timing->set_projector_settle_ms(SceneDefaults::kProjectorSettleMs);
  if (!timing->has_initial_angle_deg()) timing->set_initial_angle_deg(SceneDefaults::kInitialAngleDeg);
  if (!timing->has_light_ramp_ms()) timing->set_light_ramp_ms(SceneDefaults::kLightRampMs);

  if (std::string e = ValidateScene(s); !e.empty()) throw SceneError(prefix + e);
  return s;
}

std::string ValidateScene(const Scene& s) {
  if (!s.has_calibration()) return "calibration: missing";
  const RigCalibration& cal = s.calibration();
  if (std::string e = CheckIntrinsics(cal.camera(), "calibration.camera", 16384); !e.empty()) return e;
  if (std::string e = CheckPose(cal.camera_pose(), "calibration.camera_pose"); !e.empty()) return e;
  // The gray-code images are held in memory: 4096^2 is plenty for a projector.
  if (std::string e = CheckIntrinsics(cal.projector(), "calibration.projector", 4096); !e.empty()) return e;
  if (std::string e = CheckPose(cal.projector_pose(), "calibration.projector_pose"); !e.empty()) return e;
  if (cal.lights_size() < 1 || cal.lights_size() > 8) {
    return "calibration.lights: the controller has 1..8 lights, the scene has " + std::to_string(cal.lights_size());
  }
  for (int i = 0; i < cal.lights_size(); ++i) {
    const LightSource& l = cal.lights(i);
    const std::string name = "calibration.lights[" + std::to_string(i) + "]";
    if (!l.has_position() || !FiniteVec(l.position())) return name + ".position is missing or not finite";
    if (!(Finite(l.intensity()) && l.intensity() >= 0)) return name + ".intensity must be >= 0";
    if (l.has_color() && !(Finite(l.color().r()) && Finite(l.color().g()) && Finite(l.color().b()) &&
                           l.color().r() >= 0 && l.color().g() >= 0 && l.color().b() >= 0)) {
      return name + ".color must be finite and >= 0";
    }
  }
  if (!FiniteVec(cal.turntable_axis()) || std::abs(VecNorm(cal.turntable_axis()) - 1) > 1e-9) {
    return "calibration.turntable_axis must be a non-zero vector";
  }
  if (!FiniteVec(cal.turntable_center())) return "calibration.turntable_center is not finite";
  if (cal.mode() != TURNTABLE && cal.mode() != LIGHT_SPIN) return "calibration.mode: unknown rig mode";
  if (s.width() != cal.camera().width() || s.height() != cal.camera().height()) {
    return "width, height: differ from calibration.camera (unresolved scene?)";
  }

  std::set<std::string> materials;
  for (int i = 0; i < s.materials_size(); ++i) {
    const SceneMaterial& m = s.materials(i);
    const std::string name = "materials[" + std::to_string(i) + "]";
    if (m.name().empty()) return name + ": no name";
    if (!materials.insert(m.name()).second) {
      return name + ": material '" + m.name() + "' is defined twice" +
             (s.use_default_materials() ? "" : " (a scene material may not reuse a default material's name)");
    }
    if (std::string e = ValidateSignature(m.signature()); !e.empty()) return name + " (" + m.name() + "): " + e;
    if (m.model() != RADIOMETRIC && m.model() != BLEND) return name + " (" + m.name() + "): unknown model";
  }
  if (s.materials().empty()) return "materials: the library is empty (set use_default_materials or add materials)";

  if (s.objects().empty()) return "objects: the scene has none";
  for (int o = 0; o < s.objects_size(); ++o) {
    const SceneObject& object = s.objects(o);
    const std::string oname = "objects[" + std::to_string(o) + "]" +
                              (object.name().empty() ? "" : " (" + object.name() + ")");
    if (std::string e = CheckPlacement(object.placement(), oname); !e.empty()) return e;
    if (object.parts().empty()) return oname + ": no parts";
    for (int p = 0; p < object.parts_size(); ++p) {
      const Part& part = object.parts(p);
      const std::string name =
          oname + ".parts[" + std::to_string(p) + "]" + (part.name().empty() ? "" : " (" + part.name() + ")");
      if (part.material().empty()) return name + ": no material";
      if (!materials.count(part.material())) {
        return name + ": material '" + part.material() + "' is not in the library";
      }
      if (std::string e = CheckPlacement(part.placement(), name); !e.empty()) return e;
      if (std::string e = CheckShape(part, name); !e.empty()) return e;
      for (int c = 0; c < part.clip_size(); ++c) {
        const ClipPlane& clip = part.clip(c);
        const std::string cname = name + ".clip[" + std::to_string(c) + "]";
        if (!FiniteVec(clip.normal()) || VecNorm(clip.normal()) == 0) return cname + ".normal must be non-zero";
        if (!Finite(clip.offset())) return cname + ".offset is not finite";
        if (!clip.material().empty() && !materials.count(clip.material())) {
          return cname + ": material '" + clip.material() + "' is not in the library";
        }
      }
      if (part.has_albedo_noise()) {
        const AlbedoNoise& n = part.albedo_noise();
        if (!(n.amplitude() >= 0 && n.amplitude() <= 1)) return name + ".albedo_noise.amplitude must be in 0..1";
        if (!(n.bump() >= 0 && n.bump() <= 2)) return name + ".albedo_noise.bump must be in 0..2";
        if (!(Finite(n.scale()) && n.scale() > 0)) return name + ".albedo_noise.scale must be > 0";
        if (n.octaves() > 8) return name + ".albedo_noise.octaves must be at most 8";
      }
    }
  }

  const Sensor& sensor = s.sensor();
  if (sensor.bit_depth() != 8 && sensor.bit_depth() != 16) return "sensor.bit_depth must be 8 or 16";
  if (!(Finite(cal.reference_exposure_ms()) && cal.reference_exposure_ms() > 0)) {
    return "calibration.reference_exposure_ms must be > 0";
  }
  if (!(Finite(sensor.full_well()) && sensor.full_well() > 0)) return "sensor.full_well must be > 0";
  if (!(Finite(sensor.read_noise()) && sensor.read_noise() >= 0 && sensor.read_noise() < 1)) {
    return "sensor.read_noise must be in [0, 1)";
  }
  if (!(Finite(s.projector_light().intensity()) && s.projector_light().intensity() >= 0)) {
    return "projector_light.intensity must be >= 0";
  }
  const ControllerTiming& t = s.controller();
  if (!(t.projector_settle_ms() >= 0 && t.projector_settle_ms() <= 10000)) {
    return "controller.projector_settle_ms must be in 0..10000";
  }
  if (!(t.initial_angle_deg() >= 0 && t.initial_angle_deg() < 360)) {
    return "controller.initial_angle_deg must be in [0, 360)";
  }
  if (t.light_ramp_ms() > 65535) return "controller.light_ramp_ms must be at most 65535";
  return "";
}

Scene LoadScene(const std::string& path) { return LoadScene(path, 0, 0); }

Scene LoadScene(const std::string& path, uint32_t width, uint32_t height) {
  Scene scene;
  try {
    ReadMessage(path, &scene);
  } catch (const MessageIoError& e) {
    throw SceneError(e.what());
  }
  if (width != 0 || height != 0) {
    scene.set_width(width);
    scene.set_height(height);
  }
  return ResolveScene(scene, fs::path(path).parent_path().string(), path);
}

int ProjectorPatternCount(const Scene& s) {
  // OpenCV's GrayCodePattern::computeNumberOfPatternImages, to the letter
  // (floating-point ceil(log(size) / log(2))): bit planes per direction, each
  // with its inverse. The renderer checks it against OpenCV's own count.
  auto bits = [](uint32_t size) {
    return static_cast<int>(std::ceil(std::log(static_cast<double>(size)) / std::log(2.0)));
  };
  const Intrinsics& p = s.calibration().projector();
  return 2 + 2 * (bits(p.width()) + bits(p.height()));
}

}  // namespace matscan
