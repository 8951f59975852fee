#pragma once
// What the later stages read out of a capture Dataset: the observations of a
// set of points in each point's local frame (the input of a fit), and the
// cloud for looking at (PLY).

#include <cstdint>
#include <vector>

#include "dataset.pb.h"
#include "observations.pb.h"
#include "worker/geometry/ply.h"

namespace matscan::geometry {

// Every colour observation of the given points (all points when `points` is
// empty): light and view directions in the point's local frame (eq. 6.7,
// normal and an adjacent mesh edge), the colour, and the irradiance
// intensity / distance^2. Throws std::invalid_argument when the Dataset's
// arrays are inconsistent (naming the field) or a point id is out of range.
RegionObservations ObservationsOfPoints(const Dataset& dataset, const std::vector<uint32_t>& points);

// The same for many regions at once, in one pass: `region_of_point[i]` is
// point i's region, 0..num_regions-1, or >= num_regions for none; returns
// the observations of every region. Throws std::invalid_argument as
// ObservationsOfPoints, or when region_of_point is not one per point.
// `max_per_region` > 0 keeps at most that many of a region's observations,
// evenly spread over them in their order (view, point, light), without
// materialising the rest (a large region has millions); `totals`, if
// given, gets every region's number of observations before the cap.
std::vector<RegionObservations> ObservationsOfRegions(const Dataset& dataset,
                                                      const std::vector<uint32_t>& region_of_point,
                                                      uint32_t num_regions, size_t max_per_region = 0,
                                                      std::vector<uint64_t>* totals = nullptr);

// The Dataset's points with normals, faces, and each point's mean observed
// colour (8-bit); region and material 0.
PlyCloud CloudOfDataset(const Dataset& dataset);

// Throws std::invalid_argument naming the first inconsistent field.
void CheckDataset(const Dataset& dataset);

}  // namespace matscan::geometry
