#pragma once
// Training sets: validation and canonical form, and the default training set -
// the thesis's thirteen materials (§3.1.1), six fabrics and seven tiles, with
// their signatures and where each value comes from. The default data lives in
// worker/data/default_training_set.txtpb and is embedded at build time.

#include "signature.pb.h"

namespace matscan {

// Every sample's signature validated and put in canonical form, every model
// made explicit (unspecified reads as radiometric). Throws
// std::invalid_argument naming the material and sample that is invalid, or a
// material without a name, or a name used twice.
TrainingSet CanonicalTrainingSet(const TrainingSet& set);

// Parsed once, canonical. Throws std::runtime_error if the embedded file does
// not parse (a build defect, caught by the tests).
const TrainingSet& DefaultTrainingSet();

// The embedded file as text (what `matscan train export --default` writes).
const char* DefaultTrainingSetText();

}  // namespace matscan
