#include "rig_agent/sim/dataset_truth.h"

#include <algorithm>
#include <cmath>
#include <map>
#include <stdexcept>

#include "rig_agent/sim/render.h"
#include "rig_agent/sim/scene.h"

namespace matscan {

namespace {

std::vector<std::string> TruthOfPoints(const Dataset& d, const std::string& scene_path, bool parts) {
  const uint32_t w = d.calibration().camera().width(), h = d.calibration().camera().height();
  Scene scene;
  try {
    scene = LoadScene(scene_path, w, h);
  } catch (const std::exception& e) {
    throw std::runtime_error(scene_path + ": " + e.what());
  }
  Renderer renderer(scene);
  const std::vector<std::string> part_names = renderer.PartNames();
  const size_t n = static_cast<size_t>(d.points_size() / 3);
  std::vector<std::map<uint16_t, int>> votes(n);
  for (const CameraView& view : d.views()) {
    RigView rv;
    rv.table_angle_deg = view.turntable_angle_deg();
    rv.noise_free = true;
    const Frame frame = renderer.Render(rv, true);
    for (int j = 0; j < view.point_index_size(); ++j) {
      const long x = std::lround(view.pixel(2 * j)), y = std::lround(view.pixel(2 * j + 1));
      if (x < 0 || y < 0 || x >= static_cast<long>(w) || y >= static_cast<long>(h)) continue;
      const size_t k = static_cast<size_t>(y) * w + x;
      const uint16_t m = parts ? frame.truth.part_id[k] : frame.truth.material_id[k];
      if (m && view.point_index(j) < n) ++votes[view.point_index(j)][m];
    }
  }
  std::vector<std::string> truth(n);
  for (size_t i = 0; i < n; ++i) {
    if (votes[i].empty()) continue;
    const auto best = std::max_element(votes[i].begin(), votes[i].end(),
                                       [](const auto& a, const auto& b) { return a.second < b.second; });
    truth[i] = parts ? part_names[best->first - 1] : scene.materials(best->first - 1).name();
  }
  return truth;
}

}  // namespace

std::vector<std::string> MaterialTruthOfPoints(const Dataset& d, const std::string& scene_path) {
  return TruthOfPoints(d, scene_path, false);
}

std::vector<std::string> PartTruthOfPoints(const Dataset& d, const std::string& scene_path) {
  return TruthOfPoints(d, scene_path, true);
}

}  // namespace matscan
