#include "worker/training/training_set.h"

#include <set>
#include <stdexcept>

#include "proto/message_io.h"
#include "worker/reflectance/brdf.h"

namespace matscan {
namespace internal {
extern const char kDefaultTrainingSetText[];
}

const char* DefaultTrainingSetText() { return internal::kDefaultTrainingSetText; }

TrainingSet CanonicalTrainingSet(const TrainingSet& in) {
  TrainingSet set = in;
  std::set<std::string> names;
  for (Material& m : *set.mutable_materials()) {
    if (m.name().empty()) throw std::invalid_argument("a material has no name");
    if (!names.insert(m.name()).second) {
      throw std::invalid_argument("material '" + m.name() + "' appears twice");
    }
    for (int i = 0; i < m.samples_size(); ++i) {
      TrainingSample& sample = *m.mutable_samples(i);
      const ReflectanceModel model = sample.model() == BLEND ? BLEND : RADIOMETRIC;
      sample.set_model(model);
      try {
        *sample.mutable_signature() = CanonicalSignature(sample.signature(), model);
      } catch (const std::invalid_argument& e) {
        throw std::invalid_argument("material '" + m.name() + "' sample " + std::to_string(i) +
                                    ": " + e.what());
      }
    }
  }
  return set;
}

const TrainingSet& DefaultTrainingSet() {
  static const TrainingSet set = [] {
    TrainingSet s;
    FromText(internal::kDefaultTrainingSetText, &s, "default training set");
    return CanonicalTrainingSet(s);
  }();
  return set;
}

}  // namespace matscan
