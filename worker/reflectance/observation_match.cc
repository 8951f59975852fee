#include "worker/reflectance/observation_match.h"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <stdexcept>

#include "worker/reflectance/lobe_kernel.h"

namespace matscan {
namespace {

constexpr double kPi = std::numbers::pi;

V3 HalfVector(V3 u, V3 v) {
  const V3 h = u + v;
  const double n = Norm(h);
  return n > 1e-12 ? (1.0 / n) * h : V3{0, 0, 1};
}

// Why an observation is left out, or kUsable; `u` and `v` come back unit.
enum class Use { kUsable, kSaturated, kGrazing, kInvalid };
Use Classify(const Observation& o, const ObservationMatchOptions& options, V3* u, V3* v) {
  *u = {o.light().x(), o.light().y(), o.light().z()};
  *v = {o.view().x(), o.view().y(), o.view().z()};
  const double c[3] = {o.color().r(), o.color().g(), o.color().b()};
  if (!IsFinite(*u) || !IsFinite(*v) || !std::isfinite(o.irradiance()) || o.irradiance() < 0) return Use::kInvalid;
  const double nu = Norm(*u), nv = Norm(*v);
  if (!(nu > 1e-9) || !(nv > 1e-9)) return Use::kInvalid;
  for (double x : c) {
    if (!std::isfinite(x) || x < 0) return Use::kInvalid;
  }
  *u = (1.0 / nu) * *u;
  *v = (1.0 / nv) * *v;
  if (u->z <= options.min_cos_light || v->z <= options.min_cos_view) return Use::kGrazing;
  for (double x : c) {
    if (x >= options.saturation_threshold) return Use::kSaturated;
  }
  return Use::kUsable;
}


}  // namespace

std::string ObservationMatchOptions::Check() const {
  if (!(saturation_threshold > 0)) return "saturation_threshold must be > 0";
  if (!(min_cos_light >= 0 && min_cos_light < 1)) return "min_cos_light must be in [0, 1)";
  if (!(min_cos_view >= 0 && min_cos_view < 1)) return "min_cos_view must be in [0, 1)";
  if (!(error_floor > 0)) return "error_floor must be > 0";
  if (!(outlier_factor >= 1)) return "outlier_factor must be >= 1";
  if (!(outlier_min > 0 && outlier_min <= 1)) return "outlier_min must be in (0, 1]";
  if (max_observations < 1) return "max_observations must be >= 1";
  return "";
}

namespace {

// The bins' edges as cosines, so that binning needs no trigonometry: index =
// the number of edges an angle has passed (its cosine is at or below).
struct BinEdges {
  std::array<double, 11> theta_h;  // square-root spaced: (k / 12)^2 x 90 degrees
  std::array<double, 5> theta_d, phi_d;  // evenly over 90 and 180 degrees
  BinEdges() {
    for (int k = 1; k <= 11; ++k) theta_h[k - 1] = std::cos((k / 12.0) * (k / 12.0) * kPi / 2);
    for (int k = 1; k <= 5; ++k) {
      theta_d[k - 1] = std::cos(k * kPi / 12);
      phi_d[k - 1] = std::cos(k * kPi / 6);
    }
  }
};

template <size_t N>
int Passed(const std::array<double, N>& edges, double cosine) {
  int i = 0;
  while (i < static_cast<int>(N) && cosine <= edges[i]) ++i;
  return i;
}

}  // namespace

int ObservationBin(V3 u, V3 v) {
  static const BinEdges edges;
  const V3 h = HalfVector(u, v);
  // The half vector's frame: h, a bitangent normal to h and the normal (any
  // when h is the normal), and the tangent; u's difference angles in it.
  V3 b = Cross(V3{0, 0, 1}, h);
  const double nb = Norm(b);
  b = nb > 1e-9 ? (1.0 / nb) * b : V3{0, 1, 0};
  const V3 t = Cross(b, h);
  const double cos_theta_d = std::clamp(Dot(u, h), -1.0, 1.0);
  // phi_d folded to [0, 180) by reciprocity: a pair and its 180-degree
  // rotation about h (x, y -> -x, -y) are one bin.
  double x = Dot(u, t), y = Dot(u, b);
  if (y < 0) {
    x = -x;
    y = -y;
  }
  const double r = std::hypot(x, y);
  const double cos_phi_d = r > 1e-12 ? x / r : 1.0;
  const int ih = Passed(edges.theta_h, h.z);
  const int id = Passed(edges.theta_d, cos_theta_d);
  const int ip = Passed(edges.phi_d, cos_phi_d);
  return (ih * 6 + id) * 6 + ip;
}

int HemisphereCell(V3 u, V3 v) {
  const V3 h = HalfVector(u, v);
  const int ring = std::clamp(static_cast<int>((1 - h.z) * 8), 0, 7);
  const int sector = static_cast<int>((std::atan2(h.y, h.x) + kPi) / (2 * kPi) * 16) % 16;
  return ring * 16 + sector;
}

PreparedObservations PrepareObservations(const RegionObservations& observations,
                                         const ObservationMatchOptions& options, bool with_bins) {
  if (std::string e = options.Check(); !e.empty()) throw std::invalid_argument("observation match options: " + e);
  PreparedObservations out;
  struct Usable {
    int index;
    V3 u, v;
  };
  std::vector<Usable> usable;
  usable.reserve(static_cast<size_t>(observations.observations_size()));
  std::vector<uint8_t> seen(kHemisphereCells, 0);
  double max_cos_half = 0;
  for (int i = 0; i < observations.observations_size(); ++i) {
    V3 u, v;
    switch (Classify(observations.observations(i), options, &u, &v)) {
      case Use::kUsable:
        usable.push_back({i, u, v});
        seen[HemisphereCell(u, v)] = 1;
        max_cos_half = std::max(max_cos_half, HalfVector(u, v).z);
        break;
      case Use::kSaturated: ++out.saturated; break;
      case Use::kGrazing: ++out.grazing; break;
      case Use::kInvalid: ++out.invalid; break;
    }
  }
  out.coverage.observed_cells = static_cast<int>(std::count(seen.begin(), seen.end(), 1));
  out.coverage.fraction = static_cast<double>(out.coverage.observed_cells) / kHemisphereCells;
  if (!usable.empty()) out.coverage.min_half_angle_deg = std::acos(std::min(1.0, max_cos_half)) * 180 / kPi;

  const size_t limit = static_cast<size_t>(options.max_observations);
  const size_t stride = usable.size() > limit ? (usable.size() + limit - 1) / limit : 1;
  const size_t kept = (usable.size() + stride - 1) / stride;
  for (auto* column : {&out.a, &out.b, &out.log_b, &out.scale, &out.r, &out.g, &out.bl}) column->reserve(kept);
  if (with_bins) out.bin.reserve(kept);
  for (size_t k = 0; k < usable.size(); k += stride) {
    const Observation& o = observations.observations(usable[k].index);
    const V3 u = usable[k].u, v = usable[k].v;
    out.a.push_back(static_cast<float>(u.x * v.x + u.y * v.y));
    out.b.push_back(static_cast<float>(u.z * v.z));
    out.log_b.push_back(static_cast<float>(std::log(u.z * v.z)));
    out.scale.push_back(static_cast<float>(o.irradiance() * u.z));
    out.r.push_back(static_cast<float>(o.color().r()));
    out.g.push_back(static_cast<float>(o.color().g()));
    out.bl.push_back(static_cast<float>(o.color().b()));
    if (with_bins) out.bin.push_back(static_cast<uint16_t>(ObservationBin(u, v)));
  }
  return out;
}

BinCorrection CorrectionOf(const ObservationSummary& summary) {
  BinCorrection out;
  if (summary.bins_size() == 0) return out;
  if (summary.layout() != 1) {
    throw std::invalid_argument("observation summary: bin layout " + std::to_string(summary.layout()) +
                                " is not known (this matscan reads layout 1)");
  }
  out.factor.assign(kObservationBins, {1.0f, 1.0f, 1.0f});
  for (const ObservationBinSummary& b : summary.bins()) {
    if (b.bin() >= static_cast<uint32_t>(kObservationBins)) {
      throw std::invalid_argument("observation summary: bin " + std::to_string(b.bin()) + " is out of range");
    }
    const double r[3] = {b.ratio().r(), b.ratio().g(), b.ratio().b()};
    for (int c = 0; c < 3; ++c) {
      if (!(std::isfinite(r[c]) && r[c] >= 0)) {
        throw std::invalid_argument("observation summary: bin " + std::to_string(b.bin()) +
                                    " has a ratio that is negative or not finite");
      }
      out.factor[b.bin()][c] = static_cast<float>(r[c]);
    }
  }
  return out;
}

namespace {

// The prediction of prepared observation i, computed in double precision
// from the prepared (single-precision) columns: the summaries' and the blend
// form's path (the radiometric errors of
// classification take the single-precision kernel).
Color PredictPrepared(const BrdfParams& brdf, const PreparedObservations& obs, size_t i) {
  return CombineTerms(brdf, SpecularTerm(brdf, obs.a[i], obs.b[i]), DiffuseTerm(brdf, obs.b[i]), obs.scale[i]);
}

// The radiometric model for the kernel; false when it has more lobes than
// the kernel takes.
bool KernelModel(const BrdfParams& brdf, kernel::RadiometricLobes* out) {
  if (brdf.model == BLEND) return false;
  for (const LobeParams& l : brdf.lobes) {
    if (l.cxy == 0 && l.cz == 0) continue;  // a dead lobe
    if (out->count == 3) return false;
    out->cxy[out->count] = static_cast<float>(l.cxy);
    out->cz[out->count] = static_cast<float>(l.cz);
    out->n[out->count] = static_cast<float>(l.n);
    ++out->count;
  }
  out->cd = static_cast<float>(brdf.cd);
  out->nd = static_cast<float>(brdf.nd);
  for (int c = 0; c < 3; ++c) {
    out->spec[c] = static_cast<float>(brdf.specular[c]);
    out->diff[c] = static_cast<float>(brdf.diffuse[c]);
  }
  return true;
}

}  // namespace

void ObservationErrors(const BrdfParams& brdf, const PreparedObservations& obs, const BinCorrection& correction,
                       double error_floor, std::vector<float>* errors) {
  const size_t m = obs.size();
  errors->resize(m);
  const bool corrected = !correction.factor.empty();
  if (corrected && obs.bin.size() != obs.size()) {
    throw std::invalid_argument("observation errors: a corrected sample needs the observations' bins");
  }
  kernel::RadiometricLobes model;
  if (KernelModel(brdf, &model)) {
    // The factors per observation (1 without a correction).
    thread_local std::vector<float> fr, fg, fb;
    fr.assign(m, 1.0f);
    fg.assign(m, 1.0f);
    fb.assign(m, 1.0f);
    if (corrected) {
      for (size_t i = 0; i < m; ++i) {
        const auto& f = correction.factor[obs.bin[i]];
        fr[i] = f[0];
        fg[i] = f[1];
        fb[i] = f[2];
      }
    }
    kernel::RadiometricErrors(obs.a.data(), obs.b.data(), obs.log_b.data(), obs.scale.data(), obs.r.data(),
                              obs.g.data(), obs.bl.data(), fr.data(), fg.data(), fb.data(), static_cast<int>(m), model,
                              static_cast<float>(error_floor), errors->data());
    return;
  }
  for (size_t i = 0; i < m; ++i) {
    Color p = PredictPrepared(brdf, obs, i);
    if (corrected) {
      for (int c = 0; c < 3; ++c) p[c] *= correction.factor[obs.bin[i]][c];
    }
    const double o[3] = {obs.r[i], obs.g[i], obs.bl[i]};
    double d2 = 0, o2 = 0, p2 = 0;
    for (int c = 0; c < 3; ++c) {
      d2 += (o[c] - p[c]) * (o[c] - p[c]);
      o2 += o[c] * o[c];
      p2 += p[c] * p[c];
    }
    const double e = std::sqrt(d2) / (std::sqrt(o2) + std::sqrt(p2) + error_floor);
    (*errors)[i] = std::isfinite(e) ? static_cast<float>(e) : 1.0f;
  }
}

std::vector<uint8_t> InlierMask(const std::vector<float>& own_errors, const ObservationMatchOptions& options) {
  std::vector<uint8_t> mask(own_errors.size(), 1);
  if (own_errors.empty()) return mask;
  std::vector<float> sorted = own_errors;
  auto mid = sorted.begin() + sorted.size() / 2;
  std::nth_element(sorted.begin(), mid, sorted.end());
  const double limit = std::max(options.outlier_factor * *mid, options.outlier_min);
  for (size_t i = 0; i < own_errors.size(); ++i) mask[i] = own_errors[i] <= limit;
  return mask;
}

double MeanError(const std::vector<float>& errors, const std::vector<uint8_t>& inlier) {
  double sum = 0;
  size_t n = 0;
  for (size_t i = 0; i < errors.size(); ++i) {
    if (inlier[i]) {
      sum += errors[i];
      ++n;
    }
  }
  return n > 0 ? sum / static_cast<double>(n) : 0;
}

Coverage CoverageOf(const RegionObservations& observations, const ObservationMatchOptions& options) {
  return PrepareObservations(observations, options, false).coverage;
}

CoveragePicture DrawCoverage(const RegionObservations& observations, const ObservationMatchOptions& options,
                             int size) {
  if (size < 32) throw std::invalid_argument("coverage picture: size must be >= 32");
  CoveragePicture pic;
  pic.size = size;
  pic.rgb.assign(static_cast<size_t>(size) * size * 3, 255);
  std::vector<uint8_t> seen(kHemisphereCells, 0);
  std::vector<V3> halves;
  for (const Observation& o : observations.observations()) {
    V3 u, v;
    if (Classify(o, options, &u, &v) != Use::kUsable) continue;
    seen[HemisphereCell(u, v)] = 1;
    halves.push_back(HalfVector(u, v));
  }
  const double radius = 0.5 * (size - 4);
  const double centre = 0.5 * size;
  auto set = [&](int x, int y, uint16_t r, uint16_t g, uint16_t b) {
    if (x < 0 || y < 0 || x >= size || y >= size) return;
    uint16_t* p = &pic.rgb[3 * (static_cast<size_t>(y) * size + x)];
    p[0] = r;
    p[1] = g;
    p[2] = b;
  };
  // The disk: the hemisphere seen from above (x right, y up), its observed
  // cells shaded, rings every 30 degrees.
  for (int y = 0; y < size; ++y) {
    for (int x = 0; x < size; ++x) {
      const double hx = (x + 0.5 - centre) / radius, hy = (centre - y - 0.5) / radius;
      const double r2 = hx * hx + hy * hy;
      if (r2 > 1) continue;
      const V3 h{hx, hy, std::sqrt(1 - r2)};
      const int cell = HemisphereCell(h, h);
      const double theta = std::acos(h.z) * 180 / kPi;
      const double ring_gap = std::abs(std::fmod(theta + 15, 30) - 15);
      if (ring_gap < 0.35 && theta > 1) {
        set(x, y, 150, 150, 150);
      } else if (seen[cell]) {
        set(x, y, 190, 215, 240);
      } else {
        set(x, y, 235, 235, 235);
      }
    }
  }
  for (int k = 0; k < 720; ++k) {  // the rim: grazing
    const double a = k * kPi / 360;
    set(static_cast<int>(centre + radius * std::cos(a)), static_cast<int>(centre - radius * std::sin(a)), 60, 60, 60);
  }
  for (const V3& h : halves) {  // one pixel each: where they crowd, the picture says so
    set(static_cast<int>(centre + radius * h.x), static_cast<int>(centre - radius * h.y), 200, 60, 20);
  }
  return pic;
}

ObservationSummary SummariseObservations(const RegionObservations& observations, const Signature& fitted,
                                         ReflectanceModel model, const ObservationMatchOptions& options,
                                         int min_count) {
  ObservationMatchOptions all = options;
  all.max_observations = std::max(options.max_observations, observations.observations_size());
  const PreparedObservations obs = PrepareObservations(observations, all);
  std::vector<std::array<double, 3>> observed(kObservationBins, {0, 0, 0}), predicted(kObservationBins, {0, 0, 0});
  std::vector<uint32_t> count(kObservationBins, 0);
  const BrdfParams brdf = ToBrdf(fitted, model);
  // Left out: the observations the fit misses by far (InlierMask) *and*
  // that are darker than it predicts - cast shadows and creases, which would
  // pull the ratios down. Those brighter than predicted stay: a highlight the
  // fit missed is what the correction is for.
  std::vector<float> errors;
  ObservationErrors(brdf, obs, BinCorrection{}, options.error_floor, &errors);
  const std::vector<uint8_t> inlier = InlierMask(errors, options);
  for (size_t i = 0; i < obs.size(); ++i) {
    const Color p = PredictPrepared(brdf, obs, i);
    const double o[3] = {obs.r[i], obs.g[i], obs.bl[i]};
    if (!inlier[i] && o[0] + o[1] + o[2] < p[0] + p[1] + p[2]) continue;
    for (int c = 0; c < 3; ++c) {
      observed[obs.bin[i]][c] += o[c];
      predicted[obs.bin[i]][c] += p[c];
    }
    ++count[obs.bin[i]];
  }
  ObservationSummary out;
  out.set_layout(1);
  out.set_observations(obs.size());
  for (int b = 0; b < kObservationBins; ++b) {
    if (count[b] < static_cast<uint32_t>(std::max(1, min_count))) continue;
    ObservationBinSummary* s = out.add_bins();
    s->set_bin(static_cast<uint32_t>(b));
    s->set_count(count[b]);
    double r[3];
    for (int c = 0; c < 3; ++c) {
      // A channel the signature predicts (next to) nothing in, or the sample
      // shows nothing in: no correction there. Ratios are bounded so that one
      // bin cannot turn the signature into something else.
      const double floor = 1e-4 * count[b];
      r[c] = predicted[b][c] > floor && observed[b][c] > floor
                 ? std::clamp(observed[b][c] / predicted[b][c], 1.0 / 16, 16.0)
                 : 1.0;
    }
    s->mutable_ratio()->set_r(r[0]);
    s->mutable_ratio()->set_g(r[1]);
    s->mutable_ratio()->set_b(r[2]);
  }
  return out;
}

}  // namespace matscan
