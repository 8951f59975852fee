#include "worker/reflectance/fit.h"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <vector>

#include "tests/reflectance/signatures.h"
#include "worker/reflectance/brdf.h"
#include "worker/reflectance/synthetic.h"

namespace matscan {
namespace {

using testing::MakeSignature;

bool AllFinite(const Signature& s) {
  bool ok = std::isfinite(s.specular_color().r()) && std::isfinite(s.specular_color().g()) &&
            std::isfinite(s.specular_color().b()) && std::isfinite(s.diffuse_color().r()) &&
            std::isfinite(s.diffuse_color().g()) && std::isfinite(s.diffuse_color().b()) &&
            std::isfinite(s.diffuse().cd()) && std::isfinite(s.diffuse().n());
  for (const Lobe& l : s.lobes()) ok = ok && std::isfinite(l.cxy()) && std::isfinite(l.cz()) && std::isfinite(l.n());
  return ok;
}

// Synthetic data has no sensor: nothing saturates.
FitOptions NoSensorOptions(ReflectanceModel model = RADIOMETRIC) {
  FitOptions o;
  o.model = model;
  o.saturation_threshold = 1e9;
  return o;
}

struct RecoveryCase {
  const char* name;
  Signature truth;
};

class Recovery : public ::testing::TestWithParam<RecoveryCase> {};

// Observations from known parameters with 1% noise fit back to a BRDF within
// 2% of the signal (RMS over the comparison directions).
TEST_P(Recovery, FitsBackWithinTwoPercentInBrdfSpace) {
  const Signature& truth = GetParam().truth;
  const RegionObservations obs = SimulateHemisphere(truth, RADIOMETRIC, 10000, 75, 0.01, 7);
  const FitResult r = FitRegion(obs, NoSensorOptions());
  ASSERT_TRUE(r.ok()) << r.report.message();
  EXPECT_TRUE(AllFinite(r.signature));
  const double rel = RelativeBrdfRmse(ResponseTable(ToBrdf(truth, RADIOMETRIC)),
                                      ResponseTable(ToBrdf(r.signature, RADIOMETRIC)));
  EXPECT_LT(rel, 0.02) << GetParam().name;
  // The residual is the noise, not a misfit.
  EXPECT_LT(r.report.relative_rmse(), 0.013);
  EXPECT_EQ(r.report.observations_used(), 10000u);
  // Not a local minimum: within 1% of the truth's own cost on the data it saw
  // (the fit's weak prior may cost it a little).
  EXPECT_LE(r.report.cost(), FitCost(obs, truth, NoSensorOptions()) * 1.01);
}

INSTANTIATE_TEST_SUITE_P(
    Materials, Recovery,
    ::testing::Values(
        RecoveryCase{"one_lobe_shiny",
                     MakeSignature({0.5, 0.5, 0.55}, {0.10, 0.06, 0.04}, {{-1, 1, 300}})},
        RecoveryCase{"one_lobe_matte",
                     MakeSignature({0.12, 0.10, 0.08}, {0.20, 0.15, 0.10}, {{-0.8, 0.9, 3}})},
        RecoveryCase{"three_lobe_shiny",
                     MakeSignature({0.8, 0.8, 0.8}, {0.05, 0.10, 0.20},
                                   {{-1, 1, 400}, {-0.9, 0.9, 40}, {0.7, 0.8, 3}})},
        RecoveryCase{"three_lobe_matte",
                     MakeSignature({0.15, 0.12, 0.10}, {0.15, 0.12, 0.09},
                                   {{-1, 0.9, 5}, {0.9, 0.6, 2}, {-0.6, 0.5, 1.5}}, /*cd=*/1, /*nd=*/0.2)}),
    [](const ::testing::TestParamInfo<RecoveryCase>& info) { return info.param.name; });

TEST(Fit, BlendFormRecovers) {
  const Signature truth = MakeSignature({0.9, 0.85, 0.8}, {0.2, 0.35, 0.5}, {{-1, 1, 60}}, /*cd=*/0.4, /*nd=*/0.0);
  const RegionObservations obs = SimulateHemisphere(truth, BLEND, 5000, 75, 0.01, 3);
  const FitResult r = FitRegion(obs, NoSensorOptions(BLEND));
  ASSERT_TRUE(r.ok()) << r.report.message();
  EXPECT_EQ(r.report.model(), BLEND);
  const double rel = RelativeBrdfRmse(ResponseTable(ToBrdf(truth, BLEND)),
                                      ResponseTable(ToBrdf(r.signature, BLEND)));
  EXPECT_LT(rel, 0.02);
}

TEST(Fit, ReportSaysHowItEnded) {
  const Signature truth = MakeSignature({0.3, 0.3, 0.3}, {0.2, 0.1, 0.1}, {{-1, 1, 30}});
  SwatchCaptureOptions capture;
  const RegionObservations obs = SimulateSwatchCapture(truth, RADIOMETRIC, capture);
  const FitResult r = FitRegion(obs);
  ASSERT_TRUE(r.ok());
  const FitReport& rep = r.report;
  EXPECT_EQ(rep.status(), "converged");
  EXPECT_TRUE(rep.converged());
  EXPECT_GT(rep.iterations(), 0u);
  EXPECT_GE(rep.starts(), 1u);
  EXPECT_GT(rep.rmse(), 0);
  EXPECT_FALSE(rep.message().empty());
  // Every observation is either used or excluded for exactly one reason.
  EXPECT_EQ(rep.observations_used() + rep.excluded_invalid() + rep.excluded_shadowed() +
                rep.excluded_grazing() + rep.excluded_saturated() + rep.excluded_dark(),
            rep.observations_total());
  // The swatch capture includes lights behind the surface: they are shadowed.
  EXPECT_GT(rep.excluded_shadowed(), 0u);
}

// Multi-start off is the cheap, single-start fit, in both model forms.
TEST(Fit, WithoutMultiStartOneStartRuns) {
  const Signature truth = MakeSignature({0.3, 0.3, 0.3}, {0.2, 0.1, 0.1}, {{-1, 1, 30}});
  const RegionObservations obs = SimulateSwatchCapture(truth, RADIOMETRIC, SwatchCaptureOptions{});
  FitOptions single;
  single.multi_start = false;
  for (ReflectanceModel model : {RADIOMETRIC, BLEND}) {
    single.model = model;
    FitOptions several = single;
    several.multi_start = true;
    const FitResult one = FitRegion(obs, single), many = FitRegion(obs, several);
    ASSERT_TRUE(one.ok()) << one.report.message();
    ASSERT_TRUE(many.ok()) << many.report.message();
    EXPECT_EQ(one.report.starts(), 1u) << ReflectanceModel_Name(model);
    EXPECT_LE(one.report.starts(), many.report.starts()) << ReflectanceModel_Name(model);
    // The blend form's multi-start runs several heuristic starts (the
    // radiometric one a single greedy dictionary start).
    if (model == BLEND) {
      EXPECT_GT(many.report.starts(), 1u);
    }
  }
}

TEST(Fit, ExcludesDarkSaturatedShadowedAndGrazingObservations) {
  RegionObservations obs;
  auto add = [&](V3 u, V3 v, double c, double e) { AddObservation(u, v, {c, c, c}, e, &obs); };
  const V3 up = Normalized({0.1, 0, 1});
  add(up, up, 0.001, 1);              // dark
  add(up, up, 0.99, 1);               // saturated
  add(Normalized({1, 0, 0.05}), up, 0.3, 1);  // light at grazing: shadowed
  add(up, Normalized({1, 0, 0.05}), 0.3, 1);  // view at grazing
  add(up, up, std::nan(""), 1);       // invalid
  add({0, 0, 0}, up, 0.3, 1);         // zero direction: invalid
  add(up, up, 0.3, -1);               // negative irradiance: invalid
  add(up, up, 0.3, std::numeric_limits<double>::infinity());  // invalid
  const FitResult r = FitRegion(obs);
  EXPECT_EQ(r.status, FitStatus::kInsufficientData);
  EXPECT_EQ(r.report.excluded_dark(), 1u);
  EXPECT_EQ(r.report.excluded_saturated(), 1u);
  EXPECT_EQ(r.report.excluded_shadowed(), 1u);
  EXPECT_EQ(r.report.excluded_grazing(), 1u);
  EXPECT_EQ(r.report.excluded_invalid(), 4u);
  EXPECT_EQ(r.report.observations_used(), 0u);
  EXPECT_NE(r.report.message().find("4 invalid"), std::string::npos) << r.report.message();
}

TEST(Fit, EmptyAndTinyInputsAreInsufficientData) {
  const FitResult empty = FitRegion(RegionObservations());
  EXPECT_EQ(empty.status, FitStatus::kInsufficientData);
  EXPECT_FALSE(empty.ok());
  EXPECT_EQ(empty.report.status(), "insufficient_data");

  const Signature truth = MakeSignature({0.3, 0.3, 0.3}, {0.2, 0.1, 0.1}, {{-1, 1, 30}});
  RegionObservations one = SimulateHemisphere(truth, RADIOMETRIC, 1, 60, 0.0, 1);
  const FitResult r1 = FitRegion(one);
  EXPECT_EQ(r1.status, FitStatus::kInsufficientData);
  EXPECT_NE(r1.report.message().find("need at least"), std::string::npos);
}

TEST(Fit, AllDarkIsInsufficientData) {
  const Signature black = MakeSignature({0, 0, 0}, {0.0001, 0.0001, 0.0001}, {});
  const RegionObservations obs = SimulateHemisphere(black, RADIOMETRIC, 500, 70, 0.0, 2);
  const FitResult r = FitRegion(obs);
  EXPECT_EQ(r.status, FitStatus::kInsufficientData);
  EXPECT_EQ(r.report.excluded_dark(), 500u);
}

TEST(Fit, NonFiniteValuesNeverReachTheSignature) {
  const Signature truth = MakeSignature({0.3, 0.3, 0.3}, {0.2, 0.1, 0.1}, {{-1, 1, 30}});
  RegionObservations obs = SimulateHemisphere(truth, RADIOMETRIC, 2000, 70, 0.01, 4);
  // Poison a tenth of them in every field in turn.
  for (int i = 0; i < obs.observations_size(); i += 10) {
    Observation* o = obs.mutable_observations(i);
    switch ((i / 10) % 5) {
      case 0: o->mutable_color()->set_g(std::nan("")); break;
      case 1: o->mutable_light()->set_x(std::numeric_limits<double>::infinity()); break;
      case 2: o->mutable_view()->Clear(); break;
      case 3: o->set_irradiance(std::nan("")); break;
      case 4: o->mutable_light()->Clear(); break;
    }
  }
  const FitResult r = FitRegion(obs, NoSensorOptions());
  ASSERT_TRUE(r.ok()) << r.report.message();
  EXPECT_EQ(r.report.excluded_invalid(), 200u);
  EXPECT_TRUE(AllFinite(r.signature));
  EXPECT_LT(RelativeBrdfRmse(ResponseTable(ToBrdf(truth, RADIOMETRIC)),
                             ResponseTable(ToBrdf(r.signature, RADIOMETRIC))),
            0.03);
}

TEST(Fit, MaterialWithNoSpecularPart) {
  const Signature lambert = MakeSignature({0, 0, 0}, {0.2, 0.15, 0.1}, {});
  const RegionObservations obs = SimulateHemisphere(lambert, RADIOMETRIC, 3000, 75, 0.01, 5);
  const FitResult r = FitRegion(obs, NoSensorOptions());
  ASSERT_TRUE(r.ok()) << r.report.message();
  EXPECT_TRUE(AllFinite(r.signature));
  EXPECT_NEAR(r.signature.diffuse_color().r(), 0.2, 0.004);
  EXPECT_NEAR(r.signature.diffuse().n(), 0.0, 0.02);
  EXPECT_LT(RelativeBrdfRmse(ResponseTable(ToBrdf(lambert, RADIOMETRIC)),
                             ResponseTable(ToBrdf(r.signature, RADIOMETRIC))),
            0.02);
}

TEST(Fit, OptionsAreChecked) {
  FitOptions o;
  EXPECT_EQ(o.Check(), "");
  o.num_lobes = 4;
  EXPECT_NE(o.Check().find("num_lobes"), std::string::npos);
  EXPECT_THROW(FitRegion(RegionObservations(), o), std::invalid_argument);
  o = FitOptions();
  o.saturation_threshold = o.dark_threshold;
  EXPECT_NE(o.Check().find("saturation_threshold"), std::string::npos);
}

TEST(Fit, FewerLobesWork) {
  const Signature truth = MakeSignature({0.4, 0.4, 0.4}, {0.1, 0.1, 0.2}, {{-1, 1, 80}});
  const RegionObservations obs = SimulateHemisphere(truth, RADIOMETRIC, 3000, 75, 0.01, 9);
  FitOptions o = NoSensorOptions();
  o.num_lobes = 1;
  const FitResult r = FitRegion(obs, o);
  ASSERT_TRUE(r.ok());
  EXPECT_LT(RelativeBrdfRmse(ResponseTable(ToBrdf(truth, RADIOMETRIC)),
                             ResponseTable(ToBrdf(r.signature, RADIOMETRIC))),
            0.02);
}

TEST(Fit, LobeSupportRule) {
  EXPECT_EQ(MinLobeSupport(100), 8u);
  EXPECT_EQ(MinLobeSupport(10000), 20u);
  // Observations along the mirror direction at angles theta: a = -sin^2,
  // b = cos^2. A mirror lobe peaks at grazing; a needle (n = 5000) reaches a
  // tenth of its peak only on the few most grazing ones.
  std::vector<double> a, b;
  for (int k = 0; k < 1000; ++k) {
    const double theta = 1.4 * k / 999.0;
    a.push_back(-std::sin(theta) * std::sin(theta));
    b.push_back(std::cos(theta) * std::cos(theta));
  }
  const size_t broad = LobeSupport(a.data(), b.data(), a.size(), -1, 0.7, 3);
  const size_t needle = LobeSupport(a.data(), b.data(), a.size(), -1, 0.5, 5000);
  EXPECT_GT(broad, 500u);
  EXPECT_GT(needle, 0u);
  EXPECT_LT(needle, MinLobeSupport(a.size()));
  EXPECT_EQ(LobeSupport(a.data(), b.data(), a.size(), 0, 0, 10), 0u);  // a dead lobe
}

}  // namespace
}  // namespace matscan
