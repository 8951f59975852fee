#pragma once
// Pinhole devices of the rig (camera and projector) with OpenCV's distortion
// model, and the turntable's rigid motion. Conventions (proto/calibration.proto):
// a Pose is rig_from_device (row-major rotation, device centre); the device
// looks down +z, x right, y down; pixel centres sit at integer coordinates.

#include <Eigen/Core>
#include <string>

#include "calibration.pb.h"

namespace matscan::geometry {

class PinholeDevice {
 public:
  // Throws std::invalid_argument naming `what` and the bad field (focal
  // lengths <= 0, a rotation that is not 9 numbers or not orthonormal, a
  // zero size).
  static PinholeDevice FromCalibration(const Intrinsics& intrinsics, const Pose& pose,
                                       const std::string& what);

  int width() const { return width_; }
  int height() const { return height_; }
  const Eigen::Vector3d& center() const { return center_; }
  // Metres per pixel at depth 1 (1 / focal length, the mean of x and y).
  double pixel_angle() const { return 2.0 / (fx_ + fy_); }
  // The optical axis in the rig frame.
  Eigen::Vector3d axis() const { return rotation_.col(2); }

  // Pixel of a rig-frame point and its depth along the optical axis; false
  // when the point is behind the device.
  bool Project(const Eigen::Vector3d& rig_point, Eigen::Vector2d* pixel, double* depth) const;
  // The unit direction, in the rig frame, of the ray through a pixel.
  Eigen::Vector3d Ray(const Eigen::Vector2d& pixel) const;

 private:
  void Distort(double x, double y, double* xd, double* yd) const;
  int width_ = 0, height_ = 0;
  double fx_ = 1, fy_ = 1, cx_ = 0, cy_ = 0;
  double k1_ = 0, k2_ = 0, p1_ = 0, p2_ = 0, k3_ = 0;
  Eigen::Matrix3d rotation_ = Eigen::Matrix3d::Identity();  // rig_from_device
  Eigen::Vector3d center_ = Eigen::Vector3d::Zero();
};

// The turntable: the object frame coincides with the rig frame at angle 0; a
// point p of the object is, at angle a, at c + R(axis, a) (p - c).
class Turntable {
 public:
  // Throws std::invalid_argument when the axis is zero or not finite.
  explicit Turntable(const RigCalibration& calibration);
  Eigen::Vector3d ObjectToRig(const Eigen::Vector3d& p, double angle_deg) const;
  Eigen::Vector3d RigToObject(const Eigen::Vector3d& p, double angle_deg) const;
  // Directions (no translation).
  Eigen::Vector3d RotateToRig(const Eigen::Vector3d& d, double angle_deg) const;
  Eigen::Vector3d RotateToObject(const Eigen::Vector3d& d, double angle_deg) const;

 private:
  Eigen::Matrix3d Rotation(double angle_deg) const;
  Eigen::Vector3d axis_, center_;
};

}  // namespace matscan::geometry
