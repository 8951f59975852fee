#pragma once
// Nearest-neighbour classification of a region's signature over the training
// set (thesis ch. 9), with the two failure cases the thesis names (§9.2): a
// region too small to trust is *unknown*, a region whose nearest entry is too
// far is *unknown*, and two materials nearly equally close make it
// *ambiguous*. Every answer carries a confidence in [0, 1].
//
// A region is classified on its own observations (ClassifyObservations, the
// default; see observation_match.h): each training sample predicts what the
// region's capture saw, and the distance is the mean relative error of that
// prediction over the region's inliers. Two signatures alone are compared in
// BRDF space (BrdfDistance over the fixed direction pairs: about the typical
// relative difference of the two reflectances), or, as an option, between
// canonical parameter vectors (ParameterDistance).

#include <string>
#include <vector>

#include "classification.pb.h"
#include "observations.pb.h"
#include "signature.pb.h"
#include "worker/reflectance/brdf.h"
#include "worker/reflectance/fit.h"
#include "worker/reflectance/observation_match.h"

namespace matscan {

struct ClassifyOptions {
  enum class Metric { kObservations, kBrdf, kParameter };
  // How a region is compared with the training set: by predicting its
  // observations (ClassifyObservations), or by its fitted signature. A
  // signature alone (Classify) is compared in BRDF space under
  // kObservations, there being no observations.
  Metric metric = Metric::kObservations;

  // --- the observations metric (distances are mean relative errors r) ---
  // The nearest material's error above this: unknown, however poorly the
  // region's own fit does (a sanity bound; the rule below decides).
  double unknown_error = 0.25;
  // The nearest material predicts the observations worse than the region's
  // own fit by more than max(unknown_excess_ratio x the own fit's error,
  // unknown_excess_min): unknown - nothing in the set explains what was
  // seen as well as the region explains itself. Relative, because the own
  // fit's error is the noise floor of that region (thin parts and metals
  // have high floors). Measured on rendered captures: materials of the set
  // come within 11% of their own fit's error, strangers stay 55% or more
  // above it (white rubber against ceramic: 0.068 against 0.044).
  double unknown_excess_ratio = 0.3;
  double unknown_excess_min = 0.01;
  // Runner-up within this of the nearest: ambiguous.
  double ambiguity_error_margin = 0.005;
  // Width of the confidence kernel over the errors above the own fit's.
  double confidence_error_scale = 0.02;
  ObservationMatchOptions match;

  // --- the signature metrics (brdf, parameter) ---
  // Nearest material farther than this: unknown (not in the training set).
  // In BRDF space 0.35 is a typical reflectance difference of about 40%.
  double unknown_distance = 0.35;
  // Second-nearest material within this of the nearest: ambiguous.
  double ambiguity_margin = 0.02;
  // A region with fewer usable observations or points than these is unknown
  // (a count of -1 means "not known" and is not checked).
  int min_observations = 200;
  int min_points = 20;
  // Width of the Gaussian kernel that turns distances into the posterior
  // share of the nearest material, part of the confidence.
  double confidence_scale = 0.05;
  // Nearest materials listed in the answer.
  int candidates = 3;

  // Empty when valid, else one line naming the field and the constraint.
  std::string Check() const;
};

// What is known about the region besides its signature.
struct RegionEvidence {
  long long observations = -1;  // usable observations of the fit
  long long points = -1;        // surface points of the region
};

// The training set prepared for queries: canonical signatures and their
// response tables, computed once.
class TrainingIndex {
 public:
  // Throws std::invalid_argument naming the material whose signature is invalid.
  explicit TrainingIndex(const TrainingSet& set);

  size_t num_materials() const { return num_materials_; }
  size_t num_samples() const { return entries_.size(); }

  // Classifies `query` (fitted with `model`). Throws std::invalid_argument when
  // the options fail Check() or the query signature is invalid.
  Classification Classify(const Signature& query, ReflectanceModel model,
                          const RegionEvidence& evidence, const ClassifyOptions& options) const;

  // Classifies a region from its observations (in the `model` form) by the
  // observations metric, whatever options.metric says. `own_fit` is the
  // region's fitted signature: it decides which observations are outliers
  // (nullptr when the fit failed: then none are) and its error is the floor
  // the unknown_excess rules measure from. The answer also carries the
  // coverage of the hemisphere. Without an own fit there is no floor to
  // measure from: only the unknown_error bound applies. Throws
  // std::invalid_argument when the options fail Check() or `own_fit` is
  // invalid.
  Classification ClassifyObservations(const RegionObservations& observations, const Signature* own_fit,
                                      ReflectanceModel model, const RegionEvidence& evidence,
                                      const ClassifyOptions& options) const;

 private:
  struct Entry {
    std::string material, family;
    ReflectanceModel model;
    Signature signature;
    std::vector<double> table;
    BrdfParams brdf;
    BinCorrection correction;  // from the sample's own observations, when it was scanned
  };
  std::vector<Entry> entries_;
  bool any_correction_ = false;  // a sample with a summary: predictions need the bins
  size_t num_materials_ = 0;
};

// A fitted region's answer by options.metric: the observations metric
// (default; the region's observations predicted by each material, the fit
// deciding the outliers), or the fitted signature in BRDF or parameter
// space. A fit without a signature (it failed, or too few usable
// observations) gives unknown: the size rule's reason when it applies, else
// the fit's. `points` is the region's surface points when known (-1: not
// known). The one place a region's fit meets the classifier: the CLI, the
// object analysis and the benchmarks all come through here.
Classification ClassifyFitted(const TrainingIndex& index, const RegionObservations& observations,
                              const FitResult& fit, long long points, const ClassifyOptions& options);

// A region from its observations to its answer: fitted (the signature stays
// in the result: it describes the region), then ClassifyFitted.
struct RegionAnswer {
  FitResult fit;
  Classification classification;
};
RegionAnswer ClassifyRegion(const TrainingIndex& index, const RegionObservations& observations,
                            const FitOptions& fit_options, const ClassifyOptions& options, long long points = -1);

}  // namespace matscan
