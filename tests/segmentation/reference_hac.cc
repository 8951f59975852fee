#include "tests/segmentation/reference_hac.h"

#include <cmath>

namespace matscan::segmentation::reference {

std::vector<uint32_t> Hac(const HacInput& in, const HacOptions& o) {
  const int n = in.num_regions, d = in.dims;
  auto strip = [&](int r) { return &in.strips[size_t(r) * d]; };
  std::vector<std::vector<int>> clusters;
  for (int r = 0; r < n; ++r) clusters.push_back({r});
  auto centroid = [&](const std::vector<int>& c) {
    std::vector<double> v(d, 0.0);
    double s = 0;
    for (int r : c) {
      for (int k = 0; k < d; ++k) v[k] += in.sizes[r] * strip(r)[k];
      s += in.sizes[r];
    }
    for (double& x : v) x /= s;
    return v;
  };
  auto linkage = [&](const std::vector<int>& a, const std::vector<int>& b) {
    if (o.linkage == Linkage::kCentroid) {
      const std::vector<double> x = centroid(a), y = centroid(b);
      return StripDistanceOf(x.data(), y.data(), d, in.channels, o.distance);
    }
    double worst = 0, sum = 0, weight = 0;
    for (int p : a) {
      for (int q : b) {
        const double v = StripDistanceOf(strip(p), strip(q), d, in.channels, o.distance);
        worst = std::max(worst, v);
        sum += in.sizes[p] * in.sizes[q] * v;
        weight += in.sizes[p] * in.sizes[q];
      }
    }
    return o.linkage == Linkage::kComplete ? worst : sum / weight;
  };
  const double t_d = DistanceThreshold(o.threshold, in.channels, o.distance);
  while (clusters.size() > 1) {
    double best = HUGE_VAL;
    size_t bi = 0, bj = 0;
    for (size_t i = 0; i < clusters.size(); ++i) {
      for (size_t j = i + 1; j < clusters.size(); ++j) {
        const double v = linkage(clusters[i], clusters[j]);
        if (v < best) best = v, bi = i, bj = j;
      }
    }
    if (best > t_d) break;
    clusters[bi].insert(clusters[bi].end(), clusters[bj].begin(), clusters[bj].end());
    clusters.erase(clusters.begin() + bj);
  }
  std::vector<int> cluster_of(n);
  for (size_t c = 0; c < clusters.size(); ++c) {
    for (int r : clusters[c]) cluster_of[r] = static_cast<int>(c);
  }
  // Renumber by lowest region.
  std::vector<int> id(clusters.size(), -1);
  std::vector<uint32_t> out(n);
  uint32_t next = 0;
  for (int r = 0; r < n; ++r) {
    int& c = id[cluster_of[r]];
    if (c < 0) c = static_cast<int>(next++);
    out[r] = static_cast<uint32_t>(c);
  }
  return out;
}

}  // namespace matscan::segmentation::reference
