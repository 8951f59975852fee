#include "worker/reflectance/fit.h"

#include <ceres/ceres.h>

#include <Eigen/Dense>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <numeric>
#include <stdexcept>
#include <vector>

#include "worker/reflectance/brdf.h"
#include "worker/reflectance/lobe_kernel.h"

namespace matscan {
namespace {

constexpr int kBlock = 256;  // observations per vectorised block
// Lobes start a little inside the box (peak 0.95, not 1): a parameter that
// starts on a bound makes Ceres's projected steps poor predictors of the cost.
constexpr double kAtomPeak = 0.95;
// The prior's total weight relative to the real observations (AppendBrdfPrior).
constexpr double kPriorWeight = 1e-6;
// The least relative cost reduction for which the initialisation adds a lobe.
constexpr double kLobeGain = 0.002;
// A lobe must reach a tenth of its peak on at least this many observations
// (and 0.2% of them) to be kept.
constexpr size_t kMinLobeSupport = 8;
constexpr double kMaxLogExponent = 9.2103403719761836;  // ln(1e4)

// Bounds of the nonlinear parameters. With |cxy| <= 1 and cz <= 1 no lobe base
// exceeds 1 anywhere on the hemisphere (|a| + b <= 1), so exp(n log base)
// cannot overflow whatever n is.
constexpr double kCxyMin = -1, kCxyMax = 1;
constexpr double kCzMin = -3, kCzMax = 1;
constexpr double kNdMin = -1, kNdMax = 5;
constexpr double kLogCdMin = -15, kLogCdMax = 15;

// The usable observations, as arrays: a = ux vx + uy vy, b = uz vz, the
// column weight w = E uz (radiometric) or 1 (blend), and the colours.
struct Samples {
  std::vector<double> a, b, log_b, w;
  std::vector<double> y;  // r g b per observation
  size_t size() const { return a.size(); }
};

Samples SelectObservations(const RegionObservations& in, const FitOptions& options,
                           FitReport* report) {
  Samples s;
  const size_t total = static_cast<size_t>(in.observations_size());
  s.a.reserve(total);
  s.b.reserve(total);
  s.log_b.reserve(total);
  s.w.reserve(total);
  s.y.reserve(3 * total);
  uint64_t invalid = 0, shadowed = 0, grazing = 0, saturated = 0, dark = 0;
  const bool radiometric = options.model != BLEND;
  for (const Observation& o : in.observations()) {
    V3 u{o.light().x(), o.light().y(), o.light().z()};
    V3 v{o.view().x(), o.view().y(), o.view().z()};
    const double c[3] = {o.color().r(), o.color().g(), o.color().b()};
    const double e = o.irradiance();
    const bool finite = IsFinite(u) && IsFinite(v) && std::isfinite(c[0]) &&
                        std::isfinite(c[1]) && std::isfinite(c[2]) && std::isfinite(e);
    if (!finite || Norm(u) < 1e-6 || Norm(v) < 1e-6 || (radiometric && !(e > 0))) {
      ++invalid;
      continue;
    }
    u = Normalized(u);
    v = Normalized(v);
    if (u.z <= options.min_cos_light) {
      ++shadowed;
      continue;
    }
    if (v.z <= options.min_cos_view) {
      ++grazing;
      continue;
    }
    const double hi = std::max({c[0], c[1], c[2]});
    if (hi >= options.saturation_threshold) {
      ++saturated;
      continue;
    }
    if (hi < options.dark_threshold) {
      ++dark;
      continue;
    }
    s.a.push_back(u.x * v.x + u.y * v.y);
    s.b.push_back(u.z * v.z);
    s.log_b.push_back(std::log(u.z * v.z));
    s.w.push_back(radiometric ? e * u.z : 1.0);
    s.y.insert(s.y.end(), c, c + 3);
  }
  if (report) {
    report->set_observations_total(total);
    report->set_observations_used(s.size());
    report->set_excluded_invalid(invalid);
    report->set_excluded_shadowed(shadowed);
    report->set_excluded_grazing(grazing);
    report->set_excluded_saturated(saturated);
    report->set_excluded_dark(dark);
  }
  return s;
}

Samples Subset(const Samples& s, const std::vector<size_t>& index) {
  Samples out;
  for (size_t i : index) {
    out.a.push_back(s.a[i]);
    out.b.push_back(s.b[i]);
    out.log_b.push_back(s.log_b[i]);
    out.w.push_back(s.w[i]);
    out.y.insert(out.y.end(), s.y.begin() + 3 * i, s.y.begin() + 3 * i + 3);
  }
  return out;
}

// A deterministic subsample for the starts: the brightest observations
// relative to their irradiance (where highlights are) plus an even stride
// through the rest.
std::vector<size_t> ChooseSubsample(const Samples& s, size_t budget) {
  const size_t n = s.size();
  std::vector<size_t> all(n);
  std::iota(all.begin(), all.end(), 0);
  if (n <= budget) return all;
  std::vector<double> key(n);
  for (size_t i = 0; i < n; ++i) {
    key[i] = std::max({s.y[3 * i], s.y[3 * i + 1], s.y[3 * i + 2]}) / s.w[i];
  }
  const size_t bright = budget / 5;
  std::nth_element(all.begin(), all.begin() + bright, all.end(),
                   [&](size_t x, size_t y) { return key[x] > key[y]; });
  std::vector<char> taken(n, 0);
  std::vector<size_t> out(all.begin(), all.begin() + bright);
  for (size_t i : out) taken[i] = 1;
  const double stride = static_cast<double>(n) / static_cast<double>(budget - bright);
  for (double x = 0; out.size() < budget && x < n; x += stride) {
    const size_t i = static_cast<size_t>(x);
    if (!taken[i]) {
      taken[i] = 1;
      out.push_back(i);
    }
  }
  std::sort(out.begin(), out.end());
  return out;
}

// Appends the weak prior of the radiometric fit: virtual observations of
// colour 0 at ComparisonDirections(), whose total weight is kPriorWeight of
// the real observations'. Where the capture saw the surface they change
// nothing measurable; where it saw nothing they pick, among the fits that
// explain the data equally well, the one that does not invent reflectance -
// without them a lobe can grow without bound towards directions no
// observation covers (grazing forward scatter on a flat swatch, say) and two
// captures of one material extrapolate to different signatures.
void AppendBrdfPrior(Samples* s) {
  double sum_w2 = 0;
  for (double w : s->w) sum_w2 += w * w;
  const auto& pairs = ComparisonDirections();
  double sum_uz2 = 0;
  for (const DirectionPair& p : pairs) sum_uz2 += p.u.z * p.u.z;
  const double e = std::sqrt(kPriorWeight * sum_w2 / sum_uz2);
  for (const DirectionPair& p : pairs) {
    s->a.push_back(p.u.x * p.v.x + p.u.y * p.v.y);
    s->b.push_back(p.u.z * p.v.z);
    s->log_b.push_back(std::log(std::max(p.u.z * p.v.z, 1e-12)));
    s->w.push_back(e * p.u.z);
    s->y.insert(s->y.end(), {0.0, 0.0, 0.0});
  }
}

// 1/2 the sum of squared colour residuals of `p` over `s`.
double SamplesCost(const Samples& s, const BrdfParams& p) {
  double sum = 0;
  for (size_t k = 0; k < s.size(); ++k) {
    const double fs = SpecularTerm(p, s.a[k], s.b[k]);
    const double fd = DiffuseTerm(p, s.b[k]);
    for (int c = 0; c < 3; ++c) {
      const double predicted = p.model == BLEND
                                   ? (fs * p.specular[c] + fd * p.diffuse[c]) / (fs + fd)
                                   : s.w[k] * (fs * p.specular[c] + fd * p.diffuse[c]);
      const double r = s.y[3 * k + c] - predicted;
      sum += r * r;
    }
  }
  return 0.5 * sum;
}

// Where each nonlinear parameter lives in the vector Ceres optimises:
// [cxy_0, cz_0, log n_0, ..., cxy_{L-1}, cz_{L-1}, log n_{L-1}, nd, (log cd)].
struct Layout {
  ReflectanceModel model = RADIOMETRIC;
  int lobes = 3;
  int size() const { return 3 * lobes + 1 + (model == BLEND ? 1 : 0); }
  int nd() const { return 3 * lobes; }
  int log_cd() const { return 3 * lobes + 1; }
};

// The colours for fixed lobe shapes.
struct Linear {
  double xs[3] = {0, 0, 0};  // specular colour
  double xd[3] = {0, 0, 0};  // diffuse colour
};

// min |y - xs s - xd d|^2 over xs, xd >= 0, from the Gram entries.
void SolveNonNegative2(double ss, double sd, double dd, double sy, double dy, double* xs,
                       double* xd) {
  const double det = ss * dd - sd * sd;
  if (ss > 0 && dd > 0 && det > 1e-12 * ss * dd) {
    const double s = (dd * sy - sd * dy) / det;
    const double d = (ss * dy - sd * sy) / det;
    if (s >= 0 && d >= 0) {
      *xs = s;
      *xd = d;
      return;
    }
  }
  // The optimum lies on a boundary: the better of the two one-column fits.
  const double s_only = ss > 0 ? std::max(0.0, sy / ss) : 0.0;
  const double d_only = dd > 0 ? std::max(0.0, dy / dd) : 0.0;
  const double cost_s = s_only * s_only * ss - 2 * s_only * sy;
  const double cost_d = d_only * d_only * dd - 2 * d_only * dy;
  if (cost_s <= cost_d) {
    *xs = s_only;
    *xd = 0;
  } else {
    *xs = 0;
    *xd = d_only;
  }
}

// min |y - xs s - xd d|^2 over free xs, xd; a singular system falls back to
// the better single column.
void SolveFree2(double ss, double sd, double dd, double sy, double dy, double* xs, double* xd) {
  const double det = ss * dd - sd * sd;
  if (ss > 0 && dd > 0 && det > 1e-12 * ss * dd) {
    *xs = (dd * sy - sd * dy) / det;
    *xd = (ss * dy - sd * sy) / det;
    return;
  }
  const double s_only = ss > 0 ? sy / ss : 0.0;
  const double d_only = dd > 0 ? dy / dd : 0.0;
  if (s_only * sy >= d_only * dy) {
    *xs = s_only;
    *xd = 0;
  } else {
    *xs = 0;
    *xd = d_only;
  }
}

// The variable-projection problem over one set of samples: given the lobe
// parameters, solves the colours and returns the cost, and on request the
// Gauss-Newton normal equations of the reduced problem (Kaufman's Jacobian).
class ReducedProblem {
 public:
  // `non_negative`: colours constrained to >= 0 (the physical fit); without
  // it they are free, which keeps the lobe gradients alive while a start
  // passes through shapes whose best colour would be clamped to zero.
  ReducedProblem(const Samples& samples, Layout layout, bool non_negative)
      : s_(samples), layout_(layout), non_negative_(non_negative), as_(samples.size()),
        ad_(samples.size()) {}

  const Layout& layout() const { return layout_; }
  size_t size() const { return s_.size(); }

  // Cost = 1/2 sum of squared residuals. `h`/`g` may be null (cost only).
  double Evaluate(const double* theta, Linear* lin, Eigen::MatrixXd* h, Eigen::VectorXd* g) const {
    const int lobes = layout_.lobes;
    const int p = layout_.size();
    const bool blend = layout_.model == BLEND;
    const bool deriv = h != nullptr;
    const int nv = p + 2;  // derivative vectors, then the two colour columns
    const int is = p, id = p + 1;
    double cxy[3], cz[3], n[3];
    for (int i = 0; i < lobes; ++i) {
      cxy[i] = theta[3 * i];
      cz[i] = theta[3 * i + 1];
      n[i] = std::exp(theta[3 * i + 2]);
    }
    const double nd = theta[layout_.nd()];
    const double cd = blend ? std::exp(theta[layout_.log_cd()]) : 1.0;

    Eigen::MatrixXd gamma = Eigen::MatrixXd::Zero(nv, nv);
    Eigen::MatrixXd vy = Eigen::MatrixXd::Zero(nv, 3);
    block_.resize(kBlock, nv);
    double fs[kBlock], lobe[kBlock], log_base[kBlock], slope[kBlock], gd[kBlock];
    const size_t total = s_.size();
    for (size_t start = 0; start < total; start += kBlock) {
      const int m = static_cast<int>(std::min<size_t>(kBlock, total - start));
      const double* a = &s_.a[start];
      const double* b = &s_.b[start];
      const double* lb = &s_.log_b[start];
      const double* w = &s_.w[start];
      double* col_s = &as_[start];
      double* col_d = &ad_[start];
      auto column = [&](int q) { return block_.data() + static_cast<size_t>(q) * kBlock; };
      std::fill(fs, fs + m, 0.0);
      for (int i = 0; i < lobes; ++i) {
        kernel::Lobe(a, b, m, cxy[i], cz[i], n[i], lobe, log_base, deriv ? slope : nullptr);
        for (int k = 0; k < m; ++k) fs[k] += lobe[k];
        if (deriv) {
          double* d_cxy = column(3 * i);
          double* d_cz = column(3 * i + 1);
          double* d_logn = column(3 * i + 2);
          for (int k = 0; k < m; ++k) {
            d_cxy[k] = slope[k] * a[k];
            d_cz[k] = slope[k] * b[k];
            d_logn[k] = n[i] * lobe[k] * log_base[k];
          }
        }
      }
      kernel::Power(lb, m, nd, gd);  // b^nd
      if (!blend) {
        for (int k = 0; k < m; ++k) {
          col_s[k] = w[k] * fs[k];
          col_d[k] = w[k] * gd[k];
        }
        if (deriv) {
          for (int q = 0; q < 3 * lobes; ++q) {
            double* d = column(q);
            for (int k = 0; k < m; ++k) d[k] *= w[k];
          }
          double* d_nd = column(layout_.nd());
          for (int k = 0; k < m; ++k) d_nd[k] = col_d[k] * lb[k];
        }
      } else {
        for (int k = 0; k < m; ++k) {
          const double fd = cd * gd[k];
          const double inv = 1.0 / (fs[k] + fd);  // fd > 0: never zero
          col_s[k] = fs[k] * inv;
          col_d[k] = fd * inv;
          gd[k] = col_d[k] * inv;  // reused: the factor of the lobe derivatives
        }
        if (deriv) {
          // A_s = fs / (fs + fd): dA_s/dθ = (dfs/dθ fd - fs dfd/dθ) / (fs + fd)^2.
          for (int q = 0; q < 3 * lobes; ++q) {
            double* d = column(q);
            for (int k = 0; k < m; ++k) d[k] *= gd[k];
          }
          double* d_nd = column(layout_.nd());
          double* d_cd = column(layout_.log_cd());
          for (int k = 0; k < m; ++k) {
            d_cd[k] = -col_s[k] * col_d[k];
            d_nd[k] = d_cd[k] * lb[k];
          }
        }
      }
      std::copy(col_s, col_s + m, column(is));
      std::copy(col_d, col_d + m, column(id));
      const Eigen::Map<const Eigen::Matrix<double, Eigen::Dynamic, 3, Eigen::RowMajor>> y(
          &s_.y[3 * start], m, 3);
      if (deriv) {
        const auto bm = block_.topRows(m);
        gamma.selfadjointView<Eigen::Lower>().rankUpdate(bm.transpose());
        vy.noalias() += bm.transpose() * y;
      } else {
        const auto bm = block_.topRows(m).rightCols(2);
        gamma.bottomRightCorner(2, 2).selfadjointView<Eigen::Lower>().rankUpdate(bm.transpose());
        vy.bottomRows(2).noalias() += bm.transpose() * y;
      }
    }
    gamma.triangularView<Eigen::StrictlyUpper>() = gamma.transpose();

    Linear local;
    Linear& x = lin ? *lin : local;
    for (int c = 0; c < 3; ++c) {
      if (non_negative_) {
        SolveNonNegative2(gamma(is, is), gamma(is, id), gamma(id, id), vy(is, c), vy(id, c),
                          &x.xs[c], &x.xd[c]);
      } else {
        SolveFree2(gamma(is, is), gamma(is, id), gamma(id, id), vy(is, c), vy(id, c), &x.xs[c],
                   &x.xd[c]);
      }
    }

    // The cost from explicit residuals (no cancellation near a perfect fit).
    double sum = 0;
    for (size_t k = 0; k < total; ++k) {
      for (int c = 0; c < 3; ++c) {
        const double r = s_.y[3 * k + c] - x.xs[c] * as_[k] - x.xd[c] * ad_[k];
        sum += r * r;
      }
    }
    const double cost = 0.5 * sum;
    if (!deriv) return cost;

    // Kaufman: J_c = -(I - P_c) M_c with M_c[:, q] = coef_cq V_q and P_c the
    // projection onto the channel's active colour columns.
    h->setZero(p, p);
    g->setZero(p);
    for (int c = 0; c < 3; ++c) {
      Eigen::VectorXd coef(p);
      for (int q = 0; q < p; ++q) {
        if (blend) {
          coef[q] = x.xs[c] - x.xd[c];  // A_d = 1 - A_s
        } else {
          coef[q] = q == layout_.nd() ? x.xd[c] : x.xs[c];
        }
      }
      std::vector<int> active;
      if (!non_negative_ || x.xs[c] > 0) active.push_back(is);
      if (!non_negative_ || x.xd[c] > 0) active.push_back(id);
      Eigen::MatrixXd hc = gamma.topLeftCorner(p, p);
      if (!active.empty()) {
        const int na = static_cast<int>(active.size());
        Eigen::MatrixXd gpa(p, na), gaa(na, na);
        for (int j = 0; j < na; ++j) {
          gpa.col(j) = gamma.col(active[j]).head(p);
          for (int k = 0; k < na; ++k) gaa(j, k) = gamma(active[j], active[k]);
        }
        hc.noalias() -= gpa * gaa.ldlt().solve(gpa.transpose());
      }
      *h += coef.asDiagonal() * hc * coef.asDiagonal();
      const Eigen::VectorXd vr =
          vy.col(c).head(p) - gamma.col(is).head(p) * x.xs[c] - gamma.col(id).head(p) * x.xd[c];
      *g -= coef.cwiseProduct(vr);
    }
    return cost;
  }

 private:
  const Samples& s_;
  Layout layout_;
  bool non_negative_;
  mutable std::vector<double> as_, ad_;
  mutable Eigen::MatrixXd block_;
};

// The reduced problem as one Ceres residual block of P + 1 residuals whose
// normal equations equal those of all 3N colour residuals: J~ = R with
// R^T R = H, r~ = (R^-T g, sqrt(|r|^2 - |R^-T g|^2)). The cost is exact.
class ReducedCostFunction final : public ceres::CostFunction {
 public:
  explicit ReducedCostFunction(const ReducedProblem* problem) : problem_(problem) {
    const int p = problem->layout().size();
    set_num_residuals(p + 1);
    mutable_parameter_block_sizes()->push_back(p);
  }

  bool Evaluate(double const* const* parameters, double* residuals,
                double** jacobians) const override {
    const int p = problem_->layout().size();
    if (jacobians == nullptr || jacobians[0] == nullptr) {
      const double cost = problem_->Evaluate(parameters[0], nullptr, nullptr, nullptr);
      if (!std::isfinite(cost)) return false;
      std::fill(residuals, residuals + p, 0.0);
      residuals[p] = std::sqrt(2 * cost);
      return true;
    }
    Eigen::MatrixXd h;
    Eigen::VectorXd g;
    const double cost = problem_->Evaluate(parameters[0], nullptr, &h, &g);
    if (!std::isfinite(cost) || !h.allFinite() || !g.allFinite()) return false;
    // A tiny ridge keeps the factorisation defined where a lobe is dead.
    const double ridge = 1e-12 * (h.diagonal().cwiseAbs().maxCoeff() + 1e-300);
    h.diagonal().array() += ridge;
    Eigen::LLT<Eigen::MatrixXd> llt(h);
    if (llt.info() != Eigen::Success) return false;
    const Eigen::MatrixXd r = llt.matrixU();
    const Eigen::VectorXd top = llt.matrixU().transpose().solve(g);
    const double rest = std::max(0.0, 2 * cost - top.squaredNorm());
    Eigen::Map<Eigen::VectorXd> res(residuals, p + 1);
    res.head(p) = top;
    res[p] = std::sqrt(rest);
    Eigen::Map<Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>> jac(
        jacobians[0], p + 1, p);
    jac.topRows(p) = r;
    jac.row(p).setZero();
    return true;
  }

 private:
  const ReducedProblem* problem_;
};

struct SolveOutcome {
  std::vector<double> theta;
  double cost = 0;
  ceres::TerminationType termination = ceres::FAILURE;
  std::string message;
  int iterations = 0;
};

void SetBounds(const Layout& layout, ceres::Problem* problem, double* theta) {
  for (int i = 0; i < layout.lobes; ++i) {
    problem->SetParameterLowerBound(theta, 3 * i, kCxyMin);
    problem->SetParameterUpperBound(theta, 3 * i, kCxyMax);
    problem->SetParameterLowerBound(theta, 3 * i + 1, kCzMin);
    problem->SetParameterUpperBound(theta, 3 * i + 1, kCzMax);
    problem->SetParameterLowerBound(theta, 3 * i + 2, 0.0);
    problem->SetParameterUpperBound(theta, 3 * i + 2, kMaxLogExponent);
  }
  problem->SetParameterLowerBound(theta, layout.nd(), kNdMin);
  problem->SetParameterUpperBound(theta, layout.nd(), kNdMax);
  if (layout.model == BLEND) {
    problem->SetParameterLowerBound(theta, layout.log_cd(), kLogCdMin);
    problem->SetParameterUpperBound(theta, layout.log_cd(), kLogCdMax);
  }
}

SolveOutcome Solve(const ReducedProblem& reduced, std::vector<double> theta, int max_iterations,
                   double function_tolerance) {
  ReducedCostFunction cost(&reduced);
  ceres::Problem::Options problem_options;
  problem_options.cost_function_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
  ceres::Problem problem(problem_options);
  problem.AddResidualBlock(&cost, nullptr, theta.data());
  SetBounds(reduced.layout(), &problem, theta.data());
  ceres::Solver::Options options;
  options.minimizer_type = ceres::TRUST_REGION;
  options.trust_region_strategy_type = ceres::LEVENBERG_MARQUARDT;
  options.linear_solver_type = ceres::DENSE_QR;
  options.max_num_iterations = max_iterations;
  options.num_threads = 1;
  options.function_tolerance = function_tolerance;
  options.gradient_tolerance = 1e-14;
  options.parameter_tolerance = 1e-10;
  options.logging_type = ceres::SILENT;
  options.minimizer_progress_to_stdout = false;
  options.max_num_line_search_step_size_iterations = 0;
  ceres::Solver::Summary summary;
  ceres::Solve(options, &problem, &summary);
  SolveOutcome out;
  out.theta = theta;
  out.cost = summary.final_cost;
  out.termination = summary.termination_type;
  out.message = summary.message;
  out.iterations = summary.num_successful_steps + summary.num_unsuccessful_steps;
  return out;
}

struct StartLobe {
  double cxy, cz, n;
};

// Lobe shapes the initialisation tries (the dictionary of AddBestLobe).
// Directions on the boundary of the box (each lobe peaks at 1) - forward,
// upward, retro-reflective and grazing.
constexpr double kDictionaryDirections[][2] = {
    {-1, 1},  {-0.75, 1}, {-0.5, 1},  {-0.25, 1}, {0, 1},   {0.5, 1},  {1, 1},  {-1, 0.5},
    {-1, 0},  {-1, -0.5}, {-1, -1.5}, {1, 0.5},   {1, 0},   {1, -0.3}, {1, -1}};
// Exponents from broad to mirror-like, each twice the last: base^(2n) is
// (base^n)^2, so a direction's whole ladder costs one exp and one log.
constexpr double kDictionaryFirstExponent = 1.5;
constexpr int kDictionaryExponents = 12;  // 1.5 .. 3072

// Least squares of y on up to three columns per channel (free colours),
// returning the residual sum of squares over the channels and the
// coefficients. Columns with no energy are skipped.
double FreeLeastSquares(const Eigen::Matrix3d& gram, const Eigen::Matrix3d& rhs, double yy,
                        int columns, Eigen::Matrix3d* coef) {
  const Eigen::MatrixXd g = gram.topLeftCorner(columns, columns);
  Eigen::LDLT<Eigen::MatrixXd> ldlt(g);
  double rss = yy;
  coef->setZero();
  for (int c = 0; c < 3; ++c) {
    const Eigen::VectorXd r = rhs.col(c).head(columns);
    const Eigen::VectorXd x = ldlt.solve(r);
    if (!x.allFinite()) return std::numeric_limits<double>::infinity();
    coef->col(c).head(columns) = x;
    rss -= x.dot(r);
  }
  return rss;
}

bool IsLive(const std::vector<double>& theta, int i) {
  return theta[3 * i] != 0 || theta[3 * i + 1] != 0;
}

// One step of matching pursuit over the dictionary of lobe shapes: every candidate lobe is
// scored with its own free colour next to the live lobes of `theta` and the
// diffuse term; the best is put in the dead slot `slot`, folded into the
// shared specular colour at its relative weight, and Levenberg-Marquardt
// polishes all lobes. False when no candidate helps. Radiometric form only (in
// the blend form lobes do not enter as added columns).
bool AddBestLobe(const ReducedProblem& reduced, const Samples& samples, int slot, int iterations,
                 double tolerance, int* used_iterations, std::vector<double>* theta_io) {
  std::vector<double>& theta = *theta_io;
  const Layout& layout = reduced.layout();
  const size_t m = samples.size();
  std::vector<double> lobe(m), log_base(m), fixed(m, 0.0), diffuse(m);
  double yy = 0;
  for (double v : samples.y) yy += v * v;
  bool any_live = false;
  for (int i = 0; i < layout.lobes; ++i) {
    if (i == slot || !IsLive(theta, i)) continue;
    any_live = true;
    kernel::Lobe(samples.a.data(), samples.b.data(), static_cast<int>(m), theta[3 * i],
                 theta[3 * i + 1], std::exp(theta[3 * i + 2]), lobe.data(), log_base.data(), nullptr);
    for (size_t k = 0; k < m; ++k) fixed[k] += lobe[k];
  }
  kernel::Power(samples.log_b.data(), static_cast<int>(m), theta[layout.nd()], diffuse.data());
  // Gram entries of the fixed columns: the live lobes and the diffuse term.
  double ff = 0, fd = 0, dd = 0;
  Eigen::Vector3d fy = Eigen::Vector3d::Zero(), dy = Eigen::Vector3d::Zero();
  for (size_t k = 0; k < m; ++k) {
    fixed[k] *= samples.w[k];
    diffuse[k] *= samples.w[k];
    ff += fixed[k] * fixed[k];
    fd += fixed[k] * diffuse[k];
    dd += diffuse[k] * diffuse[k];
    for (int c = 0; c < 3; ++c) {
      fy[c] += fixed[k] * samples.y[3 * k + c];
      dy[c] += diffuse[k] * samples.y[3 * k + c];
    }
  }
  double best_rss = std::numeric_limits<double>::infinity();
  StartLobe best_atom{};
  double best_ratio = 0;
  for (const auto& direction : kDictionaryDirections) {
    kernel::Lobe(samples.a.data(), samples.b.data(), static_cast<int>(m), direction[0], direction[1],
                 kDictionaryFirstExponent, lobe.data(), log_base.data(), nullptr);
    double n = kDictionaryFirstExponent;
    for (int e = 0; e < kDictionaryExponents; ++e, n *= 2) {
      if (e > 0) {
        for (size_t k = 0; k < m; ++k) lobe[k] *= lobe[k];
      }
      double aa = 0, af = 0, ad = 0;
      Eigen::Vector3d ay = Eigen::Vector3d::Zero();
      for (size_t k = 0; k < m; ++k) {
        const double v = samples.w[k] * lobe[k];
        aa += v * v;
        af += v * fixed[k];
        ad += v * diffuse[k];
        for (int c = 0; c < 3; ++c) ay[c] += v * samples.y[3 * k + c];
      }
      if (!(aa > 1e-300)) break;  // never seen, nor will a sharper lobe be
      // Column order: candidate, diffuse, live lobes (when there are any).
      Eigen::Matrix3d gram, rhs, coef;
      gram << aa, ad, af, ad, dd, fd, af, fd, ff;
      rhs.row(0) = ay.transpose();
      rhs.row(1) = dy.transpose();
      rhs.row(2) = fy.transpose();
      const double rss = FreeLeastSquares(gram, rhs, yy, any_live ? 3 : 2, &coef);
      const double candidate_color = coef.row(0).sum();
      if (!(candidate_color > 0) || !(rss < best_rss)) continue;
      const double placed_color = any_live ? coef.row(2).sum() : 0.0;
      best_rss = rss;
      best_atom = {direction[0], direction[1], n};
      best_ratio = placed_color > 0 ? candidate_color / placed_color : -1;
    }
  }
  if (!std::isfinite(best_rss)) return false;
  // Fold the candidate's weight relative to the live lobes into lobe scales:
  // (s C)^n = s^n C^n, keeping every lobe's peak below 1.
  double atom_scale = kAtomPeak;
  if (any_live && best_ratio > 0 && best_ratio < 1) {
    atom_scale = kAtomPeak * std::pow(best_ratio, 1 / best_atom.n);
  } else if (any_live && best_ratio >= 1) {
    for (int i = 0; i < layout.lobes; ++i) {
      if (i == slot || !IsLive(theta, i)) continue;
      const double s = std::pow(kAtomPeak / best_ratio, 1 / std::exp(theta[3 * i + 2]));
      theta[3 * i] *= s;
      theta[3 * i + 1] *= s;
    }
  }
  theta[3 * slot] = best_atom.cxy * atom_scale;
  theta[3 * slot + 1] = best_atom.cz * atom_scale;
  theta[3 * slot + 2] = std::log(best_atom.n);
  SolveOutcome outcome = Solve(reduced, theta, iterations, tolerance);
  *used_iterations += outcome.iterations;
  theta = std::move(outcome.theta);
  return true;
}

// The greedy initialisation: lobes added one at a time (AddBestLobe) while
// each earns its place.
std::vector<double> GreedyStart(const ReducedProblem& reduced, const Samples& samples,
                                int iterations, int* used_iterations) {
  const Layout& layout = reduced.layout();
  std::vector<double> theta(layout.size(), 0.0);  // every lobe dead (cxy = cz = 0)
  double cost = std::numeric_limits<double>::infinity();
  for (int stage = 0; stage < layout.lobes; ++stage) {
    std::vector<double> next = theta;
    if (!AddBestLobe(reduced, samples, stage, iterations, 1e-6, used_iterations, &next)) break;
    const double next_cost = reduced.Evaluate(next.data(), nullptr, nullptr, nullptr);
    // A lobe must earn its place: one that lowers the cost by less than
    // kLobeGain stays dead. Redundant lobes only slow the solver down (flat
    // directions) and fit noise.
    if (stage > 0 && !(next_cost < (1 - kLobeGain) * cost)) break;
    theta = std::move(next);
    cost = next_cost;
  }
  return theta;
}

// Hand-picked initialisations: a forward lobe sized by a scan of exponents
// with companions of other shapes. The starts of the blend form, and the
// radiometric fit's one start (the first) when multi_start is off.
std::vector<std::vector<double>> HeuristicStarts(const ReducedProblem& reduced,
                                                 const Samples& samples, bool multi_start) {
  const Layout& layout = reduced.layout();
  const int p = layout.size();
  const bool blend = layout.model == BLEND;

  double best_n = 10, best_log_cd = 0, best_cost = std::numeric_limits<double>::infinity();
  std::vector<double> theta(p, 0.0);  // lobes 1.. dead: cxy = cz = 0
  const std::vector<double> cd_grid = blend ? std::vector<double>{-4, -2, 0, 2, 4}
                                            : std::vector<double>{0};
  for (double n = 1; n <= 4096; n *= 2) {
    for (double log_cd : cd_grid) {
      theta[0] = -1;
      theta[1] = 1;
      theta[2] = std::log(n);
      if (blend) theta[layout.log_cd()] = log_cd;
      const double cost = reduced.Evaluate(theta.data(), nullptr, nullptr, nullptr);
      if (cost < best_cost) {
        best_cost = cost;
        best_n = n;
        best_log_cd = log_cd;
      }
    }
  }

  auto clamp_n = [](double n) { return std::clamp(n, 1.0, 1e4); };
  const double n0 = best_n;
  std::vector<std::vector<StartLobe>> lobe_sets = {
      // Forward lobe at the scanned sharpness, a broader forward lobe, an upward one.
      {{-1, 1, n0}, {-1, 1, std::max(1.5, n0 / 8)}, {0.6, 1, 3}},
  };
  if (multi_start) {  // radiometric calls come here only with multi_start off
    // Off-specular, retro-reflective and grazing shapes (fabrics).
    lobe_sets.push_back({{-1, 0.9, n0}, {1, 0.5, 8}, {-0.5, -0.5, 5}});
    lobe_sets.push_back({{-1, 1, 4 * n0}, {-1, 1, n0}, {-1, 0.3, 3}});
    lobe_sets.push_back({{-1, 1, n0}, {0, 1, 2}, {1, -0.2, 20}});
  }
  const std::vector<double> nd_starts = {0.0, 0.5, 0.0, 0.0};

  std::vector<std::vector<double>> starts;
  const size_t m = samples.size();
  const size_t min_support = std::max<size_t>(10, m / 50);
  for (size_t k = 0; k < lobe_sets.size(); ++k) {
    std::vector<double> t(p, 0.0);
    for (int i = 0; i < layout.lobes; ++i) {
      StartLobe l = lobe_sets[k][i];
      // Guard against dead lobes: a lobe positive on (almost) no observation
      // has a zero gradient and would never move.
      size_t support = 0;
      for (size_t j = 0; j < m; ++j) support += (l.cxy * samples.a[j] + l.cz * samples.b[j]) > 0;
      if (support < min_support) l = {-1, 1, l.n};
      t[3 * i] = l.cxy;
      t[3 * i + 1] = l.cz;
      t[3 * i + 2] = std::log(clamp_n(l.n));
    }
    t[layout.nd()] = nd_starts[k % nd_starts.size()];
    if (blend) t[layout.log_cd()] = best_log_cd;
    starts.push_back(std::move(t));
  }
  return starts;
}

// Observations on which lobe i reaches a tenth of its largest value there.
size_t SupportOf(const std::vector<double>& theta, const Samples& samples, int i) {
  return matscan::LobeSupport(samples.a.data(), samples.b.data(), samples.size(), theta[3 * i],
                              theta[3 * i + 1], std::exp(theta[3 * i + 2]));
}

// Lobes positive somewhere with at least `min_support` supporting observations.
int LiveLobes(const Layout& layout, const std::vector<double>& theta, const Samples& samples,
              size_t min_support) {
  int live = 0;
  for (int i = 0; i < layout.lobes; ++i) {
    if (theta[3 * i] == 0 && theta[3 * i + 1] == 0) continue;
    if (SupportOf(theta, samples, i) > min_support) ++live;
  }
  return live;
}

// Kills (cxy = cz = 0) every lobe with less support; true if any was killed.
bool PruneUnsupportedLobes(const Layout& layout, const Samples& samples, size_t min_support,
                           std::vector<double>* theta) {
  bool pruned = false;
  for (int i = 0; i < layout.lobes; ++i) {
    if ((*theta)[3 * i] == 0 && (*theta)[3 * i + 1] == 0) continue;
    if (SupportOf(*theta, samples, i) < min_support) {
      (*theta)[3 * i] = 0;
      (*theta)[3 * i + 1] = 0;
      pruned = true;
    }
  }
  return pruned;
}

Signature SignatureFrom(const Layout& layout, const std::vector<double>& theta, const Linear& x) {
  BrdfParams p;
  p.model = layout.model;
  for (int c = 0; c < 3; ++c) {
    p.specular[c] = x.xs[c];
    p.diffuse[c] = x.xd[c];
  }
  for (int i = 0; i < layout.lobes; ++i) {
    p.lobes.push_back({theta[3 * i], theta[3 * i + 1], std::exp(theta[3 * i + 2])});
  }
  p.nd = theta[layout.nd()];
  p.cd = layout.model == BLEND ? std::exp(theta[layout.log_cd()]) : 1.0;
  return ToSignature(p);
}

bool SignatureFinite(const Signature& s) {
  auto rgb = [](const Rgb& c) {
    return std::isfinite(c.r()) && std::isfinite(c.g()) && std::isfinite(c.b());
  };
  if (!rgb(s.specular_color()) || !rgb(s.diffuse_color())) return false;
  for (const Lobe& l : s.lobes()) {
    if (!std::isfinite(l.cxy()) || !std::isfinite(l.cz()) || !std::isfinite(l.n())) return false;
  }
  return std::isfinite(s.diffuse().cd()) && std::isfinite(s.diffuse().n());
}

}  // namespace

const char* FitStatusName(FitStatus status) {
  switch (status) {
    case FitStatus::kConverged:
      return "converged";
    case FitStatus::kNoConvergence:
      return "no_convergence";
    case FitStatus::kInsufficientData:
      return "insufficient_data";
    case FitStatus::kFailed:
      return "failed";
  }
  return "failed";
}

std::string FitOptions::Check() const {
  if (model != RADIOMETRIC && model != BLEND) return "model must be radiometric or blend";
  if (num_lobes < 1 || num_lobes > 3) return "num_lobes must be 1, 2 or 3";
  if (!(dark_threshold >= 0 && dark_threshold < 1)) return "dark_threshold must be in [0, 1)";
  if (!(saturation_threshold > dark_threshold)) return "saturation_threshold must exceed dark_threshold";
  if (!(min_cos_light >= 0 && min_cos_light < 1)) return "min_cos_light must be in [0, 1)";
  if (!(min_cos_view >= 0 && min_cos_view < 1)) return "min_cos_view must be in [0, 1)";
  if (min_observations < 1) return "min_observations must be >= 1";
  if (start_iterations < 1 || max_iterations < 1) return "iteration limits must be >= 1";
  if (start_subsample < 100) return "start_subsample must be >= 100";
  return "";
}

FitResult FitRegion(const RegionObservations& observations, const FitOptions& options) {
  if (std::string e = options.Check(); !e.empty()) throw std::invalid_argument("fit options: " + e);
  const auto t0 = std::chrono::steady_clock::now();
  FitResult result;
  FitReport& report = result.report;
  report.set_model(options.model == BLEND ? BLEND : RADIOMETRIC);
  const Samples samples = SelectObservations(observations, options, &report);
  auto finish = [&](FitStatus status, std::string message) {
    result.status = status;
    report.set_status(FitStatusName(status));
    report.set_converged(status == FitStatus::kConverged);
    report.set_message(std::move(message));
    report.set_seconds(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
    return result;
  };
  if (samples.size() < static_cast<size_t>(options.min_observations)) {
    return finish(FitStatus::kInsufficientData,
                  std::to_string(samples.size()) + " usable observations of " +
                      std::to_string(report.observations_total()) + ", need at least " +
                      std::to_string(options.min_observations) + " (excluded: " +
                      std::to_string(report.excluded_invalid()) + " invalid, " +
                      std::to_string(report.excluded_shadowed()) + " shadowed, " +
                      std::to_string(report.excluded_grazing()) + " grazing, " +
                      std::to_string(report.excluded_saturated()) + " saturated, " +
                      std::to_string(report.excluded_dark()) + " dark)");
  }

  Layout layout{options.model == BLEND ? BLEND : RADIOMETRIC, options.num_lobes};
  const bool prior = layout.model == RADIOMETRIC;
  Samples problem_samples = samples;
  if (prior) AppendBrdfPrior(&problem_samples);
  const ReducedProblem full(problem_samples, layout, /*non_negative=*/true);
  const ReducedProblem full_free(problem_samples, layout, /*non_negative=*/false);
  const std::vector<size_t> index = ChooseSubsample(samples, options.start_subsample);
  const bool subsampled = index.size() < samples.size();
  Samples sub = subsampled ? Subset(samples, index) : samples;
  if (prior) AppendBrdfPrior(&sub);
  const Samples& start_samples = sub;
  const ReducedProblem start_problem(start_samples, layout, /*non_negative=*/false);

  uint32_t iterations = 0;
  SolveOutcome best;
  best.cost = std::numeric_limits<double>::infinity();
  uint32_t num_starts = 0;
  // Starts compete on cost with a price per live lobe: a start that needs an
  // extra lobe must beat the others by kLobeGain (the greedy start's rule).
  double best_score = std::numeric_limits<double>::infinity();
  auto consider = [&](SolveOutcome outcome) {
    ++num_starts;
    const double score =
        outcome.cost * (1 + kLobeGain * LiveLobes(layout, outcome.theta, start_samples, 0));
    if (std::isfinite(score) && score < best_score) {
      best_score = score;
      best = std::move(outcome);
    }
  };
  // Radiometric: the greedy dictionary start, or with multi_start off the
  // forward-lobe start alone. Blend: the heuristic starts (several of them
  // with multi_start).
  if (layout.model == RADIOMETRIC && options.multi_start) {
    int greedy_iterations = 0;
    SolveOutcome greedy;
    greedy.theta = GreedyStart(start_problem, start_samples, options.start_iterations,
                               &greedy_iterations);
    greedy.cost = start_problem.Evaluate(greedy.theta.data(), nullptr, nullptr, nullptr);
    iterations += greedy_iterations;
    consider(std::move(greedy));
  }
  if (layout.model == BLEND || !options.multi_start) {
    for (const std::vector<double>& start :
         HeuristicStarts(start_problem, start_samples, options.multi_start)) {
      SolveOutcome outcome = Solve(start_problem, start, options.start_iterations, 1e-6);
      iterations += outcome.iterations;
      consider(std::move(outcome));
    }
  }
  report.set_starts(num_starts);
  if (!std::isfinite(best.cost)) {
    report.set_iterations(iterations);
    return finish(FitStatus::kFailed, "every start failed: " + best.message);
  }
  // The refinement on every observation runs with free colours first: where
  // the best colour of a lobe shape would be negative, non-negative least
  // squares clamps it to zero and with it every lobe gradient, and the solver
  // stalls. Only an optimum with a negative colour is refined again under the
  // constraint.
  SolveOutcome final_outcome = Solve(full_free, best.theta, options.max_iterations, 1e-7);
  iterations += final_outcome.iterations;
  {
    Linear free_colors;
    full_free.Evaluate(final_outcome.theta.data(), &free_colors, nullptr, nullptr);
    bool negative = false;
    for (int c = 0; c < 3; ++c) negative |= free_colors.xs[c] < 0 || free_colors.xd[c] < 0;
    if (negative) {
      final_outcome = Solve(full, final_outcome.theta, options.max_iterations, 1e-7);
      iterations += final_outcome.iterations;
    }
  }
  // A lobe that is significant on only a handful of observations fits noise
  // (a needle on one highlight pixel) and extrapolates wildly: drop it and
  // refine what is left.
  const size_t min_support = MinLobeSupport(samples.size());
  if (PruneUnsupportedLobes(layout, samples, min_support, &final_outcome.theta)) {
    final_outcome = Solve(full, final_outcome.theta, options.max_iterations, 1e-7);
    iterations += final_outcome.iterations;
  }
  report.set_iterations(iterations);

  Linear x;
  const double objective = full.Evaluate(final_outcome.theta.data(), &x, nullptr, nullptr);
  const Signature raw = SignatureFrom(layout, final_outcome.theta, x);
  if (!std::isfinite(objective) || !SignatureFinite(raw)) {
    return finish(FitStatus::kFailed, "the solver produced non-finite values: " + final_outcome.message);
  }
  result.signature = CanonicalSignature(raw, layout.model);
  const double cost = SamplesCost(samples, ToBrdf(raw, layout.model));
  double signal = 0;
  for (double v : samples.y) signal += v * v;
  const double n3 = 3.0 * static_cast<double>(samples.size());
  report.set_cost(cost);
  report.set_rmse(std::sqrt(2 * cost / n3));
  report.set_relative_rmse(signal > 0 ? std::sqrt(2 * cost / signal) : 0.0);
  switch (final_outcome.termination) {
    case ceres::CONVERGENCE:
      return finish(FitStatus::kConverged, final_outcome.message);
    case ceres::NO_CONVERGENCE:
      return finish(FitStatus::kNoConvergence, final_outcome.message);
    default:
      // A failed last step leaves the best point found, which is still usable.
      return finish(FitStatus::kNoConvergence, "solver stopped early: " + final_outcome.message);
  }
}

size_t MinLobeSupport(size_t usable_observations) {
  return std::max<size_t>(kMinLobeSupport, usable_observations / 500);
}

size_t LobeSupport(const double* a, const double* b, size_t m, double cxy, double cz, double n) {
  std::vector<double> lobe(m), log_base(m);
  kernel::Lobe(a, b, static_cast<int>(m), cxy, cz, n, lobe.data(), log_base.data(), nullptr);
  double peak = 0;
  for (double v : lobe) peak = std::max(peak, v);
  if (!(peak > 0)) return 0;
  size_t support = 0;
  for (double v : lobe) support += v >= 0.1 * peak;
  return support;
}

double FitCost(const RegionObservations& observations, const Signature& signature,
               const FitOptions& options) {
  return SamplesCost(SelectObservations(observations, options, nullptr),
                     ToBrdf(signature, options.model));
}

}  // namespace matscan
