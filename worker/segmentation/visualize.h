#pragma once
// The pictures the thesis judges segmentations and clusterings by:
//   Fig. 4-3  regions in their average colours (over-merging shows as a
//             colour that is in no input) and in random colours (under-
//             merging shows as boundaries inside one material)
//   Fig. 5-1  the intensity-strip plot: a row per region, a column per image
//   Fig. 5-3  the same rows ordered by cluster
//   Fig. 5-4  that plot beside the distance matrix, clusters as diagonal
//             squares holding their regions' colours, rows aligned
//   Fig. 5-7  pre- vs post-clustering side by side
// (Fig. 5-2, the mean image, is MeanImage in region_stats.h.) Pure pixel
// work; writing them is image_io.h's.

#include <array>
#include <cstdint>
#include <vector>

#include "worker/segmentation/hac.h"
#include "worker/segmentation/image.h"
#include "worker/segmentation/region_stats.h"

namespace matscan::segmentation {

using Colour = std::array<uint8_t, 3>;

// A fixed, well-spread colour per id (the same id is the same colour in
// every picture).
Colour RandomColour(uint32_t id);
// [0, 1] RGB to 8 bits.
Colour ToColour(const std::array<double, 3>& rgb);

// Every pixel in the colour of its label: colour_of_label[label], label 0
// (and labels past the end) in `background`.
RgbImage PaintLabels(const LabelImage& labels, const std::vector<Colour>& colour_of_label,
                     Colour background = {128, 128, 128});

// The colour of every label id in the mean image (index = label id).
std::vector<Colour> MeanColourOfLabels(const RegionStrips& strips);

// Region order for the plots: clusters in order of their first region,
// regions within a cluster in index order. Identity when clusters is null.
std::vector<int> ClusterOrder(int num_regions, const std::vector<uint32_t>* cluster_of_region);

struct StripPlotStyle {
  // Target extent of the plot area; cells are whole pixels.
  int target_width = 900;
  int target_height = 900;
  // Scale so that the brightest strip value shows as full intensity: a
  // light-spin stack is mostly dark (5.2.1).
  bool normalise = true;
};

// Fig. 5-1 (clusters null) or 5-3 (clusters given: rows in cluster order,
// and a bar at the left in each cluster's colour, with a dark line between
// clusters). At most target_height rows: more regions are subsampled evenly.
RgbImage StripPlot(const RegionStrips& strips, const std::vector<uint32_t>* cluster_of_region,
                   const StripPlotStyle& style = {});

// Fig. 5-4: the clustered strip plot and, to its right on the same rows, the
// distance matrix of the regions (grey: brighter = more distant, scaled to
// the largest distance shown) with every cluster's diagonal square filled
// with its regions' mean-image colours, a row each, and outlined.
RgbImage ClusterPicture(const RegionStrips& strips, const std::vector<uint32_t>& cluster_of_region,
                        StripDistance distance, const StripPlotStyle& style = {});

// Images left to right with a gap, on a dark background.
RgbImage SideBySide(const std::vector<const RgbImage*>& images, int gap = 8);
// Images top to bottom with a gap.
RgbImage Stacked(const std::vector<const RgbImage*>& images, int gap = 8);

}  // namespace matscan::segmentation
