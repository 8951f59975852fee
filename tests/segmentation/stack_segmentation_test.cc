// Image-stack segmentation: the thesis's Fig. 2-2, an edge seen under one
// light only, every metric on stacks of 1, 2, 6 and 100 images, skipping,
// masks and bad input.

#include <gtest/gtest.h>

#include <map>
#include <random>

#include "tests/segmentation/reference_felzenszwalb.h"
#include "worker/segmentation/image_segmentation.h"
#include "worker/segmentation/region_stats.h"
#include "worker/segmentation/synthetic.h"

namespace matscan::segmentation {
namespace {

RgbImage Flat(int w, int h, int v) { return {w, h, std::vector<uint8_t>(size_t(w) * h * 3, uint8_t(v))}; }

void AddNoise(RgbImage& im, int amplitude, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_int_distribution<int> n(-amplitude, amplitude);
  for (uint8_t& c : im.rgb) c = static_cast<uint8_t>(std::clamp(int(c) + n(rng), 0, 255));
}

StackSegmentation Segment(const std::vector<RgbImage>& stack, StackSegmentationOptions o, const Mask* mask = nullptr) {
  StackSegmentation s = SegmentImageStack(stack, mask, o);
  EXPECT_TRUE(s.ok()) << s.message;
  return s;
}

// Fraction of the object's pixels whose region is mostly one true facet.
double Purity(const StackSegmentation& s, const SyntheticStack& truth) {
  std::map<std::pair<uint32_t, uint32_t>, uint32_t> overlap;
  std::map<uint32_t, uint32_t> best;
  for (size_t p = 0; p < s.labels.pixels(); ++p) {
    if (!truth.object.inside[p]) continue;
    ++overlap[{s.labels.labels[p], truth.truth.labels[p]}];
  }
  double total = 0, pure = 0;
  for (const auto& [key, count] : overlap) best[key.first] = std::max(best[key.first], count), total += count;
  for (const auto& [region, count] : best) pure += count;
  return pure / total;
}

TEST(StackSegmentation, Figure22GivesExactlyThreeComponents) {
  // Grey box on white above a white-to-black gradient (Fig. 2-2): the
  // gradient's steps are small and even, so it merges into one component
  // that stays apart from the white and from the box.
  const RgbImage im = Figure22Image(240, 160);
  StackSegmentationOptions o;
  o.sigma = 0;  // a noise-free drawing: nothing to smooth
  o.k = 3000;
  const StackSegmentation s = Segment({im}, o);
  ASSERT_EQ(s.num_regions(), 3u);
  // The box is exactly its 120 x 40 pixels; the gradient holds all of the
  // bottom half but its white first column, which joins the white above.
  std::vector<uint32_t> sizes = s.sizes;
  std::sort(sizes.begin(), sizes.end());
  EXPECT_EQ(sizes[0], 120u * 40u);
  const uint32_t gradient = s.labels.labels[size_t(150) * 240 + 120];
  EXPECT_GE(s.sizes[gradient - 1], 240u * 80u - 80u);
  EXPECT_NE(gradient, s.labels.labels[5]);
  // And the reference agrees pixel for pixel.
  EXPECT_EQ(s.labels.labels, reference::SegmentImage(im, 0, 3000, 20));
}

// Two halves of one colour in every image but image `lit`, where the right
// half is brighter: the edge between them shows under one light only.
std::vector<RgbImage> OneLightEdgeStack(int images, int lit, int contrast) {
  std::vector<RgbImage> stack;
  for (int i = 0; i < images; ++i) {
    RgbImage im = Flat(80, 50, 60 + 10 * i);
    if (i == lit) {
      for (int y = 0; y < im.height; ++y) {
        for (int x = 40; x < im.width; ++x) {
          for (int c = 0; c < 3; ++c) im.pixel(x, y)[c] = static_cast<uint8_t>(im.pixel(x, y)[c] + contrast);
        }
      }
    }
    AddNoise(im, 3, 100 + i);
    stack.push_back(std::move(im));
  }
  return stack;
}

// Whether some region has at least 10% of its pixels on each side of x = 40.
bool SomeRegionStraddles(const StackSegmentation& s) {
  std::map<uint32_t, std::pair<int, int>> sides;
  for (int y = 0; y < s.labels.height; ++y) {
    for (int x = 0; x < s.labels.width; ++x) {
      auto& [left, right] = sides[s.labels.labels[size_t(y) * s.labels.width + x]];
      (x < 40 ? left : right)++;
    }
  }
  for (const auto& [region, lr] : sides) {
    const double n = lr.first + lr.second;
    if (lr.first >= 0.1 * n && lr.second >= 0.1 * n) return true;
  }
  return false;
}

TEST(StackSegmentation, EdgeVisibleUnderOneLightIsFoundByTheStack) {
  const std::vector<RgbImage> stack = OneLightEdgeStack(6, 3, 40);
  StackSegmentationOptions o;
  o.k = 100;
  // Any single image but the lit one misses the edge.
  EXPECT_TRUE(SomeRegionStraddles(Segment({stack[0]}, o)));
  EXPECT_TRUE(SomeRegionStraddles(Segment({stack[5]}, o)));
  EXPECT_FALSE(SomeRegionStraddles(Segment({stack[3]}, o)));
  o.metric = StackMetric::kMax;
  EXPECT_FALSE(SomeRegionStraddles(Segment(stack, o)));
  // The mean dilutes the edge six times; at this contrast it still shows.
  o.metric = StackMetric::kMean;
  EXPECT_FALSE(SomeRegionStraddles(Segment(stack, o)));
  // The median of six, five of them without the edge, cannot see it.
  o.metric = StackMetric::kMedian;
  EXPECT_TRUE(SomeRegionStraddles(Segment(stack, o)));
}

TEST(StackSegmentation, EveryMetricAndSkipRuleMatchesThePlainReference) {
  // Random small stacks (1..20 images, odd and even counts, so that the
  // median's sorting network and the kept-subset medians are exercised),
  // every metric, skipping off, dark, bright and both: partitions identical.
  std::mt19937_64 rng(17);
  int compared = 0;
  for (int trial = 0; trial < 36; ++trial) {
    SyntheticStackOptions so;
    so.width = 20 + static_cast<int>(rng() % 30);
    so.height = 12 + static_cast<int>(rng() % 25);
    so.images = 1 + static_cast<int>(rng() % 20);
    so.facets = 6;
    so.noise = 3;
    so.seed = rng();
    const SyntheticStack stack = RenderSyntheticStack(so);
    const int metric = trial % 3;
    const int skip_dark = (trial / 3) % 2 ? 20 : -1;
    const int skip_bright = (trial / 6) % 2 ? 120 : 256;
    StackSegmentationOptions o;
    o.metric = metric == 0 ? StackMetric::kMean : metric == 1 ? StackMetric::kMedian : StackMetric::kMax;
    o.skip_dark = skip_dark;
    o.skip_bright = skip_bright;
    o.sigma = trial % 4 == 0 ? 0.0 : 0.6;
    o.k = 50;
    o.min_size = 5;
    const StackSegmentation s = Segment(stack.images, o);
    const std::vector<uint32_t> ref = reference::SegmentStack(
        stack.images, static_cast<float>(o.sigma), 50, 5, metric, skip_dark, skip_bright);
    ASSERT_EQ(s.labels.labels, ref) << "trial " << trial << ": " << so.images << " images, metric "
                                    << StackMetricName(o.metric) << ", skip " << skip_dark << "/" << skip_bright;
    ++compared;
  }
  EXPECT_EQ(compared, 36);
}

TEST(StackSegmentation, MedianFollowsTheMajorityOfImages) {
  // 11 and 12 images (odd and even counts, past the small-stack sort): the
  // edge shows in some of them. The median separates the halves exactly
  // when more than half of the images show the edge.
  for (int images : {11, 12}) {
    for (int showing : {images / 2 - 1, images / 2 + 2}) {
      std::vector<RgbImage> stack;
      for (int i = 0; i < images; ++i) {
        std::vector<RgbImage> one = OneLightEdgeStack(1, i < showing ? 0 : -1, 40);
        stack.push_back(std::move(one[0]));
      }
      StackSegmentationOptions o;
      o.k = 100;
      o.metric = StackMetric::kMedian;
      EXPECT_EQ(SomeRegionStraddles(Segment(stack, o)), showing < images / 2)
          << images << " images, " << showing << " showing the edge";
    }
  }
}

TEST(StackSegmentation, EveryMetricOnStacksOf1_2_6_100) {
  for (int n : {1, 2, 6, 100}) {
    SyntheticStackOptions so;
    so.width = 96;
    so.height = 64;
    so.images = n;
    so.facets = 12;
    so.seed = 5 + n;
    const SyntheticStack truth = RenderSyntheticStack(so);
    for (StackMetric m : {StackMetric::kMean, StackMetric::kMedian, StackMetric::kMax}) {
      StackSegmentationOptions o;
      o.metric = m;
      o.k = 100;
      const StackSegmentation s = Segment(truth.images, o, &truth.object);
      ASSERT_TRUE(s.ok());
      uint64_t covered = 0;
      for (uint32_t z : s.sizes) covered += z;
      uint64_t inside = 0;
      for (uint8_t v : truth.object.inside) inside += v;
      EXPECT_EQ(covered, inside) << n << " images, " << StackMetricName(m);
      // One image cannot tell facets apart whose shading happens to match;
      // stacks must get nearly every pixel into a one-facet region.
      EXPECT_GT(Purity(s, truth), n == 1 ? 0.6 : 0.9) << n << " images, " << StackMetricName(m);
      if (n == 1) {
        // One image: the metric does not matter.
        o.metric = StackMetric::kMax;
        EXPECT_EQ(s.labels.labels, Segment(truth.images, o, &truth.object).labels.labels);
      }
    }
  }
}

TEST(StackSegmentation, MeanAndMedianOfTwoIdenticalImagesIsTheSingleImage) {
  const RgbImage im = RenderSyntheticStack({.width = 70, .height = 50, .images = 1}).images[0];
  StackSegmentationOptions o;
  const std::vector<uint32_t> one = Segment({im}, o).labels.labels;
  for (StackMetric m : {StackMetric::kMean, StackMetric::kMedian, StackMetric::kMax}) {
    o.metric = m;
    EXPECT_EQ(Segment({im, im}, o).labels.labels, one) << StackMetricName(m);
    EXPECT_EQ(Segment({im, im, im}, o).labels.labels, one) << StackMetricName(m);
  }
}

TEST(StackSegmentation, BrightSkippingIgnoresASaturatedHighlight) {
  // Image 0 has a saturated highlight on a uniform surface; images 1 and 2
  // show the surface plainly. Without skipping the highlight's outline is
  // an edge (max metric: the highlight and the halo smoothing leaves around
  // it come out as regions); skipping saturated pixels removes it.
  std::vector<RgbImage> stack = {Flat(60, 40, 100), Flat(60, 40, 110), Flat(60, 40, 90)};
  for (int y = 10; y < 25; ++y) {
    for (int x = 20; x < 40; ++x) stack[0].pixel(x, y)[0] = stack[0].pixel(x, y)[1] = stack[0].pixel(x, y)[2] = 255;
  }
  StackSegmentationOptions o;
  EXPECT_GE(Segment(stack, o).num_regions(), 2u);
  o.skip_bright = 250;
  EXPECT_EQ(Segment(stack, o).num_regions(), 1u);
}

TEST(StackSegmentation, DarkSkippingFallsBackToAllImagesWhenEveryImageIsSkipped) {
  // Every pixel is dark in every image: every edge is skipped everywhere,
  // so every edge falls back to all images: the same as no skipping.
  SyntheticStackOptions so;
  so.width = 64;
  so.height = 48;
  so.images = 4;
  std::vector<RgbImage> stack = RenderSyntheticStack(so).images;
  for (RgbImage& im : stack) {
    for (uint8_t& c : im.rgb) c = c / 16;  // all <= 15
  }
  StackSegmentationOptions o;
  for (StackMetric m : {StackMetric::kMean, StackMetric::kMedian, StackMetric::kMax}) {
    o.metric = m;
    o.skip_dark = -1;
    const std::vector<uint32_t> off = Segment(stack, o).labels.labels;
    o.skip_dark = 20;
    EXPECT_EQ(Segment(stack, o).labels.labels, off) << StackMetricName(m);
  }
}

TEST(StackSegmentation, DarkSkippingDropsAnUnderexposedImage) {
  // Image 0 is underexposed noise that would cut the surface into pieces;
  // with dark skipping only the other images speak.
  std::vector<RgbImage> stack = {Flat(60, 40, 3), Flat(60, 40, 120), Flat(60, 40, 130)};
  AddNoise(stack[0], 3, 1);
  StackSegmentationOptions o;
  o.min_size = 0;
  o.k = 5;
  EXPECT_GT(Segment(stack, o).num_regions(), 1u);
  o.skip_dark = 6;
  EXPECT_EQ(Segment(stack, o).num_regions(), 1u);
}

TEST(StackSegmentation, BilateralPrefilterRuns) {
  SyntheticStackOptions so;
  so.width = 80;
  so.height = 60;
  so.noise = 6;
  const SyntheticStack truth = RenderSyntheticStack(so);
  StackSegmentationOptions o;
  o.k = 50;
  const uint32_t plain = Segment(truth.images, o).num_regions();
  o.bilateral = true;
  const StackSegmentation filtered = Segment(truth.images, o);
  // It flattens noise inside facets: fewer regions, not more.
  EXPECT_LE(filtered.num_regions(), plain);
  EXPECT_GT(filtered.timings.filter_seconds, 0);
}

TEST(StackSegmentation, MaskedPixelsAreLabelZeroAndRegionsStayInside) {
  SyntheticStackOptions so;
  so.width = 80;
  so.height = 60;
  const SyntheticStack truth = RenderSyntheticStack(so);
  const StackSegmentation s = Segment(truth.images, {}, &truth.object);
  for (size_t p = 0; p < s.labels.pixels(); ++p) {
    ASSERT_EQ(s.labels.labels[p] == 0, truth.object.inside[p] == 0) << p;
  }
}

TEST(StackSegmentation, BadInputIsRefusedWithAMessage) {
  StackSegmentationOptions o;
  EXPECT_EQ(SegmentImageStack({}, nullptr, o).message, "no images");
  const std::vector<RgbImage> sizes = {Flat(10, 10, 1), Flat(10, 11, 1)};
  const StackSegmentation s = SegmentImageStack(sizes, nullptr, o);
  EXPECT_FALSE(s.ok());
  EXPECT_NE(s.message.find("image 2 is 10x11"), std::string::npos) << s.message;
  const std::vector<RgbImage> one = {Flat(10, 10, 1)};
  const Mask wrong{5, 5, std::vector<uint8_t>(25, 1)};
  EXPECT_NE(SegmentImageStack(one, &wrong, o).message.find("mask"), std::string::npos);
  const std::vector<RgbImage> empty = {RgbImage{}};
  EXPECT_FALSE(SegmentImageStack(empty, nullptr, o).ok());
  o.k = 0;
  EXPECT_THROW(SegmentImageStack(one, nullptr, o), std::invalid_argument);
  StackSegmentationOptions bad;
  bad.skip_dark = 100;
  bad.skip_bright = 50;
  EXPECT_NE(bad.Check().find("skip_bright"), std::string::npos);
  bad = {};
  bad.sigma = -1;
  EXPECT_NE(bad.Check().find("sigma"), std::string::npos);
}

TEST(RegionStrips, MeansPerImageAndMeanImageColour) {
  LabelImage labels{2, 1, {1, 2}};
  RgbImage a{2, 1, {255, 0, 0, 0, 0, 255}};
  RgbImage b{2, 1, {0, 0, 0, 51, 51, 51}};
  RegionStrips s;
  std::string error;
  ASSERT_TRUE(ComputeRegionStrips(labels, std::vector<RgbImage>{a, b}, &s, &error));
  ASSERT_EQ(s.num_regions(), 2);
  EXPECT_EQ(s.strips, (std::vector<double>{1, 0, 0, 0, 0, 0, 0, 0, 1, 0.2, 0.2, 0.2}));
  EXPECT_DOUBLE_EQ(s.mean_colour[0][0], 0.5);
  EXPECT_DOUBLE_EQ(s.mean_colour[1][2], 0.6);
  const LabelImage merged = MergeLabels(LabelImage{3, 1, {2, 0, 1}}, s, {0, 0});
  EXPECT_EQ(merged.labels, (std::vector<uint32_t>{1, 0, 1}));
  LabelImage wrong{3, 1, {1, 1, 1}};
  EXPECT_FALSE(ComputeRegionStrips(wrong, std::vector<RgbImage>{a}, &s, &error));
  EXPECT_NE(error.find("3x1"), std::string::npos);
}

}  // namespace
}  // namespace matscan::segmentation
