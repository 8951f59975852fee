#pragma once
// A disjoint-set forest over 0..n-1 as a parent array, with path halving.
// (The Felzenszwalb core keeps its own, packed with each root's size and
// threshold for its inner loop: worker/segmentation/felzenszwalb_core.h.)

#include <cstdint>
#include <numeric>
#include <vector>

namespace matscan::segmentation {

// The root of x's set; every other node on the way skips to its grandparent.
inline uint32_t FindRoot(std::vector<uint32_t>& parent, uint32_t x) {
  while (parent[x] != x) x = parent[x] = parent[parent[x]];
  return x;
}

struct UnionFind {
  explicit UnionFind(size_t n) : parent(n) { std::iota(parent.begin(), parent.end(), 0u); }
  uint32_t Find(uint32_t x) { return FindRoot(parent, x); }
  std::vector<uint32_t> parent;
};

}  // namespace matscan::segmentation
