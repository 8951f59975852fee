#include "worker/reflectance/classify.h"

#include <algorithm>
#include <cmath>
#include <iomanip>
#include <limits>
#include <map>
#include <sstream>
#include <stdexcept>

#include "worker/reflectance/brdf.h"
#include "worker/training/training_set.h"

namespace matscan {
namespace {

ReflectanceModel Normalise(ReflectanceModel m) { return m == BLEND ? BLEND : RADIOMETRIC; }

std::string Fixed(double v, int digits = 3) {
  std::ostringstream out;
  out << std::fixed << std::setprecision(digits) << v;
  return out.str();
}

}  // namespace

std::string ClassifyOptions::Check() const {
  if (!(unknown_distance > 0)) return "unknown_distance must be > 0";
  if (!(ambiguity_margin >= 0)) return "ambiguity_margin must be >= 0";
  if (!(confidence_scale > 0)) return "confidence_scale must be > 0";
  if (!(unknown_error > 0 && unknown_error <= 1)) return "unknown_error must be in (0, 1]";
  if (!(unknown_excess_ratio >= 0)) return "unknown_excess_ratio must be >= 0";
  if (!(unknown_excess_min > 0)) return "unknown_excess_min must be > 0";
  if (!(ambiguity_error_margin >= 0)) return "ambiguity_error_margin must be >= 0";
  if (!(confidence_error_scale > 0)) return "confidence_error_scale must be > 0";
  if (std::string e = match.Check(); !e.empty()) return "match." + e;
  if (min_observations < 0) return "min_observations must be >= 0";
  if (min_points < 0) return "min_points must be >= 0";
  if (candidates < 1) return "candidates must be >= 1";
  return "";
}

TrainingIndex::TrainingIndex(const TrainingSet& set) {
  TrainingSet canonical;
  try {
    canonical = CanonicalTrainingSet(set);
  } catch (const std::invalid_argument& e) {
    throw std::invalid_argument(std::string("training set: ") + e.what());
  }
  for (const Material& m : canonical.materials()) {
    for (int i = 0; i < m.samples_size(); ++i) {
      const TrainingSample& sample = m.samples(i);
      Entry e;
      e.material = m.name();
      e.family = m.family();
      e.model = sample.model();
      e.signature = sample.signature();
      e.brdf = ToBrdf(e.signature, e.model);
      e.table = ResponseTable(e.brdf);
      try {
        e.correction = CorrectionOf(sample.observed());
      } catch (const std::invalid_argument& error) {
        throw std::invalid_argument("training set: material '" + m.name() + "' sample " + std::to_string(i + 1) +
                                    ": " + error.what());
      }
      any_correction_ |= !e.correction.factor.empty();
      entries_.push_back(std::move(e));
    }
    if (m.samples_size() > 0) ++num_materials_;
  }
}

namespace {

void SetUnknown(const std::string& reason, double confidence, Classification* out) {
  out->set_status("unknown");
  out->set_reason(reason);
  out->set_confidence(std::clamp(confidence, 0.0, 1.0));
}

// The size rule (thesis 9.2.1), decided before any comparison: too little
// data makes the answer "unknown" certain.
bool TooSmall(const RegionEvidence& evidence, const ClassifyOptions& options, Classification* out) {
  std::string reason;
  if (evidence.points >= 0 && evidence.points < options.min_points) {
    reason = "region has " + std::to_string(evidence.points) + " points, fewer than " +
             std::to_string(options.min_points);
  } else if (evidence.observations >= 0 && evidence.observations < options.min_observations) {
    reason = "region has " + std::to_string(evidence.observations) + " usable observations, fewer than " +
             std::to_string(options.min_observations);
  } else {
    return false;
  }
  SetUnknown(reason, 1.0, out);
  return true;
}

// Each material's nearest sample, closest first; the first `candidates` go
// into the answer, with the nearest as its material and distance.
std::vector<Candidate> Rank(std::map<std::string, Candidate> nearest, int candidates, Classification* out) {
  std::vector<Candidate> ranked;
  for (auto& [name, c] : nearest) ranked.push_back(c);
  std::sort(ranked.begin(), ranked.end(), [](const Candidate& a, const Candidate& b) {
    return a.distance() < b.distance() || (a.distance() == b.distance() && a.material() < b.material());
  });
  for (size_t i = 0; i < ranked.size() && i < static_cast<size_t>(candidates); ++i) *out->add_nearest() = ranked[i];
  if (!ranked.empty()) {
    out->set_material(ranked[0].material());
    out->set_distance(ranked[0].distance());
  }
  return ranked;
}

void Keep(const std::string& material, const std::string& family, double d, std::map<std::string, Candidate>* nearest) {
  if (!std::isfinite(d)) d = std::numeric_limits<double>::max();  // never nearest; keeps the order strict
  auto it = nearest->find(material);
  if (it == nearest->end() || d < it->second.distance()) {
    Candidate c;
    c.set_material(material);
    c.set_family(family);
    c.set_distance(d);
    (*nearest)[material] = c;
  }
}

// Known or ambiguous, once the unknown rules have passed: the confidence is
// the posterior share of the nearest material (of the two, when ambiguous)
// under a Gaussian kernel over the distances above `floor`, times
// `closeness` (how far inside the unknown limit the nearest is).
void Decide(const std::vector<Candidate>& ranked, double floor, double margin, double scale, double closeness,
            Classification* out) {
  const double s2 = 2 * scale * scale;
  auto excess = [&](const Candidate& c) { return std::max(0.0, c.distance() - floor); };
  const double e1 = excess(ranked[0]);
  double total = 0;
  std::vector<double> weight;
  for (const Candidate& c : ranked) {
    const double e = excess(c);
    weight.push_back(std::exp(-(e * e - e1 * e1) / s2));
    total += weight.back();
  }
  closeness = std::clamp(closeness, 0.0, 1.0);
  const double d1 = ranked[0].distance();
  if (ranked.size() >= 2 && ranked[1].distance() - d1 < margin) {
    out->set_status("ambiguous");
    out->set_reason("'" + ranked[0].material() + "' (" + Fixed(d1) + ") and '" + ranked[1].material() + "' (" +
                    Fixed(ranked[1].distance()) + ") are within the margin " + Fixed(margin));
    out->set_confidence(std::clamp((weight[0] + weight[1]) / total * closeness, 0.0, 1.0));
    return;
  }
  out->set_status("known");
  out->set_confidence(std::clamp(weight[0] / total * closeness, 0.0, 1.0));
}

std::string NoEntries(ReflectanceModel model) {
  return std::string("the training set has no ") + (model == BLEND ? "blend" : "radiometric") + "-model entries";
}

}  // namespace

Classification TrainingIndex::Classify(const Signature& query, ReflectanceModel model,
                                       const RegionEvidence& evidence,
                                       const ClassifyOptions& options) const {
  if (std::string e = options.Check(); !e.empty()) throw std::invalid_argument("classify options: " + e);
  model = Normalise(model);
  // A signature alone has no observations to predict: compared in BRDF space.
  const bool brdf_metric = options.metric != ClassifyOptions::Metric::kParameter;
  Classification out;
  out.set_metric(brdf_metric ? "brdf" : "parameter");
  if (TooSmall(evidence, options, &out)) return out;
  const Signature canonical = CanonicalSignature(query, model);  // validates

  const std::vector<double> table = brdf_metric ? ResponseTable(ToBrdf(canonical, model))
                                                : std::vector<double>();
  std::map<std::string, Candidate> nearest;
  for (const Entry& e : entries_) {
    if (e.model != model) continue;
    Keep(e.material, e.family,
         brdf_metric ? BrdfDistance(table, e.table) : ParameterDistance(canonical, e.signature), &nearest);
  }
  const std::vector<Candidate> ranked = Rank(std::move(nearest), options.candidates, &out);
  if (ranked.empty()) {
    SetUnknown(NoEntries(model), 1.0, &out);
    return out;
  }
  const double d1 = ranked[0].distance();
  if (d1 > options.unknown_distance) {
    SetUnknown("nearest material '" + ranked[0].material() + "' is at " + Fixed(d1) + ", beyond " +
                   Fixed(options.unknown_distance),
               1.0 - options.unknown_distance / d1, &out);
    return out;
  }
  Decide(ranked, 0.0, options.ambiguity_margin, options.confidence_scale, 1.0 - d1 / options.unknown_distance, &out);
  return out;
}

Classification TrainingIndex::ClassifyObservations(const RegionObservations& observations, const Signature* own_fit,
                                                   ReflectanceModel model, const RegionEvidence& evidence,
                                                   const ClassifyOptions& options) const {
  if (std::string e = options.Check(); !e.empty()) throw std::invalid_argument("classify options: " + e);
  model = Normalise(model);
  Classification out;
  out.set_metric("observations");
  const PreparedObservations obs = PrepareObservations(observations, options.match, any_correction_);
  out.set_coverage(obs.coverage.fraction);
  out.set_min_half_angle_deg(obs.coverage.min_half_angle_deg);
  if (TooSmall(evidence, options, &out)) return out;
  if (obs.size() == 0) {
    SetUnknown("the region has no usable observations (" + std::to_string(obs.saturated) + " saturated, " +
                   std::to_string(obs.grazing) + " grazing, " + std::to_string(obs.invalid) + " invalid)",
               1.0, &out);
    return out;
  }
  std::vector<float> errors;
  std::vector<uint8_t> inlier(obs.size(), 1);
  double own_error = 0;
  if (own_fit != nullptr) {
    ObservationErrors(ToBrdf(CanonicalSignature(*own_fit, model), model), obs, BinCorrection{},
                      options.match.error_floor, &errors);
    inlier = InlierMask(errors, options.match);
    own_error = MeanError(errors, inlier);
  }
  const size_t compared = static_cast<size_t>(std::count(inlier.begin(), inlier.end(), 1));
  out.set_own_fit_error(own_error);
  out.set_observations_compared(compared);
  out.set_observations_outliers(obs.size() - compared);

  std::map<std::string, Candidate> nearest;
  for (const Entry& e : entries_) {
    if (e.model != model) continue;
    ObservationErrors(e.brdf, obs, e.correction, options.match.error_floor, &errors);
    Keep(e.material, e.family, MeanError(errors, inlier), &nearest);
  }
  const std::vector<Candidate> ranked = Rank(std::move(nearest), options.candidates, &out);
  if (ranked.empty()) {
    SetUnknown(NoEntries(model), 1.0, &out);
    return out;
  }
  const double d1 = ranked[0].distance();
  const double excess = d1 - own_error;
  const double excess_limit = std::max(options.unknown_excess_ratio * own_error, options.unknown_excess_min);
  if (d1 > options.unknown_error) {
    SetUnknown("nearest material '" + ranked[0].material() + "' predicts the observations with error " + Fixed(d1) +
                   ", beyond " + Fixed(options.unknown_error),
               1.0 - options.unknown_error / d1, &out);
    return out;
  }
  if (own_fit != nullptr && excess > excess_limit) {
    SetUnknown("nearest material '" + ranked[0].material() + "' predicts the observations with error " + Fixed(d1) +
                   ", " + Fixed(excess) + " above the region's own fit (" + Fixed(own_error) + "), beyond " +
                   Fixed(excess_limit),
               1.0 - excess_limit / excess, &out);
    return out;
  }
  const double closeness = std::min(1.0 - d1 / options.unknown_error,
                                    own_fit != nullptr ? 1.0 - std::max(0.0, excess) / excess_limit : 1.0);
  Decide(ranked, own_error, options.ambiguity_error_margin, options.confidence_error_scale, closeness, &out);
  return out;
}

Classification ClassifyFitted(const TrainingIndex& index, const RegionObservations& observations,
                              const FitResult& fit, long long points, const ClassifyOptions& options) {
  if (std::string e = options.Check(); !e.empty()) throw std::invalid_argument("classify options: " + e);
  const ReflectanceModel model = Normalise(fit.report.model());
  const bool observations_metric = options.metric == ClassifyOptions::Metric::kObservations;
  RegionEvidence evidence;
  evidence.points = points;
  evidence.observations = static_cast<long long>(fit.report.observations_used());
  if (!fit.ok()) {
    Classification c;
    c.set_metric(observations_metric ? "observations"
                 : options.metric == ClassifyOptions::Metric::kBrdf ? "brdf"
                                                                    : "parameter");
    if (!TooSmall(evidence, options, &c)) {
      SetUnknown("the fit gave no signature (" + fit.report.status() + ": " + fit.report.message() + ")", 1.0, &c);
    }
    return c;
  }
  if (observations_metric) return index.ClassifyObservations(observations, &fit.signature, model, evidence, options);
  return index.Classify(fit.signature, model, evidence, options);
}

RegionAnswer ClassifyRegion(const TrainingIndex& index, const RegionObservations& observations,
                            const FitOptions& fit_options, const ClassifyOptions& options, long long points) {
  RegionAnswer answer;
  answer.fit = FitRegion(observations, fit_options);
  answer.classification = ClassifyFitted(index, observations, answer.fit, points, options);
  return answer;
}

}  // namespace matscan
