#include "rig_agent/sim/dataset_truth.h"

#include <algorithm>
#include <cmath>
#include <map>
#include <stdexcept>

#include "rig_agent/sim/render.h"
#include "rig_agent/sim/scene.h"

namespace matscan {

std::vector<std::string> MaterialTruthOfPoints(const Dataset& d, const std::string& scene_path) {
  const uint32_t w = d.calibration().camera().width(), h = d.calibration().camera().height();
  Scene scene;
  try {
    scene = LoadScene(scene_path, w, h);
  } catch (const std::exception& e) {
    throw std::runtime_error(scene_path + ": " + e.what());
  }
  Renderer renderer(scene);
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
      const uint16_t m = frame.truth.material_id[static_cast<size_t>(y) * w + x];
      if (m && view.point_index(j) < n) ++votes[view.point_index(j)][m];
    }
  }
  std::vector<std::string> truth(n);
  for (size_t i = 0; i < n; ++i) {
    if (votes[i].empty()) continue;
    const auto best = std::max_element(votes[i].begin(), votes[i].end(),
                                       [](const auto& a, const auto& b) { return a.second < b.second; });
    truth[i] = scene.materials(best->first - 1).name();
  }
  return truth;
}

}  // namespace matscan
