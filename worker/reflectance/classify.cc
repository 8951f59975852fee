#include "worker/reflectance/classify.h"

#include <algorithm>
#include <cmath>
#include <iomanip>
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
    for (const TrainingSample& sample : m.samples()) {
      Entry e;
      e.material = m.name();
      e.family = m.family();
      e.model = sample.model();
      e.signature = sample.signature();
      e.table = ResponseTable(ToBrdf(e.signature, e.model));
      entries_.push_back(std::move(e));
    }
    if (m.samples_size() > 0) ++num_materials_;
  }
}

Classification TrainingIndex::Classify(const Signature& query, ReflectanceModel model,
                                       const RegionEvidence& evidence,
                                       const ClassifyOptions& options) const {
  if (std::string e = options.Check(); !e.empty()) throw std::invalid_argument("classify options: " + e);
  model = Normalise(model);
  const bool brdf_metric = options.metric == ClassifyOptions::Metric::kBrdf;
  Classification out;
  out.set_metric(brdf_metric ? "brdf" : "parameter");
  auto unknown = [&](const std::string& reason, double confidence) {
    out.set_status("unknown");
    out.set_reason(reason);
    out.set_confidence(std::clamp(confidence, 0.0, 1.0));
    return out;
  };
  // Too little data: decided by rule before any comparison, so the answer
  // "unknown" is certain.
  if (evidence.points >= 0 && evidence.points < options.min_points) {
    return unknown("region has " + std::to_string(evidence.points) + " points, fewer than " +
                       std::to_string(options.min_points),
                   1.0);
  }
  if (evidence.observations >= 0 && evidence.observations < options.min_observations) {
    return unknown("region has " + std::to_string(evidence.observations) +
                       " usable observations, fewer than " + std::to_string(options.min_observations),
                   1.0);
  }
  const Signature canonical = CanonicalSignature(query, model);  // validates

  // Nearest sample of each material.
  const std::vector<double> table = brdf_metric ? ResponseTable(ToBrdf(canonical, model))
                                                : std::vector<double>();
  std::map<std::string, Candidate> nearest;
  for (const Entry& e : entries_) {
    if (e.model != model) continue;
    const double d = brdf_metric ? BrdfDistance(table, e.table) : ParameterDistance(canonical, e.signature);
    auto it = nearest.find(e.material);
    if (it == nearest.end() || d < it->second.distance()) {
      Candidate c;
      c.set_material(e.material);
      c.set_family(e.family);
      c.set_distance(d);
      nearest[e.material] = c;
    }
  }
  std::vector<Candidate> ranked;
  for (auto& [name, c] : nearest) ranked.push_back(c);
  std::sort(ranked.begin(), ranked.end(), [](const Candidate& a, const Candidate& b) {
    return a.distance() < b.distance() || (a.distance() == b.distance() && a.material() < b.material());
  });
  for (size_t i = 0; i < ranked.size() && i < static_cast<size_t>(options.candidates); ++i) {
    *out.add_nearest() = ranked[i];
  }

  if (!ranked.empty()) {
    out.set_material(ranked[0].material());
    out.set_distance(ranked[0].distance());
  }
  if (ranked.empty()) {
    return unknown(std::string("the training set has no ") +
                       (model == BLEND ? "blend" : "radiometric") + "-model entries",
                   1.0);
  }

  const double d1 = ranked[0].distance();
  if (d1 > options.unknown_distance) {
    return unknown("nearest material '" + ranked[0].material() + "' is at " + Fixed(d1) +
                       ", beyond " + Fixed(options.unknown_distance),
                   1.0 - options.unknown_distance / d1);
  }
  // Posterior share under a Gaussian kernel over the materials' distances.
  const double s2 = 2 * options.confidence_scale * options.confidence_scale;
  double total = 0;
  std::vector<double> weight;
  for (const Candidate& c : ranked) {
    weight.push_back(std::exp(-(c.distance() * c.distance() - d1 * d1) / s2));
    total += weight.back();
  }
  const double closeness = std::clamp(1.0 - d1 / options.unknown_distance, 0.0, 1.0);
  if (ranked.size() >= 2 && ranked[1].distance() - d1 < options.ambiguity_margin) {
    out.set_status("ambiguous");
    out.set_reason("'" + ranked[0].material() + "' (" + Fixed(d1) + ") and '" +
                   ranked[1].material() + "' (" + Fixed(ranked[1].distance()) +
                   ") are within the margin " + Fixed(options.ambiguity_margin));
    out.set_confidence(std::clamp((weight[0] + weight[1]) / total * closeness, 0.0, 1.0));
    return out;
  }
  out.set_status("known");
  out.set_confidence(std::clamp(weight[0] / total * closeness, 0.0, 1.0));
  return out;
}

}  // namespace matscan
