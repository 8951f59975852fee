#pragma once
// Normals and the triangle mesh of a fused cloud (PCL, inside surface.cc
// only: its headers are heavy).

#include <Eigen/Core>
#include <array>
#include <cstdint>
#include <string>
#include <vector>

namespace matscan::geometry {

struct SurfaceOptions {
  // Neighbours of the normal estimate (PCL NormalEstimationOMP, k-search).
  int normal_neighbours = 64;
  // Greedy projection triangulation: search radius as a multiple of the
  // point spacing, mu, neighbours.
  double mesh_radius = 3.0;
  double mesh_mu = 2.5;
  int mesh_neighbours = 100;
  // Crease-aware refinement of the normals: iterations of the reweighted
  // plane fit (0 = off) and the width of its weights, a multiple of the
  // point spacing (at least three times the cloud's noise).
  int crease_iterations = 6;
  double crease_sigma = 0.5;
  // ... and the spatial width of its weights, a multiple of the spacing
  // (0 = every neighbour alike). 2 with 64 neighbours: the shoe's mean
  // normal error 3.27 -> 2.91 deg (48 neighbours, no spatial weight: 3.27).
  double crease_reach = 2.0;
  // Where the surface bends within the neighbourhood, the chosen plane's
  // normal is refined by a quadric fitted with the same weights, when an F
  // test finds its bending terms significant at this level, and by a plane
  // refitted with the same weights elsewhere (0 = neither: the reweighted
  // plane through the point). 20 on the 1280x960 library: the starfruit
  // 2.87 -> 2.35 deg, the robot 2.96 -> 2.53 (with the noise estimate that
  // no longer counts bending as noise); 10 lets more crease points bend to
  // the other face, 50 leaves the ribs planar.
  double quadric_f = 20;
  // 0 = one per core.
  int threads = 0;
  std::string Check() const;
};

// Statistical outlier removal (PCL): a point whose mean distance to its
// `neighbours` nearest is more than `std_devs` standard deviations above the
// cloud's mean is a stray (a mis-decoded pixel at a depth edge, a mixed
// pixel). Returns, per point, whether to keep it.
std::vector<bool> InlierMask(const std::vector<Eigen::Vector3d>& points, int neighbours, double std_devs);

struct Surface {
  std::vector<Eigen::Vector3d> normals;              // unit, parallel to the points
  std::vector<std::array<uint32_t, 3>> triangles;    // indices into the points
};

// `viewpoints[i]`: a position from which point i was seen (object frame); its
// normal is turned to face it. `spacing`: the typical distance between
// neighbouring points (the fusion voxel).
Surface EstimateSurface(const std::vector<Eigen::Vector3d>& points,
                        const std::vector<Eigen::Vector3d>& viewpoints, double spacing,
                        const SurfaceOptions& options);

}  // namespace matscan::geometry
