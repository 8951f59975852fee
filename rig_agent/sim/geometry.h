#pragma once
// Ray casting over the placed shapes of a scene: affine placements, the
// analytic primitives, BVH-accelerated triangle meshes and clip planes.
// Internal to the renderer (rig_agent/sim); no OpenCV, no protobuf types in
// the hot path.

#include <array>
#include <cstdint>
#include <limits>
#include <memory>
#include <vector>

#include "rig_agent/sim/mesh.h"
#include "worker/reflectance/vec3.h"

namespace matscan::sim {

inline V3 operator-(V3 a) { return {-a.x, -a.y, -a.z}; }
inline V3 operator*(V3 a, double s) { return {s * a.x, s * a.y, s * a.z}; }
inline double Get(V3 v, int i) { return i == 0 ? v.x : (i == 1 ? v.y : v.z); }

// Row-major 3x3.
struct Mat3 {
  std::array<double, 9> m{1, 0, 0, 0, 1, 0, 0, 0, 1};
  V3 operator*(V3 v) const {
    return {m[0] * v.x + m[1] * v.y + m[2] * v.z, m[3] * v.x + m[4] * v.y + m[5] * v.z,
            m[6] * v.x + m[7] * v.y + m[8] * v.z};
  }
  Mat3 operator*(const Mat3& b) const;
  Mat3 Transposed() const;
  // Precondition: invertible.
  Mat3 Inverse() const;
  static Mat3 Diagonal(V3 d);
  // Right-handed rotation by `radians` about `axis` (any non-zero length).
  static Mat3 Rotation(V3 axis, double radians);
};

// x -> a * x + t.
struct Affine {
  Mat3 a;
  V3 t;
  V3 Apply(V3 x) const { return a * x + t; }
  Affine operator*(const Affine& inner) const { return {a * inner.a, a * inner.t + t}; }
};

struct Aabb {
  V3 lo{std::numeric_limits<double>::infinity(), std::numeric_limits<double>::infinity(),
        std::numeric_limits<double>::infinity()};
  V3 hi{-std::numeric_limits<double>::infinity(), -std::numeric_limits<double>::infinity(),
        -std::numeric_limits<double>::infinity()};
  void Add(V3 p);
  void Add(const Aabb& b);
  bool Empty() const { return !(lo.x <= hi.x); }
  // The parameter interval of ray o + t d inside the box, clipped to
  // [t0, t1]; false when empty. inv_d = 1 / d per component.
  bool Hit(V3 o, V3 inv_d, double t0, double t1) const;
};

struct Clip {
  V3 normal;
  double offset = 0;
  int material = -1;  // -1: cut away
};

// The clip planes' verdict at a point of the part's frame: kCut, or the
// material index (-1 for the part's own).
inline constexpr int kCut = -2;
int ClipVerdict(const std::vector<Clip>& clips, V3 p);

// A mesh with its bounding volume hierarchy, in the part's own frame.
class MeshBvh {
 public:
  explicit MeshBvh(TriangleMesh mesh);

  struct Hit {
    double t = 0;
    uint32_t triangle = 0;
    double u = 0, v = 0;  // barycentrics of vertices 1 and 2
    int material = -1;    // the clip plane's material at the hit, -1 for none
  };
  // The closest hit with t in (t0, t1) whose point no plane of `clips` cuts
  // away; with `any`, the first one found.
  bool Intersect(V3 o, V3 d, double t0, double t1, bool any, const std::vector<Clip>& clips,
                 Hit* hit) const;

  const Aabb& bounds() const { return nodes_.empty() ? empty_ : nodes_[0].box; }
  V3 GeometricNormal(uint32_t triangle) const;  // not normalised
  V3 ShadingNormal(uint32_t triangle, double u, double v) const;  // unit

 private:
  struct Node {
    Aabb box;
    uint32_t first = 0;  // leaf: first index into order_; inner: right child (left is this + 1)
    uint32_t count = 0;  // leaf: triangle count; inner: 0
  };
  uint32_t Build(uint32_t begin, uint32_t end, std::vector<V3>& centroids, int depth);

  TriangleMesh mesh_;
  std::vector<uint32_t> order_;
  std::vector<Node> nodes_;
  Aabb empty_;
};

enum class ShapeKind { kSphere, kBox, kCylinder, kDisc, kMesh };

// A shape placed in its group's frame (the object frame for turning
// objects, the rig frame for fixed ones).
struct PlacedShape {
  ShapeKind kind = ShapeKind::kSphere;
  double radius = 0, height = 0;  // sphere, cylinder, disc (radius 0 = whole plane)
  V3 half;                        // box half sizes
  bool open = false;              // cylinder without caps
  std::shared_ptr<const MeshBvh> mesh;
  bool flat_shading = false;
  Affine to_group;    // part frame -> group frame
  Affine from_group;  // its inverse
  Mat3 normal_to_group;  // inverse transpose of to_group.a
  std::vector<Clip> clips;
  Aabb bounds;  // group frame
  bool unbounded = false;

  // Precondition: the fields above are set; computes bounds and from_group.
  void Finish();
};

// A hit in the part's own frame.
struct ShapeHit {
  double t = std::numeric_limits<double>::infinity();
  V3 local_point;
  V3 local_normal;          // geometric, not normalised
  V3 local_shading_normal;  // not normalised; equals local_normal except on smooth meshes
  int material = -1;        // a clip plane's material, or -1 for the part's own
};

// Intersects ray o + t d (group frame; d need not be unit; inv_d = 1 / d per
// component, computed once per ray) with the shape, keeping the closest hit
// with t in (t0, t1) that no clip plane cuts away. With `any`, returns at the
// first such hit.
bool IntersectShape(const PlacedShape& shape, V3 o, V3 d, V3 inv_d, double t0, double t1, bool any,
                    ShapeHit* hit);

}  // namespace matscan::sim
