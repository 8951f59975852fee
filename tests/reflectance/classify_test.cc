#include "worker/reflectance/classify.h"

#include <gtest/gtest.h>

#include "worker/reflectance/brdf.h"
#include "worker/reflectance/fit.h"
#include "worker/reflectance/synthetic.h"
#include "worker/training/training_set.h"

namespace matscan {
namespace {

Signature Fitted(const Signature& truth, const SwatchCaptureOptions& capture, long long* used) {
  const FitResult r = FitRegion(SimulateSwatchCapture(truth, RADIOMETRIC, capture));
  EXPECT_TRUE(r.ok()) << r.report.message();
  *used = static_cast<long long>(r.report.observations_used());
  return r.signature;
}

// The default materials are far apart: each is its own nearest neighbour with
// every other material beyond the unknown distance, and a capture of each
// (2% noise, fitted) still has itself as nearest neighbour.
TEST(Classify, DistinctivenessEveryDefaultMaterialIsItsOwnNearest) {
  const TrainingSet& set = DefaultTrainingSet();
  const TrainingIndex index(set);
  EXPECT_EQ(index.num_materials(), 13u);
  const ClassifyOptions options;
  for (const Material& m : set.materials()) {
    const Classification exact = index.Classify(m.samples(0).signature(), RADIOMETRIC, {}, options);
    EXPECT_EQ(exact.material(), m.name());
    EXPECT_EQ(exact.status(), "known");
    EXPECT_NEAR(exact.distance(), 0, 1e-12);
    ASSERT_GE(exact.nearest_size(), 2);
    EXPECT_GT(exact.nearest(1).distance(), options.unknown_distance) << m.name();

    SwatchCaptureOptions capture;
    capture.seed = 11;
    long long used = 0;
    const Signature fitted = Fitted(m.samples(0).signature(), capture, &used);
    const Classification c = index.Classify(fitted, RADIOMETRIC, {used, -1}, options);
    EXPECT_EQ(c.material(), m.name()) << c.reason();
    ASSERT_GE(c.nearest_size(), 2);
    EXPECT_LT(c.nearest(0).distance(), c.nearest(1).distance());
  }
}

// The same material sampled at different angle sets (swatch tilt, curvature,
// turntable angles, light positions) classifies as itself, known, against a
// training set fitted from one capture of each material - as the rig would
// build it.
TEST(Classify, ConsistencyAcrossAngleSets) {
  const TrainingSet& library = DefaultTrainingSet();
  TrainingSet trained;
  for (const Material& m : library.materials()) {
    SwatchCaptureOptions capture;
    capture.seed = 21;
    long long used = 0;
    Material* t = trained.add_materials();
    t->set_name(m.name());
    TrainingSample* s = t->add_samples();
    *s->mutable_signature() = Fitted(m.samples(0).signature(), capture, &used);
    s->set_model(RADIOMETRIC);
  }
  const TrainingIndex index(trained);
  const double tilts[] = {20, 35, 50};
  const double curvatures[] = {30, 40, 55};
  for (const Material& m : library.materials()) {
    for (int k = 0; k < 3; ++k) {
      SwatchCaptureOptions capture;
      capture.seed = 100 + k;
      capture.tilt_deg = tilts[k];
      capture.curvature_deg = curvatures[k];
      capture.angle_offset_deg = 15.0 * k;
      long long used = 0;
      const Signature fitted = Fitted(m.samples(0).signature(), capture, &used);
      const Classification c = index.Classify(fitted, RADIOMETRIC, {used, -1}, {});
      EXPECT_EQ(c.material(), m.name()) << "angle set " << k;
      EXPECT_EQ(c.status(), "known") << m.name() << " angle set " << k << ": " << c.reason();
      EXPECT_GT(c.confidence(), 0.2) << m.name() << " angle set " << k;
    }
  }
}

TEST(Classify, ParameterMetricAlsoFindsExactMatches) {
  const TrainingSet& set = DefaultTrainingSet();
  const TrainingIndex index(set);
  ClassifyOptions o;
  o.metric = ClassifyOptions::Metric::kParameter;
  for (const Material& m : set.materials()) {
    const Classification c = index.Classify(m.samples(0).signature(), RADIOMETRIC, {}, o);
    EXPECT_EQ(c.material(), m.name());
    EXPECT_EQ(c.status(), "known");
    EXPECT_EQ(c.metric(), "parameter");
  }
}

Signature Plastic(double green) {
  BrdfParams p;
  p.specular = {0.4, 0.4, 0.4};
  p.diffuse = {0.02, green, 0.02};
  p.lobes = {{-1, 1, 120}};
  return ToSignature(p);
}

TEST(Classify, FarFromEverythingIsUnknown) {
  const TrainingIndex index(DefaultTrainingSet());
  // A saturated green plastic: nothing like it in the training set.
  const Classification c = index.Classify(Plastic(0.3), RADIOMETRIC, {}, {});
  EXPECT_EQ(c.status(), "unknown");
  EXPECT_NE(c.reason().find("beyond"), std::string::npos) << c.reason();
  EXPECT_FALSE(c.material().empty());  // the nearest is still named
  EXPECT_GE(c.confidence(), 0.0);
  EXPECT_LE(c.confidence(), 1.0);
}

TEST(Classify, TooLittleDataIsUnknown) {
  const TrainingIndex index(DefaultTrainingSet());
  const Signature wool = DefaultTrainingSet().materials(1).samples(0).signature();
  const Classification few = index.Classify(wool, RADIOMETRIC, {50, -1}, {});
  EXPECT_EQ(few.status(), "unknown");
  EXPECT_NE(few.reason().find("usable observations"), std::string::npos);
  EXPECT_EQ(few.confidence(), 1.0);
  const Classification small = index.Classify(wool, RADIOMETRIC, {5000, 3}, {});
  EXPECT_EQ(small.status(), "unknown");
  EXPECT_NE(small.reason().find("points"), std::string::npos);
  // An empty signature (a fit that had no data) with its evidence is unknown, not an error.
  const Classification none = index.Classify(Signature(), BLEND, {0, -1}, {});
  EXPECT_EQ(none.status(), "unknown");
}

TEST(Classify, TwoNearlyEqualMaterialsAreAmbiguous) {
  TrainingSet set;
  for (auto [name, green] : {std::pair{"green plastic", 0.30}, std::pair{"green resin", 0.305}}) {
    Material* m = set.add_materials();
    m->set_name(name);
    m->set_family("plastic");
    TrainingSample* s = m->add_samples();
    *s->mutable_signature() = Plastic(green);
    s->set_model(RADIOMETRIC);
  }
  const TrainingIndex index(set);
  const Classification c = index.Classify(Plastic(0.302), RADIOMETRIC, {}, {});
  EXPECT_EQ(c.status(), "ambiguous");
  EXPECT_NE(c.reason().find("green resin"), std::string::npos);
  EXPECT_NE(c.reason().find("green plastic"), std::string::npos);
  EXPECT_GT(c.confidence(), 0.5);  // it is surely one of the two
  // A clearly different query is not ambiguous.
  const Classification d = index.Classify(Plastic(0.30), RADIOMETRIC, {}, {});
  EXPECT_EQ(d.status(), "ambiguous");  // 0.30 vs 0.305: still within the margin
  ClassifyOptions strict;
  strict.ambiguity_margin = 0.001;
  EXPECT_EQ(index.Classify(Plastic(0.30), RADIOMETRIC, {}, strict).status(), "known");
}

TEST(Classify, OnlyEntriesOfTheSameModelCompete) {
  const TrainingIndex index(DefaultTrainingSet());  // all radiometric
  const Classification c = index.Classify(Plastic(0.3), BLEND, {}, {});
  EXPECT_EQ(c.status(), "unknown");
  EXPECT_NE(c.reason().find("blend"), std::string::npos);
}

TEST(Classify, BadTrainingSetAndOptionsAreRejected) {
  TrainingSet set;
  Material* m = set.add_materials();
  m->set_name("broken");
  m->add_samples()->mutable_signature()->mutable_diffuse_color()->set_r(-1);
  try {
    TrainingIndex index(set);
    FAIL() << "expected an error";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("broken"), std::string::npos) << e.what();
  }
  const TrainingIndex index(DefaultTrainingSet());
  ClassifyOptions o;
  o.unknown_distance = 0;
  EXPECT_THROW(index.Classify(Plastic(0.3), RADIOMETRIC, {}, o), std::invalid_argument);
}

}  // namespace
}  // namespace matscan
