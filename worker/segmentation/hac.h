#pragma once
// Hierarchical agglomerative clustering of segmented regions (thesis ch. 5).
//
// Every region is a vector, its intensity strip: the mean colour of the
// region in each image of the stack, channels 0..1 (5.2.1). Clusters merge,
// closest pair first, while their linkage similarity is at least the
// threshold t.
//
// Distances between two strips x, y of n images (5.2.4):
//   ssd     SSD/n = sum_i |x_i - y_i|^2 / n   (eq. 5.2-5.3; x_i the RGB of image i)
//   cosine  1 - x.y / (|x| |y|)               (eq. 5.4-5.5; a zero strip has
//           similarity 0 with everything, itself included)
// Similarity, the scale t is on (the thesis's t = 0.85-0.90 for both):
//   cosine  1 - d;   ssd  1 - d / d_max, d_max = channels (3 for RGB), the
//   largest SSD/n of values in [0, 1].
// Linkage of clusters A and B (5.1):
//   complete  the largest distance between a region of A and one of B
//             (the strictest: one dissimilar pair keeps them apart)
//   average   the mean distance over region pairs, each region weighted by
//             its size (pixels), i.e. over pixel pairs; with equal sizes it
//             is UPGMA (scipy's "average")
//   centroid  the distance of the clusters' strips, each the size-weighted
//             mean of its regions' strips (eq. 5.1); not monotone: a later
//             merge can be closer than an earlier one
//
// Algorithm (hac.cc): one pass over all pairs (AVX2 and FMA where the CPU
// has them, else portable code giving the same bits). Complete and average
// linkage are reducible: clusters never span two components of the graph of
// region pairs within t, and each component is clustered by the
// nearest-neighbour chain, on the pairwise matrix (average linkage's merges
// write rows only, the columns are read back from them when needed), or
// for complete linkage on a sparse graph its pairs within t alone. Centroid: the pairwise matrix and Muellner's
// generic heap-based algorithm with Lance-Williams updates (for cosine,
// updates of the Gram matrix, which are linear in eq. 5.1). Every path
// gives the clusters of "always the closest pair" stopped at the threshold
// (the tests compare with a plain O(n^3) reference); memory is at most the
// n x n matrix, time in practice O(n^2). Ties between equal distances are
// broken deterministically; where a tie decides a merge, complete and
// average linkage can take another, equally close, pair than the reference.

#include <cstdint>
#include <string>
#include <vector>

namespace matscan::segmentation {

enum class Linkage { kComplete, kAverage, kCentroid };
enum class StripDistance { kSsd, kCosine };
const char* LinkageName(Linkage linkage);
const char* StripDistanceName(StripDistance distance);
bool ParseLinkage(const std::string& name, Linkage* linkage);
bool ParseStripDistance(const std::string& name, StripDistance* distance);

struct HacOptions {
  // Complete is the thesis's choice for its final results (Fig. 5-7) and the
  // strict one: over-merging is worse than under-merging.
  Linkage linkage = Linkage::kComplete;
  // 1 - cosine, the thesis's choice (Fig. 5-4). It is blind to brightness (a
  // dark region and a bright one lit alike have the same strip direction),
  // but SSD/n on the [0, 1] scale is blind to everything dark: the strips of
  // a light-spin stack are mostly dark, so whole materials fall within SSD/n
  // 0.3 of each other. On the rendered light-spin shoe
  // (tests/segmentation/rendered_stack_test.cc) SSD/n at 0.90 puts 31% of the
  // pixels in clusters of another material, cosine 4.7% (the segmentation
  // alone 1.5%). A zero strip has similarity 0 to every strip.
  StripDistance distance = StripDistance::kCosine;
  // Clusters merge while their linkage similarity is >= threshold. 0.90 is
  // the strict end of the thesis's 0.85-0.90.
  double threshold = 0.90;
  // The pairwise matrix needs 8 n (n - 1) / 2 bytes; refuse beyond this.
  uint64_t max_matrix_bytes = uint64_t{8} << 30;

  // Empty when valid, else one line naming the field and the constraint.
  std::string Check() const;
};

struct HacInput {
  // Regions, and values per strip (images x channels).
  int num_regions = 0;
  int dims = 0;
  // Values per image: 3 for RGB strips. dims must be a multiple of it.
  int channels = 3;
  // num_regions x dims, row-major; finite, in [0, 1] for the SSD scale to mean
  // what the threshold says.
  std::vector<double> strips;
  // Region sizes (pixels), > 0; they weight eq. 5.1 and average linkage.
  std::vector<double> sizes;
};

struct HacMerge {
  // Cluster ids as scipy numbers them: 0..n-1 the regions, n + m the cluster
  // made by merge m.
  uint32_t a = 0;
  uint32_t b = 0;
  double distance = 0;
  double similarity = 0;
  // Regions in the merged cluster.
  uint32_t regions = 0;
};

enum class HacStatus { kOk, kBadInput, kTooLarge };

struct HacResult {
  HacStatus status = HacStatus::kBadInput;
  std::string message;
  // Cluster of every region, 0..num_clusters-1, numbered in order of their
  // lowest region.
  std::vector<uint32_t> cluster_of_region;
  uint32_t num_clusters = 0;
  // The merges in the order made (the dendrogram up to the threshold).
  std::vector<HacMerge> merges;
  double seconds = 0;

  bool ok() const { return status == HacStatus::kOk; }
};

// Clusters the regions. Bad input (sizes or strips of the wrong length,
// non-finite values, sizes <= 0, dims not a multiple of channels) gives
// kBadInput; a matrix above max_matrix_bytes gives kTooLarge. Throws
// std::invalid_argument only when `options` fails Check().
HacResult ClusterRegions(const HacInput& input, const HacOptions& options);

// The distance of two strips, and the similarity of a distance, as defined
// above. `channels` values per image.
double StripDistanceOf(const double* x, const double* y, int dims, int channels, StripDistance distance);
double SimilarityOf(double distance, int channels, StripDistance kind);
// The largest distance that still merges at similarity threshold t.
double DistanceThreshold(double threshold, int channels, StripDistance kind);

// Testing: with `portable`, the pair and row kernels take their portable
// (non-AVX2) code even where the CPU has AVX2 and FMA. Both give the same
// bits; the tests check it. Not thread-safe against concurrent ClusterRegions calls.
void SetHacPortableKernelsForTesting(bool portable);

}  // namespace matscan::segmentation
