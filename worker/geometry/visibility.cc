#include "worker/geometry/visibility.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>

namespace matscan::geometry {

std::string VisibilityOptions::Check() const {
  if (!(depth_tolerance > 0)) return "depth_tolerance must be > 0";
  if (!(tolerance_pixels >= 0)) return "tolerance_pixels must be >= 0";
  if (!(min_facing >= 0 && min_facing < 1)) return "min_facing must be in [0, 1)";
  return "";
}

ViewMapping VisiblePoints(const std::vector<Eigen::Vector3d>& points,
                          const std::vector<Eigen::Vector3d>& normals,
                          const std::vector<std::array<uint32_t, 3>>& triangles,
                          const PinholeDevice& camera, const Turntable& turntable, double angle_deg,
                          const VisibilityOptions& options, const std::vector<float>* measured_depth) {
  if (std::string e = options.Check(); !e.empty()) throw std::invalid_argument("visibility options: " + e);
  if (normals.size() != points.size()) throw std::invalid_argument("visibility: one normal per point");
  if (measured_depth && measured_depth->size() != static_cast<size_t>(camera.width()) * camera.height()) {
    throw std::invalid_argument("visibility: the measured depth map is not the camera's size");
  }
  const int w = camera.width(), h = camera.height();
  const size_t n = points.size();
  std::vector<Eigen::Vector2d> pixel(n);
  std::vector<double> depth(n, -1);
  for (size_t i = 0; i < n; ++i) {
    double d;
    if (camera.Project(turntable.ObjectToRig(points[i], angle_deg), &pixel[i], &d)) depth[i] = d;
  }
  // The depth buffer: the mesh's triangles, and every point as a one-pixel
  // splat (where the mesh has holes).
  std::vector<float> zbuf(static_cast<size_t>(w) * h, std::numeric_limits<float>::infinity());
  auto plot = [&](int x, int y, double z) {
    if (x < 0 || y < 0 || x >= w || y >= h) return;
    float& cell = zbuf[static_cast<size_t>(y) * w + x];
    cell = std::min(cell, static_cast<float>(z));
  };
  for (const auto& t : triangles) {
    if (t[0] >= n || t[1] >= n || t[2] >= n) continue;
    if (depth[t[0]] <= 0 || depth[t[1]] <= 0 || depth[t[2]] <= 0) continue;
    const Eigen::Vector2d &a = pixel[t[0]], &b = pixel[t[1]], &c = pixel[t[2]];
    const double area = (b.x() - a.x()) * (c.y() - a.y()) - (b.y() - a.y()) * (c.x() - a.x());
    if (std::abs(area) < 1e-12) continue;
    const int x0 = std::max(0, static_cast<int>(std::floor(std::min({a.x(), b.x(), c.x()}))));
    const int x1 = std::min(w - 1, static_cast<int>(std::ceil(std::max({a.x(), b.x(), c.x()}))));
    const int y0 = std::max(0, static_cast<int>(std::floor(std::min({a.y(), b.y(), c.y()}))));
    const int y1 = std::min(h - 1, static_cast<int>(std::ceil(std::max({a.y(), b.y(), c.y()}))));
    if (x1 - x0 > 512 || y1 - y0 > 512) continue;  // a degenerate sliver across the image
    for (int y = y0; y <= y1; ++y) {
      for (int x = x0; x <= x1; ++x) {
        const double l1 = ((b.x() - x) * (c.y() - y) - (b.y() - y) * (c.x() - x)) / area;
        const double l2 = ((c.x() - x) * (a.y() - y) - (c.y() - y) * (a.x() - x)) / area;
        const double l3 = 1 - l1 - l2;
        if (l1 < 0 || l2 < 0 || l3 < 0) continue;
        plot(x, y, l1 * depth[t[0]] + l2 * depth[t[1]] + l3 * depth[t[2]]);
      }
    }
  }
  for (size_t i = 0; i < n; ++i) {
    if (depth[i] > 0) plot(static_cast<int>(std::lround(pixel[i].x())), static_cast<int>(std::lround(pixel[i].y())), depth[i]);
  }
  const Eigen::Vector3d eye = turntable.RigToObject(camera.center(), angle_deg);
  ViewMapping out;
  for (size_t i = 0; i < n; ++i) {
    if (depth[i] <= 0) continue;
    const int x = static_cast<int>(std::lround(pixel[i].x())), y = static_cast<int>(std::lround(pixel[i].y()));
    if (x < 0 || y < 0 || x >= w || y >= h) continue;
    const Eigen::Vector3d to_eye = (eye - points[i]).normalized();
    if (normals[i].dot(to_eye) <= options.min_facing) continue;
    const double tolerance = std::max(options.depth_tolerance, options.tolerance_pixels * camera.pixel_angle() * depth[i]);
    if (depth[i] > zbuf[static_cast<size_t>(y) * w + x] + tolerance) continue;
    // Colours are sampled bilinearly: the four pixels around the point must
    // all show this surface, not the background or an occluding edge.
    const int x0 = static_cast<int>(std::floor(pixel[i].x())), y0 = static_cast<int>(std::floor(pixel[i].y()));
    bool on_surface = x0 >= 0 && y0 >= 0 && x0 + 1 < w && y0 + 1 < h;
    for (int dy = 0; on_surface && dy < 2; ++dy) {
      for (int dx = 0; on_surface && dx < 2; ++dx) {
        const float z = zbuf[static_cast<size_t>(y0 + dy) * w + x0 + dx];
        on_surface = std::abs(z - depth[i]) <= tolerance;
      }
    }
    if (!on_surface) continue;
    if (measured_depth) {
      // At least three of the four pixels its colours come from measured
      // it, the nearest (the largest bilinear weight, the pixel the point
      // is seen in) among them.
      int agree = 0;
      bool nearest = false;
      for (int dy = 0; dy < 2; ++dy) {
        for (int dx = 0; dx < 2; ++dx) {
          const float m = (*measured_depth)[static_cast<size_t>(y0 + dy) * w + x0 + dx];
          const bool measured = m > 0 && std::abs(m - depth[i]) <= tolerance;
          agree += measured;
          nearest |= measured && x0 + dx == x && y0 + dy == y;
        }
      }
      if (agree < 3 || !nearest) continue;
    }
    out.point_index.push_back(static_cast<uint32_t>(i));
    out.pixel.push_back(pixel[i]);
  }
  return out;
}

}  // namespace matscan::geometry
