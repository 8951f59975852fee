#include "worker/segmentation/graph_segmentation.h"

#include <algorithm>
#include <bit>
#include <cstring>
#include <cmath>
#include <stdexcept>

#include <sys/mman.h>

#include "worker/segmentation/felzenszwalb_core.h"

namespace matscan::segmentation {
namespace internal {

void* AllocateLarge(size_t bytes) {
  constexpr size_t kHuge = size_t{2} << 20;
  if (bytes < kHuge) {
    if (void* p = std::malloc(bytes ? bytes : 1)) return p;
    throw std::bad_alloc();
  }
  const size_t rounded = (bytes + kHuge - 1) / kHuge * kHuge;
  void* p = std::aligned_alloc(kHuge, rounded);
  if (!p) throw std::bad_alloc();
#ifdef MADV_HUGEPAGE
  madvise(p, rounded, MADV_HUGEPAGE);  // advice only: failure changes nothing
#endif
  return p;
}

namespace {

// Stable insertion sort by key, for small buckets.
void InsertionSort(uint64_t* items, uint32_t n) {
  for (uint32_t i = 1; i < n; ++i) {
    const uint64_t x = items[i];
    const uint32_t key = static_cast<uint32_t>(x >> 32);
    uint32_t j = i;
    while (j > 0 && static_cast<uint32_t>(items[j - 1] >> 32) > key) {
      items[j] = items[j - 1];
      --j;
    }
    items[j] = x;
  }
}

// One stable counting pass of `from` into `to` by the digit ((key - lo) >>
// shift) & mask, given its digit counts. The destinations are ranked first
// and the items moved in a second loop: with the counters' updates and the
// scattered stores in one loop, the loads wait on the stores (2x slower).
void CountingPass(const uint64_t* from, uint64_t* to, uint32_t n, uint32_t lo, int shift,
                  uint32_t mask, const uint32_t* count, uint32_t* rank) {
  uint32_t pos[256];
  uint32_t sum = 0;
  for (uint32_t d = 0; d <= mask; ++d) {
    pos[d] = sum;
    sum += count[d];
  }
  for (uint32_t i = 0; i < n; ++i) {
    rank[i] = pos[((static_cast<uint32_t>(from[i] >> 32) - lo) >> shift) & mask]++;
  }
  for (uint32_t i = 0; i < n; ++i) to[rank[i]] = from[i];
}

}  // namespace

void SortBucket(uint64_t* items, uint32_t n, uint32_t lo, uint32_t hi, uint64_t* tmp,
                uint32_t* rank) {
  if (n < 2 || lo == hi) return;
  if (n <= 16) {
    InsertionSort(items, n);
    return;
  }
  // Passes of equal width over the bits in which the keys can differ, low
  // digit first (LSD: each pass is stable, so the result is sorted by key
  // and, for equal keys, in the original order). At most 16 bits (two
  // passes) in the buckets of BucketAndMerge but for the sparse tails.
  const int bits = std::bit_width(hi - lo);
  const int passes = (bits + 7) / 8;
  const int width = (bits + passes - 1) / passes;
  const uint32_t mask = (1u << width) - 1;
  uint32_t counts[4][256];
  for (int p = 0; p < passes; ++p) std::fill(counts[p], counts[p] + mask + 1, 0);
  // The digit counts of every pass at once (the same for any order).
  if (passes == 2) {
    for (uint32_t i = 0; i < n; ++i) {
      const uint32_t d = static_cast<uint32_t>(items[i] >> 32) - lo;
      ++counts[0][d & mask];
      ++counts[1][(d >> width) & mask];
    }
  } else {
    for (uint32_t i = 0; i < n; ++i) {
      const uint32_t d = static_cast<uint32_t>(items[i] >> 32) - lo;
      for (int p = 0; p < passes; ++p) ++counts[p][(d >> (p * width)) & mask];
    }
  }
  uint64_t* from = items;
  uint64_t* to = tmp;
  for (int p = 0; p < passes; ++p) {
    // A digit every key shares moves nothing: skip its pass.
    const uint32_t d0 = ((static_cast<uint32_t>(from[0] >> 32) - lo) >> (p * width)) & mask;
    if (counts[p][d0] == n) continue;
    CountingPass(from, to, n, lo, p * width, mask, counts[p], rank);
    std::swap(from, to);
  }
  if (from != items) std::memcpy(items, from, sizeof(uint64_t) * n);
}

}  // namespace internal

namespace {

// Slot i is edge i, named by its index: ties sort in input order.
struct EdgeList {
  std::span<const GraphEdge> edges;
  size_t Split(const uint32_t* keys, uint32_t cut, uint64_t* light, uint64_t* heavy) const {
    size_t n = 0, h = 0;
    for (size_t i = 0; i < edges.size(); ++i) {
      const uint64_t item = internal::Item(keys[i], static_cast<uint32_t>(i));
      if (keys[i] < cut) {
        light[n++] = item;
      } else {
        heavy[h++] = item;
      }
    }
    return n;
  }
  void Ends(uint32_t id, uint32_t* a, uint32_t* b) const {
    *a = edges[id].a;
    *b = edges[id].b;
  }
};

}  // namespace

std::string GraphSegmentationOptions::Check() const {
  if (!(k > 0) || !std::isfinite(k)) return "k must be a finite number > 0";
  if (min_size < 0) return "min_size must be >= 0";
  return "";
}

GraphPartition SegmentGraph(uint32_t num_vertices, std::span<const GraphEdge> edges,
                            const GraphSegmentationOptions& options) {
  if (std::string e = options.Check(); !e.empty()) {
    throw std::invalid_argument("graph segmentation options: " + e);
  }
  if (edges.size() >= (uint64_t{1} << 32)) {
    throw std::invalid_argument("graph segmentation: 2^32 edges or more");
  }
  std::vector<uint32_t> keys(edges.size());
  uint32_t min_key = internal::kNoEdge, max_key = 0;
  for (size_t i = 0; i < edges.size(); ++i) {
    const GraphEdge& e = edges[i];
    if (e.a >= num_vertices || e.b >= num_vertices) {
      throw std::invalid_argument("graph segmentation: edge " + std::to_string(i) +
                                  " names a vertex >= " + std::to_string(num_vertices));
    }
    if (!std::isfinite(e.weight)) {
      throw std::invalid_argument("graph segmentation: edge " + std::to_string(i) +
                                  " has a weight that is not finite");
    }
    // -0 and +0 are equal weights, a tie: one key for both.
    keys[i] = internal::FloatKey(e.weight == 0 ? 0.0f : e.weight);
    min_key = std::min(min_key, keys[i]);
    max_key = std::max(max_key, keys[i]);
  }
  const float k = static_cast<float>(options.k);
  internal::Workspace ws;
  ws.forest.Reset(num_vertices, k);
  ws.coarse.Reset(min_key, max_key);
  for (const uint32_t key : keys) ws.coarse.Add(key);
  ws.coarse.set_edges(keys.size());
  internal::Segment(keys, EdgeList{edges}, k, options.min_size, ws);
  GraphPartition partition;
  internal::NumberComponents(ws.forest, [](uint32_t) { return true; }, &partition.component,
                             &partition.sizes);
  return partition;
}

}  // namespace matscan::segmentation
