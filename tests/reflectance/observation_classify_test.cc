// Classification on the region's own observations (the observations metric):
// each training material predicts what the capture saw.

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>

#include "worker/reflectance/brdf.h"
#include "worker/reflectance/classify.h"
#include "worker/reflectance/fit.h"
#include "worker/reflectance/observation_match.h"
#include "worker/reflectance/synthetic.h"
#include "worker/training/training_set.h"

namespace matscan {
namespace {

const Signature& DefaultSignature(const std::string& name) {
  for (const Material& m : DefaultTrainingSet().materials()) {
    if (m.name() == name) return m.samples(0).signature();
  }
  throw std::runtime_error("no default material " + name);
}

RegionObservations Swatch(const std::string& name, uint64_t seed) {
  SwatchCaptureOptions capture;
  capture.seed = seed;
  capture.tilt_deg = 40;
  capture.angle_offset_deg = 11;
  return SimulateSwatchCapture(DefaultSignature(name), RADIOMETRIC, capture);
}

double HalfAngleDeg(const Observation& o) {
  const V3 h = Normalized(V3{o.light().x() + o.view().x(), o.light().y() + o.view().y(),
                             o.light().z() + o.view().z()});
  return std::acos(std::clamp(h.z, -1.0, 1.0)) * 180 / M_PI;
}

Classification Answer(const RegionObservations& obs, const TrainingIndex& index,
                      const ClassifyOptions& options = {}) {
  return ClassifyRegion(index, obs, FitOptions{}, options).classification;
}

// Every default material, captured at other angles than any fit saw, is
// itself, known, with a clear runner-up.
TEST(ObservationClassify, EveryDefaultMaterialIsItself) {
  const TrainingIndex index(DefaultTrainingSet());
  for (const Material& m : DefaultTrainingSet().materials()) {
    const Classification c = Answer(Swatch(m.name(), 31), index);
    EXPECT_EQ(c.metric(), "observations");
    EXPECT_EQ(c.status(), "known") << m.name() << ": " << c.reason();
    EXPECT_EQ(c.material(), m.name()) << c.reason();
    ASSERT_GE(c.nearest_size(), 2);
    EXPECT_GT(c.nearest(1).distance() - c.nearest(0).distance(), 0.01) << m.name();
    EXPECT_GT(c.confidence(), 0.3) << m.name();
  }
}

// Wood's clear coat (n = 45) is a sharp lobe: with every observation within
// 20 degrees of the mirror direction taken away, no observation shows it and
// the region's own fit cannot recover it - yet what was seen is predicted
// by wood best.
TEST(ObservationClassify, AMaterialWhoseSharpLobeIsNeverObservedIsStillItself) {
  const TrainingIndex index(DefaultTrainingSet());
  for (const std::string name : {"wood", "ceramic", "vinyl"}) {
    RegionObservations all = Swatch(name, 41), away;
    for (const Observation& o : all.observations()) {
      if (HalfAngleDeg(o) > 20) *away.add_observations() = o;
    }
    ASSERT_GT(away.observations_size(), 1000);
    const Classification c = Answer(away, index);
    EXPECT_EQ(c.status(), "known") << name << ": " << c.reason();
    EXPECT_EQ(c.material(), name) << c.reason();
    EXPECT_GE(c.min_half_angle_deg(), 20);
  }
}

// Cast shadows (a fifth of the observations nearly black where the model says
// lit) and saturated highlights do not change the answer, and barely its
// distance: the own fit's outliers and the saturation rule keep them out.
TEST(ObservationClassify, ShadowedAndSaturatedObservationsDoNotChangeTheAnswer) {
  const TrainingIndex index(DefaultTrainingSet());
  for (const std::string name : {"leather", "wood", "cotton"}) {
    const RegionObservations clean = Swatch(name, 51);
    RegionObservations spoiled = clean;
    for (int i = 0; i < spoiled.observations_size(); ++i) {
      Observation* o = spoiled.mutable_observations(i);
      if (i % 5 == 0) {  // in the shadow of another part
        o->mutable_color()->set_r(0.05 * o->color().r());
        o->mutable_color()->set_g(0.05 * o->color().g());
        o->mutable_color()->set_b(0.05 * o->color().b());
      } else if (i % 17 == 0) {  // clipped at white
        o->mutable_color()->set_r(1.0);
        o->mutable_color()->set_g(1.0);
        o->mutable_color()->set_b(1.0);
      }
    }
    const Classification a = Answer(clean, index), b = Answer(spoiled, index);
    EXPECT_EQ(a.material(), name);
    EXPECT_EQ(b.material(), name) << b.reason();
    EXPECT_EQ(b.status(), "known") << b.reason();
    EXPECT_NEAR(b.distance(), a.distance(), 0.01) << name;
    EXPECT_GT(b.observations_outliers(), b.observations_compared() / 10) << "the shadows are outliers";
  }
}

// The loss itself: r is bounded, so one observation that no material could
// explain weighs at most 1 / (number compared); and the mean (unlike a
// median) lets the few observations near the mirror direction, which tell a
// glossy material from a matte one of the same colour, count.
TEST(ObservationClassify, TheLossIsBoundedAndTheHighlightsCount) {
  const BrdfParams wood = ToBrdf(DefaultSignature("wood"), RADIOMETRIC);
  Signature matte_sig = DefaultSignature("wood");
  matte_sig.mutable_specular_color()->set_r(0);
  matte_sig.mutable_specular_color()->set_g(0);
  matte_sig.mutable_specular_color()->set_b(0);
  const BrdfParams matte = ToBrdf(CanonicalSignature(matte_sig, RADIOMETRIC), RADIOMETRIC);
  const PreparedObservations prepared = PrepareObservations(Swatch("wood", 61), {});
  std::vector<float> e_wood, e_matte;
  ObservationErrors(wood, prepared, {}, 0.01, &e_wood);
  ObservationErrors(matte, prepared, {}, 0.01, &e_matte);
  for (const auto* errors : {&e_matte, &e_wood}) {
    for (float e : *errors) {
      EXPECT_GE(e, 0);
      EXPECT_LE(e, 1);
    }
  }
  const std::vector<uint8_t> all(prepared.size(), 1);
  auto median = [](std::vector<float> e) {
    std::nth_element(e.begin(), e.begin() + e.size() / 2, e.end());
    return e[e.size() / 2];
  };
  // By the median the two are nearly the same; by the mean the gloss shows.
  EXPECT_LT(std::abs(median(e_matte) - median(e_wood)), 0.01);
  EXPECT_GT(MeanError(e_matte, all), MeanError(e_wood, all) + 0.01);
}

// A region that is two materials is not taken for a third with confidence.
TEST(ObservationClassify, ARegionOfTwoMaterialsIsNotAThirdWithHighConfidence) {
  const TrainingIndex index(DefaultTrainingSet());
  const std::pair<const char*, const char*> pairs[] = {
      {"leather", "ceramic"}, {"wool", "metal"}, {"polyester", "wood"}, {"velvet", "glass"}};
  for (const auto& [x, y] : pairs) {
    RegionObservations mixed = Swatch(x, 71);
    const RegionObservations other = Swatch(y, 72);
    for (int i = 0; i < other.observations_size(); ++i) *mixed.add_observations() = other.observations(i);
    const Classification c = Answer(mixed, index);
    const bool third = c.material() != x && c.material() != y;
    EXPECT_FALSE(c.status() == "known" && third && c.confidence() > 0.3)
        << x << " + " << y << " answered " << c.material() << " (" << c.status() << ", confidence "
        << c.confidence() << ")";
  }
}

// A material outside the set is unknown.
TEST(ObservationClassify, StrangersAreUnknown) {
  const TrainingIndex index(DefaultTrainingSet());
  // A red lacquer (bright sharp coat over a saturated red), a black rubber
  // (dark, broad faint sheen), a brushed gold.
  Signature lacquer = DefaultSignature("ceramic");
  lacquer.mutable_diffuse_color()->set_r(0.45);
  lacquer.mutable_diffuse_color()->set_g(0.03);
  lacquer.mutable_diffuse_color()->set_b(0.04);
  Signature rubber = DefaultSignature("cotton");
  rubber.mutable_diffuse_color()->set_r(0.02);
  rubber.mutable_diffuse_color()->set_g(0.02);
  rubber.mutable_diffuse_color()->set_b(0.022);
  rubber.mutable_specular_color()->set_r(0.03);
  rubber.mutable_specular_color()->set_g(0.03);
  rubber.mutable_specular_color()->set_b(0.03);
  Signature gold = DefaultSignature("metal");
  gold.mutable_specular_color()->set_r(gold.specular_color().r() * 1.0);
  gold.mutable_specular_color()->set_g(gold.specular_color().g() * 0.7);
  gold.mutable_specular_color()->set_b(gold.specular_color().b() * 0.25);
  for (const auto& [name, sig] : {std::pair{"lacquer", lacquer}, {"rubber", rubber}, {"gold", gold}}) {
    SwatchCaptureOptions capture;
    capture.seed = 81;
    const Classification c = Answer(SimulateSwatchCapture(sig, RADIOMETRIC, capture), index);
    EXPECT_EQ(c.status(), "unknown") << name << " answered " << c.material() << " at " << c.distance();
  }
}

// Training samples from scans: a summary of what the swatch saw corrects its
// signature where it was seen. A swatch whose fit missed its sharp lobe
// predicts its own observations better with the correction.
TEST(ObservationClassify, ScannedSwatchSummaryCorrectsTheSignatureWhereItWasSeen) {
  const RegionObservations swatch = Swatch("wood", 91);
  // A signature deliberately blind to the clear coat: wood without it.
  Signature blind = DefaultSignature("wood");
  blind.mutable_lobes(0)->set_cxy(0);
  blind.mutable_lobes(0)->set_cz(0);
  blind.mutable_lobes(0)->set_n(1);
  const Signature canonical = CanonicalSignature(blind, RADIOMETRIC);
  const ObservationSummary summary = SummariseObservations(swatch, canonical, RADIOMETRIC, {});
  EXPECT_EQ(summary.layout(), 1u);
  EXPECT_GT(summary.bins_size(), 20);
  EXPECT_LT(summary.ByteSizeLong(), 20000u) << "a compact summary";
  const BinCorrection correction = CorrectionOf(summary);
  ASSERT_EQ(correction.factor.size(), static_cast<size_t>(kObservationBins));

  const RegionObservations other = Swatch("wood", 92);
  const PreparedObservations prepared = PrepareObservations(other, {});
  // Near the highlight, where the blind signature is wrong.
  std::vector<uint8_t> near(prepared.size(), 0);
  size_t n_near = 0;
  for (size_t i = 0; i < prepared.size(); ++i) n_near += near[i] = prepared.bin[i] < 4 * 36;
  ASSERT_GT(n_near, 20u);
  std::vector<float> plain, corrected;
  ObservationErrors(ToBrdf(canonical, RADIOMETRIC), prepared, {}, 0.01, &plain);
  ObservationErrors(ToBrdf(canonical, RADIOMETRIC), prepared, correction, 0.01, &corrected);
  EXPECT_LT(MeanError(corrected, near), 0.85 * MeanError(plain, near));

  // In a training set: the blind signature is nearer to what another wood
  // capture saw with its summary than without, and is wood.
  TrainingSet blind_set = DefaultTrainingSet(), scanned_set;
  for (int i = 0; i < blind_set.materials_size(); ++i) {
    if (blind_set.materials(i).name() == "wood") *blind_set.mutable_materials(i)->mutable_samples(0)->mutable_signature() = canonical;
  }
  scanned_set = blind_set;
  for (int i = 0; i < scanned_set.materials_size(); ++i) {
    if (scanned_set.materials(i).name() == "wood") *scanned_set.mutable_materials(i)->mutable_samples(0)->mutable_observed() = summary;
  }
  auto wood_distance = [](const Classification& c) {
    for (const Candidate& n : c.nearest()) {
      if (n.material() == "wood") return n.distance();
    }
    return 1.0;
  };
  const Classification without = Answer(other, TrainingIndex(blind_set));
  const Classification with = Answer(other, TrainingIndex(scanned_set));
  EXPECT_EQ(with.material(), "wood") << with.reason();
  EXPECT_LT(wood_distance(with), wood_distance(without) - 0.001);

  ObservationSummary bad = summary;
  bad.set_layout(7);
  EXPECT_THROW(CorrectionOf(bad), std::invalid_argument);
  bad = summary;
  bad.mutable_bins(0)->set_bin(kObservationBins);
  EXPECT_THROW(CorrectionOf(bad), std::invalid_argument);
}

TEST(ObservationClassify, CoverageSaysHowMuchOfTheHemisphereWasSeen) {
  const RegionObservations dense = SimulateHemisphere(DefaultSignature("cotton"), RADIOMETRIC, 20000, 80, 0.01, 3);
  const Coverage full = CoverageOf(dense, {});
  EXPECT_GT(full.fraction, 0.8);  // up to 80 degrees: the last ring (beyond 83) is unseen
  EXPECT_LT(full.min_half_angle_deg, 3);
  RegionObservations one;
  for (int i = 0; i < 50; ++i) *one.add_observations() = dense.observations(0);
  const Coverage single = CoverageOf(one, {});
  EXPECT_EQ(single.observed_cells, 1);
  const Classification c = Answer(Swatch("cotton", 5), TrainingIndex(DefaultTrainingSet()));
  EXPECT_GT(c.coverage(), 0.05);
  EXPECT_LT(c.coverage(), 0.9) << "a turntable capture sees part of the hemisphere";
  const CoveragePicture pic = DrawCoverage(dense, {}, 64);
  EXPECT_EQ(pic.rgb.size(), 64u * 64u * 3u);
}

TEST(ObservationClassify, SmallRegionsAreUnknownAndOptionsAreChecked) {
  const TrainingIndex index(DefaultTrainingSet());
  const RegionObservations obs = Swatch("wool", 7);
  const Classification c = ClassifyRegion(index, obs, FitOptions{}, ClassifyOptions{}, 5).classification;
  EXPECT_EQ(c.status(), "unknown");
  EXPECT_NE(c.reason().find("5 points"), std::string::npos) << c.reason();
  ClassifyOptions bad;
  bad.unknown_error = 0;
  EXPECT_NE(bad.Check().find("unknown_error"), std::string::npos);
  bad = {};
  bad.match.outlier_factor = 0.5;
  EXPECT_NE(bad.Check().find("match.outlier_factor"), std::string::npos);
  EXPECT_THROW(index.ClassifyObservations(obs, nullptr, RADIOMETRIC, {}, bad), std::invalid_argument);
}

}  // namespace
}  // namespace matscan
