#pragma once
// Regions of a rendered capture picked by the renderer's truth: every point of
// a Dataset whose mapped pixels show one material in every view that sees it,
// and whose mesh neighbours are of the same material (well inside its part),
// grouped by material. What classification is measured on (issue 15): the
// segmentation is perfect, so every error is the classifier's. Shared by the
// classification test and benchmark. Needs what scan_fixture.h needs.

#include <map>
#include <set>
#include <string>
#include <vector>

#include "tests/rig_agent/scan_fixture.h"

namespace matscan::testing {

struct TruthRegion {
  std::string material;
  bool fixture = false;  // the rig's own (the turntable's felt), not the object's
  std::vector<uint32_t> points;
};

// At most `max_points` points per material, evenly spread over its points.
inline std::vector<TruthRegion> TruthRegions(const Dataset& d, const std::string& scene_path, int width, int height,
                                             size_t max_points) {
  const Scene resolved = LoadScene(scene_path, static_cast<uint32_t>(width), static_cast<uint32_t>(height));
  std::set<std::string> object_materials, fixture_materials;
  for (const SceneObject& o : resolved.objects()) {
    for (const Part& p : o.parts()) {
      (o.fixture() ? fixture_materials : object_materials).insert(p.material());
      for (const ClipPlane& c : p.clip()) {
        if (!c.material().empty()) (o.fixture() ? fixture_materials : object_materials).insert(c.material());
      }
    }
  }
  const size_t n = static_cast<size_t>(d.points_size() / 3);
  constexpr int kNone = -1, kMixed = -2;
  std::vector<int> material(n, kNone);
  Evaluate(d, scene_path, width, height,
           [&](size_t, const GroundTruthMaps& truth, size_t pixel, uint32_t point, double) {
             const int m = static_cast<int>(truth.material_id[pixel]) - 1;
             if (m < 0) {
               material[point] = kMixed;
             } else if (material[point] == kNone) {
               material[point] = m;
             } else if (material[point] != m) {
               material[point] = kMixed;
             }
           });
  // Well inside: every mesh neighbour agrees.
  std::vector<char> inside(n, 1);
  for (int t = 0; t + 2 < d.triangles_size(); t += 3) {
    const uint32_t v[3] = {d.triangles(t), d.triangles(t + 1), d.triangles(t + 2)};
    for (int a = 0; a < 3; ++a) {
      for (int b = 0; b < 3; ++b) {
        if (material[v[a]] != material[v[b]]) inside[v[a]] = 0;
      }
    }
  }
  std::map<int, std::vector<uint32_t>> by_material;
  for (uint32_t i = 0; i < n; ++i) {
    if (material[i] >= 0 && inside[i]) by_material[material[i]].push_back(i);
  }
  std::vector<TruthRegion> out;
  for (auto& [m, points] : by_material) {
    TruthRegion r;
    r.material = resolved.materials(m).name();
    r.fixture = !object_materials.count(r.material);
    const size_t stride = points.size() > max_points ? (points.size() + max_points - 1) / max_points : 1;
    for (size_t k = 0; k < points.size(); k += stride) r.points.push_back(points[k]);
    out.push_back(std::move(r));
  }
  return out;
}

}  // namespace matscan::testing
