#include "worker/segmentation/hac.h"

#include <immintrin.h>
#include <sys/mman.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <memory>
#include <new>
#include <numeric>
#include <stdexcept>
#include <type_traits>

#include "worker/segmentation/union_find.h"

namespace matscan::segmentation {
namespace {

// Sum of squared differences with four independent partial sums of fused
// multiply-adds (std::fma: one rounding, whatever the CPU), combined in a
// fixed order. The file is built without FMA contraction, and the vector
// kernels below do the same operations lane by lane, so every distance has
// the same bits whichever code computes it. Compiled also for CPUs with FMA,
// where std::fma is one instruction.
__attribute__((target_clones("fma", "default"))) double SquaredDistance(const double* x, const double* y, int d) {
  double acc[4] = {0, 0, 0, 0};
  for (int k = 0; k < d; ++k) {
    const double t = x[k] - y[k];
    acc[k % 4] = std::fma(t, t, acc[k % 4]);
  }
  return (acc[0] + acc[1]) + (acc[2] + acc[3]);
}

__attribute__((target_clones("fma", "default"))) double Dot(const double* x, const double* y, int d) {
  double acc[4] = {0, 0, 0, 0};
  for (int k = 0; k < d; ++k) acc[k % 4] = std::fma(x[k], y[k], acc[k % 4]);
  return (acc[0] + acc[1]) + (acc[2] + acc[3]);
}

// Whether to run the AVX2 kernels (with FMA): where the CPU has both,
// unless a test asked for the portable code (SetHacPortableKernelsForTesting).
bool g_portable_kernels = false;
bool UseAvx2() {
  static const bool has_avx2 = __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma");
  return has_avx2 && !g_portable_kernels;
}

// What the matrix holds for a pair of strips x, y.
enum class PairValue {
  kSsd,         // SquaredDistance(x, y) / images: SSD/n
  kOneMinusDot  // 1 - Dot(x, y): the cosine distance of unit strips
  , kDot        // Dot(x, y): the Gram matrix (centroid + cosine)
};

// Strips in groups of four, interleaved value by value (value k of the
// group's strip p at 4 k + p), zero-padded to a whole group: one vector load
// gives value k of four strips, so a kernel computes four pairs at once with
// each pair's arithmetic in its own lane.
std::vector<double> Interleave(const double* rows, int count, int d) {
  std::vector<double> out(size_t((count + 3) / 4) * 4 * d, 0.0);
  for (int r = 0; r < count; ++r) {
    double* g = &out[size_t(r / 4) * 4 * d + r % 4];
    for (int k = 0; k < d; ++k) g[4 * k] = rows[size_t(r) * d + k];
  }
  return out;
}

// Step k of the pairs (x_r, y_p), r < kRows, p = 0..3, y4 a group from
// Interleave: lane p of acc[r] repeats step k of SquaredDistance(x_r, y_p)
// or Dot(x_r, y_p). Two strips x share each load of y4: with one, the loads
// (not the arithmetic) bounded the kernel.
template <PairValue kind, int kRows>
__attribute__((target("avx2,fma"), always_inline)) inline void Step(const double* const* x, const double* y4, int k,
                                                                   __m256d* acc) {
  const __m256d yv = _mm256_loadu_pd(y4 + 4 * size_t(k));
  for (int r = 0; r < kRows; ++r) {
    const __m256d xv = _mm256_broadcast_sd(x[r] + k);
    if constexpr (kind == PairValue::kSsd) {
      const __m256d t = _mm256_sub_pd(xv, yv);
      acc[r] = _mm256_fmadd_pd(t, t, acc[r]);
    } else {
      acc[r] = _mm256_fmadd_pd(xv, yv, acc[r]);
    }
  }
}

// The values of pairs (x[r], y_p) into out[r][p], r < kRows (1 or 2).
template <PairValue kind, int kRows>
__attribute__((target("avx2,fma"), always_inline)) inline void PairsAvx2(const double* const* x, const double* y4,
                                                                        int d, double images, double* const* out) {
  __m256d a0[kRows], a1[kRows], a2[kRows], a3[kRows];
  for (int r = 0; r < kRows; ++r) a0[r] = a1[r] = a2[r] = a3[r] = _mm256_setzero_pd();
  int k = 0;
  for (; k + 4 <= d; k += 4) {
    Step<kind, kRows>(x, y4, k, a0);
    Step<kind, kRows>(x, y4, k + 1, a1);
    Step<kind, kRows>(x, y4, k + 2, a2);
    Step<kind, kRows>(x, y4, k + 3, a3);
  }
  if (k < d) Step<kind, kRows>(x, y4, k, a0);
  if (k + 1 < d) Step<kind, kRows>(x, y4, k + 1, a1);
  if (k + 2 < d) Step<kind, kRows>(x, y4, k + 2, a2);
  for (int r = 0; r < kRows; ++r) {
    __m256d v = _mm256_add_pd(_mm256_add_pd(a0[r], a1[r]), _mm256_add_pd(a2[r], a3[r]));
    if constexpr (kind == PairValue::kSsd) v = _mm256_div_pd(v, _mm256_set1_pd(images));
    if constexpr (kind == PairValue::kOneMinusDot) v = _mm256_sub_pd(_mm256_set1_pd(1.0), v);
    _mm256_storeu_pd(out[r], v);
  }
}

template <PairValue kind, int kRows>
void PairsScalar(const double* const* x, const double* y4, int d, double images, double* const* out) {
  for (int r = 0; r < kRows; ++r) {
    for (int p = 0; p < 4; ++p) {
      double acc[4] = {0, 0, 0, 0};
      for (int k = 0; k < d; ++k) {
        const double y = y4[4 * size_t(k) + p];
        if constexpr (kind == PairValue::kSsd) {
          const double t = x[r][k] - y;
          acc[k % 4] = std::fma(t, t, acc[k % 4]);
        } else {
          acc[k % 4] = std::fma(x[r][k], y, acc[k % 4]);
        }
      }
      const double v = (acc[0] + acc[1]) + (acc[2] + acc[3]);
      out[r][p] = kind == PairValue::kSsd ? v / images : kind == PairValue::kOneMinusDot ? 1.0 - v : v;
    }
  }
}

// The pair loops call their sink once per four pairs: it must be inlined
// into them (the AVX2 loop included; a sink uses no AVX2 of its own).
#define MATSCAN_SINK __attribute__((always_inline))

constexpr int kPairTile = 64;

// Calls sink(i, j0, v) for every strip i of `rows` and every group of four
// strips j0..j0+3 with j0 + 3 > i, v[p] the value of pair (i, j0 + p). Lanes
// with j0 + p <= i or j0 + p >= count are to be ignored. Where target(i, j0)
// gives a pointer instead of nullptr, the kernel stores the four values
// there and the sink is not called (a matrix row: no round trip through
// v, which measurably stalled the pass on short strips). Rows go through
// the kernel two at a time, sharing its loads of the four strips. Tiles of
// 64 x 64 pairs keep both tiles' strips in L2; tile_done(i0, i1, j0, j1) follows
// each tile's pairs (i in [i0, i1), j in [j0, j1), j > i), while they are
// in cache. The loop is compiled once per instruction set, so that the
// kernel and the sink are inlined into it.
// Group g of rows i..i+ROWS-1: to their matrix rows or through v[r] to the
// sink (a macro, not a lambda: a lambda would not get the AVX2 target).
#define MATSCAN_PAIR_GROUP(KERNEL, ROWS, x, i, g)                                         \
  {                                                                                        \
    double* out[ROWS];                                                                     \
    for (int r = 0; r < ROWS; ++r) {                                                       \
      double* const t = target(i + r, g);                                                  \
      out[r] = t ? t : v[r];                                                               \
    }                                                                                      \
    KERNEL<kind, ROWS>(x, y4 + size_t(g) * d, d, images, out);                             \
    for (int r = 0; r < ROWS; ++r) {                                                       \
      if (out[r] == v[r]) sink(i + r, g, v[r]);                                            \
    }                                                                                      \
  }
#define MATSCAN_UPPER_PAIRS_LOOP(KERNEL)                                                   \
  constexpr int kTile = kPairTile;                                                         \
  alignas(32) double v[2][4];                                                              \
  for (int i0 = 0; i0 < count; i0 += kTile) {                                              \
    const int i1 = std::min(count, i0 + kTile);                                            \
    for (int j0 = i0; j0 < count; j0 += kTile) {                                           \
      const int j1 = std::min(count, j0 + kTile);                                          \
      int i = i0;                                                                          \
      for (; i + 1 < i1; i += 2) { /* rows i and i + 1 together */                         \
        const double* x[2] = {rows + size_t(i) * d, rows + size_t(i + 1) * d};             \
        const int g0 = std::max(j0, i + 1) / 4 * 4, g1 = std::max(j0, i + 2) / 4 * 4;      \
        if (g0 < g1 && g0 < j1) MATSCAN_PAIR_GROUP(KERNEL, 1, x, i, g0) /* row i only */   \
        for (int g = g1; g < j1; g += 4) MATSCAN_PAIR_GROUP(KERNEL, 2, x, i, g)            \
      }                                                                                    \
      for (; i < i1; ++i) {                                                                \
        const double* x[1] = {rows + size_t(i) * d};                                       \
        for (int g = std::max(j0, i + 1) / 4 * 4; g < j1; g += 4) {                        \
          MATSCAN_PAIR_GROUP(KERNEL, 1, x, i, g)                                           \
        }                                                                                  \
      }                                                                                    \
      tile_done(i0, i1, j0, j1);                                                           \
    }                                                                                      \
  }

template <PairValue kind, class Target, class Sink, class TileDone>
__attribute__((target("avx2,fma"))) void UpperPairsAvx2(const double* rows, const double* y4, int count, int d,
                                                     double images, Target& target, Sink& sink,
                                                     TileDone& tile_done) {
  MATSCAN_UPPER_PAIRS_LOOP(PairsAvx2)
}

template <PairValue kind, class Target, class Sink, class TileDone>
void UpperPairsScalar(const double* rows, const double* y4, int count, int d, double images, Target& target,
                      Sink& sink, TileDone& tile_done) {
  MATSCAN_UPPER_PAIRS_LOOP(PairsScalar)
}
#undef MATSCAN_UPPER_PAIRS_LOOP
#undef MATSCAN_PAIR_GROUP

template <PairValue kind, class Target, class Sink, class TileDone>
void ForUpperPairs(const double* rows, int count, int d, double images, Target&& target, Sink&& sink,
                   TileDone&& tile_done) {
  const std::vector<double> y4 = Interleave(rows, count, d);
  if (UseAvx2()) UpperPairsAvx2<kind>(rows, y4.data(), count, d, images, target, sink, tile_done);
  else UpperPairsScalar<kind>(rows, y4.data(), count, d, images, target, sink, tile_done);
}

// Uninitialised doubles; from 2 MB on, on 2 MB boundaries with transparent
// huge pages, faulted in by one madvise call (MADV_POPULATE_WRITE, Linux
// 5.14) rather than one fault per page (every matrix is written whole
// anyway). Both are advice only: without them the pages come as the kernel
// gives them. On this project's VMs (Firecracker guests) writing a fresh 4 KB
// page costs far more than the arithmetic of the pairs it holds: with 4 KB
// pages the stores into the matrix were 86% of the pair pass. Measured in
// fresh processes, one call each (2 shared cores, load 4-7): 3000 x 18
// average SSD 0.16-0.18 s on 4 KB pages, 0.045-0.08 s on huge pages
// populated; 10000 x 18 average SSD 1.83-1.87 s, 0.65 s (huge pages faulted
// one by one in the pass instead: 1.47-1.75 s). Earlier measurements on this
// VM had found fresh huge pages slower than 4 KB ones (0.9-1.5 ms/MB against
// 0.35 ms/MB, faulted one by one): populated at once they are not.
class MatrixBuffer {
 public:
  explicit MatrixBuffer(size_t count) {
    constexpr size_t kHuge = size_t{2} << 20;
    const size_t bytes = std::max<size_t>(count, 1) * sizeof(double);
    if (bytes < kHuge) {
      p_ = static_cast<double*>(std::malloc(bytes));
    } else {
      const size_t rounded = (bytes + kHuge - 1) / kHuge * kHuge;
      p_ = static_cast<double*>(std::aligned_alloc(kHuge, rounded));
#ifdef MADV_HUGEPAGE
      if (p_) madvise(p_, rounded, MADV_HUGEPAGE);  // advice only
#endif
#ifdef MADV_POPULATE_WRITE
      if (p_) madvise(p_, bytes, MADV_POPULATE_WRITE);  // advice only
#endif
    }
    if (!p_) throw std::bad_alloc();
  }
  ~MatrixBuffer() { std::free(p_); }
  MatrixBuffer(const MatrixBuffer&) = delete;
  MatrixBuffer& operator=(const MatrixBuffer&) = delete;
  double& operator[](size_t i) { return p_[i]; }
  const double& operator[](size_t i) const { return p_[i]; }

 private:
  double* p_ = nullptr;
};

// The condensed upper triangle of an n x n symmetric matrix.
class Condensed {
 public:
  explicit Condensed(size_t n) : n_(n), v_(n * (n - 1) / 2) {}
  double get(size_t i, size_t j) const { return v_[Index(i, j)]; }
  void set(size_t i, size_t j, double x) { v_[Index(i, j)] = x; }
  void SetUpper(size_t i, size_t j, double x) { v_[Index(i, j)] = x; }
  void MirrorTile(size_t, size_t, size_t, size_t) {}

 private:
  size_t Index(size_t i, size_t j) const {  // i != j
    if (i > j) std::swap(i, j);
    return i * (2 * n_ - i - 1) / 2 + (j - i - 1);
  }

  size_t n_;
  MatrixBuffer v_;
};

// The full n x n matrix, both halves kept equal: twice the memory of
// Condensed, but a row is contiguous and only the column a merge writes is
// strided. Used while it fits the memory budget.
class Square {
 public:
  explicit Square(size_t n) : n_(n), v_(n * n) {}
  double get(size_t i, size_t j) const { return v_[i * n_ + j]; }
  void set(size_t i, size_t j, double x) { v_[i * n_ + j] = x, v_[j * n_ + i] = x; }
  double* row(size_t i) { return &v_[i * n_]; }
  const double* row(size_t i) const { return &v_[i * n_]; }
  // Filling: the upper triangle, and the lower one from it a tile at a
  // time (MirrorTile: rows [i0, i1), columns [j0, j1), j0 >= i0), while
  // the tile is in cache, not one strided write per entry; +inf on the
  // diagonal, so that a row's minimum is over the other clusters.
  void SetUpper(size_t i, size_t j, double x) { v_[i * n_ + j] = x; }
  void MirrorTile(size_t i0, size_t i1, size_t j0, size_t j1) {
    for (size_t j = j0; j < j1; ++j) {
      double* out = &v_[j * n_];
      const double* in = &v_[j];
      for (size_t i = i0; i < std::min(i1, j); ++i) out[i] = in[i * n_];
      if (j < i1) out[j] = HUGE_VAL;
    }
  }
  // Keeps rows and columns `keep` (ascending) only, in place: row p of the
  // result is row keep[p] at columns keep[...]. Forward copies are safe:
  // every value is read at or after the place it is written to.
  void Compact(const std::vector<uint32_t>& keep) {
    const size_t m = keep.size();
    for (size_t p = 0; p < m; ++p) {
      const double* in = &v_[keep[p] * n_];
      double* out = &v_[p * m];
      for (size_t q = 0; q < m; ++q) out[q] = in[keep[q]];
    }
    n_ = m;
  }
  void Symmetrize() {
    for (size_t i0 = 0; i0 < n_; i0 += kPairTile) {
      for (size_t j0 = i0; j0 < n_; j0 += kPairTile) {
        MirrorTile(i0, std::min(n_, i0 + kPairTile), j0, std::min(n_, j0 + kPairTile));
      }
    }
  }

 private:
  size_t n_;
  MatrixBuffer v_;
};

// Fills `m` with the values of all pairs of `rows`.
template <class Matrix>
void FillMatrix(const double* rows, int count, int d, double images, PairValue kind, Matrix& m) {
  auto target = [&](int i, int j0) MATSCAN_SINK -> double* {
    if constexpr (std::is_same_v<Matrix, Square>) {
      if (j0 > i && j0 + 3 < count) return m.row(i) + j0;  // all four in the upper triangle
    }
    return nullptr;
  };
  auto sink = [&](int i, int j0, const double* v) MATSCAN_SINK {
    for (int p = 0; p < 4; ++p) {
      const int j = j0 + p;
      if (j > i && j < count) m.SetUpper(i, j, v[p]);
    }
  };
  auto tile_done = [&](int i0, int i1, int j0, int j1) { m.MirrorTile(i0, i1, j0, j1); };
  switch (kind) {
    case PairValue::kSsd: ForUpperPairs<PairValue::kSsd>(rows, count, d, images, target, sink, tile_done); break;
    case PairValue::kOneMinusDot:
      ForUpperPairs<PairValue::kOneMinusDot>(rows, count, d, images, target, sink, tile_done);
      break;
    case PairValue::kDot: ForUpperPairs<PairValue::kDot>(rows, count, d, images, target, sink, tile_done); break;
  }
}

// A binary min-heap of indices keyed by key[i], ties to the lower index,
// with positions so keys can change in place.
class IndexedHeap {
 public:
  explicit IndexedHeap(const std::vector<double>& key) : key_(key), pos_(key.size(), kAbsent) {}
  bool empty() const { return heap_.empty(); }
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

// Unit strips for cosine (a zero strip stays zero: similarity 0).
std::vector<double> UnitStrips(const HacInput& in) {
  const int n = in.num_regions, d = in.dims;
  std::vector<double> unit = in.strips;
  for (int i = 0; i < n; ++i) {
    const double nn = Dot(&in.strips[size_t(i) * d], &in.strips[size_t(i) * d], d);
    const double inv = nn > 0 ? 1.0 / std::sqrt(nn) : 0.0;
    for (int k = 0; k < d; ++k) unit[size_t(i) * d + k] *= inv;
  }
  return unit;
}

// Centroid linkage: Muellner's generic algorithm on matrix `m` (Square or
// Condensed) over all regions; records merges in `result` and joins merged
// regions in `parent`. Centroid distances are not monotone (a merged
// cluster can come closer to a third than its parts were), so neither the
// nearest-neighbour chain nor the split into threshold-graph components
// applies.
template <class Matrix>
void RunCentroid(const HacInput& in, const HacOptions& options, Matrix& m, HacResult* out,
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
  const double t_d = DistanceThreshold(options.threshold, channels, kind);
  // Centroid + cosine works on the Gram matrix of the cluster strips (the
  // strips merge linearly, eq. 5.1, so the Gram matrix updates linearly);
  // centroid + SSD on squared distances (Lance-Williams).
  const bool gram = kind == StripDistance::kCosine;
  std::vector<double> norm2(n);  // gram: |strip|^2 of every cluster
  if (gram) {
    for (int i = 0; i < n; ++i) norm2[i] = Dot(&in.strips[size_t(i) * d], &in.strips[size_t(i) * d], d);
    FillMatrix(in.strips.data(), n, d, images, PairValue::kDot, m);
  } else {
    FillMatrix(in.strips.data(), n, d, images, PairValue::kSsd, m);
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

  // Nearest active neighbour of i among the slots after it.
  auto recompute = [&](uint32_t i) {
    double best = HUGE_VAL;
    uint32_t arg = i;
    for (int j = i + 1; j < n; ++j) {
      if (!active[j]) continue;
      const double v = dist(i, j);
      if (v < best) best = v, arg = j;
    }
    nn[i] = arg;
    mind[i] = best;
    if (arg == i) heap.Remove(i);
    else heap.Update(i);
  };
  for (int p = 0; p + 1 < n; ++p) recompute(p);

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
    for (int k = 0; k < n; ++k) {
      if (!active[k] || static_cast<uint32_t>(k) == j) continue;
      const double dik = m.get(i, k), djk = m.get(j, k);
      // On the Gram matrix the merged strip (si xi + sj xj) / s is linear;
      // on squared distances Lance-Williams' centroid formula.
      const double v = gram ? (si * dik + sj * djk) / s : (si * dik + sj * djk) / s - si * sj * dij / (s * s);
      m.set(j, k, v);
      // Slots before j whose nearest distance dropped below their bound
      // take the new cluster; the others keep a valid lower bound (their
      // old neighbour's distance), checked lazily when they reach the top.
      if (static_cast<uint32_t>(k) < j) {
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

// Where a component's merges go: its slots are regions members[0..m-1]
// (ascending), numbered globally as scipy numbers clusters.
struct MergeLog {
  const uint32_t* members;
  int num_regions;
  int channels;
  StripDistance kind;
  std::vector<uint32_t>* parent;  // union-find over regions
  std::vector<HacMerge>* merges;  // in the order made

  uint32_t Find(uint32_t x) { return FindRoot(*parent, x); }
};

// The smallest row[y] + penalty[y], y < count: the nearest active cluster
// (penalty 0 for active slots, +inf for the others; x + 0 is x exactly),
// and the first y that has it (any y when all are +inf), in one pass: each
// lane keeps its first strict minimum and its index, and the lanes'
// candidates are combined by value, then by index.
__attribute__((target("avx2"))) double MaskedArgMinAvx2(const double* row, const double* penalty, size_t count,
                                                       uint32_t* arg) {
  __m256d m0 = _mm256_set1_pd(HUGE_VAL), m1 = m0;
  __m256d i0 = _mm256_setzero_pd(), i1 = i0;  // indices as doubles: exact
  __m256d idx = _mm256_set_pd(3, 2, 1, 0);
  const __m256d four = _mm256_set1_pd(4), eight = _mm256_set1_pd(8);
  size_t y = 0;
  for (; y + 8 <= count; y += 8) {
    const __m256d v0 = _mm256_add_pd(_mm256_loadu_pd(row + y), _mm256_loadu_pd(penalty + y));
    const __m256d v1 = _mm256_add_pd(_mm256_loadu_pd(row + y + 4), _mm256_loadu_pd(penalty + y + 4));
    const __m256d lt0 = _mm256_cmp_pd(v0, m0, _CMP_LT_OQ), lt1 = _mm256_cmp_pd(v1, m1, _CMP_LT_OQ);
    m0 = _mm256_blendv_pd(m0, v0, lt0);
    i0 = _mm256_blendv_pd(i0, idx, lt0);
    m1 = _mm256_blendv_pd(m1, v1, lt1);
    i1 = _mm256_blendv_pd(i1, _mm256_add_pd(idx, four), lt1);
    idx = _mm256_add_pd(idx, eight);
  }
  alignas(32) double mv[8], iv[8];
  _mm256_store_pd(mv, m0), _mm256_store_pd(mv + 4, m1);
  _mm256_store_pd(iv, i0), _mm256_store_pd(iv + 4, i1);
  double best = HUGE_VAL, at = 0;
  for (int l = 0; l < 8; ++l) {
    if (mv[l] < best || (mv[l] == best && iv[l] < at)) best = mv[l], at = iv[l];
  }
  uint32_t a = static_cast<uint32_t>(at);
  for (; y < count; ++y) {
    const double v = row[y] + penalty[y];
    if (v < best) best = v, a = static_cast<uint32_t>(y);
  }
  *arg = a;
  return best;
}

double MaskedArgMin(const double* row, const double* penalty, size_t count, uint32_t* arg) {
  if (UseAvx2()) return MaskedArgMinAvx2(row, penalty, count, arg);
  double best = HUGE_VAL;
  uint32_t a = 0;
  for (size_t y = 0; y < count; ++y) {
    const double v = row[y] + penalty[y];
    if (v < best) best = v, a = static_cast<uint32_t>(y);
  }
  *arg = a;
  return best;
}

// Bit z of the result: whether row[z] <= t_d, z < count <= 64.
__attribute__((target("avx2"))) uint64_t NearMaskAvx2(const double* row, int count, double t_d) {
  const __m256d t = _mm256_set1_pd(t_d);
  uint64_t mask = 0;
  int z = 0;
  for (; z + 4 <= count; z += 4) {
    const uint64_t m = _mm256_movemask_pd(_mm256_cmp_pd(_mm256_loadu_pd(row + z), t, _CMP_LE_OQ));
    mask |= m << z;
  }
  for (; z < count; ++z) mask |= uint64_t{row[z] <= t_d} << z;
  return mask;
}

uint64_t NearMask(const double* row, int count, double t_d) {
  if (UseAvx2()) return NearMaskAvx2(row, count, t_d);
  uint64_t mask = 0;
  for (int z = 0; z < count; ++z) mask |= uint64_t{row[z] <= t_d} << z;
  return mask;
}

// Average linkage's merge of rows rs and rr (sizes ss and sr) into rs, for
// every k < count: the size-weighted mean, clamped into the range of the two
// (rounding cannot take it out). The same operations as NnChain's loop over
// the active slots, four at a time; for +inf (the diagonal) it gives +inf.
__attribute__((target("avx2"))) void MergeRowsAvx2(double* rs, const double* rr, size_t count, double ss, double sr) {
  const double total = ss + sr;
  const __m256d vs = _mm256_set1_pd(ss), vr = _mm256_set1_pd(sr), vt = _mm256_set1_pd(total);
  size_t k = 0;
  for (; k + 4 <= count; k += 4) {
    const __m256d ds = _mm256_loadu_pd(rs + k), dr = _mm256_loadu_pd(rr + k);
    const __m256d v = _mm256_div_pd(_mm256_add_pd(_mm256_mul_pd(vs, ds), _mm256_mul_pd(vr, dr)), vt);
    _mm256_storeu_pd(rs + k, _mm256_min_pd(_mm256_max_pd(v, _mm256_min_pd(ds, dr)), _mm256_max_pd(ds, dr)));
  }
  for (; k < count; ++k) {
    const double ds = rs[k], dr = rr[k];
    rs[k] = std::clamp((ss * ds + sr * dr) / total, std::min(ds, dr), std::max(ds, dr));
  }
}

// Complete and average linkage: the nearest-neighbour chain (Murtagh 1983;
// Muellner 2011, "NN-chain-linkage") on the distances `m` of one component's
// `count` regions, stopped at t_d.
//
// Follow nearest neighbours from any cluster until two are each other's
// nearest, and merge those. For a reducible linkage (merging A and B brings
// neither closer to a third C than the nearer of them was) every such pair is
// a merge of the closest-pair-first dendrogram, so the merges up to t_d and
// the clusters at t_d are the same as the heap algorithm's; only the order in
// which they are found differs (the caller sorts them). Complete linkage
// (a maximum) is reducible as computed; the size-weighted average is a mean
// of the two distances, and it is clamped into their range so that rounding
// cannot take it below the smaller one. Reducibility also means a cluster
// whose nearest neighbour is beyond t_d never merges again: it leaves the
// active set, and with it the whole chain (whose distances only shrink toward
// the top).
//
// `subset`, when given, are the slots to cluster (the others stay out, as
// if already inactive): a component clustered on the matrix of all regions.
// A square matrix is compacted to the active slots whenever they are at
// most half of its rows (scans and merges then cost the active slots, not
// the rows): it is left unusable for anything else.
template <class Matrix>
void NnChain(Matrix& m, int count, const std::vector<double>& region_size, Linkage linkage, double t_d,
             MergeLog& log, const std::vector<uint32_t>* subset = nullptr) {
  std::vector<uint32_t> active, position(count, 0);  // active slots, compact, in any order
  std::vector<double> penalty(count, 0.0);           // +inf for inactive slots
  if (subset) {
    active = *subset;
    std::fill(penalty.begin(), penalty.end(), HUGE_VAL);
    for (size_t q = 0; q < active.size(); ++q) position[active[q]] = static_cast<uint32_t>(q), penalty[active[q]] = 0;
  } else {
    active.resize(count);
    std::iota(active.begin(), active.end(), 0u);
    std::iota(position.begin(), position.end(), 0u);
  }
  std::vector<double> size(count);
  std::vector<uint32_t> regions(count, 1), label(count), member(log.members, log.members + count);
  for (int x = 0; x < count; ++x) {
    size[x] = region_size[member[x]];
    label[x] = member[x];
  }
  auto deactivate = [&](uint32_t x) {
    penalty[x] = HUGE_VAL;
    const uint32_t last = active.back();
    active[position[x]] = last;
    position[last] = position[x];
    active.pop_back();
  };
  // Average linkage on the square matrix writes a merge's new values into
  // the merged slot's row only, not its column (a cache miss per entry).
  // The value of a pair is then in the row of whichever of its two slots
  // was made whole last: whole_at[x] is the number of merges made when row
  // x was last whole. Before a row is scanned or merged, Refresh makes it
  // whole again, taking from their own rows the values of the slots merged
  // since (each once, the active ones only): a row read once per merge
  // after its last refresh, not written at every merge.
  constexpr bool kSquare = std::is_same_v<Matrix, Square>;
  const bool lazy = kSquare && linkage == Linkage::kAverage;
  std::vector<uint32_t> whole_at, merged_at, merged_slot;  // merged_slot[t]: the slot merge t wrote
  if (lazy) whole_at.assign(count, 0), merged_at.assign(count, 0);
  auto refresh = [&](uint32_t x) {
    if constexpr (kSquare) {
      if (!lazy) return;
      double* row = m.row(x);
      const uint32_t made = static_cast<uint32_t>(merged_slot.size());
      for (uint32_t t = whole_at[x]; t < made; ++t) {
        const uint32_t y = merged_slot[t];
        // Only the last merge into y counts; inactive slots are not read.
        if (merged_at[y] == t + 1 && penalty[y] == 0) row[y] = m.row(y)[x];
      }
      whole_at[x] = made;
    }
  };
  std::vector<uint32_t> chain;
  // Slot p of the compacted matrix is old slot keep[p]; every row whole
  // first, so that the values are where the rows say.
  auto compact = [&]() {
    if constexpr (kSquare) {
      for (const uint32_t a : active) refresh(a);
      std::vector<uint32_t> keep(active);
      std::sort(keep.begin(), keep.end());
      std::vector<uint32_t> slot(count, 0);
      for (size_t p = 0; p < keep.size(); ++p) slot[keep[p]] = static_cast<uint32_t>(p);
      m.Compact(keep);
      for (size_t p = 0; p < keep.size(); ++p) {
        size[p] = size[keep[p]], regions[p] = regions[keep[p]];
        label[p] = label[keep[p]], member[p] = member[keep[p]];
      }
      for (uint32_t& c : chain) c = slot[c];
      // The active slots keep their order (the chains start where they would
      // have: the same merges, ties included).
      for (size_t q = 0; q < active.size(); ++q) active[q] = slot[active[q]], position[active[q]] = q;
      count = static_cast<int>(keep.size());
      std::fill_n(penalty.begin(), count, 0.0);
      if (lazy) std::fill_n(whole_at.begin(), count, 0), std::fill_n(merged_at.begin(), count, 0), merged_slot.clear();
    }
  };
  constexpr size_t kMinCompacted = 256;  // below, compacting gains nothing
  while (active.size() > 1) {
    if (kSquare && active.size() >= kMinCompacted && 2 * active.size() <= size_t(count)) compact();
    if (chain.empty()) chain.push_back(active.back());
    const uint32_t x = chain.back();
    refresh(x);
    // Nearest active neighbour of x; the chain's previous cluster wins ties
    // (so the chain cannot cycle), the others go to the first found.
    const bool has_prev = chain.size() >= 2;
    const uint32_t prev = has_prev ? chain[chain.size() - 2] : x;
    double best;
    uint32_t arg = prev;
    if constexpr (std::is_same_v<Matrix, Square>) {
      // One vectorised pass over the whole row for the minimum and the
      // first slot that has it.
      const double* row = m.row(x);
      uint32_t first = 0;
      best = MaskedArgMin(row, penalty.data(), count, &first);
      if (!has_prev || row[prev] != best) arg = first;
    } else {
      best = has_prev ? m.get(x, prev) : HUGE_VAL;
      for (const uint32_t y : active) {
        if (y == x) continue;
        const double v = m.get(x, y);
        if (v < best) best = v, arg = y;
      }
    }
    if (!(best <= t_d)) {
      for (const uint32_t c : chain) deactivate(c);
      chain.clear();
      continue;
    }
    if (!has_prev || arg != prev) {
      chain.push_back(arg);
      continue;
    }
    // x and prev are each other's nearest: merge them into the lower slot.
    chain.resize(chain.size() - 2);
    const uint32_t s = std::min(x, prev), r = std::max(x, prev);
    refresh(prev);  // scanned before the chain's last merge, maybe
    deactivate(r);
    const double ss = size[s], sr = size[r], total = ss + sr;
    if (lazy) {
      if constexpr (kSquare) {
        double* rs = m.row(s);
        const double* rr = m.row(r);
        if (UseAvx2() && 2 * active.size() >= size_t(count)) {
          // Most slots active: the whole row, four at a time (the inactive
          // slots' values do not matter).
          MergeRowsAvx2(rs, rr, count, ss, sr);
        } else {
          for (const uint32_t k : active) {
            if (k == s) continue;
            const double ds = rs[k], dr = rr[k];
            rs[k] = std::clamp((ss * ds + sr * dr) / total, std::min(ds, dr), std::max(ds, dr));
          }
        }
        merged_slot.push_back(s);
        merged_at[s] = whole_at[s] = static_cast<uint32_t>(merged_slot.size());
      }
    } else if (linkage == Linkage::kComplete) {
      // Beyond t_d a value only has to stay beyond t_d (it can never be a
      // merge): then the maximum need not be written.
      for (const uint32_t k : active) {
        if (k == s) continue;
        const double ds = m.get(s, k), dr = m.get(r, k);
        if (ds > t_d || ds >= dr) continue;
        m.set(s, k, dr);
      }
    } else {
      for (const uint32_t k : active) {
        if (k == s) continue;
        const double ds = m.get(s, k), dr = m.get(r, k);
        const double v = (ss * ds + sr * dr) / total;
        m.set(s, k, std::clamp(v, std::min(ds, dr), std::max(ds, dr)));
      }
    }
    const uint32_t a = std::min(label[s], label[r]), b = std::max(label[s], label[r]);
    log.merges->push_back({a, b, best, SimilarityOf(best, log.channels, log.kind), regions[s] + regions[r]});
    (*log.parent)[log.Find(member[r])] = log.Find(member[s]);
    size[s] = total;
    regions[s] += regions[r];
    label[s] = static_cast<uint32_t>(log.num_regions + log.merges->size() - 1);
  }
}


// The region pairs within t_d, as they come from the pair pass: blocks of a
// fixed size, so that growing never copies.
struct Edge {
  uint32_t i, j;  // i < j
  double v;
};
class EdgeList {
 public:
  void Push(uint32_t i, uint32_t j, double v) {
    if (blocks_.empty() || blocks_.back().size() == kBlock) {
      blocks_.emplace_back();
      blocks_.back().reserve(kBlock);
    }
    blocks_.back().push_back({i, j, v});
    ++size_;
  }
  size_t size() const { return size_; }
  template <class F>
  void ForEach(F&& f) const {
    for (const std::vector<Edge>& b : blocks_) {
      for (const Edge& e : b) f(e);
    }
  }
  void Clear() {
    blocks_.clear();
    blocks_.shrink_to_fit();
    size_ = 0;
  }

 private:
  static constexpr size_t kBlock = size_t{1} << 16;
  std::vector<std::vector<Edge>> blocks_;
  size_t size_ = 0;
};

// Complete linkage on the graph of region pairs within t_d, without a
// matrix. The complete linkage of two clusters is within t_d only if every
// region pair across them is, so a cluster pair is either an edge of the
// graph (its linkage stored) or never merges: the merged cluster's
// neighbours are the common neighbours of its two parts, at the larger of
// the two values. Memory and time follow the edges, not n^2.
//
// The same nearest-neighbour chain as NnChain, and the same values (a
// maximum rounds nothing), so the same clusters; ties go to the chain's
// previous cluster, then to the lowest slot. Every pair is in both its
// rows, and each entry knows where its mirror is in the other row (an
// offset in that row), so a merge updates the mirrors without searching.
// An entry is dead when its value is above t_d (killed) or its neighbour
// has merged away (!alive).
void SparseCompleteChain(const EdgeList& edges, int n, double t_d, MergeLog& log) {
  std::vector<uint64_t> begin(size_t(n) + 1, 0);
  edges.ForEach([&](const Edge& e) { ++begin[e.i + 1], ++begin[e.j + 1]; });
  for (int x = 0; x < n; ++x) begin[x + 1] += begin[x];
  std::vector<uint64_t> end(begin.begin(), begin.end() - 1);  // the fill cursor, then each row's end
  std::unique_ptr<uint32_t[]> neighbour(new uint32_t[begin[n]]);
  std::unique_ptr<uint32_t[]> mirror(new uint32_t[begin[n]]);  // offset of the mirror in the neighbour's row
  std::unique_ptr<double[]> value(new double[begin[n]]);
  edges.ForEach([&](const Edge& e) {
    const uint64_t pi = end[e.i]++, pj = end[e.j]++;
    neighbour[pi] = e.j, value[pi] = e.v, mirror[pi] = static_cast<uint32_t>(pj - begin[e.j]);
    neighbour[pj] = e.i, value[pj] = e.v, mirror[pj] = static_cast<uint32_t>(pi - begin[e.i]);
  });

  std::vector<uint8_t> alive(n, 1);
  std::vector<uint32_t> active, position(n, 0);  // slots that may still merge
  for (int x = 0; x < n; ++x) {
    if (end[x] > begin[x]) position[x] = static_cast<uint32_t>(active.size()), active.push_back(x);
  }
  auto deactivate = [&](uint32_t x) {
    const uint32_t last = active.back();
    active[position[x]] = last;
    position[last] = position[x];
    active.pop_back();
  };
  std::vector<double> in_r(n, HUGE_VAL);  // during a merge: the live values of r's row
  std::vector<uint32_t> regions(n, 1), label(n);
  std::iota(label.begin(), label.end(), 0u);
  std::vector<uint32_t> chain;
  while (!active.empty()) {
    if (chain.empty()) chain.push_back(active.back());
    const uint32_t x = chain.back();
    const bool has_prev = chain.size() >= 2;
    const uint32_t prev = has_prev ? chain[chain.size() - 2] : x;
    double best = HUGE_VAL, to_prev = HUGE_VAL;
    uint32_t arg = x;
    for (uint64_t q = begin[x]; q < end[x]; ++q) {
      const double v = value[q];
      if (!(v <= t_d)) continue;
      const uint32_t y = neighbour[q];
      if (!alive[y]) continue;
      if (v < best || (v == best && y < arg)) best = v, arg = y;
      if (y == prev) to_prev = v;
    }
    if (has_prev && to_prev == best) arg = prev;
    if (arg == x) {
      // No live neighbour: x never merges again (only a chain's first
      // cluster can get here; a later one has its predecessor within t_d).
      for (const uint32_t c : chain) deactivate(c);
      chain.clear();
      continue;
    }
    if (!has_prev || arg != prev) {
      chain.push_back(arg);
      continue;
    }
    // x and prev are each other's nearest: merge them into the lower slot,
    // whose row becomes the common live neighbours (in place, in order: the
    // merged row is never longer than the one it overwrites).
    chain.resize(chain.size() - 2);
    const uint32_t s = std::min(x, prev), r = std::max(x, prev);
    alive[r] = 0;
    deactivate(r);
    for (uint64_t q = begin[r]; q < end[r]; ++q) {
      if (value[q] <= t_d && alive[neighbour[q]]) in_r[neighbour[q]] = value[q];
    }
    uint64_t w = begin[s];
    for (uint64_t q = begin[s]; q < end[s]; ++q) {
      const uint32_t k = neighbour[q];
      const double vs = value[q];
      if (!(vs <= t_d) || !alive[k]) continue;
      const uint64_t back = begin[k] + mirror[q];  // row k's entry for s
      const double vr = in_r[k];
      if (vr <= t_d) {
        const double v = std::max(vs, vr);
        neighbour[w] = k, value[w] = v, mirror[w] = mirror[q];
        value[back] = v, mirror[back] = static_cast<uint32_t>(w - begin[s]);
        ++w;
      } else {
        value[back] = HUGE_VAL;  // the merged cluster is beyond t_d from k
      }
    }
    end[s] = w;
    for (uint64_t q = begin[r]; q < end[r]; ++q) in_r[neighbour[q]] = HUGE_VAL;
    if (w == begin[s]) deactivate(s);  // no neighbour left: s is final
    const uint32_t a = std::min(label[s], label[r]), b = std::max(label[s], label[r]);
    log.merges->push_back({a, b, best, SimilarityOf(best, log.channels, log.kind), regions[s] + regions[r]});
    (*log.parent)[log.Find(log.members[r])] = log.Find(log.members[s]);
    regions[s] += regions[r];
    label[s] = static_cast<uint32_t>(log.num_regions + log.merges->size() - 1);
  }
}

// Complete and average linkage. Both are maxima or weighted means of region
// distances, so two clusters can only come within t_d if some region pair
// across them is: clusters never span two components of the graph of region
// pairs within t_d. One pass over all pairs, then by linkage:
//  - complete: the pass keeps the pairs within t_d, and SparseCompleteChain
//    clusters on them (no matrix), while they are few enough (below);
//  - average (or complete with too many pairs within t_d): clusters are
//    made per component, so a merge costs the component's size, not n.
//    While the n x n matrix fits the budget, the pass fills it and finds the
//    components (a complete-linkage pass that finds the graph too dense
//    switches to this half-way); a large component is clustered on that
//    matrix (last: NnChain compacts it), a small one on a copy of its part,
//    and no pair is computed twice. Otherwise the pass finds only the components, and each gets a
//    matrix of its own size (condensed if need be) from a second pass over
//    its pairs.
// The distances are the same bits on every path (the same kernel), and so
// are the clusters (up to ties, see hac.h).
void RunReducible(const HacInput& in, const HacOptions& options, HacResult* out, std::vector<uint32_t>& parent) {
  HacResult& result = *out;
  const int n = in.num_regions, d = in.dims;
  const int channels = in.channels;
  const double images = d / channels;
  const StripDistance kind = options.distance;
  const double t_d = DistanceThreshold(options.threshold, channels, kind);
  std::vector<double> unit;
  const double* rows = in.strips.data();
  if (kind == StripDistance::kCosine) {
    unit = UnitStrips(in);
    rows = unit.data();
  }
  const PairValue value = kind == StripDistance::kSsd ? PairValue::kSsd : PairValue::kOneMinusDot;
  auto fits_square = [&](uint64_t m) {
    const uint64_t bytes = m * m * sizeof(double);
    return bytes <= options.max_matrix_bytes && bytes <= (uint64_t{2} << 30);
  };

  std::vector<uint32_t> group(n);
  std::iota(group.begin(), group.end(), 0u);
  auto group_of = [&](uint32_t x) {
    while (group[x] != x) x = group[x] = group[group[x]];
    return x;
  };
  auto join = [&](int i, int j) {
    const uint32_t a = group_of(i), b = group_of(j);
    if (a != b) group[std::max(a, b)] = std::min(a, b);
  };
  // Joins the pairs within t_d of a tile of the matrix's upper triangle.
  auto join_tile = [&](const Square& m, int i0, int i1, int j0, int j1) {
    for (int i = i0; i < i1; ++i) {
      const int jb = std::max(j0, i + 1);
      if (jb >= j1) continue;
      uint64_t near = NearMask(m.row(i) + jb, j1 - jb, t_d);
      if (!near) continue;
      uint32_t root = group_of(i);
      do {
        const uint32_t j = jb + __builtin_ctzll(near);
        near &= near - 1;
        if (group[j] == root) continue;
        const uint32_t b = group_of(j);
        if (b == root) continue;
        group[std::max(root, b)] = std::min(root, b);
        root = std::min(root, b);
      } while (near);
    }
  };
  // What the pass does with each group of four pairs:
  //  kCollect  complete linkage: keep the pairs within t_d for
  //            SparseCompleteChain, while they are at most a tenth of all
  //            pairs and within the memory budget (48 bytes each, list and
  //            rows). A denser graph is faster on the matrix (measured:
  //            18-value SSD strips, about a fifth within t_d, are), and the
  //            pass goes on in kFill (the pairs beyond t_d seen so far are
  //            +inf there: for complete linkage a value beyond t_d only has
  //            to stay beyond it) or, if the matrix does not fit, kJoin.
  //  kFill     store the pair in the n x n matrix, a finished tile mirrored
  //            into the lower triangle and its pairs within t_d joined.
  //  kJoin     only join the components (each gets its own matrix later).
  enum class Mode { kCollect, kFill, kJoin };
  const bool square_fits = fits_square(uint64_t(n));
  Mode mode = options.linkage == Linkage::kComplete ? Mode::kCollect : square_fits ? Mode::kFill : Mode::kJoin;
  constexpr uint64_t kBytesPerEdge = sizeof(Edge) + 2 * (2 * sizeof(uint32_t) + sizeof(double));
  const uint64_t sparse_limit = std::min(uint64_t(n) * (n - 1) / 2 / 10, options.max_matrix_bytes / kBytesPerEdge);
  EdgeList edges;
  std::unique_ptr<Square> all;  // kFill: the distances of all pairs
  // Switching to kFill at pair (i, .): the upper triangle of the rows the
  // pass has begun (i's tile of rows and those before) is +inf but for the
  // kept pairs; the other rows the pass fills whole.
  // (The matrices are on huge pages: see MatrixBuffer.)
  auto finish_tile = [&](int i0, int i1, int j0, int j1) {
    all->MirrorTile(i0, i1, j0, j1);
    join_tile(*all, i0, i1, j0, j1);
  };
  auto start_filling = [&](int i, int j) {
    all = std::make_unique<Square>(n);
    const int ti = i / kPairTile * kPairTile, tj = j / kPairTile * kPairTile;
    const int begun = std::min(n, ti + kPairTile);
    for (int r = 0; r < begun; ++r) std::fill_n(all->row(r) + r + 1, n - r - 1, HUGE_VAL);
    edges.ForEach([&](const Edge& e) { all->SetUpper(e.i, e.j, e.v); });
    // The tiles the pass has finished: those of the rows before i's tile,
    // and those of i's tile before j's.
    for (int a = 0; a < ti + kPairTile; a += kPairTile) {
      for (int b = a; b < (a < ti ? n : tj); b += kPairTile) {
        finish_tile(a, std::min(n, a + kPairTile), b, std::min(n, b + kPairTile));
      }
    }
  };
  // The graph's density is judged early, on the pairs seen so far (at
  // least the first tile of rows), not only at the limit.
  uint64_t seen_pairs = 0;
  const uint64_t sample = std::max<uint64_t>(uint64_t(kPairTile) * n, uint64_t(n) * (n - 1) / 2 / 64);
  if (mode == Mode::kFill) all = std::make_unique<Square>(n);
  auto target = [&](int i, int j0) MATSCAN_SINK -> double* {
    // kFill: all four in the upper triangle go straight to the matrix.
    return mode == Mode::kFill && j0 > i && j0 + 3 < n ? all->row(i) + j0 : nullptr;
  };
  auto pass = [&](int i, int j0, const double* v) MATSCAN_SINK {
    if (mode == Mode::kFill) {
      for (int p = 0; p < 4; ++p) {
        const int j = j0 + p;
        if (j > i && j < n) all->SetUpper(i, j, v[p]);
      }
      return;
    }
    // The groups of four with no pair within t_d (most of them, mostly) are
    // skipped with one test each.
    seen_pairs += 4;
    if (v[0] > t_d && v[1] > t_d && v[2] > t_d && v[3] > t_d) return;
    for (int p = 0; p < 4; ++p) {
      const int j = j0 + p;
      if (!(j > i && j < n && v[p] <= t_d)) continue;
      if (mode == Mode::kJoin) {
        join(i, j);
        continue;
      }
      edges.Push(i, j, v[p]);
      if (edges.size() > sparse_limit || (seen_pairs >= sample && edges.size() * 10 > seen_pairs)) {
        if (square_fits) {
          start_filling(i, j);
          mode = Mode::kFill;
          // The rest of this group (the current pair included) is stored again
          // below: the same values.
        } else {
          edges.ForEach([&](const Edge& e) { join(e.i, e.j); });
          mode = Mode::kJoin;
        }
        edges.Clear();
        if (mode == Mode::kFill) {
          for (int q = 0; q < 4; ++q) {
            if (j0 + q > i && j0 + q < n) all->SetUpper(i, j0 + q, v[q]);
          }
          return;
        }
      }
    }
  };
  auto tile_done = [&](int i0, int i1, int j0, int j1) {
    if (mode == Mode::kFill) finish_tile(i0, i1, j0, j1);
  };
  if (value == PairValue::kSsd) ForUpperPairs<PairValue::kSsd>(rows, n, d, images, target, pass, tile_done);
  else ForUpperPairs<PairValue::kOneMinusDot>(rows, n, d, images, target, pass, tile_done);
  const bool sparse = mode == Mode::kCollect;
  const bool one_pass = mode == Mode::kFill;
  // The components, each its regions in ascending order (none when the
  // sparse path clusters all regions at once).
  std::vector<std::vector<uint32_t>> groups;
  if (sparse) {
    std::vector<uint32_t> identity(n);
    std::iota(identity.begin(), identity.end(), 0u);
    MergeLog log{identity.data(), n, channels, kind, &parent, &result.merges};
    SparseCompleteChain(edges, n, t_d, log);
  } else {
    std::vector<int32_t> index(n, -1);
    for (int x = 0; x < n; ++x) {
      const uint32_t g = group_of(x);
      if (index[g] < 0) {
        index[g] = static_cast<int32_t>(groups.size());
        groups.emplace_back();
      }
      groups[index[g]].push_back(x);
    }
  }
  std::vector<uint32_t> identity;
  std::vector<double> gathered;
  // A large component is clustered last: it compacts the matrix of all
  // regions, which the others copy their parts from.
  size_t large = groups.size();
  for (size_t g = 0; g < groups.size(); ++g) {
    if (one_pass && 2 * groups[g].size() >= size_t(n) && large == groups.size()) large = g;
  }
  if (large < groups.size()) std::swap(groups[large], groups.back());
  for (const std::vector<uint32_t>& members : groups) {
    const int m = static_cast<int>(members.size());
    if (m < 2) continue;
    if (one_pass) {
      if (&members == &groups.back() && large < groups.size()) {
        // Large: on the matrix of all regions (a row scan costs n, at most
        // twice the component's size).
        if (identity.empty()) {
          identity.resize(n);
          std::iota(identity.begin(), identity.end(), 0u);
        }
        MergeLog log{identity.data(), n, channels, kind, &parent, &result.merges};
        NnChain(*all, n, in.sizes, options.linkage, t_d, log, &members);
      } else {
        // Small: a copy of the component's part of the matrix.
        MergeLog log{members.data(), n, channels, kind, &parent, &result.merges};
        Square matrix(m);
        for (int p = 0; p < m; ++p) {
          for (int q = p + 1; q < m; ++q) matrix.SetUpper(p, q, all->get(members[p], members[q]));
        }
        matrix.Symmetrize();
        NnChain(matrix, m, in.sizes, options.linkage, t_d, log);
      }
      continue;
    }
    const double* comp = rows;
    if (m < n) {
      gathered.resize(size_t(m) * d);
      for (int q = 0; q < m; ++q) std::copy_n(rows + size_t(members[q]) * d, d, &gathered[size_t(q) * d]);
      comp = gathered.data();
    }
    MergeLog log{members.data(), n, channels, kind, &parent, &result.merges};
    if (fits_square(uint64_t(m))) {
      Square matrix(m);
      FillMatrix(comp, m, d, images, value, matrix);
      NnChain(matrix, m, in.sizes, options.linkage, t_d, log);
    } else {
      Condensed matrix(m);
      FillMatrix(comp, m, d, images, value, matrix);
      NnChain(matrix, m, in.sizes, options.linkage, t_d, log);
    }
  }

  // List the merges closest first, as the closest-pair-first algorithm makes
  // them (merge distances of complete and average linkage never decrease,
  // so children still precede parents; the stable sort keeps equal distances
  // in creation order), renumbering the cluster ids.
  if (result.merges.size() > 1) {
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

void SetHacPortableKernelsForTesting(bool portable) { g_portable_kernels = portable; }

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

  if (options.linkage != Linkage::kCentroid) {
    RunReducible(in, options, &result, parent);
    return finish();
  }
  // Centroid: the square matrix while it fits the budget (faster merges;
  // every merge writes a whole column, a page per entry without huge
  // pages), else the condensed triangle.
  const uint64_t square_bytes = uint64_t(n) * n * sizeof(double);
  if (square_bytes <= options.max_matrix_bytes && square_bytes <= (uint64_t{2} << 30)) {
    Square m(n);
    RunCentroid(in, options, m, &result, parent);
  } else {
    Condensed m(n);
    RunCentroid(in, options, m, &result, parent);
  }
  return finish();
}

}  // namespace matscan::segmentation
