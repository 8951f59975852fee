#include "worker/analysis/evaluation.h"

#include <algorithm>
#include <stdexcept>

#include "worker/analysis/map_output.h"

namespace matscan::analysis {

MapEvaluation EvaluateMap(const MaterialMap& map, const std::vector<std::string>& truth, double over_merge_share) {
  if (truth.size() != static_cast<size_t>(map.point_region_size())) {
    throw std::invalid_argument("truth: one entry per point of the map expected");
  }
  std::map<uint32_t, std::string> name = MaterialNames(map);
  std::set<std::string> known;
  for (const auto& [id, n] : name) {
    if (id != 0) known.insert(n);
  }
  const std::vector<uint32_t> material = PointMaterials(map);
  MapEvaluation e;
  std::map<uint32_t, std::map<std::string, size_t>> region_truth;
  for (size_t i = 0; i < truth.size(); ++i) {
    if (truth[i].empty()) continue;
    const std::string answer = name.count(material[i]) ? name[material[i]] : "unknown";
    const bool inside = known.count(truth[i]) > 0;
    if (!inside) {
      e.outside_training.insert(truth[i]);
      if (answer != "unknown") e.outside_all_unknown = false;
    }
    ++e.points;
    if (answer == truth[i] || (!inside && answer == "unknown")) ++e.correct;
    ++e.confusion[truth[i]][answer];
    ++e.per_material[truth[i]].truth;
    ++e.per_material[answer].answered;
    ++region_truth[map.point_region(static_cast<int>(i))][truth[i]];
  }
  for (auto& [m, s] : e.per_material) {
    const size_t hit = e.confusion.count(m) && e.confusion[m].count(m) ? e.confusion[m][m] : 0;
    s.precision = s.answered ? static_cast<double>(hit) / s.answered : 0;
    s.recall = s.truth ? static_cast<double>(hit) / s.truth : 0;
  }
  for (const auto& [region, shares] : region_truth) {
    if (shares.size() < 2) continue;
    std::vector<std::pair<size_t, std::string>> order;
    size_t total = 0;
    for (const auto& [m, c] : shares) order.emplace_back(c, m), total += c;
    std::sort(order.rbegin(), order.rend());
    const double second = static_cast<double>(order[1].first) / total;
    if (second > over_merge_share) e.over_merged.push_back({region, total, order[0].second, order[1].second, second});
  }
  return e;
}

double AdjustedRandIndex(const std::vector<uint32_t>& labels, const std::vector<std::string>& truth) {
  if (labels.size() != truth.size()) throw std::invalid_argument("adjusted Rand index: labels and truth differ in length");
  std::map<std::pair<uint32_t, std::string>, double> cell;
  std::map<uint32_t, double> row;
  std::map<std::string, double> column;
  double n = 0;
  for (size_t i = 0; i < labels.size(); ++i) {
    if (truth[i].empty()) continue;
    ++cell[{labels[i], truth[i]}];
    ++row[labels[i]];
    ++column[truth[i]];
    ++n;
  }
  auto pairs = [](double x) { return x * (x - 1) / 2; };
  double index = 0, a = 0, b = 0;
  for (const auto& [k, c] : cell) index += pairs(c);
  for (const auto& [k, c] : row) a += pairs(c);
  for (const auto& [k, c] : column) b += pairs(c);
  const double expected = n > 1 ? a * b / pairs(n) : 0, max = (a + b) / 2;
  return max == expected ? 1.0 : (index - expected) / (max - expected);
}

}  // namespace matscan::analysis
