// matscan cluster: a label image + its stack -> regions merged by HAC (ch. 5).

#include <cstdio>
#include <string>

#include "ops/cli/cli.h"
#include "ops/cli/segmentation_flags.h"
#include "worker/segmentation/hac.h"
#include "worker/segmentation/image_io.h"
#include "worker/segmentation/region_stats.h"
#include "worker/segmentation/visualize.h"

namespace matscan::cli {
namespace {

namespace seg = matscan::segmentation;

const char kHelp[] =
    "usage: matscan cluster --labels labels.png (--images F... | --dir D)\n"
    "                       [--linkage complete|average|centroid] [--distance ssd|cosine]\n"
    "                       [--threshold T] [--out merged.png] [--viz DIR] [--json]\n\n"
    "Merges the regions of a segmentation (matscan segment) that behave alike over the\n"
    "stack, by hierarchical agglomerative clustering of their intensity strips - each\n"
    "region's mean RGB in every image, scaled to [0, 1] (thesis ch. 5). The stack must be\n"
    "the one the labels were made from (same size; same order for a meaningful strip).\n\n"
    "The threshold T is a SIMILARITY, as in the thesis (t = 0.85-0.90), for both distances:\n"
    "  cosine  similarity = 1 - d = x.y / (|x||y|)          (eq. 5.4-5.5)\n"
    "  ssd     similarity = 1 - d / 3, d = SSD/n, the mean over the n images of the squared\n"
    "          RGB distance (eq. 5.2-5.3); 3 is its largest value for colours in [0, 1]\n"
    "Clusters merge, closest first, while their linkage similarity is >= T. Higher T is\n"
    "stricter (fewer merges); over-merging loses detail, so the defaults are strict.\n\n"
    "  --labels F      the 16-bit label image (required)\n"
    "  --images F...   the stack; or --dir D, every image in D in name order\n"
    "  --linkage L     complete (default: the largest region-to-region distance, strictest),\n"
    "                  average (mean over pixel pairs: regions weighted by size),\n"
    "                  centroid (distance of the size-weighted mean strips, eq. 5.1)\n"
    "  --distance D    cosine (default) or ssd. Cosine ignores brightness: a dark and a\n"
    "                  bright region lit alike look the same to it. SSD/n ignores the dark:\n"
    "                  on a mostly dark stack whole materials are within 1 - 0.9 of each other\n"
    "  --threshold T   similarity in [0, 1] (default 0.90)\n"
    "  --out F         write the merged labels (16-bit PNG, cluster ids 1..C, 0 kept)\n"
    "  --viz DIR       write the thesis's pictures to DIR: strips_before.png (Fig. 5-1),\n"
    "                  strips_after.png (5-3), fig5-4.png (strips beside the distance matrix,\n"
    "                  clusters as diagonal squares in their regions' colours), fig5-7.png\n"
    "                  (pre vs post clustering: average colours above, random below),\n"
    "                  mean_image.png (5-2)\n"
    "  --json          print the region counts before and after, the label -> cluster map\n"
    "                  (id in --labels -> id in --out) and the merges\n\n"
    "examples:\n"
    "  matscan cluster --labels labels.png --dir captures/view0 --out merged.png --viz viz\n"
    "  matscan cluster --labels labels.png --images a.png b.png --linkage average \\\n"
    "                  --distance ssd --threshold 0.87 --json\n\n"
    "exit status: 0 clustered, 1 unreadable files or labels that do not match the images,\n"
    "2 bad usage\n";

}  // namespace

int RunCluster(const std::vector<std::string>& argv) {
  if (PrintHelpIfAsked(argv, kHelp)) return 0;
  Args args(argv);
  const std::string labels_path = args.Require("--labels");
  const std::vector<std::string> paths = StackPaths(args);
  seg::HacOptions o;
  if (std::optional<std::string> l = args.Value("--linkage")) {
    if (!seg::ParseLinkage(*l, &o.linkage)) {
      throw UsageError("--linkage must be complete, average or centroid, not '" + *l + "'");
    }
  }
  if (std::optional<std::string> d = args.Value("--distance")) {
    if (!seg::ParseStripDistance(*d, &o.distance)) throw UsageError("--distance must be ssd or cosine, not '" + *d + "'");
  }
  o.threshold = args.Double("--threshold", o.threshold);
  if (!(o.threshold >= 0 && o.threshold <= 1)) throw UsageError("--threshold is a similarity in [0, 1]");
  const std::optional<std::string> out = args.Value("--out");
  const std::optional<std::string> viz = args.Value("--viz");
  const bool json = args.Flag("--json");
  args.Finish();

  const seg::LabelImage labels = seg::ReadLabelImage(labels_path);
  const std::vector<seg::RgbImage> images = seg::ReadImageStack(paths);
  if (labels.width != images[0].width || labels.height != images[0].height) {
    throw Failure(labels_path + ": the labels are " + std::to_string(labels.width) + "x" +
                  std::to_string(labels.height) + ", the images (" + paths[0] + ", ...) are " +
                  std::to_string(images[0].width) + "x" + std::to_string(images[0].height));
  }
  seg::RegionStrips strips;
  std::string error;
  if (!seg::ComputeRegionStrips(labels, images, &strips, &error)) throw Failure(labels_path + ": " + error);
  if (strips.num_regions() == 0) throw Failure(labels_path + ": has no regions (every pixel is 0)");

  seg::HacInput input;
  input.num_regions = strips.num_regions();
  input.dims = 3 * strips.num_images;
  input.channels = 3;
  input.strips = strips.strips;
  input.sizes = strips.sizes;
  const seg::HacResult hac = seg::ClusterRegions(input, o);
  if (!hac.ok()) throw Failure(labels_path + ": " + hac.message);

  uint32_t max_label = 0;
  for (uint32_t l : strips.label_ids) max_label = std::max(max_label, l);
  const seg::LabelImage merged = seg::MergeLabels(labels, strips, hac.cluster_of_region);
  if (out) seg::WriteLabelImage(*out, merged);

  if (viz) {
    MakeVizDir(*viz);
    WriteVizImage(*viz, "strips_before.png", seg::StripPlot(strips, nullptr));
    WriteVizImage(*viz, "strips_after.png", seg::StripPlot(strips, &hac.cluster_of_region));
    WriteVizImage(*viz, "fig5-4.png", seg::ClusterPicture(strips, hac.cluster_of_region, o.distance));
    WriteVizImage(*viz, "mean_image.png", seg::MeanImage(images));
    // Fig. 5-7: regions before and after, in mean-image colours and random.
    const std::vector<seg::Colour> region_colour = seg::MeanColourOfLabels(strips);
    std::vector<std::array<double, 3>> sum(hac.num_clusters + 1, {0, 0, 0});
    std::vector<double> weight(hac.num_clusters + 1, 0);
    for (int r = 0; r < strips.num_regions(); ++r) {
      const uint32_t c = hac.cluster_of_region[r] + 1;
      for (int k = 0; k < 3; ++k) sum[c][k] += strips.mean_colour[r][k] * strips.sizes[r];
      weight[c] += strips.sizes[r];
    }
    std::vector<seg::Colour> cluster_colour(hac.num_clusters + 1), cluster_random(hac.num_clusters + 1);
    std::vector<seg::Colour> region_random(size_t(max_label) + 1);
    for (uint32_t c = 1; c <= hac.num_clusters; ++c) {
      cluster_colour[c] = seg::ToColour({sum[c][0] / weight[c], sum[c][1] / weight[c], sum[c][2] / weight[c]});
      cluster_random[c] = seg::RandomColour(c);
    }
    for (uint32_t l = 1; l <= max_label; ++l) region_random[l] = seg::RandomColour(l);
    const seg::RgbImage pre = seg::PaintLabels(labels, region_colour);
    const seg::RgbImage post = seg::PaintLabels(merged, cluster_colour);
    const seg::RgbImage pre_random = seg::PaintLabels(labels, region_random);
    const seg::RgbImage post_random = seg::PaintLabels(merged, cluster_random);
    const seg::RgbImage top = seg::SideBySide({&pre, &post});
    const seg::RgbImage bottom = seg::SideBySide({&pre_random, &post_random});
    WriteVizImage(*viz, "fig5-7.png", seg::Stacked({&top, &bottom}));
  }

  if (json) {
    std::string map, merges;
    for (int r = 0; r < strips.num_regions(); ++r) {
      map.append(r ? ", \"" : "\"").append(std::to_string(strips.label_ids[r])).append("\": ");
      map.append(std::to_string(hac.cluster_of_region[r] + 1));
    }
    for (size_t m = 0; m < hac.merges.size(); ++m) {
      const seg::HacMerge& g = hac.merges[m];
      char buf[160];
      std::snprintf(buf, sizeof buf, "%s[%u, %u, %.9g, %.9g, %u]", m ? ", " : "", g.a, g.b, g.distance, g.similarity,
                    g.regions);
      merges += buf;
    }
    std::printf(
        "{\"labels\": \"%s\", \"images\": %zu, \"linkage\": \"%s\", \"distance\": \"%s\", \"threshold\": %g,\n"
        " \"distance_threshold\": %.9g, \"regions_before\": %d, \"regions_after\": %u, \"seconds\": %.6f,\n"
        " \"cluster_of_label\": {%s},\n"
        " \"merges\": [%s]}\n",
        labels_path.c_str(), images.size(), seg::LinkageName(o.linkage), seg::StripDistanceName(o.distance),
        o.threshold, seg::DistanceThreshold(o.threshold, 3, o.distance), strips.num_regions(), hac.num_clusters,
        hac.seconds, map.c_str(), merges.c_str());
  } else {
    std::printf("clustered %d regions into %u (%s linkage, %s, similarity >= %g) in %.3f s\n", strips.num_regions(),
                hac.num_clusters, seg::LinkageName(o.linkage), seg::StripDistanceName(o.distance), o.threshold,
                hac.seconds);
    if (out) std::printf("wrote %s\n", out->c_str());
    if (viz) std::printf("wrote pictures in %s\n", viz->c_str());
  }
  return 0;
}

}  // namespace matscan::cli
