#pragma once
// Felzenszwalb-Huttenlocher graph segmentation ("Efficient Graph-Based Image
// Segmentation", IJCV 2004; thesis 2.1.2) over any graph: the pixels of an
// image (image_segmentation.h) or, later, the vertices of a triangle mesh
// (thesis ch. 8, Method 2).
//
// Edges are processed in non-decreasing weight order; two components C1, C2
// joined by an edge of weight w merge when w <= Int(C) + k/|C| for both, where
// Int(C) is the largest weight that merged into C (the original program keeps
// this as one float threshold per component: w + k/|C| at its last merge).
// Afterwards, in the same edge order, every edge whose ends lie in different
// components, one of them smaller than min_size vertices, joins them.
//
// Ties. The original program sorts with std::sort, which leaves equal weights
// in an unspecified order. The merge phase does not depend on that order (at
// one weight level, exactly the components whose threshold admits the weight
// merge, along the tied edges), but the min_size pass does. Here ties are
// broken by the edge's position in the input, i.e. the sort is stable: the
// partition is a function of the graph alone.

#include <cstdint>
#include <span>
#include <string>
#include <vector>

namespace matscan::segmentation {

struct GraphSegmentationOptions {
  // The scale parameter k of the threshold function k/|C|: larger k prefers
  // larger components. The thesis uses k = 10 for its stack results.
  double k = 10;
  // Components smaller than this (in vertices) are merged into a neighbour
  // afterwards; 0 or 1 disables the pass.
  int min_size = 20;

  // Empty when valid, else one line naming the field and the constraint.
  std::string Check() const;
};

struct GraphEdge {
  uint32_t a = 0;
  uint32_t b = 0;
  // Dissimilarity of a and b; any finite value (NaN and infinities are
  // rejected).
  float weight = 0;
};

struct GraphPartition {
  // Component of every vertex, 0..num_components-1, numbered in order of
  // their smallest vertex.
  std::vector<uint32_t> component;
  // Vertices per component.
  std::vector<uint32_t> sizes;
  uint32_t num_components() const { return static_cast<uint32_t>(sizes.size()); }
};

// Segments a graph of `num_vertices` vertices. Self-loops are allowed and
// ignored; parallel edges are allowed. Throws std::invalid_argument when
// `options` fails Check(), an edge names a vertex >= num_vertices, a weight
// is not finite, or there are 2^32 edges or more.
GraphPartition SegmentGraph(uint32_t num_vertices, std::span<const GraphEdge> edges,
                            const GraphSegmentationOptions& options);

}  // namespace matscan::segmentation
