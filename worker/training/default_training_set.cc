#include "worker/training/default_training_set.h"

#include <stdexcept>

#include "proto/message_io.h"
#include "worker/reflectance/brdf.h"

namespace matscan {
namespace internal {
extern const char kDefaultTrainingSetText[];
}

const char* DefaultTrainingSetText() { return internal::kDefaultTrainingSetText; }

const TrainingSet& DefaultTrainingSet() {
  static const TrainingSet set = [] {
    TrainingSet s;
    FromText(internal::kDefaultTrainingSetText, &s, "default training set");
    for (Material& m : *s.mutable_materials()) {
      for (TrainingSample& sample : *m.mutable_samples()) {
        const ReflectanceModel model = sample.model() == BLEND ? BLEND : RADIOMETRIC;
        sample.set_model(model);
        *sample.mutable_signature() = CanonicalSignature(sample.signature(), model);
      }
    }
    return s;
  }();
  return set;
}

}  // namespace matscan
