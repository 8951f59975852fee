#pragma once
// Fusing the views of a turntable scan into one cloud in the object frame,
// with duplicate removal: points of all views that fall in one voxel become
// one point (their mean).

#include <Eigen/Core>
#include <string>
#include <vector>

namespace matscan::geometry {

struct FusionOptions {
  // Edge of the voxels, metres: points closer than about this merge.
  double voxel_size = 0.001;
  std::string Check() const;
};

struct FusedCloud {
  std::vector<Eigen::Vector3d> points;  // object frame
  std::vector<int> view;                // for each point, the view that saw it most
  std::vector<int> support;             // points of all views merged into it
};

// `views[v]` holds view v's points, already in the object frame.
FusedCloud FusePoints(const std::vector<std::vector<Eigen::Vector3d>>& views,
                      const FusionOptions& options);

}  // namespace matscan::geometry
