#pragma once
// The default training set: the thesis's thirteen materials (§3.1.1), six
// fabrics and seven tiles, with their signatures and where each value comes
// from. The data lives in worker/data/default_training_set.txtpb and is
// embedded at build time.

#include "signature.pb.h"

namespace matscan {

// Parsed once; every signature in canonical form. Throws std::runtime_error
// if the embedded file does not parse (a build defect, caught by the tests).
const TrainingSet& DefaultTrainingSet();

// The embedded file as text (what `matscan train export --default` writes).
const char* DefaultTrainingSetText();

}  // namespace matscan
