#include "rig_agent/sim/render.h"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <limits>
#include <map>
#include <mutex>
#include <stdexcept>
#include <thread>

#include "rig_agent/sim/geometry.h"
#include "rig_agent/sim/gray_code.h"
#include "rig_agent/sim/mesh.h"
#include "rig_agent/sim/scene.h"
#include "worker/reflectance/brdf.h"

namespace matscan {
namespace {

using sim::Affine;
using sim::Mat3;
using sim::PlacedShape;
using sim::ShapeHit;
using sim::ShapeKind;
using sim::operator-;

constexpr double kPi = 3.14159265358979323846;
constexpr double kDeg = kPi / 180.0;
constexpr double kInf = std::numeric_limits<double>::infinity();
// Shadow rays start this far (metres) off the surface, along the geometric
// normal, so a surface does not shadow itself.
constexpr double kShadowOffset = 2e-5;

V3 FromProto(const Vec3& v) { return {v.x(), v.y(), v.z()}; }

Affine FromPlacement(const Placement& p) {
  V3 scale = {1, 1, 1};
  if (p.has_scale()) scale = FromProto(p.scale());
  Mat3 rotation;
  const V3 axis = FromProto(p.rotation_axis());
  if (p.rotation_deg() != 0 && Norm(axis) > 0) rotation = Mat3::Rotation(axis, p.rotation_deg() * kDeg);
  return {rotation * Mat3::Diagonal(scale), FromProto(p.translation())};
}

Mat3 FromPose(const Pose& pose) {
  Mat3 r;
  for (int i = 0; i < 9; ++i) r.m[i] = pose.rotation(i);
  return r;
}

// splitmix64: the hash behind every random number of a frame.
inline uint64_t Mix(uint64_t x) {
  x += 0x9e3779b97f4a7c15ull;
  x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ull;
  x = (x ^ (x >> 27)) * 0x94d049bb133111ebull;
  return x ^ (x >> 31);
}

// The standard normal quantile (Acklam's rational approximation, relative
// error below 1.2e-9), for the table below.
double NormalQuantile(double p) {
  static const double a[] = {-3.969683028665376e+01, 2.209460984245205e+02, -2.759285104469687e+02,
                             1.383577518672690e+02,  -3.066479806614716e+01, 2.506628277459239e+00};
  static const double b[] = {-5.447609879822406e+01, 1.615858368580409e+02, -1.556989798598866e+02,
                             6.680131188771972e+01,  -1.328068155288572e+01};
  static const double c[] = {-7.784894002430293e-03, -3.223964580411365e-01, -2.400758277161838e+00,
                             -2.549732539343734e+00, 4.374664141464968e+00,  2.938163982698783e+00};
  static const double d[] = {7.784695709041462e-03, 3.224671290700398e-01, 2.445134137142996e+00,
                             3.754408661907416e+00};
  if (p < 0.02425) {
    const double q = std::sqrt(-2 * std::log(p));
    return (((((c[0] * q + c[1]) * q + c[2]) * q + c[3]) * q + c[4]) * q + c[5]) /
           ((((d[0] * q + d[1]) * q + d[2]) * q + d[3]) * q + 1);
  }
  if (p > 1 - 0.02425) return -NormalQuantile(1 - p);
  const double q = p - 0.5, r = q * q;
  return (((((a[0] * r + a[1]) * r + a[2]) * r + a[3]) * r + a[4]) * r + a[5]) * q /
         (((((b[0] * r + b[1]) * r + b[2]) * r + b[3]) * r + b[4]) * r + 1);
}

// Standard normal deviates from 16 bits of a hash: the quantiles of 65536
// equal-probability cells (tails to 4.3 sigma). One hash gives a pixel's
// three channels, and the sensor model costs a table lookup per channel.
const float* NormalTable() {
  static const std::vector<float> table = [] {
    std::vector<float> t(65536);
    for (int i = 0; i < 65536; ++i) t[i] = static_cast<float>(NormalQuantile((i + 0.5) / 65536.0));
    return t;
  }();
  return table.data();
}

// Fractal value noise in [-1, 1], deterministic per seed.
class ValueNoise {
 public:
  ValueNoise(uint64_t seed, int octaves) : seed_(seed), octaves_(std::max(1, octaves)) {}

  double operator()(V3 p) const {
    double sum = 0, amp = 1, norm = 0;
    for (int o = 0; o < octaves_; ++o) {
      sum += amp * Octave(p, static_cast<uint64_t>(o));
      norm += amp;
      amp *= 0.5;
      p = 2.0 * p;
    }
    return sum / norm;
  }

  V3 Gradient(V3 p) const {
    const double h = 0.05;
    return {((*this)(p + V3{h, 0, 0}) - (*this)(p - V3{h, 0, 0})) / (2 * h),
            ((*this)(p + V3{0, h, 0}) - (*this)(p - V3{0, h, 0})) / (2 * h),
            ((*this)(p + V3{0, 0, h}) - (*this)(p - V3{0, 0, h})) / (2 * h)};
  }

 private:
  double Lattice(int64_t x, int64_t y, int64_t z, uint64_t octave) const {
    uint64_t h = Mix(seed_ ^ (octave * 0x632be59bd9b4e019ull));
    h = Mix(h ^ static_cast<uint64_t>(x));
    h = Mix(h ^ static_cast<uint64_t>(y));
    h = Mix(h ^ static_cast<uint64_t>(z));
    return static_cast<double>(h >> 11) * (2.0 / 9007199254740992.0) - 1.0;
  }
  static double Fade(double t) { return t * t * t * (t * (t * 6 - 15) + 10); }

  double Octave(V3 p, uint64_t octave) const {
    const double fx = std::floor(p.x), fy = std::floor(p.y), fz = std::floor(p.z);
    const int64_t x = static_cast<int64_t>(fx), y = static_cast<int64_t>(fy), z = static_cast<int64_t>(fz);
    const double u = Fade(p.x - fx), v = Fade(p.y - fy), w = Fade(p.z - fz);
    double c[2][2][2];
    for (int i = 0; i < 2; ++i) {
      for (int j = 0; j < 2; ++j) {
        for (int k = 0; k < 2; ++k) c[i][j][k] = Lattice(x + i, y + j, z + k, octave);
      }
    }
    auto lerp = [](double a, double b, double t) { return a + (b - a) * t; };
    return lerp(lerp(lerp(c[0][0][0], c[1][0][0], u), lerp(c[0][1][0], c[1][1][0], u), v),
                lerp(lerp(c[0][0][1], c[1][0][1], u), lerp(c[0][1][1], c[1][1][1], u), v), w);
  }

  uint64_t seed_;
  int octaves_;
};

struct MaterialEval {
  std::string name;
  BrdfParams full;
  // The model is linear in the two colours, so a textured diffuse colour is
  // the specular half plus the diffuse half scaled.
  BrdfParams specular_half, diffuse_half;
};

struct CompiledPart {
  PlacedShape shape;
  int material = 0;
  // The material of a hit on this part: the shape's own (a mesh's per-face
  // material) where it has one.
  int MaterialOf(int shape_material) const { return shape_material >= 0 ? shape_material : material; }
  int group = 0;  // 0 fixed (rig frame), 1 turning (object frame)
  std::string name;
  std::string object;
  bool fixture = false;
  bool textured = false;
  double amplitude = 0, inv_scale = 1, bump = 0;
  std::unique_ptr<ValueNoise> noise;
};

// A pinhole device with OpenCV's distortion model. Deliberately not
// worker/geometry's camera model: the renderer is the ground truth that
// geometry is measured against, and one model shared by both would let a
// mistake in it (a sign in the distortion, a half-pixel offset) cancel out.
// The scan tests triangulate rendered frames with the other model and measure
// the points against this one's truth, so a disagreement shows there.
struct PinholeDevice {
  double fx = 1, fy = 1, cx = 0, cy = 0;
  double k1 = 0, k2 = 0, p1 = 0, p2 = 0, k3 = 0;
  bool distorted = false;
  int width = 0, height = 0;
  Mat3 rig_from_device;
  V3 centre;

  void Set(const Intrinsics& k, const Pose& pose) {
    fx = k.fx();
    fy = k.fy();
    cx = k.cx();
    cy = k.cy();
    width = static_cast<int>(k.width());
    height = static_cast<int>(k.height());
    if (k.distortion_size() >= 4) {
      k1 = k.distortion(0);
      k2 = k.distortion(1);
      p1 = k.distortion(2);
      p2 = k.distortion(3);
      if (k.distortion_size() >= 5) k3 = k.distortion(4);
      distorted = k1 != 0 || k2 != 0 || p1 != 0 || p2 != 0 || k3 != 0;
    }
    rig_from_device = FromPose(pose);
    centre = FromProto(pose.translation());
  }

  void Distort(double x, double y, double* xd, double* yd) const {
    const double r2 = x * x + y * y;
    const double radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3));
    *xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x);
    *yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y;
  }

  // The ray direction (rig frame) through pixel (u, v), scaled so its
  // device-z component is 1: the ray parameter is the depth.
  V3 Ray(double u, double v) const {
    double x = (u - cx) / fx, y = (v - cy) / fy;
    if (distorted) {
      // Fixed-point inversion of the distortion, as cv::undistortPoints.
      const double xd = x, yd = y;
      for (int i = 0; i < 20; ++i) {
        const double r2 = x * x + y * y;
        const double radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3));
        const double dx = 2 * p1 * x * y + p2 * (r2 + 2 * x * x);
        const double dy = p1 * (r2 + 2 * y * y) + 2 * p2 * x * y;
        x = (xd - dx) / radial;
        y = (yd - dy) / radial;
      }
    }
    return rig_from_device * V3{x, y, 1};
  }

  // The pixel a rig-frame point projects to; false behind the device.
  bool Project(V3 p, double* u, double* v) const {
    const V3 q = rig_from_device.Transposed() * (p - centre);
    if (q.z <= 1e-9) return false;
    double x = q.x / q.z, y = q.y / q.z;
    if (distorted) Distort(x, y, &x, &y);
    *u = fx * x + cx;
    *v = fy * y + cy;
    return true;
  }
};

// What a camera ray found, in the rig frame.
struct SurfaceSample {
  float p[3];
  float ng[3];  // geometric normal, facing the camera
  float ns[3];  // shading normal (interpolated, textured), facing the camera
  float albedo = 1;
  int16_t material = -1;  // -1: nothing hit
  int16_t part = -1;
};

V3 ToV3(const float* f) { return {f[0], f[1], f[2]}; }
void Store(V3 v, float* f) {
  f[0] = static_cast<float>(v.x);
  f[1] = static_cast<float>(v.y);
  f[2] = static_cast<float>(v.z);
}

// Runs fn(begin, end) over [0, n) in chunks on `threads` threads.
template <typename Fn>
void ParallelFor(int n, int threads, Fn&& fn) {
  const int chunk = 8;
  if (threads <= 1 || n <= chunk) {
    fn(0, n);
    return;
  }
  std::atomic<int> next{0};
  auto work = [&] {
    for (;;) {
      const int begin = next.fetch_add(chunk);
      if (begin >= n) return;
      fn(begin, std::min(n, begin + chunk));
    }
  };
  std::vector<std::thread> pool;
  for (int i = 1; i < threads; ++i) pool.emplace_back(work);
  work();
  for (std::thread& t : pool) t.join();
}

}  // namespace

std::string RenderOptions::Check() const {
  if (threads < 0 || threads > 256) return "threads must be in 0..256";
  if (samples_per_axis < 1 || samples_per_axis > 4) return "samples_per_axis must be in 1..4";
  return "";
}

struct Renderer::Impl {
  Scene scene;
  RenderOptions options;
  int threads = 1;
  std::vector<MaterialEval> materials;
  std::vector<CompiledPart> parts;
  std::vector<int> groups[2];  // part indices per group
  // Per group, the parts of each object under one bounding box, so a ray
  // that misses an object tests one box instead of every part of it.
  struct Cluster {
    sim::Aabb bounds;
    bool unbounded = false;
    std::vector<int> parts;
  };
  std::vector<Cluster> clusters[2];
  PinholeDevice camera, projector;
  ProjectorImages patterns;
  std::vector<V3> light_positions;  // at table angle 0
  std::vector<Color> light_colors;
  std::vector<double> light_intensities;
  Color projector_color{1, 1, 1};
  double projector_intensity = 0;
  V3 axis, centre;
  bool light_spin = false;

  // The cache of the last angle (see render.h).
  std::mutex mutex;
  bool geometry_valid = false;
  double geometry_key = 0;
  std::vector<SurfaceSample> samples;   // width * height * spp
  GroundTruthMaps truth;                // per pixel (centre rays)
  std::vector<double> light_keys;       // angle each light's transport is for; NaN = none
  std::vector<std::vector<float>> light_transport;  // rgb per sample
  bool projector_valid = false;
  std::vector<float> projector_transport;
  std::vector<int32_t> projector_pixel;  // per sample; -1 = not lit by the projector

  int spp() const { return options.samples_per_axis * options.samples_per_axis; }

  // Rotation taking the object frame to the rig frame at `angle`.
  Mat3 TableRotation(double angle_deg) const { return Mat3::Rotation(axis, angle_deg * kDeg); }

  struct Frames {
    Mat3 rig_from_object, object_from_rig;
    bool turning = false;
  };
  Frames FramesAt(double angle_deg) const {
    Frames f;
    f.turning = !light_spin && !groups[1].empty() && angle_deg != 0;
    f.rig_from_object = TableRotation(light_spin ? 0 : angle_deg);
    f.object_from_rig = f.rig_from_object.Transposed();
    return f;
  }

  struct Hit {
    ShapeHit shape;
    int part = -1;
  };

  // Closest hit (or any, for shadows) of o + t d, t in (t0, t1), rig frame.
  bool Trace(const Frames& f, V3 o, V3 d, double t0, double t1, bool any, Hit* hit) const {
    bool found = false;
    for (int g = 0; g < 2; ++g) {
      if (groups[g].empty()) continue;
      V3 og = o, dg = d;
      if (g == 1 && f.turning) {
        og = centre + f.object_from_rig * (o - centre);
        dg = f.object_from_rig * d;
      }
      const V3 inv_d = {1.0 / dg.x, 1.0 / dg.y, 1.0 / dg.z};
      for (const Cluster& cluster : clusters[g]) {
        if (!cluster.unbounded && !cluster.bounds.Hit(og, inv_d, t0, t1)) continue;
        for (int index : cluster.parts) {
          ShapeHit h;
          if (!sim::IntersectShape(parts[index].shape, og, dg, inv_d, t0, t1, any, &h)) continue;
          found = true;
          t1 = h.t;
          hit->shape = h;
          hit->part = index;
          if (any) return true;
        }
      }
    }
    return found;
  }

  bool Occluded(const Frames& f, V3 from, V3 to) const {
    Hit h;
    return Trace(f, from, to - from, 0, 1 - 1e-7, true, &h);
  }

  // Turns a hit into a surface sample (rig frame, facing the viewer at `eye`).
  SurfaceSample Shade(const Frames& f, const Hit& hit, V3 o, V3 d) const {
    SurfaceSample s;
    const CompiledPart& part = parts[hit.part];
    const V3 p = o + hit.shape.t * d;
    const Mat3& to_rig = f.rig_from_object;
    const bool turn = part.group == 1 && f.turning;
    auto to_world = [&](V3 local_normal) {
      V3 n = part.shape.normal_to_group * local_normal;
      if (turn) n = to_rig * n;
      const double len = Norm(n);
      return len > 0 ? (1.0 / len) * n : V3{0, 0, 1};
    };
    V3 ng = to_world(hit.shape.local_normal);
    V3 nsmooth = to_world(hit.shape.local_shading_normal);
    double albedo = 1;
    V3 ns = nsmooth;
    if (part.textured) {
      const V3 q = part.inv_scale * hit.shape.local_point;
      albedo = std::max(0.0, 1 + part.amplitude * (*part.noise)(q));
      if (part.bump > 0) {
        const V3 ln = Normalized(hit.shape.local_shading_normal);
        const V3 g = part.noise->Gradient(q);
        const V3 tangential = g - Dot(g, ln) * ln;
        ns = to_world(ln - part.bump * tangential);
      }
    }
    // Surfaces are two-sided: turn the normals towards the viewer.
    const V3 view = -d;
    if (Dot(ng, view) < 0) ng = -ng;
    if (Dot(nsmooth, view) < 0) nsmooth = -nsmooth;
    if (Dot(ns, view) <= 0) ns = Dot(ns, ng) < 0 ? -ns : nsmooth;
    Store(p, s.p);
    Store(ng, s.ng);
    Store(ns, s.ns);
    s.albedo = static_cast<float>(albedo);
    s.material = static_cast<int16_t>(part.MaterialOf(hit.shape.material));
    s.part = static_cast<int16_t>(hit.part);
    return s;
  }

  // The colour at sample `s` from a point source at `light` with irradiance
  // `intensity` / d^2 (radiometric form; the blend form ignores E), before
  // the source's colour.
  Color Reflect(const Frames& f, const SurfaceSample& s, V3 light, double intensity) const {
    Color out{0, 0, 0};
    const V3 p = ToV3(s.p), ng = ToV3(s.ng), ns = ToV3(s.ns);
    const V3 to_light = light - p;
    const double d2 = Dot(to_light, to_light);
    if (!(d2 > 0)) return out;
    const V3 u_world = (1.0 / std::sqrt(d2)) * to_light;
    // A light behind the geometric surface is an attached shadow whatever
    // the shading normal says.
    if (Dot(u_world, ng) <= 0) return out;
    LocalFrame frame;
    const V3 edge = std::abs(ns.x) < 0.9 ? V3{1, 0, 0} : V3{0, 1, 0};
    if (!MakeLocalFrame(ns, edge, &frame)) return out;
    const V3 u = ToLocal(frame, u_world);
    const V3 v = ToLocal(frame, Normalized(camera.centre - p));
    if (u.z <= 0 || v.z <= 0) return out;
    if (Occluded(f, p + kShadowOffset * ng, light)) return out;
    const MaterialEval& m = materials[s.material];
    const double e = intensity / d2;
    if (s.albedo == 1.0f) return PredictColor(m.full, u, v, e);
    const Color spec = PredictColor(m.specular_half, u, v, e);
    const Color diff = PredictColor(m.diffuse_half, u, v, e);
    for (int c = 0; c < 3; ++c) out[c] = spec[c] + s.albedo * diff[c];
    return out;
  }

  V3 LightAt(int i, double angle_deg) const {
    if (!light_spin) return light_positions[i];
    return centre + TableRotation(angle_deg) * (light_positions[i] - centre);
  }

  void CastGeometry(double angle_deg) {
    const Frames f = FramesAt(angle_deg);
    const int w = camera.width, h = camera.height, n = options.samples_per_axis, spp_n = spp();
    samples.assign(static_cast<size_t>(w) * h * spp_n, SurfaceSample{});
    truth.width = w;
    truth.height = h;
    truth.material_id.assign(static_cast<size_t>(w) * h, 0);
    truth.part_id.assign(static_cast<size_t>(w) * h, 0);
    truth.depth.assign(static_cast<size_t>(w) * h, 0.f);
    truth.normal.assign(static_cast<size_t>(w) * h * 3, 0.f);
    ParallelFor(h, threads, [&](int y0, int y1) {
      for (int y = y0; y < y1; ++y) {
        for (int x = 0; x < w; ++x) {
          const size_t pixel = static_cast<size_t>(y) * w + x;
          const V3 d = camera.Ray(x, y);
          Hit hit;
          bool centre_hit = false;
          for (int k = 0; k < spp_n; ++k) {
            // Sub-pixel offsets on an n x n grid centred in the pixel; with
            // one ray, it is the centre ray of the ground truth as well.
            const double dx = n == 1 ? 0 : ((k % n) + 0.5) / n - 0.5;
            const double dy = n == 1 ? 0 : ((k / n) + 0.5) / n - 0.5;
            const V3 ds = n == 1 ? d : camera.Ray(x + dx, y + dy);
            Hit sample_hit;
            if (Trace(f, camera.centre, ds, 1e-6, kInf, false, &sample_hit)) {
              samples[pixel * spp_n + k] = Shade(f, sample_hit, camera.centre, ds);
              if (n == 1) {
                hit = sample_hit;
                centre_hit = true;
              }
            }
          }
          if (n > 1) centre_hit = Trace(f, camera.centre, d, 1e-6, kInf, false, &hit);
          if (centre_hit) {
            const CompiledPart& part = parts[hit.part];
            // The material the centre ray sees (what Shade records), without shading it.
            const int material = part.MaterialOf(hit.shape.material);
            // The smooth normal, before any bump: the shape's true normal.
            V3 normal = part.shape.normal_to_group * hit.shape.local_shading_normal;
            if (part.group == 1 && f.turning) normal = f.rig_from_object * normal;
            normal = Normalized(normal);
            if (Dot(normal, d) > 0) normal = -normal;
            truth.material_id[pixel] = static_cast<uint16_t>(material + 1);
            truth.part_id[pixel] = static_cast<uint16_t>(hit.part + 1);
            truth.depth[pixel] = static_cast<float>(hit.shape.t);
            Store(normal, &truth.normal[pixel * 3]);
          }
        }
      }
    });
  }

  void LightTransport(int light, double angle_deg) {
    const Frames f = FramesAt(angle_deg);
    const V3 position = LightAt(light, angle_deg);
    const Color color = light_colors[light];
    const double intensity = light_intensities[light];
    std::vector<float>& out = light_transport[light];
    out.assign(samples.size() * 3, 0.f);
    const int rows = camera.height, row_samples = camera.width * spp();
    ParallelFor(rows, threads, [&](int y0, int y1) {
      for (size_t i = static_cast<size_t>(y0) * row_samples; i < static_cast<size_t>(y1) * row_samples; ++i) {
        const SurfaceSample& s = samples[i];
        if (s.material < 0) continue;
        const Color c = Reflect(f, s, position, intensity);
        for (int k = 0; k < 3; ++k) out[i * 3 + k] = static_cast<float>(c[k] * color[k]);
      }
    });
  }

  void ProjectorTransport(double angle_deg) {
    const Frames f = FramesAt(angle_deg);
    projector_transport.assign(samples.size() * 3, 0.f);
    projector_pixel.assign(samples.size(), -1);
    const int rows = camera.height, row_samples = camera.width * spp();
    ParallelFor(rows, threads, [&](int y0, int y1) {
      for (size_t i = static_cast<size_t>(y0) * row_samples; i < static_cast<size_t>(y1) * row_samples; ++i) {
        const SurfaceSample& s = samples[i];
        if (s.material < 0) continue;
        double u, v;
        if (!projector.Project(ToV3(s.p), &u, &v)) continue;
        // Projector pixel k covers [k - 0.5, k + 0.5) (OpenCV's pixel centres).
        const long px = std::lround(u), py = std::lround(v);
        if (px < 0 || py < 0 || px >= projector.width || py >= projector.height) continue;
        const Color c = Reflect(f, s, projector.centre, projector_intensity);
        if (c[0] == 0 && c[1] == 0 && c[2] == 0) continue;
        projector_pixel[i] = static_cast<int32_t>(py * projector.width + px);
        for (int k = 0; k < 3; ++k) projector_transport[i * 3 + k] = static_cast<float>(c[k] * projector_color[k]);
      }
    });
  }
};

Renderer::Renderer(const Scene& resolved, const RenderOptions& options) : impl_(std::make_unique<Impl>()) {
  if (std::string e = options.Check(); !e.empty()) throw std::invalid_argument("RenderOptions." + e);
  if (std::string e = ValidateScene(resolved); !e.empty()) throw SceneError(e);
  Impl& m = *impl_;
  m.scene = resolved;
  m.options = options;
  m.threads = options.threads > 0 ? options.threads : std::max(1u, std::thread::hardware_concurrency());
  const RigCalibration& cal = resolved.calibration();
  m.camera.Set(cal.camera(), cal.camera_pose());
  m.projector.Set(cal.projector(), cal.projector_pose());
  m.axis = FromProto(cal.turntable_axis());
  m.centre = FromProto(cal.turntable_center());
  m.light_spin = cal.mode() == LIGHT_SPIN;
  for (const LightSource& l : cal.lights()) {
    m.light_positions.push_back(FromProto(l.position()));
    m.light_intensities.push_back(l.intensity());
    m.light_colors.push_back(l.has_color() ? Color{l.color().r(), l.color().g(), l.color().b()} : Color{1, 1, 1});
  }
  m.projector_intensity = resolved.projector_light().intensity();
  if (resolved.projector_light().has_color()) {
    const Rgb& c = resolved.projector_light().color();
    m.projector_color = {c.r(), c.g(), c.b()};
  }
  m.patterns = MakeProjectorImages(m.projector.width, m.projector.height);
  if (m.patterns.count() != ProjectorPatternCount(resolved)) {
    throw std::runtime_error("OpenCV's gray-code sequence has " + std::to_string(m.patterns.count() - 2) +
                             " images, ProjectorPatternCount expects " +
                             std::to_string(ProjectorPatternCount(resolved) - 2));
  }

  std::map<std::string, int> material_index;
  for (const SceneMaterial& sm : resolved.materials()) {
    MaterialEval e;
    e.name = sm.name();
    e.full = ToBrdf(sm.signature(), sm.model());
    e.specular_half = e.full;
    e.specular_half.diffuse = {0, 0, 0};
    e.diffuse_half = e.full;
    e.diffuse_half.specular = {0, 0, 0};
    material_index[e.name] = static_cast<int>(m.materials.size());
    m.materials.push_back(std::move(e));
  }
  if (m.materials.size() > 30000) throw SceneError("materials: more than 30000");

  for (const SceneObject& object : resolved.objects()) {
    const Affine object_placement = FromPlacement(object.placement());
    const int group = (object.fixed() || m.light_spin) ? 0 : 1;
    Impl::Cluster cluster;
    for (const Part& p : object.parts()) {
      CompiledPart part;
      part.name = p.name();
      part.object = object.name();
      part.fixture = object.fixture();
      part.group = group;
      part.material = material_index.at(p.material());
      PlacedShape& s = part.shape;
      switch (p.shape_case()) {
        case Part::kSphere:
          s.kind = ShapeKind::kSphere;
          s.radius = p.sphere().radius();
          break;
        case Part::kBox:
          s.kind = ShapeKind::kBox;
          s.half = 0.5 * FromProto(p.box().size());
          break;
        case Part::kCylinder:
          s.kind = ShapeKind::kCylinder;
          s.radius = p.cylinder().radius();
          s.height = p.cylinder().height();
          s.open = p.cylinder().open();
          break;
        case Part::kDisc:
          s.kind = ShapeKind::kDisc;
          s.radius = p.disc().radius();
          break;
        case Part::kMesh:
          s.kind = ShapeKind::kMesh;
          try {
            s.mesh = std::make_shared<sim::MeshBvh>(ReadPly(p.mesh().ply()));
          } catch (const MeshError& e) {
            throw SceneError("objects (" + object.name() + ").parts (" + p.name() + ").mesh: " + e.what());
          }
          s.flat_shading = p.mesh().flat_shading();
          break;
        case Part::kRevolution:
          s.kind = ShapeKind::kMesh;
          s.mesh = std::make_shared<sim::MeshBvh>(TessellateRevolution(p.revolution()));
          break;
        case Part::SHAPE_NOT_SET:
          throw SceneError("part without a shape");
      }
      s.to_group = object_placement * FromPlacement(p.placement());
      for (const ClipPlane& c : p.clip()) {
        sim::Clip clip;
        clip.normal = FromProto(c.normal());
        clip.offset = c.offset();
        clip.material = c.material().empty() ? -1 : material_index.at(c.material());
        s.clips.push_back(clip);
      }
      s.Finish();
      if (p.has_albedo_noise() && (p.albedo_noise().amplitude() > 0 || p.albedo_noise().bump() > 0)) {
        const AlbedoNoise& n = p.albedo_noise();
        part.textured = true;
        part.amplitude = n.amplitude();
        part.inv_scale = 1.0 / n.scale();
        part.bump = n.bump();
        const uint64_t seed = Mix(n.seed() ^ Mix(m.parts.size() + 1));
        part.noise = std::make_unique<ValueNoise>(seed, n.octaves() == 0 ? 3 : static_cast<int>(n.octaves()));
      }
      m.groups[group].push_back(static_cast<int>(m.parts.size()));
      cluster.parts.push_back(static_cast<int>(m.parts.size()));
      cluster.unbounded |= part.shape.unbounded;
      cluster.bounds.Add(part.shape.bounds);
      m.parts.push_back(std::move(part));
    }
    m.clusters[group].push_back(std::move(cluster));
  }
  if (m.parts.size() > 30000) throw SceneError("objects: more than 30000 parts");
  m.light_keys.assign(m.light_positions.size(), std::numeric_limits<double>::quiet_NaN());
  m.light_transport.resize(m.light_positions.size());
}

Renderer::~Renderer() = default;

const Scene& Renderer::scene() const { return impl_->scene; }
int Renderer::pattern_count() const { return impl_->patterns.count(); }

std::vector<std::string> Renderer::PartNames() const {
  std::vector<std::string> out;
  for (const CompiledPart& p : impl_->parts) out.push_back(p.object + "/" + p.name);
  return out;
}

std::vector<std::array<double, 3>> Renderer::LightPositions(double angle) const {
  std::vector<std::array<double, 3>> out;
  for (size_t i = 0; i < impl_->light_positions.size(); ++i) {
    const V3 p = impl_->LightAt(static_cast<int>(i), angle);
    out.push_back({p.x, p.y, p.z});
  }
  return out;
}

Frame Renderer::Render(const RigView& view, bool with_truth) {
  Impl& m = *impl_;
  if (!std::isfinite(view.table_angle_deg)) throw std::invalid_argument("table angle is not finite");
  if (view.light_levels.size() > m.light_positions.size()) {
    throw std::invalid_argument("light_levels: " + std::to_string(view.light_levels.size()) +
                                " levels for " + std::to_string(m.light_positions.size()) + " lights");
  }
  for (double level : view.light_levels) {
    if (!(level >= 0 && level <= 1)) throw std::invalid_argument("light level outside 0..1");
  }
  for (const ProjectorShowing& p : view.projector) {
    if (p.pattern < 0 || p.pattern >= m.patterns.count()) {
      throw std::invalid_argument("projector pattern " + std::to_string(p.pattern) + " outside 0.." +
                                  std::to_string(m.patterns.count() - 1));
    }
    if (!(p.weight >= 0 && p.weight <= 1)) throw std::invalid_argument("projector weight outside 0..1");
  }
  if (!(view.exposure_ms >= 0 && std::isfinite(view.exposure_ms))) {
    throw std::invalid_argument("exposure_ms must be >= 0");
  }

  std::lock_guard<std::mutex> lock(m.mutex);
  // Reduce the angle so equal physical angles share the cache.
  double angle = std::fmod(view.table_angle_deg, 360.0);
  if (angle < 0) angle += 360.0;
  const double geometry_key = m.light_spin ? 0.0 : angle;
  if (!m.options.cache || !m.geometry_valid || m.geometry_key != geometry_key) {
    m.CastGeometry(angle);
    m.geometry_valid = true;
    m.geometry_key = geometry_key;
    std::fill(m.light_keys.begin(), m.light_keys.end(), std::numeric_limits<double>::quiet_NaN());
    m.projector_valid = false;
  }
  std::vector<double> levels(m.light_positions.size(), 0.0);
  for (size_t i = 0; i < view.light_levels.size(); ++i) levels[i] = view.light_levels[i];
  for (size_t i = 0; i < levels.size(); ++i) {
    if (levels[i] <= 0) continue;
    if (!m.options.cache || !(m.light_keys[i] == angle)) {
      m.LightTransport(static_cast<int>(i), angle);
      m.light_keys[i] = angle;
    }
  }
  bool projector_on = false;
  for (const ProjectorShowing& p : view.projector) projector_on |= p.weight > 0 && p.pattern != 0;
  if (projector_on && (!m.options.cache || !m.projector_valid)) {
    m.ProjectorTransport(angle);
    m.projector_valid = true;
  }

  const Sensor& sensor = m.scene.sensor();
  const double exposure =
      view.exposure_ms > 0 ? view.exposure_ms / m.scene.calibration().reference_exposure_ms() : 1.0;
  const bool noisy = !view.noise_free && !sensor.noise_free();
  const double max_value = std::pow(2.0, sensor.bit_depth()) - 1;
  const double inv_full_well = 1.0 / sensor.full_well(), read2 = sensor.read_noise() * sensor.read_noise();
  const int w = m.camera.width, h = m.camera.height, spp_n = m.spp();
  Frame frame;
  frame.width = w;
  frame.height = h;
  frame.bit_depth = static_cast<int>(sensor.bit_depth());
  frame.pixels.resize(static_cast<size_t>(w) * h * 3);
  if (m.options.keep_linear) frame.linear.resize(static_cast<size_t>(w) * h * 3);
  std::vector<std::pair<const uint8_t*, double>> shown;
  for (const ProjectorShowing& p : view.projector) {
    if (p.weight > 0 && p.pattern != 0) shown.push_back({m.patterns.images[p.pattern].data(), p.weight / 255.0});
  }
  const uint64_t seed = Mix(view.noise_seed ^ 0x5ca1ab1e0ddba11ull);
  const bool keep_linear = m.options.keep_linear;
  std::vector<const float*> lights_on;
  std::vector<double> lights_level;
  for (size_t l = 0; l < levels.size(); ++l) {
    if (levels[l] <= 0) continue;
    lights_on.push_back(m.light_transport[l].data());
    lights_level.push_back(levels[l]);
  }
  const double scale = exposure / spp_n;
  const float* normal = NormalTable();
  // The sum over sources of level x transport, from the arrays alone: a
  // sample that hit nothing has zero transport and no projector pixel.
  ParallelFor(h, m.threads, [&](int y0, int y1) {
    for (int y = y0; y < y1; ++y) {
      for (int x = 0; x < w; ++x) {
        const size_t pixel = static_cast<size_t>(y) * w + x;
        double sum[3] = {0, 0, 0};
        for (int k = 0; k < spp_n; ++k) {
          const size_t i = pixel * spp_n + k;
          for (size_t l = 0; l < lights_on.size(); ++l) {
            const float* t = lights_on[l] + i * 3;
            for (int c = 0; c < 3; ++c) sum[c] += lights_level[l] * t[c];
          }
          if (!shown.empty()) {
            const int32_t p = m.projector_pixel[i];
            if (p >= 0) {
              double value = 0;
              for (const auto& [image, weight] : shown) value += weight * image[p];
              const float* t = &m.projector_transport[i * 3];
              for (int c = 0; c < 3; ++c) sum[c] += value * t[c];
            }
          }
        }
        const uint64_t hash = noisy ? Mix(seed + pixel) : 0;
        for (int c = 0; c < 3; ++c) {
          const double clean = scale * sum[c];
          if (keep_linear) frame.linear[pixel * 3 + c] = static_cast<float>(clean);
          double value = clean;
          if (noisy) {
            const float sigma = std::sqrt(static_cast<float>(std::max(0.0, clean) * inv_full_well + read2));
            value += sigma * normal[(hash >> (16 * c)) & 0xffff];
          }
          value = std::clamp(value, 0.0, 1.0);  // the sensor clips at black and white
          frame.pixels[pixel * 3 + c] = static_cast<uint16_t>(value * max_value + 0.5);
        }
      }
    }
  });
  if (with_truth) frame.truth = m.truth;
  return frame;
}

GroundTruth Renderer::TruthMessage(const RigView& view, const GroundTruthMaps& maps) const {
  const Impl& m = *impl_;
  GroundTruth gt;
  gt.set_width(static_cast<uint32_t>(maps.width));
  gt.set_height(static_cast<uint32_t>(maps.height));
  gt.set_table_angle_deg(view.table_angle_deg);
  for (size_t i = 0; i < m.light_positions.size(); ++i) {
    gt.add_light_levels(i < view.light_levels.size() ? view.light_levels[i] : 0.0);
    const V3 p = m.LightAt(static_cast<int>(i), view.table_angle_deg);
    Vec3* v = gt.add_light_positions();
    v->set_x(p.x);
    v->set_y(p.y);
    v->set_z(p.z);
  }
  for (const ProjectorShowing& p : view.projector) {
    ProjectorShown* s = gt.add_projector();
    s->set_pattern(static_cast<uint32_t>(p.pattern));
    s->set_weight(p.weight);
  }
  gt.set_exposure_ms(view.exposure_ms > 0 ? view.exposure_ms : m.scene.calibration().reference_exposure_ms());
  for (const MaterialEval& e : m.materials) gt.add_materials(e.name);
  for (const CompiledPart& p : m.parts) {
    GroundTruthPart* part = gt.add_parts();
    part->set_name(p.name);
    part->set_object(p.object);
    part->set_fixture(p.fixture);
  }
  gt.mutable_material_id()->Add(maps.material_id.begin(), maps.material_id.end());
  gt.mutable_part_id()->Add(maps.part_id.begin(), maps.part_id.end());
  gt.mutable_depth()->Add(maps.depth.begin(), maps.depth.end());
  gt.mutable_normal()->Add(maps.normal.begin(), maps.normal.end());
  *gt.mutable_calibration() = m.scene.calibration();
  return gt;
}

}  // namespace matscan
