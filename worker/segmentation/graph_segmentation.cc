#include "worker/segmentation/graph_segmentation.h"

#include <algorithm>
#include <array>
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

void SortByKey(LargeVector<uint64_t>& items, LargeVector<uint64_t>& scratch) {
  // Three passes of 11 bits cover the 32-bit key; 2,048 counters per pass fit
  // in L1 and the scatter has few enough streams to stay cache-friendly.
  constexpr int kBits = 11;
  constexpr int kBuckets = 1 << kBits;
  constexpr int kPasses = 3;
  const size_t n = items.size();
  if (n < 2) return;
  std::vector<std::array<uint32_t, kBuckets>> counts(kPasses);
  for (auto& c : counts) c.fill(0);
  for (const uint64_t item : items) {
    const uint32_t key = static_cast<uint32_t>(item >> 32);
    ++counts[0][key & (kBuckets - 1)];
    ++counts[1][(key >> kBits) & (kBuckets - 1)];
    ++counts[2][key >> (2 * kBits)];
  }
  scratch.resize(n);
  for (int pass = 0; pass < kPasses; ++pass) {
    std::array<uint32_t, kBuckets>& c = counts[pass];
    // A digit every key shares moves nothing: skip the pass.
    bool single = false;
    for (int b = 0; b < kBuckets; ++b) {
      if (c[b] == n) single = true;
      if (c[b] != 0) break;
    }
    if (single) continue;
    uint32_t offset = 0;
    for (int b = 0; b < kBuckets; ++b) {
      const uint32_t count = c[b];
      c[b] = offset;
      offset += count;
    }
    const int shift = 32 + pass * kBits;
    const uint64_t* src = items.data();
    uint64_t* dst = scratch.data();
    for (size_t i = 0; i < n; ++i) {
      const uint64_t item = src[i];
      dst[c[(item >> shift) & (kBuckets - 1)]++] = item;
    }
    items.swap(scratch);
  }
}

}  // namespace internal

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
  internal::LargeVector<uint64_t> sorted;
  sorted.reserve(edges.size());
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
    sorted.push_back(internal::PackEdge(e.weight, static_cast<uint32_t>(i)));
  }
  internal::LargeVector<uint64_t> scratch;
  internal::SortByKey(sorted, scratch);

  const float k = static_cast<float>(options.k);
  internal::Forest forest(num_vertices, k);
  internal::SegmentSorted(
      forest, sorted,
      [&](uint32_t id, uint32_t* a, uint32_t* b) {
        *a = edges[id].a;
        *b = edges[id].b;
      },
      k, options.min_size);
  GraphPartition partition;
  internal::NumberComponents(forest, [](uint32_t) { return true; }, &partition.component,
                             &partition.sizes);
  return partition;
}

}  // namespace matscan::segmentation
