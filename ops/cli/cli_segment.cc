// matscan segment: an image stack -> a 16-bit label image (thesis ch. 4).

#include <chrono>
#include <cstdio>
#include <string>

#include "ops/cli/cli.h"
#include "ops/cli/segmentation_flags.h"
#include "worker/segmentation/image_io.h"
#include "worker/segmentation/image_segmentation.h"
#include "worker/segmentation/region_stats.h"
#include "worker/segmentation/visualize.h"

namespace matscan::cli {
namespace {

namespace seg = matscan::segmentation;

const char kHelp[] =
    "usage: matscan segment (--images F... | --dir D) --out labels.png [--metric mean|median|max]\n"
    "                       [--k K] [--sigma S] [--min-size M] [--skip-dark A] [--skip-bright B]\n"
    "                       [--bilateral] [--mask F] [--viz DIR] [--json]\n\n"
    "Segments a stack of images of one object, taken from a fixed camera under different\n"
    "lights (thesis ch. 4), into regions likely to be of one material: Felzenszwalb-\n"
    "Huttenlocher graph segmentation on the 8-neighbourhood pixel grid, where the weight\n"
    "between two neighbours combines their RGB differences in every image. With one image\n"
    "it is exactly the original algorithm. Writes the regions as a 16-bit PNG: region ids\n"
    "1..R, 0 = outside the mask.\n\n"
    "  --images F...   the stack, 8-bit RGB images of one size (PNG, JPEG, TIFF, BMP)\n"
    "  --dir D         every image in D, in name order (instead of --images)\n"
    "  --out F         the label image to write (.png, required)\n"
    "  --metric M      how one edge's differences over the stack combine: max (default:\n"
    "                  an edge seen under any light separates), mean, median (Fig. 4-2)\n"
    "  --k K           scale of the threshold k/|C|; larger k, larger regions (default 10,\n"
    "                  the thesis's value for stacks; > 0)\n"
    "  --sigma S       Gaussian smoothing of each image first (default 0.8)\n"
    "  --min-size M    merge regions smaller than M pixels into a neighbour (default 20)\n"
    "  --skip-dark A   a pixel whose brightest channel is <= A in an image is left out of\n"
    "                  that image's differences (thesis 4.5; default off)\n"
    "  --skip-bright B likewise for a channel >= B (saturated; default off). An edge left\n"
    "                  out of every image uses all images, as if skipping were off.\n"
    "  --bilateral     bilateral pre-filter of every image (slower, rarely better)\n"
    "  --mask F        object mask, the images' size; pixels that are 0 get label 0\n"
    "  --viz DIR       write the thesis's pictures to DIR: fig4-3.png (an input, regions in\n"
    "                  average colours, regions in random colours), regions_average.png,\n"
    "                  regions_random.png, mean_image.png (Fig. 5-2)\n"
    "  --json          print {regions, sizes, timings, ...} as JSON\n\n"
    "examples:\n"
    "  matscan segment --dir captures/view0 --out view0_labels.png --viz view0_viz\n"
    "  matscan segment --images a.png b.png c.png --metric mean --k 10 --out labels.png --json\n"
    "  matscan segment --images photo.png --k 300 --sigma 0.5 --out labels.png\n\n"
    "exit status: 0 segmented, 1 unreadable or unsuitable images, 2 bad usage\n";

}  // namespace

int RunSegment(const std::vector<std::string>& argv) {
  if (PrintHelpIfAsked(argv, kHelp)) return 0;
  Args args(argv);
  seg::StackSegmentationOptions o;
  const std::vector<std::string> paths = StackPaths(args);
  const std::string out = args.Require("--out");
  if (std::optional<std::string> m = args.Value("--metric")) {
    if (!seg::ParseStackMetric(*m, &o.metric)) throw UsageError("--metric must be mean, median or max, not '" + *m + "'");
  }
  o.k = args.Double("--k", o.k);
  if (!(o.k > 0)) throw UsageError("--k must be > 0");
  o.sigma = args.Double("--sigma", o.sigma);
  if (!(o.sigma >= 0 && o.sigma <= 100)) throw UsageError("--sigma must be in [0, 100]");
  const long long min_size = args.Int("--min-size", o.min_size);
  if (min_size < 0 || min_size > 1 << 30) throw UsageError("--min-size must be >= 0");
  o.min_size = static_cast<int>(min_size);
  if (args.Has("--skip-dark")) {
    const long long a = args.Int("--skip-dark", 0);
    if (a < 0 || a > 255) throw UsageError("--skip-dark must be in [0, 255]");
    o.skip_dark = static_cast<int>(a);
  }
  if (args.Has("--skip-bright")) {
    const long long b = args.Int("--skip-bright", 255);
    if (b < 0 || b > 255) throw UsageError("--skip-bright must be in [0, 255]");
    o.skip_bright = static_cast<int>(b);
  }
  o.bilateral = args.Flag("--bilateral");
  const std::optional<std::string> mask_path = args.Value("--mask");
  const std::optional<std::string> viz = args.Value("--viz");
  const bool json = args.Flag("--json");
  args.Finish();
  if (std::string e = o.Check(); !e.empty()) throw UsageError(e);

  const auto t0 = std::chrono::steady_clock::now();
  const std::vector<seg::RgbImage> images = seg::ReadImageStack(paths);
  seg::Mask mask;
  if (mask_path) mask = seg::ReadMask(*mask_path, images[0].width, images[0].height);
  const double read_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  const seg::StackSegmentation s = seg::SegmentImageStack(images, mask_path ? &mask : nullptr, o);
  if (!s.ok()) throw Failure(s.message);
  if (s.num_regions() > 65535) {
    throw Failure(out + ": " + std::to_string(s.num_regions()) +
                  " regions do not fit a 16-bit label image; raise --k or --min-size");
  }
  seg::WriteLabelImage(out, s.labels);

  if (viz) {
    MakeVizDir(*viz);
    seg::RegionStrips strips;
    std::string error;
    if (!seg::ComputeRegionStrips(s.labels, images, &strips, &error)) throw Failure(error);
    const seg::RgbImage average = seg::PaintLabels(s.labels, seg::MeanColourOfLabels(strips));
    std::vector<seg::Colour> random(s.num_regions() + 1);
    for (uint32_t l = 1; l <= s.num_regions(); ++l) random[l] = seg::RandomColour(l);
    const seg::RgbImage randomised = seg::PaintLabels(s.labels, random);
    const seg::RgbImage mean = seg::MeanImage(images);
    WriteVizImage(*viz, "regions_average.png", average);
    WriteVizImage(*viz, "regions_random.png", randomised);
    WriteVizImage(*viz, "mean_image.png", mean);
    // Fig. 4-3 shows one input; with a light-spin stack the mean image is the
    // one that shows the whole object.
    WriteVizImage(*viz, "fig4-3.png", seg::SideBySide({images.size() > 1 ? &mean : &images[0], &average, &randomised}));
  }

  const seg::StackSegmentationTimings& t = s.timings;
  if (json) {
    std::string sizes;
    for (size_t r = 0; r < s.sizes.size(); ++r) sizes.append(r ? "," : "").append(std::to_string(s.sizes[r]));
    std::printf(
        "{\"labels\": \"%s\", \"width\": %d, \"height\": %d, \"images\": %zu, \"regions\": %u,\n"
        " \"options\": {\"metric\": \"%s\", \"k\": %g, \"sigma\": %g, \"min_size\": %d, \"skip_dark\": %d, "
        "\"skip_bright\": %d, \"bilateral\": %s, \"mask\": %s},\n"
        " \"timings\": {\"read_seconds\": %.6f, \"filter_seconds\": %.6f, \"weights_seconds\": %.6f, "
        "\"sort_seconds\": %.6f, \"merge_seconds\": %.6f, \"segment_seconds\": %.6f},\n"
        " \"sizes\": [%s]}\n",
        out.c_str(), s.labels.width, s.labels.height, images.size(), s.num_regions(), seg::StackMetricName(o.metric),
        o.k, o.sigma, o.min_size, o.skip_dark, o.skip_bright, o.bilateral ? "true" : "false",
        mask_path ? "true" : "false", read_seconds, t.filter_seconds, t.weights_seconds, t.sort_seconds,
        t.merge_seconds, t.total_seconds, sizes.c_str());
  } else {
    std::printf("segmented %zu image%s of %dx%d into %u regions in %.3f s (metric %s, k %g, sigma %g, min size %d)\n",
                images.size(), images.size() == 1 ? "" : "s", s.labels.width, s.labels.height, s.num_regions(),
                t.total_seconds, seg::StackMetricName(o.metric), o.k, o.sigma, o.min_size);
    std::printf("wrote %s%s%s\n", out.c_str(), viz ? " and pictures in " : "", viz ? viz->c_str() : "");
  }
  return 0;
}

}  // namespace matscan::cli
