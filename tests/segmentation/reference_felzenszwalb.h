#pragma once
// A deliberately plain implementation of Felzenszwalb and Huttenlocher's
// segmentation, written from the paper and the structure of its authors'
// program (segment-image.h, segment-graph.h, filter.h, disjoint-set.h):
// per-channel float images, a transposing two-pass convolution, an array of
// {a, b, w} edges, a sorted pass with a union-by-rank forest, a min_size
// pass. Only the sort differs from that program: std::stable_sort instead of
// std::sort, because std::sort leaves ties in an unspecified order and the
// library defines them (graph_segmentation.h). No speed tricks: it is the
// yardstick the fast code is compared with.

#include <cstdint>
#include <vector>

#include "worker/segmentation/image.h"

namespace matscan::segmentation::reference {

struct Edge {
  int a;
  int b;
  float w;
};

// Segments a graph; returns a representative vertex per vertex.
std::vector<int> SegmentGraph(int num_vertices, std::vector<Edge> edges, float c, int min_size);

// Segments one RGB image the way the original program does; returns labels
// 1..R numbered in raster order of their first pixel (as the library does).
std::vector<uint32_t> SegmentImage(const RgbImage& image, float sigma, float c, int min_size);

// The image-stack extension (thesis ch. 4), as plainly: every image smoothed
// as above, the difference of each edge in each image, a pixel skipped in an
// image when a pixel within the Gaussian's reach is dark (max channel <=
// skip_dark) or bright (>= skip_bright) there, the metric over the kept
// images (mean in image order, median by sorting, max), all images when none
// is kept. metric: 0 mean, 1 median, 2 max.
std::vector<uint32_t> SegmentStack(const std::vector<RgbImage>& images, float sigma, float c, int min_size,
                                   int metric, int skip_dark, int skip_bright);

// Numbers representatives 1..R in order of first appearance.
std::vector<uint32_t> Canonical(const std::vector<int>& representative);

}  // namespace matscan::segmentation::reference
