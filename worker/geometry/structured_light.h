#pragma once
// One view of a structured-light scan (thesis §3.1.3): decode the gray-code
// frames of one camera and one projector into camera -> projector pixel
// correspondences (OpenCV's GrayCodePattern::getProjPixel, which returns true
// on *error*, with a shadow mask from the white and dark frames), then
// triangulate each projector pixel against the calibrated projector.

#include <Eigen/Core>
#include <cstdint>
#include <string>
#include <vector>

#include "worker/geometry/camera_model.h"
#include "worker/image/png.h"

namespace matscan::geometry {

struct DecodeOptions {
  // A pixel is lit by the projector when white - dark reaches this, as a
  // fraction of full scale (OpenCV's black threshold; shadows fail it).
  double min_white_dark = 0.015;
  // A bit decodes when |pattern - inverse| reaches this fraction of full
  // scale (OpenCV's white threshold).
  double min_bit_contrast = 0.008;
  std::string Check() const;
};

// Per camera pixel, the projector pixel it sees (row * projector width +
// column), or -1 (shadow, undecodable).
struct Correspondences {
  int width = 0, height = 0;
  int projector_width = 0, projector_height = 0;
  std::vector<int32_t> projector_pixel;
  size_t decoded() const;
};

// `patterns` are the camera frames of PROJECTOR_PATTERN 2 .. 2 + n - 1 in
// order (n must be the length of OpenCV's sequence for the projector's
// size), by pointer (frames are large: a capture's are not copied);
// `white` and `dark` those of patterns 1 and 0. Throws
// std::invalid_argument naming what is wrong (sizes differ, wrong count,
// a null frame).
Correspondences DecodeGrayCode(const std::vector<const image::Image*>& patterns, const image::Image& white,
                               const image::Image& dark, int projector_width, int projector_height,
                               const DecodeOptions& options);

// The number of images OpenCV's gray-code sequence has for a projector.
int GrayCodeImageCount(int projector_width, int projector_height);

struct TriangulationOptions {
  // Rays whose closest approach is farther than this (metres) are rejected.
  double max_ray_gap = 0.002;
  // Projector pixels seen by fewer camera pixels than this are rejected
  // (stray decodes).
  int min_camera_pixels = 1;
  // Sub-pixel camera position of each projector pixel from its neighbours
  // within this many projector pixels (a (2r+1)^2 window; 0 = the centroid
  // of its own camera pixels alone; at most 5). See Triangulate.
  int subpixel_window = 1;
  std::string Check() const;
};

// A triangulated point of one view, rig frame.
struct ViewPoint {
  Eigen::Vector3d position;
  Eigen::Vector2d camera_pixel;  // centroid of the camera pixels that saw it
  int32_t projector_pixel;
};

// One point per decoded projector pixel: the ray through the camera position
// of the projector pixel's centre (the centroid of the camera pixels that
// decoded to it, refined from its neighbours' when subpixel_window > 0)
// against the ray through the projector pixel's centre, at their closest
// approach.
std::vector<ViewPoint> Triangulate(const Correspondences& c, const PinholeDevice& camera,
                                   const PinholeDevice& projector, const TriangulationOptions& options);

}  // namespace matscan::geometry
