#include "worker/geometry/camera_model.h"

#include <Eigen/Geometry>
#include <cmath>
#include <stdexcept>

namespace matscan::geometry {
namespace {

constexpr double kPi = 3.14159265358979323846;

Eigen::Vector3d ToEigen(const Vec3& v) { return {v.x(), v.y(), v.z()}; }

}  // namespace

PinholeDevice PinholeDevice::FromCalibration(const Intrinsics& k, const Pose& pose,
                                             const std::string& what) {
  PinholeDevice d;
  if (k.width() == 0 || k.height() == 0) throw std::invalid_argument(what + ": width and height must be > 0");
  if (!(k.fx() > 0) || !(k.fy() > 0)) throw std::invalid_argument(what + ": fx and fy must be > 0");
  d.width_ = static_cast<int>(k.width());
  d.height_ = static_cast<int>(k.height());
  d.fx_ = k.fx();
  d.fy_ = k.fy();
  d.cx_ = k.cx();
  d.cy_ = k.cy();
  if (k.distortion_size() != 0 && k.distortion_size() != 4 && k.distortion_size() != 5) {
    throw std::invalid_argument(what + ": distortion must have 4 or 5 coefficients");
  }
  if (k.distortion_size() >= 4) {
    d.k1_ = k.distortion(0);
    d.k2_ = k.distortion(1);
    d.p1_ = k.distortion(2);
    d.p2_ = k.distortion(3);
    if (k.distortion_size() == 5) d.k3_ = k.distortion(4);
  }
  if (pose.rotation_size() == 0) {
    d.rotation_.setIdentity();
  } else if (pose.rotation_size() == 9) {
    for (int r = 0; r < 3; ++r) {
      for (int c = 0; c < 3; ++c) d.rotation_(r, c) = pose.rotation(3 * r + c);
    }
    const double err = (d.rotation_.transpose() * d.rotation_ - Eigen::Matrix3d::Identity()).norm();
    if (!(err < 1e-6) || !(d.rotation_.determinant() > 0)) {
      throw std::invalid_argument(what + " pose: rotation is not a proper rotation matrix");
    }
  } else {
    throw std::invalid_argument(what + " pose: rotation must have 9 numbers (row-major 3x3)");
  }
  d.center_ = ToEigen(pose.translation());
  if (!d.center_.allFinite()) throw std::invalid_argument(what + " pose: translation is not finite");
  return d;
}

void PinholeDevice::Distort(double x, double y, double* xd, double* yd) const {
  const double r2 = x * x + y * y;
  const double radial = 1 + r2 * (k1_ + r2 * (k2_ + r2 * k3_));
  *xd = x * radial + 2 * p1_ * x * y + p2_ * (r2 + 2 * x * x);
  *yd = y * radial + p1_ * (r2 + 2 * y * y) + 2 * p2_ * x * y;
}

bool PinholeDevice::Project(const Eigen::Vector3d& rig_point, Eigen::Vector2d* pixel,
                            double* depth) const {
  const Eigen::Vector3d p = rotation_.transpose() * (rig_point - center_);
  if (!(p.z() > 1e-9)) return false;
  double xd, yd;
  Distort(p.x() / p.z(), p.y() / p.z(), &xd, &yd);
  *pixel = {fx_ * xd + cx_, fy_ * yd + cy_};
  if (depth) *depth = p.z();
  return true;
}

Eigen::Vector3d PinholeDevice::Ray(const Eigen::Vector2d& pixel) const {
  const double xd = (pixel.x() - cx_) / fx_, yd = (pixel.y() - cy_) / fy_;
  double x = xd, y = yd;
  // Fixed-point inversion of the distortion (as cv::undistortPoints), until
  // the step is below 1e-14 in normalised coordinates (some 1e-11 pixel: a
  // tighter bound can sit one ulp away for all 20 steps); nothing to invert
  // without distortion.
  const bool distorted = k1_ != 0 || k2_ != 0 || k3_ != 0 || p1_ != 0 || p2_ != 0;
  for (int i = 0; distorted && i < 20; ++i) {
    double dx, dy;
    Distort(x, y, &dx, &dy);
    const double ex = xd - dx, ey = yd - dy;
    x += ex;
    y += ey;
    if (std::abs(ex) < 1e-14 && std::abs(ey) < 1e-14) break;
  }
  return (rotation_ * Eigen::Vector3d(x, y, 1)).normalized();
}

Turntable::Turntable(const RigCalibration& calibration)
    : axis_(ToEigen(calibration.turntable_axis())), center_(ToEigen(calibration.turntable_center())) {
  if (!axis_.allFinite() || !(axis_.norm() > 1e-12)) {
    throw std::invalid_argument("calibration: turntable_axis must be a non-zero vector");
  }
  axis_.normalize();
  if (!center_.allFinite()) throw std::invalid_argument("calibration: turntable_center is not finite");
}

Eigen::Matrix3d Turntable::Rotation(double angle_deg) const {
  return Eigen::AngleAxisd(angle_deg * kPi / 180.0, axis_).toRotationMatrix();
}

Eigen::Vector3d Turntable::ObjectToRig(const Eigen::Vector3d& p, double a) const {
  return center_ + Rotation(a) * (p - center_);
}
Eigen::Vector3d Turntable::RigToObject(const Eigen::Vector3d& p, double a) const {
  return center_ + Rotation(a).transpose() * (p - center_);
}
Eigen::Vector3d Turntable::RotateToRig(const Eigen::Vector3d& d, double a) const { return Rotation(a) * d; }
Eigen::Vector3d Turntable::RotateToObject(const Eigen::Vector3d& d, double a) const {
  return Rotation(a).transpose() * d;
}

}  // namespace matscan::geometry
