// Normals of EstimateSurface on analytic clouds: a box's edge (each point
// takes its own face's normal) and a ridge that bends within a
// neighbourhood (the quadric refinement follows the bend).

#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "worker/geometry/surface.h"

namespace matscan::geometry {
namespace {

constexpr double kSpacing = 0.001;
constexpr double kNoise = 0.00005;  // 5% of the spacing, as the fused clouds of the library

struct Cloud {
  std::vector<Eigen::Vector3d> points, truth, viewpoints;
  void Add(const Eigen::Vector3d& p, const Eigen::Vector3d& n, std::mt19937* rng) {
    std::normal_distribution<double> noise(0, kNoise);
    points.push_back(p + Eigen::Vector3d(noise(*rng), noise(*rng), noise(*rng)));
    truth.push_back(n);
    viewpoints.push_back(p + 0.5 * n);
  }
};

double ErrorDeg(const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
  return std::acos(std::clamp(a.normalized().dot(b.normalized()), -1.0, 1.0)) * 180 / M_PI;
}

// Two faces of a box meeting at a right-angled edge along z (the box is
// x > 0, y > 0): the face y = 0 looks along -y, the face x = 0 along -x.
// A plain plane fit averages the faces within a neighbourhood of the edge;
// the crease refinement gives each point its own face's normal, up to the
// points within about half a spacing of the edge.
TEST(Surface, PointsByABoxEdgeTakeTheirOwnFacesNormal) {
  std::mt19937 rng(1);
  Cloud c;
  for (int iz = -15; iz <= 15; ++iz) {
    for (int it = 0; it <= 20; ++it) {
      const double z = iz * kSpacing, t = (it + 0.5) * kSpacing;
      c.Add({t, 0, z}, {0, -1, 0}, &rng);
      c.Add({0, t, z}, {-1, 0, 0}, &rng);
    }
  }
  auto errors = [&](const SurfaceOptions& options, double* near_edge, double* worst) {
    const Surface s = EstimateSurface(c.points, c.viewpoints, kSpacing, options);
    double sum = 0, near_sum = 0;
    int near_n = 0;
    *worst = 0;
    for (size_t i = 0; i < c.points.size(); ++i) {
      const double e = ErrorDeg(s.normals[i], c.truth[i]);
      sum += e;
      // The distance of the point to the edge along its face.
      const double along = std::max(std::abs(c.truth[i].y()) > 0.5 ? c.points[i].x() : c.points[i].y(), 0.0);
      if (along < 3 * kSpacing) {
        near_sum += e;
        ++near_n;
      }
      if (along > kSpacing && std::abs(c.points[i].z()) < 10 * kSpacing) *worst = std::max(*worst, e);
    }
    *near_edge = near_sum / near_n;
    return sum / c.points.size();
  };
  SurfaceOptions plain;
  plain.crease_iterations = 0;
  plain.quadric_f = 0;
  double plain_near, plain_worst;
  const double plain_mean = errors(plain, &plain_near, &plain_worst);
  double near, worst;
  const double mean = errors(SurfaceOptions(), &near, &worst);
  // Within 3 spacings of the edge: 25 deg plain, 3.8 refined; the worst
  // farther than a spacing 27 and 5 deg.
  EXPECT_GT(plain_near, 10.0) << "a plain plane fit averages the faces by the edge";
  EXPECT_LT(near, 5.0) << "mean error within 3 spacings of the edge";
  EXPECT_LT(worst, 8.0) << "worst error farther than a spacing from the edge (the plain fit: " << plain_worst << ")";
  EXPECT_LT(mean, 1.0) << "the plain fit: " << plain_mean;
}

// A ridge whose bending changes within a neighbourhood: an elliptic
// cylinder (semi-axes 10 and 5 mm; the ridges at x = +-10 mm have a radius
// of curvature of 2.5 mm, like the starfruit's ribs). A plane through a point off the ridge tilts
// towards the ridge's far side; the quadric refinement takes the bend out.
TEST(Surface, APlaneFitsBendIsRefinedByTheQuadric) {
  std::mt19937 rng(2);
  Cloud c;
  const double a = 0.010, b = 0.005;
  // Points a spacing apart along the ellipse (by arc length) and along z.
  std::vector<double> ts{0};
  for (double t = 0, run = 0; t < 2 * M_PI; t += 1e-4) {
    run += 1e-4 * std::hypot(a * std::sin(t), b * std::cos(t));
    if (run >= kSpacing) {
      ts.push_back(t);
      run = 0;
    }
  }
  for (int iz = -12; iz <= 12; ++iz) {
    for (double t : ts) {
      const Eigen::Vector3d p(a * std::cos(t), b * std::sin(t), iz * kSpacing);
      c.Add(p, Eigen::Vector3d(p.x() / (a * a), p.y() / (b * b), 0).normalized(), &rng);
    }
  }
  auto mean_error = [&](const SurfaceOptions& options) {
    const Surface s = EstimateSurface(c.points, c.viewpoints, kSpacing, options);
    double sum = 0;
    int n = 0;
    for (size_t i = 0; i < c.points.size(); ++i) {
      if (std::abs(c.points[i].z()) > 6 * kSpacing) continue;  // away from the cylinder's open ends
      sum += ErrorDeg(s.normals[i], c.truth[i]);
      ++n;
    }
    return sum / n;
  };
  SurfaceOptions planes;
  planes.quadric_f = 0;
  const double plane_error = mean_error(planes), quadric_error = mean_error(SurfaceOptions());
  // 2.6 deg with planes, 1.1 with the quadric.
  EXPECT_LT(quadric_error, 0.6 * plane_error) << "planes " << plane_error << " deg";
  EXPECT_LT(quadric_error, 1.5);
}

}  // namespace
}  // namespace matscan::geometry
