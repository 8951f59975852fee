#include "worker/geometry/surface.h"

#include <pcl/features/normal_3d_omp.h>
#include <pcl/filters/statistical_outlier_removal.h>
#include <pcl/point_types.h>
#include <pcl/search/kdtree.h>
#include <pcl/surface/gp3.h>

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <span>

#include "worker/geometry/parallel.h"

namespace matscan::geometry {

namespace {

// Heights of a point's neighbours over the tangent plane of n (in units of
// the spacing, for conditioning), fitted with weights as a plane, h = c0 +
// c1 u + c2 v, and as a quadric, h = ... + c3 u^2 + c4 uv + c5 v^2.
struct HeightFit {
  bool ok = false;
  Eigen::Vector3d t1, t2;                  // the plane's axes u, v
  Eigen::Vector2d plane_slope, quadric_slope;  // (c1, c2) of each
  double rss_plane = 0, rss_quadric = 0;   // weighted residual sums, spacings^2
  double weight = 0, effective = 0;        // summed weights; neighbours as the weights count them
  // The normal of a fit's slope at the point.
  Eigen::Vector3d Normal(const Eigen::Vector3d& n, const Eigen::Vector2d& slope) const {
    return (n - slope.x() * t1 - slope.y() * t2).normalized();
  }
};

template <typename Weight>
HeightFit FitHeights(const std::vector<Eigen::Vector3d>& points, size_t i, std::span<const int> index,
                     const Eigen::Vector3d& n, double spacing, Weight weight) {
  HeightFit fit;
  fit.t1 = n.unitOrthogonal();
  fit.t2 = n.cross(fit.t1);
  Eigen::Matrix<double, 6, 6> a = Eigen::Matrix<double, 6, 6>::Zero();
  Eigen::Matrix<double, 6, 1> b = Eigen::Matrix<double, 6, 1>::Zero();
  double hh = 0, sw2 = 0;
  for (int j : index) {
    const Eigen::Vector3d d = points[static_cast<size_t>(j)] - points[i];
    const double off = n.dot(d);
    const double w = weight(off, d.squaredNorm());
    const double u = d.dot(fit.t1) / spacing, v = d.dot(fit.t2) / spacing, h = off / spacing;
    Eigen::Matrix<double, 6, 1> row;
    row << 1, u, v, u * u, u * v, v * v;
    a.selfadjointView<Eigen::Lower>().rankUpdate(row, w);
    b += w * h * row;
    hh += w * h * h;
    fit.weight += w;
    sw2 += w * w;
  }
  a = a.selfadjointView<Eigen::Lower>();
  fit.effective = sw2 > 0 ? fit.weight * fit.weight / sw2 : 0;
  if (!(fit.effective > 12)) return fit;  // too few for six parameters
  const Eigen::LDLT<Eigen::Matrix3d> plane(a.topLeftCorner<3, 3>());
  const Eigen::LDLT<Eigen::Matrix<double, 6, 6>> quadric(a);
  if (plane.info() != Eigen::Success || quadric.info() != Eigen::Success || !(quadric.rcond() > 1e-9)) return fit;
  const Eigen::Vector3d cp = plane.solve(b.head<3>());
  const Eigen::Matrix<double, 6, 1> cq = quadric.solve(b);
  if (!cp.allFinite() || !cq.allFinite()) return fit;
  // The residual sum of a least-squares fit is hh - c . b.
  fit.rss_plane = std::max(0.0, hh - cp.dot(b.head<3>()));
  fit.rss_quadric = std::max(0.0, hh - cq.dot(b));
  fit.plane_slope = cp.segment<2>(1);
  fit.quadric_slope = cq.segment<2>(1);
  fit.ok = true;
  return fit;
}

// A plane fit that lets one side of a crease win: the neighbours are
// reweighted by their distance to the plane through the point itself (a
// Gaussian of `crease_sigma` x spacing), and the plane refitted, a few times.
// Where the surface is smooth it changes nothing; at an edge, where a plain
// fit averages the two faces, it settles on the face the point lies on.
void RefineNormalsAtCreases(const std::vector<Eigen::Vector3d>& points, const pcl::PointCloud<pcl::PointXYZ>& cloud,
                            pcl::search::KdTree<pcl::PointXYZ>& tree, const SurfaceOptions& options, double spacing,
                            std::vector<Eigen::Vector3d>* normals) {
  const int k = options.normal_neighbours;
  // Runs body(i) for every point, on every core.
  auto parallel = [&](auto body) { ParallelFor(points.size(), body, options.threads, 256); };
  // The k neighbours of every point, searched once for both passes below
  // (count[i] < 3: too few, the point keeps its normal).
  std::vector<int> neighbours(points.size() * static_cast<size_t>(k));
  std::vector<int> count(points.size(), 0);
  parallel([&](size_t i) {
    thread_local std::vector<int> index;
    thread_local std::vector<float> distance;
    index.resize(static_cast<size_t>(k));
    distance.resize(static_cast<size_t>(k));
    const int found = tree.nearestKSearch(cloud[static_cast<int>(i)], k, index, distance);
    count[i] = found;
    std::copy(index.begin(), index.begin() + std::max(0, found), neighbours.begin() + i * static_cast<size_t>(k));
  });
  auto each_neighbourhood = [&](auto body) {
    parallel([&](size_t i) {
      if (count[i] < 3) return;
      body(i, std::span<const int>(&neighbours[i * static_cast<size_t>(k)], static_cast<size_t>(count[i])));
    });
  };
  // How well a plane fits each point's neighbourhood (the RMS distance of
  // the neighbours to its plane), and the typical fit, the median: a fit
  // much worse than that is at a crease (below).
  // NaN where there is no fit: the medians are of the fits there are.
  constexpr double kNone = std::numeric_limits<double>::quiet_NaN();
  std::vector<double> residual(points.size(), kNone);
  each_neighbourhood([&](size_t i, std::span<const int> index) {
    const Eigen::Vector3d& n = (*normals)[i];
    if (!n.allFinite() || n.norm() < 0.5) return;
    double sq = 0;
    for (int j : index) {
      const double off = n.dot(points[static_cast<size_t>(j)] - points[i]);
      sq += off * off;
    }
    residual[i] = std::sqrt(sq / index.size());
  });
  auto median = [](std::vector<double> v) {
    std::erase_if(v, [](double x) { return std::isnan(x); });
    if (v.empty()) return 0.0;
    std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
    return v[v.size() / 2];
  };
  const double typical = median(residual);
  // The cloud's noise: the median RMS residual of a quadric fitted to each
  // point's near neighbours. The weights below must be wider than that, or
  // they chase the noise. (A plane's residual, as before, counts the
  // surface's bending as noise: 0.35 mm on the starfruit, whose points are
  // good to 0.1 mm; the weights then let the two faces of a box's edge mix.)
  // Near neighbours count more, here and below (a bilateral fit: on a ledge
  // narrower than the neighbourhood the walls beyond it fade out).
  const double reach = options.crease_reach * spacing;
  const double inv2r2 = reach > 0 ? 1.0 / (2 * reach * reach) : 0.0;
  // A median needs no more than some thousands of samples: every stride-th
  // point (a sixth of the cost of the crease pass on the shoe otherwise).
  const size_t stride = std::max<size_t>(1, points.size() / 8192);
  std::vector<double> quadric_residual((points.size() + stride - 1) / stride, kNone);
  each_neighbourhood([&](size_t i, std::span<const int> index) {
    const Eigen::Vector3d& n = (*normals)[i];
    if (i % stride != 0 || !n.allFinite() || n.norm() < 0.5) return;
    const HeightFit fit = FitHeights(points, i, index, n, spacing, [&](double, double d2) { return std::exp(-d2 * inv2r2); });
    if (fit.ok) {
      quadric_residual[i / stride] = spacing * std::sqrt(fit.rss_quadric / fit.weight * fit.effective / (fit.effective - 6));
    }
  });
  const double noise = median(quadric_residual);
  const double sigma = std::max(options.crease_sigma * spacing, 3 * noise);
  const double inv2s2 = 1.0 / (2 * sigma * sigma);
  // A neighbour's weight: by its distance `off` to the plane through the
  // point and its squared distance `d2` to the point.
  auto bilateral = [&](double off, double d2) { return std::exp(-off * off * inv2s2 - d2 * inv2r2); };
  // Reweighted plane fits from a start; returns the normal and its support
  // (the summed weights: how many neighbours lie on its plane).
  auto refine = [&](size_t i, std::span<const int> index, Eigen::Vector3d n, double* support) {
    double total = 0;
    for (int it = 0; it <= options.crease_iterations; ++it) {
      // The last pass only measures the support: no scatter to build.
      const bool last = it == options.crease_iterations;
      Eigen::Matrix3d scatter = Eigen::Matrix3d::Zero();
      total = 0;
      for (int j : index) {
        const Eigen::Vector3d d = points[static_cast<size_t>(j)] - points[i];
        const double off = n.dot(d);
        const double w = bilateral(off, d.squaredNorm());
        if (!last) scatter += w * d * d.transpose();
        total += w;
      }
      if (last || !(total > 1e-9)) break;
      const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(scatter);
      const Eigen::Vector3d refined = eig.eigenvectors().col(0);
      n = refined.dot(n) < 0 ? -refined : refined;
    }
    *support = total;
    return n;
  };
  // The plane through the point that most neighbours lie on (chosen below)
  // is biased where the surface bends within the neighbourhood (the
  // starfruit's ribs). Refit the heights over it, with the plane fit's own
  // weights (the chosen face's neighbours), as a plane and as a quadric, and
  // take the quadric's slope at the point where its bending terms are
  // significant (an F test). Elsewhere the refitted plane's (with a free
  // offset, so the point's own noise does not tilt it): a quadric's slope is
  // noisier, most in a one-sided neighbourhood by an edge, and bends towards
  // the few neighbours of the other face there.
  auto unbend = [&](size_t i, std::span<const int> index, const Eigen::Vector3d& n) -> Eigen::Vector3d {
    const HeightFit fit = FitHeights(points, i, index, n, spacing, bilateral);
    if (!fit.ok) return n;
    const double f = ((fit.rss_plane - fit.rss_quadric) / 3) / (std::max(fit.rss_quadric, 1e-30) / (fit.effective - 6));
    return fit.Normal(n, f > options.quadric_f ? fit.quadric_slope : fit.plane_slope);
  };
  each_neighbourhood([&](size_t i, std::span<const int> index) {
    const Eigen::Vector3d n0 = (*normals)[i];
    if (!n0.allFinite() || n0.norm() < 0.5) return;
    double best_support;
    Eigen::Vector3d best = refine(i, index, n0, &best_support);
    // Where the plain fit is poor (a crease, or a ledge narrower than the
    // neighbourhood, whose walls outnumber it), the fit from the plain
    // normal can settle on a face the point does not lie on. Start also
    // from the neighbourhood's other two axes and keep the plane through
    // the point that most neighbours lie on.
    if (residual[i] > 2 * typical) {
      Eigen::Matrix3d scatter = Eigen::Matrix3d::Zero();
      for (int j : index) {
        const Eigen::Vector3d d = points[static_cast<size_t>(j)] - points[i];
        scatter += d * d.transpose();
      }
      const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(scatter);
      for (int axis = 1; axis < 3; ++axis) {
        double support;
        const Eigen::Vector3d n = refine(i, index, eig.eigenvectors().col(axis), &support);
        if (support > best_support) {
          best_support = support;
          best = n.dot(n0) < 0 ? -n : n;
        }
      }
    }
    if (options.quadric_f > 0) best = unbend(i, index, best);
    (*normals)[i] = best;
  });
}

}  // namespace

std::string SurfaceOptions::Check() const {
  if (normal_neighbours < 3) return "normal_neighbours must be >= 3";
  if (!(mesh_radius > 1)) return "mesh_radius must be > 1 (a multiple of the spacing)";
  if (!(mesh_mu > 1)) return "mesh_mu must be > 1";
  if (mesh_neighbours < 3) return "mesh_neighbours must be >= 3";
  if (threads < 0) return "threads must be >= 0";
  if (crease_iterations < 0 || !(crease_sigma > 0)) return "crease_iterations must be >= 0 and crease_sigma > 0";
  if (!(crease_reach >= 0)) return "crease_reach must be >= 0";
  if (!(quadric_f >= 0)) return "quadric_f must be >= 0";
  return "";
}

std::vector<bool> InlierMask(const std::vector<Eigen::Vector3d>& points, int neighbours, double std_devs) {
  std::vector<bool> keep(points.size(), true);
  if (points.size() <= static_cast<size_t>(neighbours)) return keep;
  pcl::PointCloud<pcl::PointXYZ>::Ptr cloud(new pcl::PointCloud<pcl::PointXYZ>);
  cloud->reserve(points.size());
  for (const Eigen::Vector3d& p : points) {
    cloud->push_back(pcl::PointXYZ(static_cast<float>(p.x()), static_cast<float>(p.y()), static_cast<float>(p.z())));
  }
  pcl::StatisticalOutlierRemoval<pcl::PointXYZ> sor(/*extract_removed_indices=*/true);
  sor.setInputCloud(cloud);
  sor.setMeanK(neighbours);
  sor.setStddevMulThresh(std_devs);
  pcl::PointCloud<pcl::PointXYZ> filtered;
  sor.filter(filtered);
  for (int i : *sor.getRemovedIndices()) keep[static_cast<size_t>(i)] = false;
  return keep;
}

Surface EstimateSurface(const std::vector<Eigen::Vector3d>& points,
                        const std::vector<Eigen::Vector3d>& viewpoints, double spacing,
                        const SurfaceOptions& options) {
  if (std::string e = options.Check(); !e.empty()) throw std::invalid_argument("surface options: " + e);
  if (viewpoints.size() != points.size()) throw std::invalid_argument("surface: one viewpoint per point");
  Surface out;
  if (points.size() < static_cast<size_t>(options.normal_neighbours)) {
    throw std::invalid_argument("surface: " + std::to_string(points.size()) +
                                " points, too few for normals (need " +
                                std::to_string(options.normal_neighbours) + ")");
  }
  pcl::PointCloud<pcl::PointXYZ>::Ptr cloud(new pcl::PointCloud<pcl::PointXYZ>);
  cloud->reserve(points.size());
  for (const Eigen::Vector3d& p : points) {
    cloud->push_back(pcl::PointXYZ(static_cast<float>(p.x()), static_cast<float>(p.y()), static_cast<float>(p.z())));
  }
  pcl::search::KdTree<pcl::PointXYZ>::Ptr tree(new pcl::search::KdTree<pcl::PointXYZ>);
  pcl::NormalEstimationOMP<pcl::PointXYZ, pcl::Normal> ne;
  ne.setNumberOfThreads(ThreadsOrCores(options.threads));
  ne.setInputCloud(cloud);
  ne.setSearchMethod(tree);
  ne.setKSearch(options.normal_neighbours);
  pcl::PointCloud<pcl::Normal> normals;
  ne.compute(normals);
  std::vector<Eigen::Vector3d> initial(points.size());
  for (size_t i = 0; i < points.size(); ++i) {
    initial[i] = {normals[i].normal_x, normals[i].normal_y, normals[i].normal_z};
  }
  if (options.crease_iterations > 0) {
    RefineNormalsAtCreases(points, *cloud, *tree, options, spacing, &initial);
  }

  pcl::PointCloud<pcl::PointNormal>::Ptr with_normals(new pcl::PointCloud<pcl::PointNormal>);
  with_normals->reserve(points.size());
  out.normals.resize(points.size());
  for (size_t i = 0; i < points.size(); ++i) {
    Eigen::Vector3d n = initial[i];
    if (!n.allFinite() || n.norm() < 0.5) n = (viewpoints[i] - points[i]).normalized();  // degenerate neighbourhood
    // Oriented towards the camera that saw the point.
    if (n.dot(viewpoints[i] - points[i]) < 0) n = -n;
    n.normalize();
    out.normals[i] = n;
    pcl::PointNormal pn;
    pn.x = cloud->points[i].x;
    pn.y = cloud->points[i].y;
    pn.z = cloud->points[i].z;
    pn.normal_x = static_cast<float>(n.x());
    pn.normal_y = static_cast<float>(n.y());
    pn.normal_z = static_cast<float>(n.z());
    with_normals->push_back(pn);
  }

  pcl::search::KdTree<pcl::PointNormal>::Ptr tree2(new pcl::search::KdTree<pcl::PointNormal>);
  tree2->setInputCloud(with_normals);
  pcl::GreedyProjectionTriangulation<pcl::PointNormal> gp3;
  gp3.setSearchRadius(options.mesh_radius * spacing);
  gp3.setMu(options.mesh_mu);
  gp3.setMaximumNearestNeighbors(options.mesh_neighbours);
  gp3.setMaximumSurfaceAngle(M_PI / 4);
  gp3.setMinimumAngle(M_PI / 18);
  gp3.setMaximumAngle(2 * M_PI / 3);
  gp3.setNormalConsistency(true);
  gp3.setInputCloud(with_normals);
  gp3.setSearchMethod(tree2);
  std::vector<pcl::Vertices> polygons;
  gp3.reconstruct(polygons);
  out.triangles.reserve(polygons.size());
  for (const pcl::Vertices& poly : polygons) {
    if (poly.vertices.size() != 3) continue;
    out.triangles.push_back({static_cast<uint32_t>(poly.vertices[0]), static_cast<uint32_t>(poly.vertices[1]),
                             static_cast<uint32_t>(poly.vertices[2])});
  }
  return out;
}

}  // namespace matscan::geometry
