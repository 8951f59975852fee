#include "worker/geometry/dataset_views.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include "worker/reflectance/brdf.h"

namespace matscan::geometry {
namespace {

V3 PointOf(const Dataset& d, uint32_t i) { return {d.points(3 * i), d.points(3 * i + 1), d.points(3 * i + 2)}; }
V3 NormalOf(const Dataset& d, uint32_t i) { return {d.normals(3 * i), d.normals(3 * i + 1), d.normals(3 * i + 2)}; }
V3 FromVec3(const Vec3& v) { return {v.x(), v.y(), v.z()}; }

}  // namespace

void CheckDataset(const Dataset& d) {
  if (d.points_size() % 3 != 0) throw std::invalid_argument("dataset: points is not a list of x y z");
  const uint32_t n = static_cast<uint32_t>(d.points_size() / 3);
  if (d.normals_size() != d.points_size()) throw std::invalid_argument("dataset: normals are not parallel to points");
  if (d.triangles_size() % 3 != 0) throw std::invalid_argument("dataset: triangles is not a list of i j k");
  for (uint32_t t : d.triangles()) {
    if (t >= n) throw std::invalid_argument("dataset: a triangle refers to point " + std::to_string(t) + " of " + std::to_string(n));
  }
  for (int v = 0; v < d.views_size(); ++v) {
    const CameraView& view = d.views(v);
    const std::string name = "dataset: views[" + std::to_string(v) + "]";
    if (view.pixel_size() != 2 * view.point_index_size()) throw std::invalid_argument(name + ": pixel is not parallel to point_index");
    for (uint32_t i : view.point_index()) {
      if (i >= n) throw std::invalid_argument(name + ": point_index " + std::to_string(i) + " is out of range");
    }
    if (view.light_intensities_size() != view.light_positions_size() ||
        view.color_observations_size() != view.light_positions_size()) {
      throw std::invalid_argument(name + ": light_positions, light_intensities and color_observations differ in length");
    }
    for (const ColorObservations& c : view.color_observations()) {
      if (c.rgb_size() != 3 * view.point_index_size()) {
        throw std::invalid_argument(name + ": a colour list is not parallel to point_index");
      }
    }
  }
}

RegionObservations ObservationsOfPoints(const Dataset& d, const std::vector<uint32_t>& points) {
  const uint32_t n = static_cast<uint32_t>(d.points_size() / 3);
  std::vector<uint32_t> region(n, points.empty() ? 0 : 1);
  for (uint32_t p : points) {
    if (p >= n) throw std::invalid_argument("point " + std::to_string(p) + " is out of range (" + std::to_string(n) + " points)");
    region[p] = 0;
  }
  return std::move(ObservationsOfRegions(d, region, 1)[0]);
}

std::vector<RegionObservations> ObservationsOfRegions(const Dataset& d, const std::vector<uint32_t>& region,
                                                      uint32_t num_regions, size_t max_per_region,
                                                      std::vector<uint64_t>* totals) {
  CheckDataset(d);
  const uint32_t n = static_cast<uint32_t>(d.points_size() / 3);
  if (region.size() != n) throw std::invalid_argument("one region per point expected (" + std::to_string(n) + " points)");
  // An adjacent mesh edge per point (eq. 6.7); the first triangle using it.
  std::vector<int64_t> neighbour(n, -1);
  for (int t = 0; t + 2 < d.triangles_size(); t += 3) {
    for (int k = 0; k < 3; ++k) {
      const uint32_t a = d.triangles(t + k), b = d.triangles(t + (k + 1) % 3);
      if (neighbour[a] < 0) neighbour[a] = b;
    }
  }
  std::vector<LocalFrame> frames(n);
  std::vector<char> framed(n, 0);
  for (uint32_t i = 0; i < n; ++i) {
    if (region[i] >= num_regions) continue;
    const V3 normal = NormalOf(d, i);
    V3 edge = neighbour[i] >= 0 ? PointOf(d, static_cast<uint32_t>(neighbour[i])) - PointOf(d, i) : V3{1, 0, 0};
    // The model is isotropic: without a mesh edge any tangent serves.
    if (!MakeLocalFrame(normal, edge, &frames[i]) && !MakeLocalFrame(normal, {0, 1, 0}, &frames[i])) continue;
    framed[i] = 1;
  }
  // With a cap, a first pass counts each region's observations; the second
  // keeps observation k of a region of `total` when floor((k + 1) cap /
  // total) passes an integer: `cap` of them, evenly spread.
  std::vector<uint64_t> total(num_regions, 0), seen(num_regions, 0);
  auto visit = [&](bool count) {
    std::vector<RegionObservations> out(count ? 0 : num_regions);
    for (const CameraView& view : d.views()) {
      const V3 eye = FromVec3(view.camera_position());
      for (int j = 0; j < view.point_index_size(); ++j) {
        const uint32_t i = view.point_index(j);
        if (!framed[i]) continue;
        const V3 p = PointOf(d, i);
        const uint32_t r = region[i];
        const V3 v = count ? V3{} : ToLocal(frames[i], Normalized(eye - p));  // once per mapping, not per light
        for (int l = 0; l < view.light_positions_size(); ++l) {
          const V3 to_light = FromVec3(view.light_positions(l)) - p;
          const double d2 = Dot(to_light, to_light);
          if (!(d2 > 0)) continue;
          if (count) {
            ++total[r];
            continue;
          }
          if (max_per_region > 0 && total[r] > max_per_region) {
            const uint64_t k = seen[r]++;
            if ((k + 1) * max_per_region / total[r] == k * max_per_region / total[r]) continue;
          }
          const V3 u = ToLocal(frames[i], Normalized(to_light));
          const float* rgb = view.color_observations(l).rgb().data() + 3 * j;
          AddObservation(u, v, {rgb[0], rgb[1], rgb[2]}, view.light_intensities(l) / d2, &out[r]);
        }
      }
    }
    return out;
  };
  if (max_per_region > 0 || totals) visit(true);
  if (totals) *totals = total;
  return visit(false);
}

PlyCloud CloudOfDataset(const Dataset& d) {
  CheckDataset(d);
  const size_t n = d.points_size() / 3;
  std::vector<double> sum(3 * n, 0.0);
  std::vector<int> count(n, 0);
  for (const CameraView& view : d.views()) {
    for (const ColorObservations& c : view.color_observations()) {
      for (int j = 0; j < view.point_index_size(); ++j) {
        const uint32_t i = view.point_index(j);
        for (int k = 0; k < 3; ++k) sum[3 * i + k] += c.rgb(3 * j + k);
        ++count[i];
      }
    }
  }
  PlyCloud cloud;
  cloud.vertices.resize(n);
  for (size_t i = 0; i < n; ++i) {
    PlyVertex& v = cloud.vertices[i];
    v.x = d.points(3 * i);
    v.y = d.points(3 * i + 1);
    v.z = d.points(3 * i + 2);
    v.nx = d.normals(3 * i);
    v.ny = d.normals(3 * i + 1);
    v.nz = d.normals(3 * i + 2);
    auto byte = [&](int k) {
      if (count[i] == 0) return static_cast<uint8_t>(128);  // never seen: grey
      // Display encoding (sRGB-like gamma) of the mean linear colour.
      const double lin = std::clamp(sum[3 * i + k] / count[i], 0.0, 1.0);
      return static_cast<uint8_t>(std::lround(255 * std::pow(lin, 1 / 2.2)));
    };
    v.red = byte(0);
    v.green = byte(1);
    v.blue = byte(2);
  }
  for (int t = 0; t + 2 < d.triangles_size(); t += 3) {
    cloud.faces.push_back({d.triangles(t), d.triangles(t + 1), d.triangles(t + 2)});
  }
  return cloud;
}

}  // namespace matscan::geometry
