// HAC: hand-computed cases for every linkage and distance, and exactly the
// clusters of the plain O(n^3) reference on random inputs.

#include <gtest/gtest.h>

#include <algorithm>
#include <cstring>
#include <random>
#include <string>

#include "tests/segmentation/reference_hac.h"
#include "worker/segmentation/hac.h"

namespace matscan::segmentation {
namespace {

// One value per "image" (channels = 1), so distances are easy by hand:
// SSD/n of 1-D points a, b is (a - b)^2; the SSD similarity is 1 - d.
HacInput Line(const std::vector<double>& x, const std::vector<double>& sizes) {
  HacInput in;
  in.num_regions = static_cast<int>(x.size());
  in.dims = 1;
  in.channels = 1;
  in.strips = x;
  in.sizes = sizes;
  return in;
}

// The same clusters and merges, the merge distances bit for bit.
void SameMergesBitForBit(const HacResult& x, const HacResult& y, const std::string& what) {
  ASSERT_EQ(x.cluster_of_region, y.cluster_of_region) << what;
  ASSERT_EQ(x.merges.size(), y.merges.size()) << what;
  for (size_t m = 0; m < x.merges.size(); ++m) {
    ASSERT_EQ(x.merges[m].a, y.merges[m].a) << what << " merge " << m;
    ASSERT_EQ(x.merges[m].b, y.merges[m].b) << what << " merge " << m;
    // Bit-identical, not merely close.
    ASSERT_EQ(std::memcmp(&x.merges[m].distance, &y.merges[m].distance, sizeof(double)), 0) << what << " merge " << m;
  }
}

// Clustered random strips: `centres` random centres (values uniform in
// [centre_lo, centre_hi]), each region one of them plus uniform noise of
// width `spread` (drawn in [spread_lo, spread_hi] once, after the centres),
// clamped to [0, 1]; sizes 1..max_size. Draws from `rng` in that order.
struct Clusters {
  int n, images, centres;
  double spread_lo, spread_hi;
  int max_size;
  double centre_lo = 0, centre_hi = 1;
};
HacInput ClusteredInput(std::mt19937_64& rng, const Clusters& c) {
  std::uniform_real_distribution<double> u(0, 1);
  HacInput in;
  in.num_regions = c.n;
  in.dims = 3 * c.images;
  std::vector<double> centre(size_t(c.centres) * in.dims);
  for (double& v : centre) v = c.centre_lo + (c.centre_hi - c.centre_lo) * u(rng);
  const double spread = c.spread_hi > c.spread_lo ? c.spread_lo + (c.spread_hi - c.spread_lo) * u(rng) : c.spread_lo;
  for (int r = 0; r < c.n; ++r) {
    const int k = static_cast<int>(rng() % c.centres);
    for (int j = 0; j < in.dims; ++j) {
      in.strips.push_back(std::clamp(centre[size_t(k) * in.dims + j] + spread * (u(rng) - 0.5), 0.0, 1.0));
    }
    in.sizes.push_back(1 + static_cast<double>(rng() % c.max_size));
  }
  return in;
}

HacResult Cluster(const HacInput& in, Linkage l, StripDistance d, double t) {
  HacOptions o;
  o.linkage = l;
  o.distance = d;
  o.threshold = t;
  HacResult r = ClusterRegions(in, o);
  EXPECT_TRUE(r.ok()) << r.message;
  return r;
}

TEST(HacByHand, CompleteSsd) {
  // Points 0, 0.3, 0.5 (sizes 1): d(0,.3)=.09 d(.3,.5)=.04 d(0,.5)=.25.
  // First merge {.3,.5} at .04; then complete({0},{.3,.5}) = max(.09,.25) = .25.
  const HacInput in = Line({0.0, 0.3, 0.5}, {1, 1, 1});
  HacResult r = Cluster(in, Linkage::kComplete, StripDistance::kSsd, 0.8);  // t_d = .2
  EXPECT_EQ(r.num_clusters, 2u);
  EXPECT_EQ(r.cluster_of_region, (std::vector<uint32_t>{0, 1, 1}));
  ASSERT_EQ(r.merges.size(), 1u);
  EXPECT_NEAR(r.merges[0].distance, 0.04, 1e-12);
  EXPECT_NEAR(r.merges[0].similarity, 0.96, 1e-12);
  EXPECT_EQ(r.merges[0].a, 1u);
  EXPECT_EQ(r.merges[0].b, 2u);
  r = Cluster(in, Linkage::kComplete, StripDistance::kSsd, 0.75);  // t_d = .25: all merge
  EXPECT_EQ(r.num_clusters, 1u);
  ASSERT_EQ(r.merges.size(), 2u);
  EXPECT_NEAR(r.merges[1].distance, 0.25, 1e-12);
  EXPECT_EQ(r.merges[1].b, 3u);  // the cluster made by merge 0
  EXPECT_EQ(r.merges[1].regions, 3u);
}

TEST(HacByHand, AverageSsdWeighsBySize) {
  // {.3,.5} first (.04). average({0}, {.3 (size 3), .5 (size 1)})
  // = (3 * .09 + 1 * .25) / 4 = .13; unweighted it would be .17.
  const HacInput in = Line({0.0, 0.3, 0.5}, {1, 3, 1});
  HacResult r = Cluster(in, Linkage::kAverage, StripDistance::kSsd, 1 - 0.15);
  EXPECT_EQ(r.num_clusters, 1u);
  ASSERT_EQ(r.merges.size(), 2u);
  EXPECT_NEAR(r.merges[1].distance, 0.13, 1e-12);
  r = Cluster(in, Linkage::kAverage, StripDistance::kSsd, 1 - 0.12);
  EXPECT_EQ(r.num_clusters, 2u);
}

TEST(HacByHand, CentroidSsdUsesSizeWeightedStrips) {
  // {.3 (size 3), .5 (size 1)} -> centroid (.9 + .5) / 4 = .35 (eq. 5.1);
  // d(0, .35) = .1225 (the unweighted centroid .4 would give .16).
  const HacInput in = Line({0.0, 0.3, 0.5}, {1, 3, 1});
  HacResult r = Cluster(in, Linkage::kCentroid, StripDistance::kSsd, 1 - 0.125);
  EXPECT_EQ(r.num_clusters, 1u);
  ASSERT_EQ(r.merges.size(), 2u);
  EXPECT_NEAR(r.merges[1].distance, 0.1225, 1e-12);
  r = Cluster(in, Linkage::kCentroid, StripDistance::kSsd, 1 - 0.12);
  EXPECT_EQ(r.num_clusters, 2u);
}

TEST(HacByHand, SsdIsMeanOverImagesOfRgbSquaredDistance) {
  // Two regions, two RGB images: differences (0.5,0,0) and (0,0,0.5):
  // SSD = .5, SSD/n = .25, similarity = 1 - .25 / 3.
  HacInput in;
  in.num_regions = 2;
  in.dims = 6;
  in.strips = {0.5, 0, 0, 0, 0, 0.5, 0, 0, 0, 0, 0, 0};
  in.sizes = {1, 1};
  HacResult r = Cluster(in, Linkage::kComplete, StripDistance::kSsd, 1 - 0.25 / 3);
  ASSERT_EQ(r.merges.size(), 1u);
  EXPECT_NEAR(r.merges[0].distance, 0.25, 1e-12);
  EXPECT_NEAR(r.merges[0].similarity, 1 - 0.25 / 3, 1e-12);
  EXPECT_EQ(Cluster(in, Linkage::kComplete, StripDistance::kSsd, 1 - 0.24 / 3).num_clusters, 2u);
}

// Cosine on 2-D strips (channels 1, two images): unit vectors at angles.
HacInput Angles(const std::vector<double>& degrees, const std::vector<double>& sizes) {
  HacInput in;
  in.num_regions = static_cast<int>(degrees.size());
  in.dims = 2;
  in.channels = 1;
  for (double a : degrees) {
    in.strips.push_back(std::cos(a * M_PI / 180));
    in.strips.push_back(std::sin(a * M_PI / 180));
  }
  in.sizes = sizes;
  return in;
}

TEST(HacByHand, CosineLinkages) {
  // 0, 20, 50 degrees. cos distances: d(0,20) = 1-cos20 = .0603,
  // d(20,50) = .1340, d(0,50) = 1-cos50 = .3572.
  const HacInput in = Angles({0, 20, 50}, {1, 1, 2});
  const double c20 = 1 - std::cos(20 * M_PI / 180), c30 = 1 - std::cos(30 * M_PI / 180),
               c50 = 1 - std::cos(50 * M_PI / 180);
  // complete: {0,20} at c20; then max(c50, c30) = c50.
  HacResult r = Cluster(in, Linkage::kComplete, StripDistance::kCosine, 1 - c50);
  ASSERT_EQ(r.merges.size(), 2u);
  EXPECT_NEAR(r.merges[0].distance, c20, 1e-12);
  EXPECT_NEAR(r.merges[1].distance, c50, 1e-12);
  EXPECT_EQ(Cluster(in, Linkage::kComplete, StripDistance::kCosine, 1 - c50 + 1e-9).num_clusters, 2u);
  // average: (1 * c50 + 1 * c30) / 2 (sizes of 0 and 20 are 1 each).
  r = Cluster(in, Linkage::kAverage, StripDistance::kCosine, 0);
  ASSERT_EQ(r.merges.size(), 2u);
  EXPECT_NEAR(r.merges[1].distance, (c50 + c30) / 2, 1e-12);
  // centroid: the merged strip is the mean of the unit vectors at 0 and 20,
  // pointing at 10 degrees; its cosine distance to 50 degrees is 1 - cos 40.
  r = Cluster(in, Linkage::kCentroid, StripDistance::kCosine, 0);
  ASSERT_EQ(r.merges.size(), 2u);
  EXPECT_NEAR(r.merges[1].distance, 1 - std::cos(40 * M_PI / 180), 1e-12);
}

TEST(HacByHand, ZeroStripIsDissimilarToEverything) {
  HacInput in = Line({0.0, 0.0}, {1, 1});
  in.dims = 1;
  EXPECT_EQ(Cluster(in, Linkage::kComplete, StripDistance::kCosine, 0.0).num_clusters, 1u);  // t_d = 1
  EXPECT_EQ(Cluster(in, Linkage::kComplete, StripDistance::kCosine, 0.01).num_clusters, 2u);
  EXPECT_EQ(Cluster(in, Linkage::kComplete, StripDistance::kSsd, 1.0).num_clusters, 1u);  // SSD 0: identical
}

TEST(HacByHand, CentroidCanInvert) {
  // An equilateral-ish triangle: after the first merge the centroid is
  // closer to the third point than the first merge distance (an inversion);
  // it still merges, as "always the closest pair" says.
  HacInput in;
  in.num_regions = 3;
  in.dims = 2;
  in.channels = 1;
  in.strips = {0, 0, 0.5, 0, 0.25, 0.43};
  in.sizes = {1, 1, 1};
  const HacResult r = Cluster(in, Linkage::kCentroid, StripDistance::kSsd, 1 - 0.13);
  ASSERT_EQ(r.merges.size(), 2u);
  EXPECT_LT(r.merges[1].distance, r.merges[0].distance);
}

TEST(Hac, MatchesReferenceOnRandomInputs) {
  std::mt19937_64 rng(3);
  const Linkage linkages[] = {Linkage::kComplete, Linkage::kAverage, Linkage::kCentroid};
  const StripDistance distances[] = {StripDistance::kSsd, StripDistance::kCosine};
  int compared = 0, nontrivial = 0;
  for (int trial = 0; trial < 31; ++trial) {
    // Clustered data: a few centres with noise, so thresholds cut through
    // the interesting part of the dendrogram. The last trials have long
    // strips (32 and 100 images: 96 and 300 values, like the benchmark).
    const int n = 5 + static_cast<int>(rng() % 45);
    const int images = trial < 25 ? 1 + static_cast<int>(rng() % 6) : trial % 2 ? 32 : 100;
    const int centres = 1 + static_cast<int>(rng() % 6);
    const HacInput in = ClusteredInput(rng, {n, images, centres, 0.05, 0.25, 500});
    for (Linkage l : linkages) {
      for (StripDistance d : distances) {
        for (double t : {0.5, 0.8, 0.85, 0.9, 0.95, 0.99}) {
          HacOptions o;
          o.linkage = l;
          o.distance = d;
          o.threshold = t;
          const HacResult fast = ClusterRegions(in, o);
          ASSERT_TRUE(fast.ok());
          const std::vector<uint32_t> ref = reference::Hac(in, o);
          ASSERT_EQ(fast.cluster_of_region, ref)
              << "trial " << trial << " " << LinkageName(l) << " " << StripDistanceName(d) << " t " << t;
          // The condensed-triangle path, taken when the square matrix does
          // not fit the budget, must agree as well.
          o.max_matrix_bytes = uint64_t(n) * (n - 1) / 2 * sizeof(double);
          const HacResult condensed = ClusterRegions(in, o);
          ASSERT_TRUE(condensed.ok()) << condensed.message;
          ASSERT_EQ(condensed.cluster_of_region, ref) << "condensed, trial " << trial;
          // The merge list is a dendrogram: every merge joins two clusters
          // that exist and were not merged yet; for complete and average
          // linkage the distances never decrease.
          std::vector<uint8_t> alive(size_t(n) + fast.merges.size(), 0);
          std::fill(alive.begin(), alive.begin() + n, 1);
          for (size_t m = 0; m < fast.merges.size(); ++m) {
            const HacMerge& g = fast.merges[m];
            ASSERT_LT(g.a, n + m);
            ASSERT_LT(g.b, n + m);
            ASSERT_TRUE(alive[g.a] && alive[g.b]) << "merge " << m;
            alive[g.a] = alive[g.b] = 0;
            alive[n + m] = 1;
            if (m > 0 && l != Linkage::kCentroid) {
              ASSERT_GE(g.distance, fast.merges[m - 1].distance);
            }
          }
          EXPECT_EQ(fast.merges.size(), size_t(n) - fast.num_clusters);
          ++compared;
          nontrivial += fast.num_clusters > 1 && fast.num_clusters < static_cast<uint32_t>(n);
        }
      }
    }
  }
  // The comparisons must have cut dendrograms, not only all-or-nothing.
  EXPECT_GT(nontrivial, compared / 3);
}

// Complete linkage on a sparse graph of pairs within t_d (many small,
// tight groups: the path that keeps only those pairs and needs no matrix)
// against the reference, also with region sizes that differ.
TEST(Hac, CompleteLinkageOnSparseGraphsMatchesReference) {
  std::mt19937_64 rng(5);
  int nontrivial = 0;
  for (int trial = 0; trial < 8; ++trial) {
    const int n = trial < 4 ? 60 : 150, images = 1 + static_cast<int>(rng() % 6);
    const HacInput in = ClusteredInput(rng, {n, images, n / 5, 0.02, 0.10, 50});
    for (StripDistance d : {StripDistance::kSsd, StripDistance::kCosine}) {
      for (double t : {0.95, 0.98, 0.99, 0.995, 0.999}) {
        HacOptions o;
        o.linkage = Linkage::kComplete;
        o.distance = d;
        o.threshold = t;
        const HacResult fast = ClusterRegions(in, o);
        ASSERT_TRUE(fast.ok());
        ASSERT_EQ(fast.cluster_of_region, reference::Hac(in, o))
            << "trial " << trial << " " << StripDistanceName(d) << " t " << t;
        nontrivial += fast.num_clusters > 1 && fast.num_clusters < static_cast<uint32_t>(n) - 1;
      }
    }
  }
  EXPECT_GT(nontrivial, 40);
}

// Inputs dense enough for the n x n matrix and large enough for several
// tiles of 64 x 64 pairs: complete linkage switches from the sparse graph to
// the matrix part-way through the pair pass (the tiles finished by then are
// mirrored at the switch), and average linkage writes a merge's values into
// its row only (the columns are taken from the merged rows when a row is
// next needed). Both give the reference's clusters, and bit for bit the
// merges of the condensed triangle, which keeps one copy of every value.
TEST(Hac, DenseMatrixPathsMatchTheCondensedTriangleAndTheReference) {
  std::mt19937_64 rng(17);
  struct Shape {
    int n, images;
    bool reference;  // the O(n^3) reference is slow beyond a few hundred
  };
  for (const Shape shape : {Shape{200, 6, true}, Shape{700, 2, false}}) {
    const HacInput in =
        ClusteredInput(rng, {shape.n, shape.images, std::max(3, shape.n / 30), 0.4, 0.4, 20, 0.1, 0.9});
    for (Linkage l : {Linkage::kComplete, Linkage::kAverage}) {
      for (StripDistance d : {StripDistance::kSsd, StripDistance::kCosine}) {
        for (double t : {0.9, 0.95}) {
          HacOptions o;
          o.linkage = l;
          o.distance = d;
          o.threshold = t;
          const std::string what = std::to_string(shape.n) + "x" + std::to_string(in.dims) + " " + LinkageName(l) +
                                   " " + StripDistanceName(d) + " t " + std::to_string(t);
          const HacResult square = ClusterRegions(in, o);
          o.max_matrix_bytes = uint64_t(shape.n) * (shape.n - 1) / 2 * sizeof(double);
          const HacResult condensed = ClusterRegions(in, o);
          ASSERT_TRUE(square.ok() && condensed.ok()) << what;
          ASSERT_NO_FATAL_FAILURE(SameMergesBitForBit(square, condensed, what));
          if (shape.reference) {
            ASSERT_EQ(square.cluster_of_region, reference::Hac(in, o)) << what;
          }
          // Cut through the dendrogram, with many merges.
          EXPECT_GT(square.merges.size(), size_t(shape.n) / 2) << what;
          EXPECT_GT(square.num_clusters, 1u) << what;
        }
      }
    }
  }
}

// The AVX2 kernels and the portable code give the same bits: the same
// merges at the same distances, on sizes that exercise the 4-strip groups,
// the 64-pair tiles, the remainders of 4-value runs and odd row counts
// (dims 3 to 300).
TEST(Hac, PortableKernelsGiveTheSameBits) {
  // Without AVX2 both runs take the portable kernels: nothing to compare.
  if (!__builtin_cpu_supports("avx2")) GTEST_SKIP() << "this CPU has no AVX2";
  std::mt19937_64 rng(11);
  struct Shape {
    int n, images;
  };
  for (const Shape shape : {Shape{7, 1}, Shape{70, 3}, Shape{131, 6}, Shape{203, 11}, Shape{150, 100}}) {
    const HacInput in = ClusteredInput(rng, {shape.n, shape.images, 2 + shape.n / 20, 0.3, 0.3, 100});
    for (Linkage l : {Linkage::kComplete, Linkage::kAverage, Linkage::kCentroid}) {
      for (StripDistance d : {StripDistance::kSsd, StripDistance::kCosine}) {
        for (double t : {0.8, 0.9, 0.97}) {
          for (bool condensed : {false, true}) {
            HacOptions o;
            o.linkage = l;
            o.distance = d;
            o.threshold = t;
            if (condensed) o.max_matrix_bytes = uint64_t(shape.n) * (shape.n - 1) / 2 * sizeof(double);
            SetHacPortableKernelsForTesting(false);
            const HacResult fast = ClusterRegions(in, o);
            SetHacPortableKernelsForTesting(true);
            const HacResult portable = ClusterRegions(in, o);
            SetHacPortableKernelsForTesting(false);
            ASSERT_TRUE(fast.ok() && portable.ok());
            const std::string what = std::to_string(shape.n) + "x" + std::to_string(in.dims) + " " +
                                     LinkageName(l) + " " + StripDistanceName(d) + " t " + std::to_string(t) +
                                     (condensed ? " condensed" : "");
            ASSERT_NO_FATAL_FAILURE(SameMergesBitForBit(fast, portable, what));
          }
        }
      }
    }
  }
}

TEST(Hac, RejectsBadInput) {
  HacInput in = Line({0.1, 0.2}, {1, 1});
  in.sizes = {1};
  EXPECT_EQ(ClusterRegions(in, {}).status, HacStatus::kBadInput);
  in = Line({0.1, 0.2}, {1, 0});
  EXPECT_EQ(ClusterRegions(in, {}).status, HacStatus::kBadInput);
  in = Line({0.1, std::nan("")}, {1, 1});
  EXPECT_EQ(ClusterRegions(in, {}).status, HacStatus::kBadInput);
  in = Line({0.1, 0.2}, {1, 1});
  in.channels = 3;  // dims 1 is not a multiple of 3
  EXPECT_EQ(ClusterRegions(in, {}).status, HacStatus::kBadInput);
  HacOptions small;
  small.max_matrix_bytes = 4;
  EXPECT_EQ(ClusterRegions(Line({0.1, 0.2, 0.3}, {1, 1, 1}), small).status, HacStatus::kTooLarge);
  HacOptions bad;
  bad.threshold = 1.5;
  EXPECT_NE(bad.Check().find("threshold"), std::string::npos);
  EXPECT_THROW(ClusterRegions(Line({0.1}, {1}), bad), std::invalid_argument);
  // Zero and one region are trivially clustered.
  EXPECT_EQ(ClusterRegions(Line({}, {}), {}).num_clusters, 0u);
  EXPECT_EQ(ClusterRegions(Line({0.4}, {2}), {}).num_clusters, 1u);
}

}  // namespace
}  // namespace matscan::segmentation
