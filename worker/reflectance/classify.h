#pragma once
// Nearest-neighbour classification of a region's signature over the training
// set (thesis ch. 9), with the two failure cases the thesis names (§9.2): a
// region too small to trust is *unknown*, a region whose nearest entry is too
// far is *unknown*, and two materials nearly equally close make it
// *ambiguous*. Every answer carries a confidence in [0, 1].
//
// Distances are measured in BRDF space (BrdfDistance over the fixed direction
// pairs: about the typical relative difference of the two reflectances), or,
// as an option, between canonical parameter vectors (ParameterDistance).

#include <string>
#include <vector>

#include "classification.pb.h"
#include "signature.pb.h"

namespace matscan {

struct ClassifyOptions {
  enum class Metric { kBrdf, kParameter };
  // How signatures are compared.
  Metric metric = Metric::kBrdf;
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

 private:
  struct Entry {
    std::string material, family;
    ReflectanceModel model;
    Signature signature;
    std::vector<double> table;
  };
  std::vector<Entry> entries_;
  size_t num_materials_ = 0;
};

}  // namespace matscan
