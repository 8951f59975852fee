#include "worker/geometry/surface.h"

#include <pcl/features/normal_3d_omp.h>
#include <pcl/filters/statistical_outlier_removal.h>
#include <pcl/point_types.h>
#include <pcl/search/kdtree.h>
#include <pcl/surface/gp3.h>

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <span>

#include "worker/geometry/parallel.h"

namespace matscan::geometry {

namespace {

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
  // The cloud's noise: the median RMS distance of a point's neighbours to its
  // plane. The weights must be wider than that, or they chase the noise.
  std::vector<double> residual(points.size(), 0.0);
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
  std::vector<double> sorted = residual;
  std::nth_element(sorted.begin(), sorted.begin() + sorted.size() / 2, sorted.end());
  const double noise = sorted[sorted.size() / 2];
  const double sigma = std::max(options.crease_sigma * spacing, 3 * noise);
  const double inv2s2 = 1.0 / (2 * sigma * sigma);
  // Near neighbours count more (a bilateral fit): on a ledge narrower than
  // the neighbourhood the walls beyond it fade out.
  const double reach = options.crease_reach * spacing;
  const double inv2r2 = reach > 0 ? 1.0 / (2 * reach * reach) : 0.0;
  // Reweighted plane fits from a start; returns the normal and its support
  // (the summed weights: how many neighbours lie on its plane).
  auto refine = [&](size_t i, std::span<const int> index, Eigen::Vector3d n, double* support) {
    double total = 0;
    for (int it = 0; it <= options.crease_iterations; ++it) {
      Eigen::Matrix3d scatter = Eigen::Matrix3d::Zero();
      total = 0;
      for (int j : index) {
        const Eigen::Vector3d d = points[static_cast<size_t>(j)] - points[i];
        const double off = n.dot(d);
        const double w = std::exp(-off * off * inv2s2 - d.squaredNorm() * inv2r2);
        scatter += w * d * d.transpose();
        total += w;
      }
      if (it == options.crease_iterations || !(total > 1e-9)) break;
      const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(scatter);
      const Eigen::Vector3d refined = eig.eigenvectors().col(0);
      n = refined.dot(n) < 0 ? -refined : refined;
    }
    *support = total;
    return n;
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
    if (residual[i] > 2 * noise) {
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
