#include "worker/geometry/fusion.h"

#include <cmath>
#include <map>
#include <stdexcept>
#include <unordered_map>

namespace matscan::geometry {
namespace {

struct Key {
  int64_t x, y, z;
  bool operator==(const Key& o) const { return x == o.x && y == o.y && z == o.z; }
};
struct KeyHash {
  size_t operator()(const Key& k) const {
    return static_cast<size_t>(k.x * 73856093LL ^ k.y * 19349663LL ^ k.z * 83492791LL);
  }
};

}  // namespace

std::string FusionOptions::Check() const {
  if (!(voxel_size > 0)) return "voxel_size must be > 0";
  return "";
}

FusedCloud FusePoints(const std::vector<std::vector<Eigen::Vector3d>>& views,
                      const FusionOptions& options) {
  if (std::string e = options.Check(); !e.empty()) throw std::invalid_argument("fusion options: " + e);
  struct Cell {
    Eigen::Vector3d sum = Eigen::Vector3d::Zero();
    int n = 0;
    std::map<int, int> per_view;
    size_t order = 0;
  };
  std::unordered_map<Key, Cell, KeyHash> cells;
  const double inv = 1.0 / options.voxel_size;
  size_t order = 0;
  for (size_t v = 0; v < views.size(); ++v) {
    for (const Eigen::Vector3d& p : views[v]) {
      if (!p.allFinite()) continue;
      const Key k{static_cast<int64_t>(std::floor(p.x() * inv)), static_cast<int64_t>(std::floor(p.y() * inv)),
                  static_cast<int64_t>(std::floor(p.z() * inv))};
      auto [it, inserted] = cells.try_emplace(k);
      if (inserted) it->second.order = order++;
      it->second.sum += p;
      ++it->second.n;
      ++it->second.per_view[static_cast<int>(v)];
    }
  }
  // Deterministic output order: first appearance.
  std::vector<const Cell*> ordered(cells.size());
  for (const auto& [k, c] : cells) ordered[c.order] = &c;
  FusedCloud out;
  out.points.reserve(ordered.size());
  for (const Cell* c : ordered) {
    out.points.push_back(c->sum / c->n);
    int best_view = 0, best = -1;
    for (const auto& [v, n] : c->per_view) {
      if (n > best) {
        best = n;
        best_view = v;
      }
    }
    out.view.push_back(best_view);
    out.support.push_back(c->n);
  }
  return out;
}

}  // namespace matscan::geometry
