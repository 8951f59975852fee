#pragma once
// What HAC needs from a segmentation (thesis 5.2.1): per region its size,
// its intensity strip (mean colour in every image of the stack) and its
// colour in the mean image (Fig. 5-2), for the pictures.

#include <array>
#include <cstdint>
#include <span>
#include <string>
#include <vector>

#include "worker/segmentation/image.h"

namespace matscan::segmentation {

struct RegionStrips {
  // The region ids present in the label image, ascending; region index r
  // (0-based, the order of everything below) is label_ids[r].
  std::vector<uint32_t> label_ids;
  int num_images = 0;
  // num_regions x (3 * num_images): mean R, G, B of the region in image i at
  // [r * 3 * num_images + 3 * i + c], scaled to [0, 1].
  std::vector<double> strips;
  // Pixels per region.
  std::vector<double> sizes;
  // Mean colour of the region in the mean image, [0, 1].
  std::vector<std::array<double, 3>> mean_colour;

  int num_regions() const { return static_cast<int>(label_ids.size()); }
};

// Computes the strips of every nonzero label. Returns false with `error`
// set when the labels and the images differ in size or there are no images.
bool ComputeRegionStrips(const LabelImage& labels, std::span<const RgbImage> images, RegionStrips* out,
                         std::string* error);

// The merged label image of a clustering: every pixel of region r gets
// cluster_of_region[r] + 1 (clusters 1..C), label 0 stays 0. `strips` names
// the regions (label_ids) the clustering was computed on.
LabelImage MergeLabels(const LabelImage& labels, const RegionStrips& strips,
                       const std::vector<uint32_t>& cluster_of_region);

// The pixel-wise mean of the stack (Fig. 5-2), rounded. Images of equal size.
RgbImage MeanImage(std::span<const RgbImage> images);

}  // namespace matscan::segmentation
