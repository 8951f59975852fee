#pragma once
// Internal to matscan_segmentation: the shared machinery of graph_segmentation.cc
// and image_segmentation.cc. Not part of the public interface.
//
// The caller hands the core one 32-bit key per edge slot (the weight's
// order-preserving image, or kNoEdge for a slot without an edge; slot order
// is the order that breaks ties of weight) with a coarse histogram of the
// keys, and a graph object that names each slot's edge by a 32-bit payload.
// Segment then runs both phases of the algorithm in exactly the original
// order, edges by (weight, slot), without sorting every edge:
//
// - Stages and filtering (as in Osipov, Sanders and Singler's Filter-Kruskal).
//   An edge whose ends are already in one component can never do anything,
//   in either phase, since components only grow. So the lightest ~30% of
//   the edges go first; then the next band, and then the rest, each without
//   the edges that lie inside one component by then: after flattening the
//   forest, a comparison of two parents, in slot order (for images, raster
//   order, which reads the forest with spatial locality). About half of all
//   edges never reach the merge loop, nor need sorting.
// - Buckets. A stage's edges are counted into a few thousand fine buckets
//   and scattered, in slot order, then each bucket is sorted stably just
//   before the merge loop reaches it, while it is in L1/L2: counting passes
//   over a few hundred edges instead of passes over all of them in DRAM.
// - The min_size pass needs only the edges the merge loop rejected with
//   their ends in different components (a few per cent): every other edge
//   joins two vertices of one component by the end of the first phase.

#include <algorithm>
#include <bit>
#include <chrono>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <new>
#include <span>
#include <vector>

namespace matscan::segmentation::internal {

// Allocates large buffers on 2 MB boundaries and asks Linux for transparent
// huge pages (the system default here is "madvise"). The forest and the edge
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

// A buffer of trivially copyable T from AllocateLarge that is never
// initialised (a page is touched only when written) and keeps its capacity,
// so that a Workspace reused across calls faults its pages in once.
template <class T>
class Buffer {
 public:
  Buffer() = default;
  Buffer(const Buffer&) = delete;
  Buffer& operator=(const Buffer&) = delete;
  ~Buffer() { std::free(data_); }
  // At least n elements; the contents are unspecified after a call that grows.
  T* Reserve(size_t n) {
    if (n > capacity_) {
      std::free(data_);
      data_ = nullptr;
      capacity_ = 0;
      data_ = static_cast<T*>(AllocateLarge(std::max<size_t>(n, 1) * sizeof(T)));
      capacity_ = n;
    }
    return data_;
  }
  T* data() const { return data_; }

 private:
  T* data_ = nullptr;
  size_t capacity_ = 0;
};

// Order-preserving map of a finite float to uint32 (the usual sign flip):
// a < b  <=>  FloatKey(a) < FloatKey(b); -0 sorts just below +0 (so a
// caller whose weights may be -0 maps it to +0 first: they tie).
inline uint32_t FloatKey(float w) {
  const uint32_t bits = std::bit_cast<uint32_t>(w);
  return (bits & 0x80000000u) ? ~bits : (bits | 0x80000000u);
}
inline float KeyFloat(uint32_t key) {
  return std::bit_cast<float>((key & 0x80000000u) ? (key & 0x7fffffffu) : ~key);
}

// An edge in flight: key << 32 | payload.
inline uint32_t ItemKey(uint64_t item) { return static_cast<uint32_t>(item >> 32); }
inline uint32_t ItemPayload(uint64_t item) { return static_cast<uint32_t>(item); }
inline uint64_t Item(uint32_t key, uint32_t payload) { return (uint64_t{key} << 32) | payload; }

// The key of an empty slot: above every finite float's key (FloatKey of the
// largest finite float is 0xff7fffff).
inline constexpr uint32_t kNoEdge = 0xffffffffu;

// A histogram of the keys in 4096 bins over [min_key, max_key] (larger keys
// share the last bin), that Segment places its stages by, and the number of
// edges. The histogram may be of a sample of the edges (a few rows of an
// image): the stages need only roughly equal shares.
class Coarse {
 public:
  static constexpr int kBits = 12;
  static constexpr uint32_t kBins = 1u << kBits;

  void Reset(uint32_t min_key, uint32_t max_key) {
    base_ = min_key;
    shift_ = std::max(0, static_cast<int>(std::bit_width(max_key - min_key)) - kBits);
    std::fill(count_, count_ + kBins + 1, 0);
    sampled_ = edges_ = 0;
  }
  uint32_t Of(uint32_t key) const {
    return std::min((key < base_ ? 0 : key - base_) >> shift_, kBins - 1);
  }
  void Add(uint32_t key) {
    ++count_[Of(key)];
    ++sampled_;
  }
  // Adds the keys of n slots but kNoEdge (counted past the last bin).
  void AddSlots(const uint32_t* keys, size_t n) {
    const uint32_t base = base_;
    const int shift = shift_;
    size_t added = 0;
    for (size_t i = 0; i < n; ++i) {
      const uint32_t key = keys[i];
      const uint32_t bin = std::min((key < base ? 0 : key - base) >> shift, kBins - 1);
      ++count_[key == kNoEdge ? kBins : bin];
      added += key != kNoEdge;
    }
    sampled_ += added;
  }
  void set_edges(size_t edges) { edges_ = edges; }

  uint32_t Count(uint32_t bin) const { return count_[bin]; }
  size_t sampled() const { return sampled_; }  // the histogram's total
  size_t edges() const { return edges_; }      // all edges
  // The first key of a bin (kBins: past the last).
  uint64_t Start(uint32_t bin) const { return uint64_t{base_} + (uint64_t{bin} << shift_); }

 private:
  uint32_t base_ = 0;
  int shift_ = 0;
  uint32_t count_[kBins + 1] = {};
  size_t sampled_ = 0, edges_ = 0;
};

// Sorts n edges with keys in [lo, hi] by key, stably. Counting passes of at
// most 8 bits over the bits in which the keys can differ (skipping a digit
// all share): fast for the few hundred edges of a bucket, in L1. `tmp` and
// `rank` hold n entries.
void SortBucket(uint64_t* items, uint32_t n, uint32_t lo, uint32_t hi, uint64_t* tmp,
                uint32_t* rank);

// The disjoint-set forest with each root's size and merge threshold in one
// 12-byte record, so that testing an edge touches one cache line per end.
class Forest {
 public:
  void Reset(uint32_t n, float initial_threshold) {
    n_ = n;
    nodes_ = nodes_buffer_.Reserve(n);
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
  // Points every vertex straight at its root: afterwards, two vertices are
  // in one component exactly when their parents are equal. In memory order,
  // most parents met are flat already: a Find takes a step or two.
  void Flatten() {
    for (uint32_t x = 0; x < n_; ++x) {
      // Two steps cover a root, a flat parent and (mostly) an unflattened
      // one; the loop is for the rest.
      uint32_t r = nodes_[nodes_[x].parent].parent;
      if (__builtin_expect(nodes_[r].parent != r, 0)) r = Find(r);
      nodes_[x].parent = r;
    }
  }
  // Joins two roots; returns the new root. Union by size keeps trees shallow.
  uint32_t Join(uint32_t a, uint32_t b) {
    const uint32_t sa = nodes_[a].size, sb = nodes_[b].size;
    if (sa < sb) std::swap(a, b);
    nodes_[b].parent = a;
    nodes_[a].size = sa + sb;
    return a;
  }
  uint32_t Parent(uint32_t x) const { return nodes_[x].parent; }
  uint32_t Size(uint32_t root) const { return nodes_[root].size; }
  float& Threshold(uint32_t root) { return nodes_[root].threshold; }
  const void* Address(uint32_t x) const { return &nodes_[x]; }
  uint32_t size() const { return n_; }

 private:
  struct Node {
    uint32_t parent;
    uint32_t size;
    float threshold;
  };
  Buffer<Node> nodes_buffer_;
  Node* nodes_ = nullptr;
  uint32_t n_ = 0;
};

// Scratch memory of the core, kept between calls.
struct Workspace {
  Coarse coarse;
  Buffer<uint64_t> list;      // one stage's edges, slot order
  Buffer<uint64_t> heavy;     // the edges of the later stages that may still matter, slot order
  Buffer<uint64_t> items;     // one stage's edges, bucketed
  Buffer<uint64_t> rejected;  // what the merge loop refused, in order
  Buffer<uint64_t> tmp;       // bucket sort
  Buffer<uint32_t> rank;      // bucket sort
  std::vector<uint32_t> counts, offsets;
  std::vector<uint32_t> ids;   // the caller's, for numbering components
  Forest forest;
  double sort_seconds = 0;     // in the last Segment
};

// Runs both phases of the algorithm on the edges of `keys` (one per slot,
// kNoEdge for none), whose histogram is ws.coarse, into ws.forest, which
// must hold the graph's vertices (Reset by the caller). Graph provides
//   // Appends the edges of the slots with key < cut to `light` and the
//   // others (not kNoEdge) to `heavy`, as (key << 32 | payload), in slot
//   // order; returns how many went to light. Both have room for one more
//   // than they receive.
//   size_t Split(const uint32_t* keys, uint32_t cut, uint64_t* light, uint64_t* heavy) const;
//   void Ends(uint32_t payload, uint32_t* a, uint32_t* b) const;
// The arithmetic is the original program's, in float: a component's
// threshold is w + k / |C| at its last merge.
template <class Graph>
void Segment(std::span<const uint32_t> keys, const Graph& graph, float k, int min_size,
             Workspace& ws);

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

// ---------------------------------------------------------------------------
// Implementation.

namespace detail {

// The first phase over items[begin, end), already in order. Appends the
// edges it refuses whose ends are in different components to `rejected`.
template <class Graph>
size_t MergeRange(Forest& forest, const uint64_t* items, size_t begin, size_t end,
                  size_t prefetch_end, const Graph& graph, float k, uint64_t* rejected,
                  size_t num_rejected) {
  // Sorted edges visit vertices in no spatial order: fetch records ahead of
  // use so that the cache misses overlap. Two stages: the vertices' records
  // kFar edges ahead, and their parents' records (usually the roots) kNear
  // edges ahead, once the first arrived; the second pays only when the
  // forest is far larger than L2.
  constexpr size_t kFar = 32;
  constexpr size_t kNear = 16;
  const size_t near_end = forest.size() > (1u << 19) ? prefetch_end : 0;
  for (size_t i = begin; i < end; ++i) {
    if (i + kFar < prefetch_end) {
      uint32_t pa, pb;
      graph.Ends(ItemPayload(items[i + kFar]), &pa, &pb);
      __builtin_prefetch(forest.Address(pa), 1);
      __builtin_prefetch(forest.Address(pb), 1);
    }
    if (i + kNear < near_end) {
      uint32_t pa, pb;
      graph.Ends(ItemPayload(items[i + kNear]), &pa, &pb);
      __builtin_prefetch(forest.Address(forest.Parent(pa)), 1);
      __builtin_prefetch(forest.Address(forest.Parent(pb)), 1);
    }
    const uint64_t item = items[i];
    uint32_t va, vb;
    graph.Ends(ItemPayload(item), &va, &vb);
    const uint32_t a = forest.Find(va);
    const uint32_t b = forest.Find(vb);
    const float w = KeyFloat(ItemKey(item));
    // One branch instead of three: which way it goes is as good as random
    // in weight order, and mispredictions are what this loop is bound by.
    if ((a != b) & (w <= forest.Threshold(a)) & (w <= forest.Threshold(b))) {
      const uint32_t root = forest.Join(a, b);
      forest.Threshold(root) = w + k / static_cast<float>(forest.Size(root));
    } else {
      rejected[num_rejected] = item;  // kept only if its ends are apart
      num_rejected += a != b;
    }
  }
  return num_rejected;
}

// Buckets the n edges of `list` (slot order) into ws.items, then sorts and
// merges them bucket by bucket: each bucket is sorted just before the merge
// loop reaches it, a window ahead, so that it is still in cache.
template <class Graph>
size_t BucketAndMerge(Workspace& ws, const uint64_t* list, size_t n, const Graph& graph, float k,
                      size_t num_rejected) {
  if (n == 0) return num_rejected;
  using Clock = std::chrono::steady_clock;
  Clock::time_point t0 = Clock::now();
  uint32_t key_lo = 0xffffffffu, key_hi = 0;
  for (size_t i = 0; i < n; ++i) {
    key_lo = std::min(key_lo, ItemKey(list[i]));
    key_hi = std::max(key_hi, ItemKey(list[i]));
  }
  const uint32_t stage_lo = key_lo, stage_hi = key_hi;
  // Any buckets monotone in the key will do (the list is in slot order, and
  // bucketing and SortBucket are stable). The sparse tails (weights
  // concentrate in a few binary orders of magnitude) go to the first and the
  // last bucket, so that the others cover the crowded keys finely: by the
  // coarse histogram (of all edges), the keys below and above which 1/256 of
  // the stage's edges lie.
  const Coarse& coarse = ws.coarse;
  if (coarse.sampled() > 0) {
    // 1/256 of the stage, in sampled edges.
    const size_t tail = n * coarse.sampled() / coarse.edges() / 256;
    uint32_t lo = coarse.Of(key_lo), hi = coarse.Of(key_hi);
    for (size_t seen = 0; lo < hi && seen + coarse.Count(lo) <= tail;) seen += coarse.Count(lo++);
    for (size_t seen = 0; hi > lo && seen + coarse.Count(hi) <= tail;) seen += coarse.Count(hi--);
    key_lo = std::max<uint64_t>(key_lo, coarse.Start(lo));
    key_hi = std::max<uint64_t>(key_lo, std::min<uint64_t>(key_hi, coarse.Start(hi + 1) - 1));
  }
  // About n / 512 buckets, up to 2^15.
  const int count_bits = std::clamp(static_cast<int>(std::bit_width(n)) - 9, 0, 15);
  const int shift = std::max(0, static_cast<int>(std::bit_width(key_hi - key_lo)) - count_bits);
  const uint32_t count = ((key_hi - key_lo) >> shift) + 1;
  auto bucket_of = [key_lo, shift, count](uint32_t key) {
    const uint32_t d = key < key_lo ? 0 : key - key_lo;
    return std::min(d >> shift, count - 1);
  };
  // Counted, and scattered, as two halves in one loop, each with its own
  // write positions (the first half's first in every bucket): neighbouring
  // edges often share a bucket, and an increment waits for the last one's
  // store; two independent chains hide that.
  ws.counts.assign(2 * size_t{count}, 0);
  uint32_t* count0 = ws.counts.data();
  uint32_t* count1 = count0 + count;
  const size_t half = n / 2;
  for (size_t i = 0; i < half; ++i) {
    ++count0[bucket_of(ItemKey(list[i]))];
    ++count1[bucket_of(ItemKey(list[half + i]))];
  }
  if (n & 1) ++count1[bucket_of(ItemKey(list[n - 1]))];
  ws.offsets.resize(count + 1);
  uint32_t largest = 0, total = 0;
  for (uint32_t b = 0; b < count; ++b) {
    ws.offsets[b] = total;
    const uint32_t size = count0[b] + count1[b];
    count1[b] = total + count0[b];  // now the write positions
    count0[b] = total;
    total += size;
    largest = std::max(largest, size);
  }
  ws.offsets[count] = total;
  uint64_t* items = ws.items.Reserve(n);
  uint64_t* tmp = ws.tmp.Reserve(largest);
  uint32_t* rank = ws.rank.Reserve(largest);
  for (size_t i = 0; i < half; ++i) {
    items[count0[bucket_of(ItemKey(list[i]))]++] = list[i];
    items[count1[bucket_of(ItemKey(list[half + i]))]++] = list[half + i];
  }
  if (n & 1) items[count1[bucket_of(ItemKey(list[n - 1]))]++] = list[n - 1];

  constexpr size_t kWindow = 4096;
  constexpr size_t kLookahead = 32;
  size_t merged = 0, sorted = 0;
  uint32_t bucket = 0;
  while (merged < n) {
    if (merged > 0) t0 = Clock::now();
    while (bucket < count && sorted < merged + kWindow) {
      const uint32_t size = ws.offsets[bucket + 1] - ws.offsets[bucket];
      // The bucket's keys: [key_lo + b << shift, + 2^shift), but the first
      // and last take the tails.
      const uint64_t start = uint64_t{key_lo} + (uint64_t{bucket} << shift);
      const uint32_t lo = bucket == 0 ? stage_lo : static_cast<uint32_t>(start);
      const uint32_t hi = bucket + 1 == count ? stage_hi
                                              : static_cast<uint32_t>(start + (uint64_t{1} << shift) - 1);
      SortBucket(items + ws.offsets[bucket], size, lo, hi, tmp, rank);
      sorted += size;
      ++bucket;
    }
    ws.sort_seconds += std::chrono::duration<double>(Clock::now() - t0).count();
    const size_t stop = sorted == n ? n : std::max(merged + 1, sorted - kLookahead);
    num_rejected = MergeRange(ws.forest, items, merged, stop, sorted, graph, k,
                              ws.rejected.data(), num_rejected);
    merged = stop;
  }
  return num_rejected;
}

}  // namespace detail

template <class Graph>
void Segment(std::span<const uint32_t> keys, const Graph& graph, float k, int min_size,
             Workspace& ws) {
  Forest& forest = ws.forest;
  const Coarse& coarse = ws.coarse;
  ws.sort_seconds = 0;
  const size_t m = coarse.edges();
  const size_t sampled = coarse.sampled();
  if (m == 0) return;
  // The stages, as ranges of keys on bin boundaries: the lightest edges,
  // then bands of heavier ones, each filtered first. Where they end does
  // not change the result, only how many edges the filters drop: merging
  // happens mostly among the light edges, after which most heavier edges
  // lie inside one component.
  constexpr double kFractions[] = {0.3, 0.5};
  std::vector<uint32_t> cuts;  // stage s: keys in [cuts[s - 1], cuts[s])
  {
    size_t seen = 0, f = 0;
    for (uint32_t b = 0; b + 1 < Coarse::kBins && f < std::size(kFractions); ++b) {
      seen += coarse.Count(b);
      if (seen < kFractions[f] * sampled) continue;
      while (f < std::size(kFractions) && seen >= kFractions[f] * sampled) ++f;
      const uint64_t cut = coarse.Start(b + 1);
      if (cut >= kNoEdge) break;
      cuts.push_back(static_cast<uint32_t>(cut));
    }
    cuts.push_back(kNoEdge);
  }
  uint64_t* list = ws.list.Reserve(m + 1);
  ws.rejected.Reserve(m);
  uint64_t* heavy = ws.heavy.Reserve(m + 1);
  size_t n = graph.Split(keys.data(), cuts[0], list, heavy);
  size_t num_heavy = m - n;
  size_t num_rejected = detail::BucketAndMerge(ws, list, n, graph, k, 0);
  for (size_t s = 1; s < cuts.size() && num_heavy > 0; ++s) {
    // The filter: of the heavier edges, only those whose ends are in
    // different components now; those of this stage to `list`, the others
    // kept (branch-free: either goes to both, and two counts advance).
    forest.Flatten();
    const uint32_t cut = cuts[s];
    n = 0;
    size_t kept = 0;
    for (size_t i = 0; i < num_heavy; ++i) {
      const uint64_t item = heavy[i];
      uint32_t va, vb;
      graph.Ends(ItemPayload(item), &va, &vb);
      const size_t apart = forest.Parent(va) != forest.Parent(vb);
      const size_t now = apart & (ItemKey(item) < cut);
      list[n] = item;
      heavy[kept] = item;
      n += now;
      kept += apart - now;
    }
    num_heavy = kept;
    num_rejected = detail::BucketAndMerge(ws, list, n, graph, k, num_rejected);
  }

  if (min_size <= 1) return;
  // The second phase, over the rejected edges only, in order; their
  // records fetched ahead as in MergeRange.
  const uint64_t* rejected = ws.rejected.data();
  const uint32_t min = static_cast<uint32_t>(min_size);
  constexpr size_t kAhead = 16;
  for (size_t i = 0; i < num_rejected; ++i) {
    if (i + kAhead < num_rejected) {
      uint32_t pa, pb;
      graph.Ends(ItemPayload(rejected[i + kAhead]), &pa, &pb);
      __builtin_prefetch(forest.Address(pa), 1);
      __builtin_prefetch(forest.Address(pb), 1);
    }
    uint32_t va, vb;
    graph.Ends(ItemPayload(rejected[i]), &va, &vb);
    const uint32_t a = forest.Find(va);
    const uint32_t b = forest.Find(vb);
    if (a != b && (forest.Size(a) < min || forest.Size(b) < min)) forest.Join(a, b);
  }
}

}  // namespace matscan::segmentation::internal
