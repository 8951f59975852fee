// Segmentation and HAC with their defaults on a physically rendered
// light-spin stack (thesis §4.2), judged against the renderer's ground truth
// of which material every pixel shows. The defaults are meant to be strict
// (over-merging is worse than under-merging): a region or a cluster that
// spans two materials puts the pixels of its minority materials in error.

#include <gtest/gtest.h>

#include <cstdio>
#include <map>
#include <string>
#include <vector>

#include "rig_agent/sim/render.h"
#include "rig_agent/sim/scene.h"
#include "worker/segmentation/hac.h"
#include "worker/segmentation/image_segmentation.h"
#include "worker/segmentation/region_stats.h"

namespace matscan::segmentation {
namespace {

struct RenderedStack {
  std::vector<RgbImage> images;
  std::vector<uint16_t> material;  // per pixel: 1 + material index, 0 = nothing
};

// Light-spin: the table positions of one revolution, each light alone.
RenderedStack RenderLightSpin(const std::string& scene_file, int width, int height, int positions) {
  const Scene scene = LoadScene(std::string(MATSCAN_SOURCE_DIR) + "/rig_agent/sim/scenes/" + scene_file,
                                static_cast<uint32_t>(width), static_cast<uint32_t>(height));
  Renderer renderer(scene, {.threads = 2});
  const int lights = scene.calibration().lights_size();
  RenderedStack out;
  for (int p = 0; p < positions; ++p) {
    for (int l = 0; l < lights; ++l) {
      RigView view;
      view.table_angle_deg = 360.0 * p / positions;
      view.light_levels.assign(static_cast<size_t>(lights), 0.0);
      view.light_levels[static_cast<size_t>(l)] = 1.0;
      view.noise_seed = static_cast<uint64_t>(p * lights + l);
      const bool truth = out.material.empty();
      const Frame f = renderer.Render(view, truth);
      EXPECT_EQ(f.bit_depth, 8);
      RgbImage im;
      im.width = f.width;
      im.height = f.height;
      im.rgb.assign(f.pixels.begin(), f.pixels.end());
      out.images.push_back(std::move(im));
      if (truth) out.material = f.truth.material_id;
    }
  }
  return out;
}

// Pixels (of those that show a material) whose region's majority material is
// another one: the cost of over-merging.
double MixedFraction(const std::vector<uint32_t>& label, const std::vector<uint16_t>& material) {
  std::map<uint32_t, std::map<uint16_t, size_t>> count;
  size_t shown = 0;
  for (size_t i = 0; i < label.size(); ++i) {
    if (material[i] == 0) continue;
    ++count[label[i]][material[i]];
    ++shown;
  }
  size_t minority = 0;
  for (const auto& [id, by_material] : count) {
    size_t total = 0, most = 0;
    for (const auto& [m, c] : by_material) {
      total += c;
      most = std::max(most, c);
    }
    minority += total - most;
  }
  return shown ? double(minority) / double(shown) : 0.0;
}

TEST(RenderedStack, DefaultsKeepTheShoesMaterialsApart) {
  const RenderedStack stack = RenderLightSpin("light_spin_shoe.txtpb", 320, 240, 12);
  const StackSegmentation seg = SegmentImageStack(stack.images, nullptr, StackSegmentationOptions{});
  ASSERT_TRUE(seg.ok()) << seg.message;
  RegionStrips strips;
  std::string error;
  ASSERT_TRUE(ComputeRegionStrips(seg.labels, stack.images, &strips, &error)) << error;
  HacInput in;
  in.num_regions = strips.num_regions();
  in.dims = 3 * strips.num_images;
  in.strips = strips.strips;
  in.sizes = strips.sizes;
  const HacResult hac = ClusterRegions(in, HacOptions{});
  ASSERT_TRUE(hac.ok()) << hac.message;
  const LabelImage merged = MergeLabels(seg.labels, strips, hac.cluster_of_region);

  const double regions_mixed = MixedFraction(seg.labels.labels, stack.material);
  const double clusters_mixed = MixedFraction(merged.labels, stack.material);
  std::printf("regions %u -> clusters %u; pixels in a region of another material: %.2f%% -> %.2f%%\n",
              seg.num_regions(), hac.num_clusters, 100 * regions_mixed, 100 * clusters_mixed);
  // Measured: 198 regions, 1.5% (the pixels along part boundaries) -> 65
  // clusters, 4.7%. SSD/n at the same threshold gives 10 clusters and 31%:
  // the shoe's dark materials have strips close in SSD whatever they are.
  EXPECT_LT(regions_mixed, 0.02);
  EXPECT_LT(clusters_mixed, 0.06);
  EXPECT_LT(hac.num_clusters, seg.num_regions() / 2) << "HAC should merge what segmentation split";
}

}  // namespace
}  // namespace matscan::segmentation
