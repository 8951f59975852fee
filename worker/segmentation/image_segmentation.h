#pragma once
// Image-stack segmentation (thesis ch. 4): Felzenszwalb-Huttenlocher on the
// 8-neighbourhood pixel grid of N >= 1 images of one scene taken from a fixed
// camera under different light, where the weight of the edge between two
// neighbouring pixels combines their colour differences in every image.
//
// Per image, as in the original program: every channel is smoothed with a
// normalised Gaussian of half-length ceil(4 sigma) + 1 (sigma floored at
// 0.01, borders clamped), and the difference of two pixels is the Euclidean
// distance of their smoothed RGB values, in float. The edge weight is the
// mean, median or maximum of those differences over the images (Fig. 4-2).
// Each pixel has four edges, to its right, lower, lower-right and upper-right
// neighbours, in that order; ties of weight are broken by that order, pixel
// by pixel in raster order (see graph_segmentation.h on ties).
//
// With one image and skipping off, the partition is exactly the original
// program's (tests/segmentation/ compares it with a plain implementation
// written from the paper on many images).

#include <chrono>
#include <memory>
#include <span>
#include <string>
#include <vector>

#include "worker/segmentation/graph_segmentation.h"
#include "worker/segmentation/image.h"

namespace matscan::segmentation {

// How the per-image differences of one edge combine into its weight.
enum class StackMetric { kMean, kMedian, kMax };
const char* StackMetricName(StackMetric metric);
// Parses "mean", "median", "max"; returns false for anything else.
bool ParseStackMetric(const std::string& name, StackMetric* metric);

struct StackSegmentationOptions {
  // Gaussian smoothing of every image before the differences (the original
  // program's sigma; Felzenszwalb and Huttenlocher use 0.8).
  double sigma = 0.8;
  // k and min_size of the graph segmentation. k = 10 is the thesis's value
  // for its stack results; small k is strict (more, smaller regions).
  double k = 10;
  int min_size = 20;
  // Max is the default because it is the strict choice: an edge visible
  // under any one light separates the regions (over-merging is worse than
  // under-merging; HAC merges what was split needlessly).
  StackMetric metric = StackMetric::kMax;
  // Edge-pixel skipping (thesis 4.5). A pixel whose brightest channel is at
  // or below skip_dark (underexposed) or at or above skip_bright (saturated)
  // in an image says nothing reliable in that image: the differences of its
  // edges in that image are left out of the metric. If every image of an edge
  // is left out, the edge falls back to the metric over all images, as if
  // skipping were off, so a region that is dark in every image is still
  // segmented by what little it shows. skip_dark < 0 and skip_bright > 255
  // turn skipping off (the defaults). Judged on the input pixels, before any
  // filtering; a pixel is also skipped when a skipped pixel lies within the
  // reach of the Gaussian (the last nonzero tap, ceil(4 sigma) pixels), since
  // smoothing mixes the unreliable value into its own.
  int skip_dark = -1;
  int skip_bright = 256;
  // Bilateral pre-filter of every image (thesis 4.5: a little effective, not
  // worth its time, so off by default), applied before the Gaussian.
  bool bilateral = false;
  // Neighbourhood diameter and the colour and space sigmas of the filter
  // (OpenCV's bilateralFilter).
  int bilateral_diameter = 9;
  double bilateral_sigma_color = 20;
  double bilateral_sigma_space = 5;

  // Empty when valid, else one line naming the field and the constraint.
  std::string Check() const;
  GraphSegmentationOptions graph() const { return {k, min_size}; }
};

enum class SegmentationStatus { kOk, kBadInput };

struct StackSegmentationTimings {
  double filter_seconds = 0;   // bilateral (if on)
  double weights_seconds = 0;  // smoothing and edge weights
  // The graph segmentation sorts edges bucket by bucket as its merge loop
  // reaches them: sort_seconds is the bucketing and sorting in it,
  // merge_seconds the rest (both phases, filtering, numbering the regions).
  double sort_seconds = 0;
  double merge_seconds = 0;
  double total_seconds = 0;
};

struct StackSegmentation {
  SegmentationStatus status = SegmentationStatus::kBadInput;
  // Why the input was refused; empty when ok().
  std::string message;
  // Region id per pixel: 1..num_regions in raster order of their first
  // pixel, 0 outside the mask.
  LabelImage labels;
  // sizes[r - 1] = pixels of region r.
  std::vector<uint32_t> sizes;
  StackSegmentationTimings timings;

  bool ok() const { return status == SegmentationStatus::kOk; }
  uint32_t num_regions() const { return static_cast<uint32_t>(sizes.size()); }
};

// Memory that SegmentImageStack keeps between calls: segmenting many images
// of about the same size with one workspace allocates and faults in its
// buffers (about 80 bytes per pixel) once instead of every call. It holds no
// results, only scratch; one per thread (it is not thread-safe).
class SegmentationWorkspace {
 public:
  SegmentationWorkspace();
  ~SegmentationWorkspace();
  SegmentationWorkspace(const SegmentationWorkspace&) = delete;
  SegmentationWorkspace& operator=(const SegmentationWorkspace&) = delete;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
  friend StackSegmentation SegmentImageStack(std::span<const RgbImage> images, const Mask* mask,
                                             const StackSegmentationOptions& options,
                                             SegmentationWorkspace* workspace);
};

// Segments a stack of images of equal size. `mask`, if not null, must have
// the images' size; pixels outside it get label 0, belong to no region and
// have no edges. `workspace`, if not null, is used and kept for the next
// call. Bad input (no images, different sizes, an empty image, a mask of the
// wrong size, more than 2^30 pixels counted in whole 4x4 tiles) gives
// kBadInput with a message; throws std::invalid_argument only when `options`
// fails Check().
StackSegmentation SegmentImageStack(std::span<const RgbImage> images, const Mask* mask,
                                    const StackSegmentationOptions& options,
                                    SegmentationWorkspace* workspace = nullptr);

// The Gaussian the original program smooths with: the half mask m[0..len-1],
// normalised so that m[0] + 2 * sum(m[1..]) = 1. Exposed for the tests.
std::vector<float> SmoothingMask(float sigma);

}  // namespace matscan::segmentation
