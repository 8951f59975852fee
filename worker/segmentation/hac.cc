#include "worker/segmentation/hac.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <numeric>
#include <stdexcept>

#include "worker/segmentation/felzenszwalb_core.h"  // LargeVector: huge pages

namespace matscan::segmentation {
namespace {

// Sum of squared differences with eight independent partial sums, combined
// in a fixed order: the compiler vectorises it (with AVX2 where the CPU has
// it, the lanes doing the same operations) and the result does not depend
// on the instruction set.
__attribute__((target_clones("avx2", "default"))) double SquaredDistance(const double* x, const double* y,
                                                                          int d) {
  double acc[8] = {0, 0, 0, 0, 0, 0, 0, 0};
  int k = 0;
  for (; k + 8 <= d; k += 8) {
    for (int l = 0; l < 8; ++l) {
      const double t = x[k + l] - y[k + l];
      acc[l] += t * t;
    }
  }
  for (int l = 0; k < d; ++k, ++l) {
    const double t = x[k] - y[k];
    acc[l] += t * t;
  }
  return ((acc[0] + acc[1]) + (acc[2] + acc[3])) + ((acc[4] + acc[5]) + (acc[6] + acc[7]));
}

__attribute__((target_clones("avx2", "default"))) double Dot(const double* x, const double* y, int d) {
  double acc[8] = {0, 0, 0, 0, 0, 0, 0, 0};
  int k = 0;
  for (; k + 8 <= d; k += 8) {
    for (int l = 0; l < 8; ++l) acc[l] += x[k + l] * y[k + l];
  }
  for (int l = 0; k < d; ++k, ++l) acc[l] += x[k] * y[k];
  return ((acc[0] + acc[1]) + (acc[2] + acc[3])) + ((acc[4] + acc[5]) + (acc[6] + acc[7]));
}

// The condensed upper triangle of an n x n symmetric matrix.
class Condensed {
 public:
  explicit Condensed(size_t n) : n_(n), v_(n * (n - 1) / 2) {}
  double get(size_t i, size_t j) const { return v_[Index(i, j)]; }
  void set(size_t i, size_t j, double x) { v_[Index(i, j)] = x; }
  void SetUpper(size_t i, size_t j, double x) { set(i, j, x); }
  void Symmetrize() {}

 private:
  size_t Index(size_t i, size_t j) const {  // i != j
    if (i > j) std::swap(i, j);
    return i * (2 * n_ - i - 1) / 2 + (j - i - 1);
  }

 private:
  size_t n_;
  internal::LargeVector<double> v_;
};

// The full n x n matrix, both halves kept equal: twice the memory of
// Condensed, but the rows a merge reads are contiguous and only the column
// it writes is strided. Used while it fits the memory budget.
class Square {
 public:
  explicit Square(size_t n) : n_(n), v_(n * n) {}
  double get(size_t i, size_t j) const { return v_[i * n_ + j]; }
  void set(size_t i, size_t j, double x) { v_[i * n_ + j] = x, v_[j * n_ + i] = x; }
  // Filling: the upper triangle, then the lower one from it in tiles (not
  // one strided write per entry).
  void SetUpper(size_t i, size_t j, double x) { v_[i * n_ + j] = x; }
  void Symmetrize() {
    constexpr size_t kTile = 64;
    for (size_t i0 = 0; i0 < n_; i0 += kTile) {
      for (size_t j0 = i0; j0 < n_; j0 += kTile) {
        for (size_t i = i0; i < std::min(n_, i0 + kTile); ++i) {
          for (size_t j = std::max(j0, i + 1); j < std::min(n_, j0 + kTile); ++j) v_[j * n_ + i] = v_[i * n_ + j];
        }
      }
    }
  }
  const double* row(size_t i) const { return &v_[i * n_]; }

 private:
  size_t n_;
  // Huge pages: a merge writes one column, a page per entry with 4 KB pages.
  internal::LargeVector<double> v_;
};

// A binary min-heap of indices keyed by key[i], ties to the lower index,
// with positions so keys can change in place.
class IndexedHeap {
 public:
  explicit IndexedHeap(const std::vector<double>& key) : key_(key), pos_(key.size(), kAbsent) {}
  bool empty() const { return heap_.empty(); }
  void Clear() {
    for (uint32_t i : heap_) pos_[i] = kAbsent;
    heap_.clear();
  }
  uint32_t top() const { return heap_[0]; }
  void Push(uint32_t i) {
    pos_[i] = heap_.size();
    heap_.push_back(i);
    Up(pos_[i]);
  }
  void Remove(uint32_t i) {
    const size_t p = pos_[i];
    if (p == kAbsent) return;
    Swap(p, heap_.size() - 1);
    heap_.pop_back();
    pos_[i] = kAbsent;
    if (p < heap_.size()) {
      Up(p);
      Down(p);
    }
  }
  // Call after key[i] changed.
  void Update(uint32_t i) {
    if (pos_[i] == kAbsent) return Push(i);
    Up(pos_[i]);
    Down(pos_[i]);
  }

 private:
  static constexpr size_t kAbsent = ~size_t{0};
  bool Less(uint32_t a, uint32_t b) const { return key_[a] < key_[b] || (key_[a] == key_[b] && a < b); }
  void Swap(size_t a, size_t b) {
    std::swap(heap_[a], heap_[b]);
    pos_[heap_[a]] = a;
    pos_[heap_[b]] = b;
  }
  void Up(size_t p) {
    while (p > 0 && Less(heap_[p], heap_[(p - 1) / 2])) {
      Swap(p, (p - 1) / 2);
      p = (p - 1) / 2;
    }
  }
  void Down(size_t p) {
    for (;;) {
      size_t best = p;
      const size_t l = 2 * p + 1, r = l + 1;
      if (l < heap_.size() && Less(heap_[l], heap_[best])) best = l;
      if (r < heap_.size() && Less(heap_[r], heap_[best])) best = r;
      if (best == p) return;
      Swap(p, best);
      p = best;
    }
  }
  const std::vector<double>& key_;
  std::vector<uint32_t> heap_;
  std::vector<size_t> pos_;
};

double CosineFromGram(double g_xy, double g_xx, double g_yy) {
  if (!(g_xx > 0) || !(g_yy > 0)) return 1.0;
  return 1.0 - g_xy / (std::sqrt(g_xx) * std::sqrt(g_yy));
}

// Muellner's generic algorithm on matrix `m` (Square or Condensed); records
// merges in `result` and joins merged regions in `parent`.
template <class Matrix>
void RunGeneric(const HacInput& in, const HacOptions& options, Matrix& m, HacResult* out,
                std::vector<uint32_t>& parent) {
  HacResult& result = *out;
  const int n = in.num_regions, d = in.dims;
  auto find = [&](uint32_t x) {
    while (parent[x] != x) x = parent[x] = parent[parent[x]];
    return x;
  };
  const int channels = in.channels;
  const double images = d / channels;
  const StripDistance kind = options.distance;
  const Linkage linkage = options.linkage;
  const double t_d = DistanceThreshold(options.threshold, channels, kind);
  // Centroid + cosine works on the Gram matrix of the cluster strips (the
  // strips merge linearly, eq. 5.1, so the Gram matrix updates linearly);
  // everything else on distances.
  const bool gram = linkage == Linkage::kCentroid && kind == StripDistance::kCosine;
  std::vector<double> norm2(n);  // gram: |strip|^2 of every cluster
  // Complete and average linkage are weighted means or maxima of region
  // distances, so two clusters can only come within t_d if some region pair
  // across them is: clusters never span two components of the graph of
  // region pairs within t_d. Each component is clustered on its own, and a
  // merge then costs the component's size, not n. (Centroid distances can
  // drop below every region pair's: one component.)
  const bool split = linkage != Linkage::kCentroid;
  std::vector<uint32_t> group(n);
  std::iota(group.begin(), group.end(), 0u);
  auto group_of = [&](uint32_t x) {
    while (group[x] != x) x = group[x] = group[group[x]];
    return x;
  };
  {
    // Unit strips for cosine (a zero strip stays zero: similarity 0).
    std::vector<double> unit;
    const double* rows = in.strips.data();
    if (kind == StripDistance::kCosine) {
      unit = in.strips;
      for (int i = 0; i < n; ++i) {
        const double nn = Dot(&in.strips[size_t(i) * d], &in.strips[size_t(i) * d], d);
        norm2[i] = nn;
        const double inv = nn > 0 ? 1.0 / std::sqrt(nn) : 0.0;
        for (int k = 0; k < d; ++k) unit[size_t(i) * d + k] *= inv;
      }
      if (!gram) rows = unit.data();
    }
    // Tiles of 64 x 64 pairs: both tiles' strips stay in L2 and every
    // matrix row is written in runs of 64.
    constexpr int kTile = 64;
    for (int i0 = 0; i0 < n; i0 += kTile) {
      const int i1 = std::min(n, i0 + kTile);
      for (int j0 = i0; j0 < n; j0 += kTile) {
        const int j1 = std::min(n, j0 + kTile);
        for (int i = i0; i < i1; ++i) {
          const double* x = rows + size_t(i) * d;
          for (int j = std::max(j0, i + 1); j < j1; ++j) {
            const double* y = rows + size_t(j) * d;
            double v;
            if (gram) v = Dot(x, y, d);
            else if (kind == StripDistance::kSsd) v = SquaredDistance(x, y, d) / images;
            else v = 1.0 - Dot(x, y, d);
            m.SetUpper(i, j, v);
            if (split && v <= t_d) {
              const uint32_t a = group_of(i), b = group_of(j);
              if (a != b) group[std::max(a, b)] = std::min(a, b);
            }
          }
        }
      }
    }
    m.Symmetrize();
  }
  auto dist = [&](uint32_t i, uint32_t j) {
    const double v = m.get(i, j);
    return gram ? CosineFromGram(v, norm2[i], norm2[j]) : v;
  };

  std::vector<double> size(in.sizes);
  std::vector<uint32_t> regions(n, 1);
  std::vector<uint32_t> label(n);  // scipy-style cluster id of each slot
  std::iota(label.begin(), label.end(), 0u);
  std::vector<uint8_t> active(n, 1);
  std::vector<uint32_t> nn(n, 0);
  std::vector<double> mind(n, HUGE_VAL);
  IndexedHeap heap(mind);

  // The components, each its slots in ascending order.
  std::vector<std::vector<uint32_t>> groups;
  {
    std::vector<int32_t> index(n, -1);
    for (int x = 0; x < n; ++x) {
      const uint32_t g = split ? group_of(x) : 0;
      if (index[g] < 0) {
        index[g] = static_cast<int32_t>(groups.size());
        groups.emplace_back();
      }
      groups[index[g]].push_back(x);
    }
  }
  std::vector<uint32_t> position(n, 0);  // of a slot in its group

  for (const std::vector<uint32_t>& members : groups) {
    if (members.size() < 2) continue;
    for (size_t p = 0; p < members.size(); ++p) position[members[p]] = static_cast<uint32_t>(p);
    heap.Clear();
    // Nearest active neighbour of i among the slots after it.
    auto recompute = [&](uint32_t i) {
      double best = HUGE_VAL;
      uint32_t arg = i;
      for (size_t p = position[i] + 1; p < members.size(); ++p) {
        const uint32_t j = members[p];
        if (!active[j]) continue;
        const double v = dist(i, j);
        if (v < best) best = v, arg = j;
      }
      nn[i] = arg;
      mind[i] = best;
      if (arg == i) heap.Remove(i);
      else heap.Update(i);
    };
    for (size_t p = 0; p + 1 < members.size(); ++p) recompute(members[p]);

    while (!heap.empty()) {
      const uint32_t i = heap.top();
      // mind[] is a lower bound of every slot's nearest distance: once the
      // smallest exceeds the threshold, no pair merges any more.
      if (mind[i] > t_d) break;
      const uint32_t j = nn[i];
      if (!active[j] || dist(i, j) != mind[i]) {
        recompute(i);  // stale: the neighbour merged or moved away
        continue;
      }
      const double dij = mind[i];
      result.merges.push_back({label[i], label[j], dij, SimilarityOf(dij, channels, kind), regions[i] + regions[j]});
      parent[find(i)] = find(j);
      // The merged cluster takes slot j; slot i leaves.
      active[i] = 0;
      heap.Remove(i);
      const double si = size[i], sj = size[j], s = si + sj;
      if (gram) norm2[j] = (si * si * norm2[i] + 2 * si * sj * m.get(i, j) + sj * sj * norm2[j]) / (s * s);
      for (const uint32_t k : members) {
        if (!active[k] || k == j) continue;
        const double dik = m.get(i, k), djk = m.get(j, k);
        double v;
        switch (linkage) {
          case Linkage::kComplete: v = std::max(dik, djk); break;
          case Linkage::kAverage: v = (si * dik + sj * djk) / s; break;
          default:
            // Centroid: on the Gram matrix the merged strip (si xi + sj xj) / s
            // is linear; on squared distances Lance-Williams' centroid formula.
            v = gram ? (si * dik + sj * djk) / s : (si * dik + sj * djk) / s - si * sj * dij / (s * s);
            break;
        }
        m.set(j, k, v);
        // Slots before j whose nearest distance dropped below their bound
        // take the new cluster; the others keep a valid lower bound (their
        // old neighbour's distance), checked lazily when they reach the top.
        if (k < j) {
          const double dk = gram ? CosineFromGram(v, norm2[k], norm2[j]) : v;
          if (dk < mind[k] || (dk == mind[k] && j < nn[k])) {
            mind[k] = dk;
            nn[k] = j;
            heap.Update(k);
          }
        }
      }
      size[j] = s;
      regions[j] += regions[i];
      label[j] = static_cast<uint32_t>(n + result.merges.size() - 1);
      recompute(j);
    }
  }

  // Components were clustered one after the other; list the merges closest
  // first, as one run over all of them would (merge distances of complete
  // and average linkage never decrease, so children still precede parents;
  // the stable sort keeps equal distances in creation order), renumbering
  // the cluster ids.
  if (groups.size() > 1 && result.merges.size() > 1) {
    std::vector<uint32_t> order(result.merges.size());
    std::iota(order.begin(), order.end(), 0u);
    std::stable_sort(order.begin(), order.end(), [&](uint32_t a, uint32_t b) {
      return result.merges[a].distance < result.merges[b].distance;
    });
    std::vector<uint32_t> renamed(order.size());
    for (size_t q = 0; q < order.size(); ++q) renamed[order[q]] = static_cast<uint32_t>(q);
    std::vector<HacMerge> sorted(order.size());
    auto id = [&](uint32_t c) { return c < static_cast<uint32_t>(n) ? c : n + renamed[c - n]; };
    for (size_t q = 0; q < order.size(); ++q) {
      sorted[q] = result.merges[order[q]];
      sorted[q].a = id(sorted[q].a);
      sorted[q].b = id(sorted[q].b);
    }
    result.merges = std::move(sorted);
  }
}

}  // namespace

const char* LinkageName(Linkage linkage) {
  switch (linkage) {
    case Linkage::kComplete: return "complete";
    case Linkage::kAverage: return "average";
    case Linkage::kCentroid: return "centroid";
  }
  return "?";
}

const char* StripDistanceName(StripDistance distance) {
  return distance == StripDistance::kSsd ? "ssd" : "cosine";
}

bool ParseLinkage(const std::string& name, Linkage* linkage) {
  if (name == "complete") *linkage = Linkage::kComplete;
  else if (name == "average") *linkage = Linkage::kAverage;
  else if (name == "centroid") *linkage = Linkage::kCentroid;
  else return false;
  return true;
}

bool ParseStripDistance(const std::string& name, StripDistance* distance) {
  if (name == "ssd") *distance = StripDistance::kSsd;
  else if (name == "cosine") *distance = StripDistance::kCosine;
  else return false;
  return true;
}

std::string HacOptions::Check() const {
  if (linkage != Linkage::kComplete && linkage != Linkage::kAverage && linkage != Linkage::kCentroid) {
    return "linkage must be complete, average or centroid";
  }
  if (distance != StripDistance::kSsd && distance != StripDistance::kCosine) {
    return "distance must be ssd or cosine";
  }
  if (!(threshold >= 0 && threshold <= 1)) return "threshold must be a similarity in [0, 1]";
  if (max_matrix_bytes == 0) return "max_matrix_bytes must be > 0";
  return "";
}

double StripDistanceOf(const double* x, const double* y, int dims, int channels, StripDistance distance) {
  if (distance == StripDistance::kSsd) return SquaredDistance(x, y, dims) / (dims / channels);
  return CosineFromGram(Dot(x, y, dims), Dot(x, x, dims), Dot(y, y, dims));
}

double SimilarityOf(double distance, int channels, StripDistance kind) {
  return kind == StripDistance::kSsd ? 1.0 - distance / channels : 1.0 - distance;
}

double DistanceThreshold(double threshold, int channels, StripDistance kind) {
  return kind == StripDistance::kSsd ? (1.0 - threshold) * channels : 1.0 - threshold;
}

HacResult ClusterRegions(const HacInput& in, const HacOptions& options) {
  if (std::string e = options.Check(); !e.empty()) throw std::invalid_argument("HAC options: " + e);
  const auto t0 = std::chrono::steady_clock::now();
  HacResult result;
  auto refuse = [&](HacStatus status, std::string message) {
    result.status = status;
    result.message = std::move(message);
    return result;
  };
  const int n = in.num_regions, d = in.dims;
  if (n < 0) return refuse(HacStatus::kBadInput, "num_regions < 0");
  if (n > 0 && (d <= 0 || in.channels <= 0 || d % in.channels != 0)) {
    return refuse(HacStatus::kBadInput, "dims (" + std::to_string(d) + ") must be a positive multiple of channels (" +
                                            std::to_string(in.channels) + ")");
  }
  if (in.strips.size() != size_t(n) * d) return refuse(HacStatus::kBadInput, "strips must hold num_regions x dims values");
  if (in.sizes.size() != size_t(n)) return refuse(HacStatus::kBadInput, "sizes must hold num_regions values");
  for (double v : in.strips) {
    if (!std::isfinite(v)) return refuse(HacStatus::kBadInput, "a strip value is not finite");
  }
  for (double s : in.sizes) {
    if (!(s > 0) || !std::isfinite(s)) return refuse(HacStatus::kBadInput, "a region size is not > 0");
  }
  const uint64_t bytes = uint64_t(n) * (n > 0 ? n - 1 : 0) / 2 * sizeof(double);
  if (bytes > options.max_matrix_bytes) {
    return refuse(HacStatus::kTooLarge, std::to_string(n) + " regions need a " + std::to_string(bytes >> 20) +
                                            " MiB distance matrix, above max_matrix_bytes (" +
                                            std::to_string(options.max_matrix_bytes >> 20) + " MiB)");
  }

  // Union-find over regions for the final clusters.
  std::vector<uint32_t> parent(n);
  std::iota(parent.begin(), parent.end(), 0u);
  auto find = [&](uint32_t x) {
    while (parent[x] != x) x = parent[x] = parent[parent[x]];
    return x;
  };
  auto finish = [&]() {
    result.cluster_of_region.assign(n, 0);
    std::vector<uint32_t> id(n, ~0u);
    for (int r = 0; r < n; ++r) {
      uint32_t& c = id[find(r)];
      if (c == ~0u) c = result.num_clusters++;
      result.cluster_of_region[r] = c;
    }
    result.status = HacStatus::kOk;
    result.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    return result;
  };
  if (n < 2) return finish();

  // The square matrix while it fits the budget (faster merges), else the
  // condensed triangle.
  const uint64_t square_bytes = uint64_t(n) * n * sizeof(double);
  if (square_bytes <= options.max_matrix_bytes && square_bytes <= (uint64_t{2} << 30)) {
    Square m(n);
    RunGeneric(in, options, m, &result, parent);
  } else {
    Condensed m(n);
    RunGeneric(in, options, m, &result, parent);
  }
  return finish();
}

}  // namespace matscan::segmentation
