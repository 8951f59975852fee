#pragma once
// Internal to matscan_segmentation: the shared machinery of graph_segmentation.cc
// and image_segmentation.cc. Not part of the public interface.
//
// Edges travel as one 64-bit word each: the weight's order-preserving key in
// the high 32 bits, the edge's id in the low 32 bits. Sorting the words by
// their high half with a stable LSD radix sort gives the edges in (weight,
// id) order without a comparison sort: edge sorting is most of the original
// program's run time, and a comparison sort of n edges costs ~log2(n) passes
// over them where this costs three.

#include <bit>
#include <cstdint>
#include <cstdlib>
#include <new>
#include <span>
#include <vector>

namespace matscan::segmentation::internal {

// Allocates large buffers on 2 MB boundaries and asks Linux for transparent
// huge pages (the system default here is "madvise"). The forest and the sort
// buffers are accessed at random over tens of MB: with 4 KB pages nearly
// every access is also a TLB miss.
void* AllocateLarge(size_t bytes);
template <class T>
struct LargeAllocator {
  using value_type = T;
  LargeAllocator() = default;
  template <class U>
  LargeAllocator(const LargeAllocator<U>&) {}
  T* allocate(size_t n) { return static_cast<T*>(AllocateLarge(n * sizeof(T))); }
  void deallocate(T* p, size_t) { std::free(p); }
  template <class U>
  bool operator==(const LargeAllocator<U>&) const { return true; }
};
template <class T>
using LargeVector = std::vector<T, LargeAllocator<T>>;

// Order-preserving map of a finite float to uint32 (the usual sign flip):
// a < b  <=>  FloatKey(a) < FloatKey(b); -0 sorts just below +0.
inline uint32_t FloatKey(float w) {
  const uint32_t bits = std::bit_cast<uint32_t>(w);
  return (bits & 0x80000000u) ? ~bits : (bits | 0x80000000u);
}
inline float KeyFloat(uint32_t key) {
  return std::bit_cast<float>((key & 0x80000000u) ? (key & 0x7fffffffu) : ~key);
}
inline uint64_t PackEdge(float w, uint32_t id) { return (uint64_t{FloatKey(w)} << 32) | id; }
inline uint32_t EdgeId(uint64_t packed) { return static_cast<uint32_t>(packed); }
inline float EdgeWeight(uint64_t packed) { return KeyFloat(static_cast<uint32_t>(packed >> 32)); }

// Sorts `items` by their high 32 bits, stably (equal keys keep their order).
// `scratch` is resized as needed and its contents are unspecified afterwards.
void SortByKey(LargeVector<uint64_t>& items, LargeVector<uint64_t>& scratch);

// The disjoint-set forest with each root's size and merge threshold in one
// 12-byte record, so that testing an edge touches one cache line per end.
class Forest {
 public:
  Forest(uint32_t n, float initial_threshold) : nodes_(n) {
    for (uint32_t i = 0; i < n; ++i) nodes_[i] = {i, 1, initial_threshold};
  }
  uint32_t Find(uint32_t x) {
    // Path halving: every other node on the path skips to its grandparent.
    while (nodes_[x].parent != x) {
      nodes_[x].parent = nodes_[nodes_[x].parent].parent;
      x = nodes_[x].parent;
    }
    return x;
  }
  // Joins two roots; returns the new root. Union by size keeps trees shallow.
  uint32_t Join(uint32_t a, uint32_t b) {
    if (nodes_[a].size < nodes_[b].size) std::swap(a, b);
    nodes_[b].parent = a;
    nodes_[a].size += nodes_[b].size;
    return a;
  }
  uint32_t Parent(uint32_t x) const { return nodes_[x].parent; }
  uint32_t Size(uint32_t root) const { return nodes_[root].size; }
  float& Threshold(uint32_t root) { return nodes_[root].threshold; }
  const void* Address(uint32_t x) const { return &nodes_[x]; }
  uint32_t size() const { return static_cast<uint32_t>(nodes_.size()); }

 private:
  struct Node {
    uint32_t parent;
    uint32_t size;
    float threshold;
  };
  LargeVector<Node> nodes_;
};

// Runs both phases of the algorithm over edges already in (weight, id)
// order. `ends(id, &a, &b)` gives an edge's vertices. The arithmetic is the
// original program's, in float: threshold = w + k / |C|.
template <class Ends>
void SegmentSorted(Forest& forest, std::span<const uint64_t> sorted, Ends ends, float k,
                   int min_size) {
  // Sorted edges visit vertices in no spatial order: fetch records ahead of
  // use so that the cache misses overlap.
  // Two stages: the vertices' records kFar edges ahead, and their parents'
  // records (usually the roots) kNear edges ahead, once the first arrived.
  constexpr size_t kFar = 32;
  constexpr size_t kNear = 16;
  const size_t m = sorted.size();
  for (size_t i = 0; i < m; ++i) {
    if (i + kFar < m) {
      uint32_t pa, pb;
      ends(EdgeId(sorted[i + kFar]), &pa, &pb);
      __builtin_prefetch(forest.Address(pa), 1);
      __builtin_prefetch(forest.Address(pb), 1);
    }
    if (i + kNear < m) {
      uint32_t pa, pb;
      ends(EdgeId(sorted[i + kNear]), &pa, &pb);
      __builtin_prefetch(forest.Address(forest.Parent(pa)), 1);
      __builtin_prefetch(forest.Address(forest.Parent(pb)), 1);
    }
    uint32_t va, vb;
    ends(EdgeId(sorted[i]), &va, &vb);
    const uint32_t a = forest.Find(va);
    const uint32_t b = forest.Find(vb);
    const float w = EdgeWeight(sorted[i]);
    // One branch instead of three: which way it goes is as good as random
    // in weight order, and mispredictions are what this loop is bound by.
    if ((a != b) & (w <= forest.Threshold(a)) & (w <= forest.Threshold(b))) {
      const uint32_t root = forest.Join(a, b);
      forest.Threshold(root) = w + k / static_cast<float>(forest.Size(root));
    }
  }
  if (min_size <= 1) return;

  // Components only grow, so an edge between two vertices whose components
  // already have min_size vertices can never join anything in this pass:
  // flag the vertices of small components once and skip every other edge
  // without touching the forest.
  const uint32_t n = forest.size();
  std::vector<uint8_t> small(n);
  for (uint32_t v = 0; v < n; ++v) small[v] = forest.Size(forest.Find(v)) < static_cast<uint32_t>(min_size);
  for (size_t i = 0; i < m; ++i) {
    uint32_t va, vb;
    ends(EdgeId(sorted[i]), &va, &vb);
    if (!small[va] && !small[vb]) continue;
    const uint32_t a = forest.Find(va);
    const uint32_t b = forest.Find(vb);
    if (a != b && (forest.Size(a) < static_cast<uint32_t>(min_size) ||
                   forest.Size(b) < static_cast<uint32_t>(min_size))) {
      forest.Join(a, b);
    }
  }
}

// Numbers the components 0.. in order of their smallest vertex (the vertices
// for which `keep(v)` is false get kNone and are not counted); fills sizes.
inline constexpr uint32_t kNone = 0xffffffffu;
template <class Keep>
void NumberComponents(Forest& forest, Keep keep, std::vector<uint32_t>* component,
                      std::vector<uint32_t>* sizes) {
  const uint32_t n = forest.size();
  std::vector<uint32_t> id_of_root(n, kNone);
  component->assign(n, kNone);
  sizes->clear();
  for (uint32_t v = 0; v < n; ++v) {
    if (!keep(v)) continue;
    const uint32_t r = forest.Find(v);
    if (id_of_root[r] == kNone) {
      id_of_root[r] = static_cast<uint32_t>(sizes->size());
      sizes->push_back(0);
    }
    (*component)[v] = id_of_root[r];
    ++(*sizes)[id_of_root[r]];
  }
}

}  // namespace matscan::segmentation::internal
