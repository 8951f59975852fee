#include "tests/bench/reflectance/straightforward_fit.h"

#include <ceres/ceres.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <vector>

#include "worker/reflectance/brdf.h"

namespace matscan::bench {
namespace {

struct ObservationResidual {
  double a, b, w, y[3];

  template <typename T>
  bool operator()(const T* colors, const T* lobes, const T* diffuse, T* r) const {
    T fs(0.0);
    for (int i = 0; i < 3; ++i) {
      const T base = lobes[3 * i] * a + lobes[3 * i + 1] * b;
      if (base > T(0.0)) fs += ceres::pow(base, lobes[3 * i + 2]);  // guarded: pow of base > 0 only
    }
    const T fd = diffuse[0] * ceres::pow(T(b), diffuse[1]);
    for (int c = 0; c < 3; ++c) r[c] = T(y[c]) - T(w) * (fs * colors[c] + fd * colors[3 + c]);
    return true;
  }
};

}  // namespace

StraightforwardResult FitStraightforward(const RegionObservations& in, const FitOptions& options) {
  std::vector<double> a, b;
  std::vector<ObservationResidual> data;
  double mean_y = 0, mean_w = 0;
  for (const Observation& o : in.observations()) {
    V3 u{o.light().x(), o.light().y(), o.light().z()};
    V3 v{o.view().x(), o.view().y(), o.view().z()};
    const double c[3] = {o.color().r(), o.color().g(), o.color().b()};
    if (!IsFinite(u) || !IsFinite(v) || Norm(u) < 1e-6 || Norm(v) < 1e-6 || !(o.irradiance() > 0)) continue;
    u = Normalized(u);
    v = Normalized(v);
    const double hi = std::max({c[0], c[1], c[2]});
    if (u.z <= options.min_cos_light || v.z <= options.min_cos_view ||
        hi >= options.saturation_threshold || hi < options.dark_threshold) {
      continue;
    }
    data.push_back({u.x * v.x + u.y * v.y, u.z * v.z, o.irradiance() * u.z, {c[0], c[1], c[2]}});
    a.push_back(data.back().a);  // for the lobe rule below
    b.push_back(data.back().b);
    mean_y += (c[0] + c[1] + c[2]) / 3;
    mean_w += o.irradiance() * u.z;
  }
  const double albedo = data.empty() ? 0.1 : mean_y / mean_w;
  // One start: the forward lobe the thesis's model is built around.
  double colors[6] = {0.1, 0.1, 0.1, albedo, albedo, albedo};
  double lobes[9] = {-1, 1, 30, -1, 1, 5, 0.5, 1, 2};
  double diffuse[2] = {1, 0};
  ceres::Problem problem;
  for (const ObservationResidual& r : data) {
    problem.AddResidualBlock(
        new ceres::AutoDiffCostFunction<ObservationResidual, 3, 6, 9, 2>(new ObservationResidual(r)),
        nullptr, colors, lobes, diffuse);
  }
  StraightforwardResult out;
  if (data.empty()) return out;
  for (int c = 0; c < 6; ++c) problem.SetParameterLowerBound(colors, c, 0);
  for (int i = 0; i < 3; ++i) {
    problem.SetParameterLowerBound(lobes, 3 * i, -1);
    problem.SetParameterUpperBound(lobes, 3 * i, 1);
    problem.SetParameterLowerBound(lobes, 3 * i + 1, -3);
    problem.SetParameterUpperBound(lobes, 3 * i + 1, 1);
    problem.SetParameterLowerBound(lobes, 3 * i + 2, 1);
    problem.SetParameterUpperBound(lobes, 3 * i + 2, 1e4);
  }
  problem.SetParameterLowerBound(diffuse, 0, 0);
  problem.SetParameterLowerBound(diffuse, 1, -1);
  problem.SetParameterUpperBound(diffuse, 1, 5);
  ceres::Solver::Options solver;
  solver.linear_solver_type = ceres::DENSE_QR;
  solver.max_num_iterations = options.max_iterations;
  solver.num_threads = 1;
  solver.logging_type = ceres::SILENT;
  ceres::Solver::Summary summary;
  const auto t0 = std::chrono::steady_clock::now();
  ceres::Solve(solver, &problem, &summary);
  out.first_solve_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  auto signature = [&] {
    BrdfParams p;
    p.specular = {colors[0], colors[1], colors[2]};
    p.diffuse = {colors[3], colors[4], colors[5]};
    for (int i = 0; i < 3; ++i) p.lobes.push_back({lobes[3 * i], lobes[3 * i + 1], lobes[3 * i + 2]});
    p.cd = diffuse[0];
    p.nd = diffuse[1];
    return CanonicalSignature(ToSignature(p), RADIOMETRIC);
  };
  out.unpruned = signature();
  int iterations = summary.num_successful_steps + summary.num_unsuccessful_steps;
  // FitRegion's lobe rule. A lobe with cxy = cz = 0 has no positive base, so
  // the guarded residual gives it neither value nor gradient: it stays dead.
  const size_t min_support = MinLobeSupport(data.size());
  for (int i = 0; i < 3; ++i) {
    if (lobes[3 * i] == 0 && lobes[3 * i + 1] == 0) continue;
    if (LobeSupport(a.data(), b.data(), a.size(), lobes[3 * i], lobes[3 * i + 1], lobes[3 * i + 2]) <
        min_support) {
      lobes[3 * i] = lobes[3 * i + 1] = 0;
      ++out.pruned_lobes;
    }
  }
  if (out.pruned_lobes > 0) {
    ceres::Solve(solver, &problem, &summary);
    iterations += summary.num_successful_steps + summary.num_unsuccessful_steps;
  }
  out.signature = signature();
  out.iterations = iterations;
  out.converged = summary.termination_type == ceres::CONVERGENCE;
  return out;
}

}  // namespace matscan::bench
