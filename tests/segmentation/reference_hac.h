#pragma once
// A plain O(n^3) HAC straight from the thesis's steps (5.1): find the closest
// pair of clusters by the linkage's definition, merge if within the
// threshold, repeat. Linkages computed from the regions every time: complete
// = max over region pairs, average = size-weighted mean over region pairs,
// centroid = distance of the size-weighted mean strips (eq. 5.1).

#include <cstdint>
#include <vector>

#include "worker/segmentation/hac.h"

namespace matscan::segmentation::reference {

// Cluster per region, numbered in order of the lowest region.
std::vector<uint32_t> Hac(const HacInput& input, const HacOptions& options);

}  // namespace matscan::segmentation::reference
