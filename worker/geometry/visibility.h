#pragma once
// Which points of the fused cloud a view sees, and where (thesis ch. 7: the
// 3D point -> pixel mappings of each camera view): a point is visible when
// its normal faces the camera and nothing of the mesh lies in front of it
// (a depth test against the mesh rasterised into the camera).

#include <Eigen/Core>
#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "worker/geometry/camera_model.h"

namespace matscan::geometry {

struct VisibilityOptions {
  // A point is hidden when the surface in front of it is nearer by more
  // than this (metres), or by more than `tolerance_pixels` camera pixels'
  // footprint at its depth, whichever is larger (a coarse camera measures
  // depth coarsely).
  double depth_tolerance = 0.002;
  double tolerance_pixels = 3;
  // The normal must face the camera: cos(normal, to camera) above this.
  double min_facing = 0.05;
  std::string Check() const;
};

struct ViewMapping {
  std::vector<uint32_t> point_index;
  std::vector<Eigen::Vector2d> pixel;
};

// Points, normals and triangles in the object frame; the view is the table at
// `angle_deg`. `measured_depth`, when given (camera z per pixel, 0 where
// this view measured nothing), must confirm a point: at least three of the
// four pixels its colours are sampled from measured its depth within the
// tolerance, the one nearest the point among them (else the largest share
// of its colour is another surface's: on the 1280x960 bowl, a rim whose edge
// the projector did not measure, in front of the far inner wall). That
// catches occluders the mesh lacks or stops short of (a
// surface too dark or too grazing for the projector: a metal rod's rim) at
// the price of the colours of surfaces this view saw in the projector's
// shadow (on the 1280x960 shoe, 2% of the mappings; the robot toy's
// mappings behind its metal legs went from 152 to 2).
ViewMapping VisiblePoints(const std::vector<Eigen::Vector3d>& points,
                          const std::vector<Eigen::Vector3d>& normals,
                          const std::vector<std::array<uint32_t, 3>>& triangles,
                          const PinholeDevice& camera, const Turntable& turntable, double angle_deg,
                          const VisibilityOptions& options,
                          const std::vector<float>* measured_depth = nullptr);

}  // namespace matscan::geometry
