#pragma once
// Scenes built in code for the simulated rig's tests: a calibrated rig
// looking at the table, materials from the default library, shapes. The
// geometry helpers here are written independently of the renderer's, so the
// tests compare the renderer against a second implementation.

#include <unistd.h>

#include <array>
#include <cmath>
#include <filesystem>
#include <string>

#include "proto/message_io.h"
#include "scene.pb.h"
#include "worker/reflectance/brdf.h"
#include "worker/training/training_set.h"

namespace matscan::testing {

inline V3 Sub(V3 a, V3 b) { return {a.x - b.x, a.y - b.y, a.z - b.z}; }

inline void SetVec(Vec3* out, V3 v) {
  out->set_x(v.x);
  out->set_y(v.y);
  out->set_z(v.z);
}
inline V3 GetVec(const Vec3& v) { return {v.x(), v.y(), v.z()}; }

// A pose at `eye` looking at `target`, x right, y down (OpenCV), z up in the rig.
inline Pose LookAt(V3 eye, V3 target) {
  const V3 z = Normalized(Sub(target, eye));
  const V3 x = Normalized(Cross(z, V3{0, 0, 1}));
  const V3 y = Cross(z, x);
  Pose pose;
  const double r[9] = {x.x, y.x, z.x, x.y, y.y, z.y, x.z, y.z, z.z};
  for (double v : r) pose.add_rotation(v);
  SetVec(pose.mutable_translation(), eye);
  return pose;
}

// The rotation of a pose applied to a device-frame vector.
inline V3 RigFromDevice(const Pose& pose, V3 d) {
  const auto& r = pose.rotation();
  return {r[0] * d.x + r[1] * d.y + r[2] * d.z, r[3] * d.x + r[4] * d.y + r[5] * d.z,
          r[6] * d.x + r[7] * d.y + r[8] * d.z};
}
inline V3 DeviceFromRig(const Pose& pose, V3 p) {
  const auto& r = pose.rotation();
  return {r[0] * p.x + r[3] * p.y + r[6] * p.z, r[1] * p.x + r[4] * p.y + r[7] * p.z,
          r[2] * p.x + r[5] * p.y + r[8] * p.z};
}

inline Intrinsics MakeIntrinsics(uint32_t w, uint32_t h, double f) {
  Intrinsics k;
  k.set_width(w);
  k.set_height(h);
  k.set_fx(f);
  k.set_fy(f);
  k.set_cx((w - 1) / 2.0);
  k.set_cy((h - 1) / 2.0);
  return k;
}

// A small rig: 160x120 camera 0.8 m in front of the table and 0.5 m up, a
// 256x128 projector beside it, one light (more can be added).
inline RigCalibration MakeCalibration(uint32_t w = 160, uint32_t h = 120) {
  RigCalibration cal;
  *cal.mutable_camera() = MakeIntrinsics(w, h, 1.2 * w);
  *cal.mutable_camera_pose() = LookAt({0, -0.8, 0.5}, {0, 0, 0.03});
  *cal.mutable_projector() = MakeIntrinsics(256, 128, 300);
  *cal.mutable_projector_pose() = LookAt({0.2, -0.7, 0.6}, {0, 0, 0.03});
  LightSource* light = cal.add_lights();
  SetVec(light->mutable_position(), {0.15, -0.25, 0.55});
  light->set_intensity(0.6);
  SetVec(cal.mutable_turntable_axis(), {0, 0, 1});
  SetVec(cal.mutable_turntable_center(), {0, 0, 0});
  cal.set_mode(TURNTABLE);
  return cal;
}

inline SceneMaterial DefaultMaterial(const std::string& name) {
  for (const Material& m : DefaultTrainingSet().materials()) {
    if (m.name() != name) continue;
    SceneMaterial out;
    out.set_name(name);
    *out.mutable_signature() = m.samples(0).signature();
    out.set_model(m.samples(0).model());
    return out;
  }
  throw std::runtime_error("no default material " + name);
}

inline Scene MakeScene(uint32_t w = 160, uint32_t h = 120) {
  Scene s;
  s.set_name("test");
  *s.mutable_calibration() = MakeCalibration(w, h);
  s.mutable_sensor()->set_bit_depth(16);
  s.mutable_sensor()->set_noise_free(true);
  return s;
}

// A scene file for a matscan-rig-sim process of this test run:
// <tmp>/matscan_<tag>_<pid>/scene.txtpb.
inline std::string WriteSceneFile(const Scene& s, const std::string& tag) {
  const std::filesystem::path dir =
      std::filesystem::temp_directory_path() / ("matscan_" + tag + "_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  const std::string file = (dir / "scene.txtpb").string();
  WriteMessage(file, s);
  return file;
}

inline Part* AddPart(Scene* s, const std::string& object, const std::string& name, const std::string& material) {
  SceneObject* o = nullptr;
  for (SceneObject& existing : *s->mutable_objects()) {
    if (existing.name() == object) o = &existing;
  }
  if (!o) {
    o = s->add_objects();
    o->set_name(object);
  }
  Part* p = o->add_parts();
  p->set_name(name);
  p->set_material(material);
  return p;
}

// The camera ray through pixel (u, v) (no distortion), scaled to unit depth.
inline V3 PixelRay(const RigCalibration& cal, double u, double v) {
  const Intrinsics& k = cal.camera();
  return RigFromDevice(cal.camera_pose(), {(u - k.cx()) / k.fx(), (v - k.cy()) / k.fy(), 1});
}

inline V3 Rotate(V3 p, V3 axis, double deg) {
  const double a = deg * 3.14159265358979323846 / 180, c = std::cos(a), s = std::sin(a);
  const V3 k = Normalized(axis);
  return c * p + s * Cross(k, p) + (1 - c) * Dot(k, p) * k;
}

}  // namespace matscan::testing
