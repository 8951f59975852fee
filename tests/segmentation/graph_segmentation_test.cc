// The fast segmentation against the plain reference: exactly the same
// partition with one image and skipping off, on random and structured images.

#include <gtest/gtest.h>

#include <random>

#include "tests/segmentation/reference_felzenszwalb.h"
#include "worker/segmentation/graph_segmentation.h"
#include "worker/segmentation/image_segmentation.h"
#include "worker/segmentation/synthetic.h"

namespace matscan::segmentation {
namespace {

RgbImage RandomImage(int w, int h, int levels, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_int_distribution<int> v(0, levels - 1);
  RgbImage im{w, h, std::vector<uint8_t>(size_t(w) * h * 3)};
  for (uint8_t& c : im.rgb) c = static_cast<uint8_t>(v(rng) * 255 / std::max(1, levels - 1));
  return im;
}

// Blocks of flat colour with a little noise: many exact ties and long runs
// of equal weights, where tie order matters in the min_size pass.
RgbImage BlockImage(int w, int h, int block, int noise, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_int_distribution<int> colour(0, 255), jitter(-noise, noise);
  RgbImage im{w, h, std::vector<uint8_t>(size_t(w) * h * 3)};
  std::vector<int> palette(3 * ((w / block + 1) * (h / block + 1)));
  for (int& c : palette) c = colour(rng);
  for (int y = 0; y < h; ++y) {
    for (int x = 0; x < w; ++x) {
      const int b = (y / block) * (w / block + 1) + x / block;
      for (int c = 0; c < 3; ++c) {
        im.pixel(x, y)[c] = static_cast<uint8_t>(std::clamp(palette[3 * b + c] + (noise ? jitter(rng) : 0), 0, 255));
      }
    }
  }
  return im;
}

void ExpectSameAsReference(const RgbImage& im, double sigma, double k, int min_size) {
  StackSegmentationOptions o;
  o.sigma = sigma;
  o.k = k;
  o.min_size = min_size;
  const StackSegmentation fast = SegmentImageStack({&im, 1}, nullptr, o);
  ASSERT_TRUE(fast.ok()) << fast.message;
  const std::vector<uint32_t> ref =
      reference::SegmentImage(im, static_cast<float>(sigma), static_cast<float>(k), min_size);
  ASSERT_EQ(fast.labels.labels.size(), ref.size());
  size_t differ = 0;
  for (size_t p = 0; p < ref.size(); ++p) differ += fast.labels.labels[p] != ref[p];
  EXPECT_EQ(differ, 0u) << im.width << "x" << im.height << " sigma " << sigma << " k " << k
                        << " min_size " << min_size << ": " << fast.num_regions() << " regions vs "
                        << *std::max_element(ref.begin(), ref.end());
}

TEST(ImageSegmentationReference, RandomImagesMatchExactly) {
  std::mt19937_64 rng(7);
  const double sigmas[] = {0, 0.3, 0.5, 0.8, 1.5};
  const double ks[] = {1, 10, 150, 500};
  const int min_sizes[] = {0, 1, 5, 20, 50};
  for (int trial = 0; trial < 60; ++trial) {
    const int w = 1 + static_cast<int>(rng() % 70), h = 1 + static_cast<int>(rng() % 50);
    const int levels = trial % 3 == 0 ? 2 : (trial % 3 == 1 ? 6 : 256);
    const RgbImage im = RandomImage(w, h, levels, rng());
    ExpectSameAsReference(im, sigmas[rng() % 5], ks[rng() % 4], min_sizes[rng() % 5]);
  }
}

TEST(ImageSegmentationReference, StructuredImagesMatchExactly) {
  for (int trial = 0; trial < 12; ++trial) {
    const RgbImage blocks = BlockImage(90 + trial, 70, 6 + trial, trial % 4, 100 + trial);
    ExpectSameAsReference(blocks, trial % 2 ? 0.8 : 0.0, 20 + 40 * trial, 10 + trial);
  }
  ExpectSameAsReference(Figure22Image(120, 90), 0.8, 300, 20);
  ExpectSameAsReference(Figure22Image(61, 40), 0.0, 10, 0);
  SyntheticStackOptions so;
  so.width = 161;
  so.height = 107;
  so.images = 3;
  const SyntheticStack stack = RenderSyntheticStack(so);
  for (const RgbImage& im : stack.images) {
    ExpectSameAsReference(im, 0.8, 10, 20);
    ExpectSameAsReference(im, 0.5, 300, 50);
  }
}

TEST(GraphSegmentation, MatchesReferenceOnRandomGraphs) {
  std::mt19937_64 rng(11);
  for (int trial = 0; trial < 40; ++trial) {
    const int n = 2 + static_cast<int>(rng() % 300);
    const int m = static_cast<int>(rng() % (4 * n));
    std::vector<GraphEdge> edges;
    std::vector<reference::Edge> ref_edges;
    std::uniform_int_distribution<int> vertex(0, n - 1);
    // Few distinct weights, some negative: ties everywhere.
    std::uniform_int_distribution<int> weight(-3, 12);
    for (int i = 0; i < m; ++i) {
      const int a = vertex(rng), b = vertex(rng);
      const float w = weight(rng) * 0.5f;
      edges.push_back({uint32_t(a), uint32_t(b), w});
      ref_edges.push_back({a, b, w});
    }
    const double k = 0.5 + trial % 7;
    const int min_size = trial % 5;
    const GraphPartition p = SegmentGraph(n, edges, {k, min_size});
    const std::vector<uint32_t> ref =
        reference::Canonical(reference::SegmentGraph(n, ref_edges, static_cast<float>(k), min_size));
    for (int v = 0; v < n; ++v) ASSERT_EQ(p.component[v] + 1, ref[v]) << "trial " << trial << " vertex " << v;
  }
}

TEST(ImageSegmentationReference, LargeImagesMatchExactly) {
  // Big enough for every stage, filter and bucket size of the fast code
  // (and the benchmark's kind of image: noisy facets, nearly every weight
  // distinct), plus one of flat blocks (long runs of equal weights).
  // The benchmark's image: 481x321, 40 facets.
  const SyntheticStack stack = RenderSyntheticStack({.width = 481, .height = 321, .images = 1, .facets = 40});
  ExpectSameAsReference(stack.images[0], 0.8, 300, 50);
  ExpectSameAsReference(stack.images[0], 0.5, 10, 20);
  ExpectSameAsReference(BlockImage(400, 300, 9, 1, 5), 0.8, 150, 30);
}

TEST(ImageSegmentation, AWorkspaceReusedAcrossImagesChangesNothing) {
  const RgbImage a = RenderSyntheticStack({.width = 160, .height = 120, .images = 1}).images[0];
  const RgbImage b = BlockImage(200, 90, 7, 3, 9);
  StackSegmentationOptions o;
  o.k = 50;
  SegmentationWorkspace workspace;
  const std::vector<uint32_t> fresh_a = SegmentImageStack({&a, 1}, nullptr, o).labels.labels;
  const std::vector<uint32_t> fresh_b = SegmentImageStack({&b, 1}, nullptr, o).labels.labels;
  for (int round = 0; round < 2; ++round) {
    EXPECT_EQ(SegmentImageStack({&a, 1}, nullptr, o, &workspace).labels.labels, fresh_a);
    EXPECT_EQ(SegmentImageStack({&b, 1}, nullptr, o, &workspace).labels.labels, fresh_b);
  }
}

TEST(GraphSegmentation, MatchesReferenceOnLargeGraphsWithDistinctWeights) {
  // Many distinct weights close together (every bucket needs its exact
  // sort), a share of exact ties, and enough edges for every stage.
  std::mt19937_64 rng(23);
  for (int trial = 0; trial < 6; ++trial) {
    const int n = 5000 + static_cast<int>(rng() % 20000);
    const int m = 4 * n;
    std::vector<GraphEdge> edges;
    std::vector<reference::Edge> ref_edges;
    std::uniform_int_distribution<int> vertex(0, n - 1);
    std::lognormal_distribution<float> spread(0.0f, 1.0f);
    for (int i = 0; i < m; ++i) {
      const int a = vertex(rng);
      // Mostly near neighbours (components that grow), some long edges.
      const int b = rng() % 8 ? std::clamp(a + static_cast<int>(rng() % 7) - 3, 0, n - 1) : vertex(rng);
      const float w = rng() % 5 ? spread(rng) : 0.25f * static_cast<float>(rng() % 8);
      edges.push_back({uint32_t(a), uint32_t(b), w});
      ref_edges.push_back({a, b, w});
    }
    const double k = trial % 2 ? 2.0 : 20.0;
    const int min_size = trial % 3 ? 10 : 0;
    const GraphPartition p = SegmentGraph(n, edges, {k, min_size});
    const std::vector<uint32_t> ref =
        reference::Canonical(reference::SegmentGraph(n, ref_edges, static_cast<float>(k), min_size));
    for (int v = 0; v < n; ++v) ASSERT_EQ(p.component[v] + 1, ref[v]) << "trial " << trial << " vertex " << v;
  }
}

TEST(GraphSegmentation, NegativeAndPositiveZeroAreATie) {
  // -0 == +0: the two tie and break by input order, as in the reference.
  // Vertex 4 is left alone by the first phase (its edges exceed the other
  // components' negative thresholds), and the min_size pass joins it along
  // the first of its edges: the +0 one, listed first.
  const std::vector<GraphEdge> edges = {
      {0, 1, -5.0f}, {2, 3, -5.0f}, {4, 2, 0.0f}, {4, 0, -0.0f}};
  std::vector<reference::Edge> ref_edges;
  for (const GraphEdge& e : edges) ref_edges.push_back({int(e.a), int(e.b), e.weight});
  const GraphPartition p = SegmentGraph(5, edges, {1.0, 2});
  const std::vector<uint32_t> ref = reference::Canonical(reference::SegmentGraph(5, ref_edges, 1.0f, 2));
  for (int v = 0; v < 5; ++v) EXPECT_EQ(p.component[v] + 1, ref[v]) << "vertex " << v;
  EXPECT_EQ(p.component[4], p.component[2]);
}

TEST(GraphSegmentation, RejectsBadInput) {
  const std::vector<GraphEdge> out_of_range = {{0, 5, 1.0f}};
  EXPECT_THROW(SegmentGraph(3, out_of_range, {}), std::invalid_argument);
  const std::vector<GraphEdge> nan = {{0, 1, std::nanf("")}};
  EXPECT_THROW(SegmentGraph(3, nan, {}), std::invalid_argument);
  EXPECT_THROW(SegmentGraph(3, {}, {0.0, 20}), std::invalid_argument);
  EXPECT_THROW(SegmentGraph(3, {}, {-1.0, 20}), std::invalid_argument);
  EXPECT_EQ(SegmentGraph(3, {}, {}).num_components(), 3u);
  EXPECT_EQ(SegmentGraph(0, {}, {}).num_components(), 0u);
}

TEST(GraphSegmentation, OptionsCheckNamesTheField) {
  GraphSegmentationOptions o;
  o.k = 0;
  EXPECT_NE(o.Check().find("k"), std::string::npos);
  o = {};
  o.min_size = -1;
  EXPECT_NE(o.Check().find("min_size"), std::string::npos);
  EXPECT_EQ(GraphSegmentationOptions{}.Check(), "");
}

}  // namespace
}  // namespace matscan::segmentation
