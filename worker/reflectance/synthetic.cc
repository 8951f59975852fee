#include "worker/reflectance/synthetic.h"

#include <algorithm>
#include <cmath>
#include <random>

#include "worker/reflectance/brdf.h"

namespace matscan {
namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kDeg = kPi / 180.0;

V3 RotateZ(V3 p, double angle) {
  const double c = std::cos(angle), s = std::sin(angle);
  return {c * p.x - s * p.y, s * p.x + c * p.y, p.z};
}

// Rotation of `p` about the x axis.
V3 RotateX(V3 p, double angle) {
  const double c = std::cos(angle), s = std::sin(angle);
  return {p.x, c * p.y - s * p.z, s * p.y + c * p.z};
}

Color Noisy(const Color& clean, double noise, double read_noise, std::mt19937_64& rng) {
  std::normal_distribution<double> gauss(0.0, 1.0);
  Color c;
  for (int k = 0; k < 3; ++k) {
    c[k] = clean[k] * (1 + noise * gauss(rng)) + read_noise * gauss(rng);
    c[k] = std::clamp(c[k], 0.0, 1.0);  // a sensor clips at black and white
  }
  return c;
}

}  // namespace

RegionObservations SimulateSwatchCapture(const Signature& signature, ReflectanceModel model,
                                         const SwatchCaptureOptions& o) {
  const BrdfParams brdf = ToBrdf(signature, model);
  std::mt19937_64 rng(o.seed);
  std::uniform_real_distribution<double> jitter(-8 * kDeg, 8 * kDeg);
  std::uniform_real_distribution<double> unit(0.0, 1.0);

  // The rig, in the table's frame (z up, table centre at the origin): the
  // camera 1.1 m away, 24 degrees up; the lights 0.9 m away around it.
  const V3 camera = {0, -1.0, 0.45};
  const double light_azimuth[8] = {-100, -60, -20, 20, 60, 100, 150, -150};
  const double light_elevation[8] = {20, 55, 35, 60, 25, 45, 40, 30};
  std::vector<V3> lights;
  const int num_lights = std::clamp(o.lights, 1, 8);
  for (int i = 0; i < num_lights; ++i) {
    const double az = (light_azimuth[i] - 90) * kDeg + jitter(rng);
    const double el = light_elevation[i] * kDeg + jitter(rng);
    lights.push_back({0.9 * std::cos(el) * std::cos(az), 0.9 * std::cos(el) * std::sin(az),
                      0.9 * std::sin(el)});
  }
  const double intensity = 2.0 * o.exposure;

  // Points on a cap of a 5 cm sphere, on a Fibonacci spiral, tilted.
  const double radius = 0.05;
  const double cap = std::clamp(o.curvature_deg, 0.0, 89.0) * kDeg;
  const double spin = 2 * kPi * unit(rng);
  const double golden = kPi * (3 - std::sqrt(5.0));
  RegionObservations out;
  for (int i = 0; i < o.points; ++i) {
    const double t = (i + 0.5) / o.points;
    const double theta = std::acos(1 - t * (1 - std::cos(cap)));
    const double phi = spin + i * golden;
    V3 normal = {std::sin(theta) * std::cos(phi), std::sin(theta) * std::sin(phi), std::cos(theta)};
    V3 edge = {-std::sin(phi), std::cos(phi), 0};  // along the spiral's parallel
    if (theta < 1e-6) edge = {1, 0, 0};
    normal = RotateX(normal, -o.tilt_deg * kDeg);
    edge = RotateX(edge, -o.tilt_deg * kDeg);
    const V3 position = radius * normal - V3{0, 0, radius};
    for (int view = 0; view < o.views; ++view) {
      const double angle = (o.angle_offset_deg + 360.0 * view / o.views) * kDeg;
      const V3 p = RotateZ(position, angle);
      const V3 n = RotateZ(normal, angle);
      const V3 e = RotateZ(edge, angle);
      LocalFrame frame;
      if (!MakeLocalFrame(n, e, &frame)) continue;
      const V3 to_camera = camera - p;
      const V3 v = ToLocal(frame, Normalized(to_camera));
      if (v.z <= 0.05) continue;  // not visible from the camera
      for (const V3& light : lights) {
        const V3 to_light = light - p;
        const double d2 = Dot(to_light, to_light);
        const V3 u = ToLocal(frame, Normalized(to_light));
        if (u.z <= 0 && !o.include_shadowed) continue;
        const double irradiance = intensity / d2;
        const Color clean = PredictColor(brdf, u, v, irradiance);
        AddObservation(u, v, Noisy(clean, o.noise, o.read_noise, rng), irradiance, &out);
      }
    }
  }
  return out;
}

RegionObservations SimulateHemisphere(const Signature& signature, ReflectanceModel model,
                                      int count, double max_theta_deg, double noise,
                                      uint64_t seed) {
  const BrdfParams brdf = ToBrdf(signature, model);
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  const double zmin = std::cos(max_theta_deg * kDeg);
  auto direction = [&] {
    const double z = zmin + (1 - zmin) * unit(rng);  // uniform in solid angle
    const double r = std::sqrt(std::max(0.0, 1 - z * z));
    const double phi = 2 * kPi * unit(rng);
    return V3{r * std::cos(phi), r * std::sin(phi), z};
  };
  RegionObservations out;
  for (int i = 0; i < count; ++i) {
    const V3 u = direction();
    // Half of the views near the mirror direction, so sharp lobes are seen.
    V3 v;
    if (i % 2 == 0) {
      v = direction();
    } else {
      const V3 mirror = {-u.x, -u.y, u.z};
      const V3 d = direction();
      v = Normalized(mirror + 0.15 * V3{d.x, d.y, 0});
      if (v.z <= zmin) v = mirror;
    }
    const double irradiance = 0.5 + 1.5 * unit(rng);
    std::normal_distribution<double> gauss(0.0, 1.0);
    Color c = PredictColor(brdf, u, v, irradiance);
    for (double& x : c) x *= 1 + noise * gauss(rng);
    AddObservation(u, v, c, irradiance, &out);
  }
  return out;
}

}  // namespace matscan
