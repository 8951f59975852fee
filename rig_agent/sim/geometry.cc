#include "rig_agent/sim/geometry.h"

#include <algorithm>
#include <cmath>

namespace matscan::sim {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();
// Leaves hold at most this many triangles.
constexpr uint32_t kLeafSize = 4;

}  // namespace

Mat3 Mat3::operator*(const Mat3& b) const {
  Mat3 r;
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) {
      r.m[i * 3 + j] = m[i * 3] * b.m[j] + m[i * 3 + 1] * b.m[3 + j] + m[i * 3 + 2] * b.m[6 + j];
    }
  }
  return r;
}

Mat3 Mat3::Transposed() const {
  Mat3 r;
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) r.m[i * 3 + j] = m[j * 3 + i];
  }
  return r;
}

Mat3 Mat3::Inverse() const {
  const auto& a = m;
  const double c00 = a[4] * a[8] - a[5] * a[7];
  const double c01 = a[5] * a[6] - a[3] * a[8];
  const double c02 = a[3] * a[7] - a[4] * a[6];
  const double det = a[0] * c00 + a[1] * c01 + a[2] * c02;
  const double s = 1.0 / det;
  Mat3 r;
  r.m = {c00 * s,
         (a[2] * a[7] - a[1] * a[8]) * s,
         (a[1] * a[5] - a[2] * a[4]) * s,
         c01 * s,
         (a[0] * a[8] - a[2] * a[6]) * s,
         (a[2] * a[3] - a[0] * a[5]) * s,
         c02 * s,
         (a[1] * a[6] - a[0] * a[7]) * s,
         (a[0] * a[4] - a[1] * a[3]) * s};
  return r;
}

Mat3 Mat3::Diagonal(V3 d) {
  Mat3 r;
  r.m = {d.x, 0, 0, 0, d.y, 0, 0, 0, d.z};
  return r;
}

Mat3 Mat3::Rotation(V3 axis, double radians) {
  const V3 k = Normalized(axis);
  const double c = std::cos(radians), s = std::sin(radians), v = 1 - c;
  Mat3 r;
  r.m = {c + k.x * k.x * v,       k.x * k.y * v - k.z * s, k.x * k.z * v + k.y * s,
         k.y * k.x * v + k.z * s, c + k.y * k.y * v,       k.y * k.z * v - k.x * s,
         k.z * k.x * v - k.y * s, k.z * k.y * v + k.x * s, c + k.z * k.z * v};
  return r;
}

void Aabb::Add(V3 p) {
  lo = {std::min(lo.x, p.x), std::min(lo.y, p.y), std::min(lo.z, p.z)};
  hi = {std::max(hi.x, p.x), std::max(hi.y, p.y), std::max(hi.z, p.z)};
}

void Aabb::Add(const Aabb& b) {
  if (b.Empty()) return;
  Add(b.lo);
  Add(b.hi);
}

bool Aabb::Hit(V3 o, V3 inv_d, double t0, double t1) const {
  for (int axis = 0; axis < 3; ++axis) {
    const double inv = Get(inv_d, axis), origin = Get(o, axis);
    double ta = (Get(lo, axis) - origin) * inv;
    double tb = (Get(hi, axis) - origin) * inv;
    // 0 * inf is NaN for a ray in the slab's plane; treat it as inside.
    if (std::isnan(ta) || std::isnan(tb)) {
      if (origin < Get(lo, axis) || origin > Get(hi, axis)) return false;
      continue;
    }
    if (ta > tb) std::swap(ta, tb);
    t0 = std::max(t0, ta);
    t1 = std::min(t1, tb);
    if (t0 > t1) return false;
  }
  return true;
}

int ClipVerdict(const std::vector<Clip>& clips, V3 p) {
  for (const Clip& c : clips) {
    if (Dot(c.normal, p) > c.offset) return c.material < 0 ? kCut : c.material;
  }
  return -1;
}

MeshBvh::MeshBvh(TriangleMesh mesh) : mesh_(std::move(mesh)) {
  const uint32_t n = static_cast<uint32_t>(mesh_.triangles.size());
  order_.resize(n);
  std::vector<V3> centroids(n);
  for (uint32_t i = 0; i < n; ++i) {
    order_[i] = i;
    const auto& t = mesh_.triangles[i];
    centroids[i] = (1.0 / 3) * (mesh_.vertices[t[0]] + mesh_.vertices[t[1]] + mesh_.vertices[t[2]]);
  }
  nodes_.reserve(2 * n / kLeafSize + 1);
  if (n > 0) Build(0, n, centroids, 0);
}

uint32_t MeshBvh::Build(uint32_t begin, uint32_t end, std::vector<V3>& centroids, int depth) {
  const uint32_t index = static_cast<uint32_t>(nodes_.size());
  nodes_.emplace_back();
  Aabb box, centre_box;
  for (uint32_t i = begin; i < end; ++i) {
    for (uint32_t v : mesh_.triangles[order_[i]]) box.Add(mesh_.vertices[v]);
    centre_box.Add(centroids[order_[i]]);
  }
  nodes_[index].box = box;
  if (end - begin <= kLeafSize || depth > 60) {
    nodes_[index].first = begin;
    nodes_[index].count = end - begin;
    return index;
  }
  // Median split along the widest axis of the centroids: simple, and good
  // enough for the few-thousand-triangle meshes of a scene.
  const V3 extent = centre_box.hi - centre_box.lo;
  const int axis = extent.x >= extent.y && extent.x >= extent.z ? 0 : (extent.y >= extent.z ? 1 : 2);
  const uint32_t mid = begin + (end - begin) / 2;
  std::nth_element(order_.begin() + begin, order_.begin() + mid, order_.begin() + end,
                   [&](uint32_t a, uint32_t b) { return Get(centroids[a], axis) < Get(centroids[b], axis); });
  Build(begin, mid, centroids, depth + 1);
  const uint32_t right = Build(mid, end, centroids, depth + 1);
  nodes_[index].first = right;
  nodes_[index].count = 0;
  return index;
}

bool MeshBvh::Intersect(V3 o, V3 d, double t0, double t1, bool any, const std::vector<Clip>& clips,
                        Hit* hit) const {
  if (nodes_.empty()) return false;
  const V3 inv_d = {1.0 / d.x, 1.0 / d.y, 1.0 / d.z};
  uint32_t stack[128];
  int top = 0;
  stack[top++] = 0;
  bool found = false;
  double best = t1;
  while (top > 0) {
    const Node& node = nodes_[stack[--top]];
    if (!node.box.Hit(o, inv_d, t0, best)) continue;
    if (node.count == 0) {
      const uint32_t self = static_cast<uint32_t>(&node - nodes_.data());
      if (top + 2 > 128) continue;  // cannot happen below depth 60; never overrun
      stack[top++] = node.first;
      stack[top++] = self + 1;
      continue;
    }
    for (uint32_t i = node.first; i < node.first + node.count; ++i) {
      const uint32_t tri = order_[i];
      const auto& t = mesh_.triangles[tri];
      const V3 a = mesh_.vertices[t[0]];
      const V3 e1 = mesh_.vertices[t[1]] - a, e2 = mesh_.vertices[t[2]] - a;
      // Moller-Trumbore.
      const V3 p = Cross(d, e2);
      const double det = Dot(e1, p);
      if (std::abs(det) < 1e-300) continue;
      const double inv_det = 1.0 / det;
      const V3 s = o - a;
      const double u = Dot(s, p) * inv_det;
      if (u < 0 || u > 1) continue;
      const V3 q = Cross(s, e1);
      const double v = Dot(d, q) * inv_det;
      if (v < 0 || u + v > 1) continue;
      const double th = Dot(e2, q) * inv_det;
      if (!(th > t0 && th < best)) continue;
      const int verdict = clips.empty() ? -1 : ClipVerdict(clips, o + th * d);
      if (verdict == kCut) continue;
      found = true;
      best = th;
      hit->t = th;
      hit->triangle = tri;
      hit->u = u;
      hit->v = v;
      hit->material = verdict;
      if (any) return true;
    }
  }
  return found;
}

V3 MeshBvh::GeometricNormal(uint32_t triangle) const {
  const auto& t = mesh_.triangles[triangle];
  const V3 a = mesh_.vertices[t[0]];
  return Cross(mesh_.vertices[t[1]] - a, mesh_.vertices[t[2]] - a);
}

V3 MeshBvh::ShadingNormal(uint32_t triangle, double u, double v) const {
  const auto& t = mesh_.triangles[triangle];
  const V3 n = (1 - u - v) * mesh_.normals[t[0]] + u * mesh_.normals[t[1]] + v * mesh_.normals[t[2]];
  const double len = Norm(n);
  if (!(len > 1e-12)) return Normalized(GeometricNormal(triangle));
  return (1.0 / len) * n;
}

void PlacedShape::Finish() {
  from_group.a = to_group.a.Inverse();
  from_group.t = -(from_group.a * to_group.t);
  normal_to_group = from_group.a.Transposed();
  Aabb local;
  unbounded = false;
  switch (kind) {
    case ShapeKind::kSphere:
      local.Add(V3{-radius, -radius, -radius});
      local.Add(V3{radius, radius, radius});
      break;
    case ShapeKind::kBox:
      local.Add(-half);
      local.Add(half);
      break;
    case ShapeKind::kCylinder:
      local.Add(V3{-radius, -radius, 0});
      local.Add(V3{radius, radius, height});
      break;
    case ShapeKind::kDisc:
      if (radius == 0) {
        unbounded = true;
      } else {
        local.Add(V3{-radius, -radius, 0});
        local.Add(V3{radius, radius, 0});
      }
      break;
    case ShapeKind::kMesh:
      local = mesh->bounds();
      break;
  }
  bounds = Aabb();
  if (unbounded) return;
  for (int corner = 0; corner < 8; ++corner) {
    const V3 p = {corner & 1 ? local.hi.x : local.lo.x, corner & 2 ? local.hi.y : local.lo.y,
                  corner & 4 ? local.hi.z : local.lo.z};
    bounds.Add(to_group.Apply(p));
  }
  // A flat shape has a zero-thickness box; pad it so slab tests are robust.
  const double pad = 1e-9 + 1e-9 * Norm(bounds.hi - bounds.lo);
  bounds.lo = bounds.lo - V3{pad, pad, pad};
  bounds.hi = bounds.hi + V3{pad, pad, pad};
}

namespace {

// Candidate hits of one primitive, in increasing t, each with its local
// normal; the caller keeps the first the clip planes allow.
struct Candidate {
  double t;
  V3 normal;
};

int SphereCandidates(double radius, V3 o, V3 d, Candidate* out) {
  const double a = Dot(d, d), b = Dot(o, d), c = Dot(o, o) - radius * radius;
  const double disc = b * b - a * c;
  if (disc < 0 || a == 0) return 0;
  const double root = std::sqrt(disc);
  // The numerically stable pair of roots.
  const double q = b > 0 ? -(b + root) : -(b - root);
  double t1 = q / a, t2 = q != 0 ? c / q : t1;
  if (t1 > t2) std::swap(t1, t2);
  out[0] = {t1, o + t1 * d};
  out[1] = {t2, o + t2 * d};
  return 2;
}

int BoxCandidates(V3 half, V3 o, V3 d, Candidate* out) {
  double tnear = -kInf, tfar = kInf;
  int near_axis = -1, far_axis = -1;
  double near_sign = 0, far_sign = 0;
  for (int axis = 0; axis < 3; ++axis) {
    const double oa = Get(o, axis), da = Get(d, axis), h = Get(half, axis);
    if (da == 0) {
      if (oa < -h || oa > h) return 0;
      continue;
    }
    double ta = (-h - oa) / da, tb = (h - oa) / da;
    double sa = -1, sb = 1;
    if (ta > tb) {
      std::swap(ta, tb);
      std::swap(sa, sb);
    }
    if (ta > tnear) {
      tnear = ta;
      near_axis = axis;
      near_sign = sa;
    }
    if (tb < tfar) {
      tfar = tb;
      far_axis = axis;
      far_sign = sb;
    }
  }
  if (tnear > tfar || near_axis < 0 || far_axis < 0) return 0;
  auto axis_normal = [](int axis, double sign) {
    return V3{axis == 0 ? sign : 0, axis == 1 ? sign : 0, axis == 2 ? sign : 0};
  };
  out[0] = {tnear, axis_normal(near_axis, near_sign)};
  out[1] = {tfar, axis_normal(far_axis, far_sign)};
  return 2;
}

int CylinderCandidates(double radius, double height, bool open, V3 o, V3 d, Candidate* out) {
  int n = 0;
  const double a = d.x * d.x + d.y * d.y;
  if (a > 0) {
    const double b = o.x * d.x + o.y * d.y, c = o.x * o.x + o.y * o.y - radius * radius;
    const double disc = b * b - a * c;
    if (disc >= 0) {
      const double root = std::sqrt(disc);
      for (double t : {(-b - root) / a, (-b + root) / a}) {
        const double z = o.z + t * d.z;
        if (z >= 0 && z <= height) out[n++] = {t, V3{o.x + t * d.x, o.y + t * d.y, 0}};
      }
    }
  }
  if (!open && d.z != 0) {
    for (double zc : {0.0, height}) {
      const double t = (zc - o.z) / d.z;
      const double x = o.x + t * d.x, y = o.y + t * d.y;
      if (x * x + y * y <= radius * radius) out[n++] = {t, V3{0, 0, zc == 0 ? -1.0 : 1.0}};
    }
  }
  // Insertion sort of at most four (std::sort trips GCC's array-bounds analysis here).
  for (int i = 1; i < n; ++i) {
    for (int j = i; j > 0 && out[j].t < out[j - 1].t; --j) std::swap(out[j], out[j - 1]);
  }
  return n;
}

int DiscCandidates(double radius, V3 o, V3 d, Candidate* out) {
  if (d.z == 0) return 0;
  const double t = -o.z / d.z;
  const double x = o.x + t * d.x, y = o.y + t * d.y;
  if (radius > 0 && x * x + y * y > radius * radius) return 0;
  out[0] = {t, V3{0, 0, 1}};
  return 1;
}

}  // namespace

bool IntersectShape(const PlacedShape& s, V3 og, V3 dg, V3 inv_d, double t0, double t1, bool any,
                    ShapeHit* hit) {
  if (!s.unbounded && !s.bounds.Hit(og, inv_d, t0, t1)) return false;
  // The ray in the part's frame; an affine map keeps the ray parameter.
  const V3 o = s.from_group.Apply(og);
  const V3 d = s.from_group.a * dg;
  if (s.kind == ShapeKind::kMesh) {
    MeshBvh::Hit h;
    if (!s.mesh->Intersect(o, d, t0, t1, any, s.clips, &h)) return false;
    hit->t = h.t;
    hit->local_point = o + h.t * d;
    hit->local_normal = s.mesh->GeometricNormal(h.triangle);
    hit->local_shading_normal = s.flat_shading ? hit->local_normal : s.mesh->ShadingNormal(h.triangle, h.u, h.v);
    hit->material = h.material;
    return true;
  }
  Candidate c[4];
  int n = 0;
  switch (s.kind) {
    case ShapeKind::kSphere:
      n = SphereCandidates(s.radius, o, d, c);
      break;
    case ShapeKind::kBox:
      n = BoxCandidates(s.half, o, d, c);
      break;
    case ShapeKind::kCylinder:
      n = CylinderCandidates(s.radius, s.height, s.open, o, d, c);
      break;
    case ShapeKind::kDisc:
      n = DiscCandidates(s.radius, o, d, c);
      break;
    case ShapeKind::kMesh:
      break;
  }
  for (int i = 0; i < n; ++i) {
    if (!(c[i].t > t0 && c[i].t < t1)) continue;
    const V3 p = o + c[i].t * d;
    const int verdict = s.clips.empty() ? -1 : ClipVerdict(s.clips, p);
    if (verdict == kCut) continue;
    hit->t = c[i].t;
    hit->local_point = p;
    hit->local_normal = c[i].normal;
    hit->local_shading_normal = c[i].normal;
    hit->material = verdict;
    return true;
  }
  return false;
}

}  // namespace matscan::sim
