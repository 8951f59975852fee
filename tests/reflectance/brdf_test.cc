#include "tests/reflectance/signatures.h"
#include "worker/reflectance/brdf.h"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <stdexcept>

#include "worker/training/training_set.h"

namespace matscan {
namespace {

using testing::MakeSignature;

void ExpectSameSignature(const Signature& a, const Signature& b, double tol = 1e-9) {
  EXPECT_NEAR(a.specular_color().r(), b.specular_color().r(), tol);
  EXPECT_NEAR(a.specular_color().g(), b.specular_color().g(), tol);
  EXPECT_NEAR(a.specular_color().b(), b.specular_color().b(), tol);
  EXPECT_NEAR(a.diffuse_color().r(), b.diffuse_color().r(), tol);
  EXPECT_NEAR(a.diffuse_color().g(), b.diffuse_color().g(), tol);
  EXPECT_NEAR(a.diffuse_color().b(), b.diffuse_color().b(), tol);
  ASSERT_EQ(a.lobes_size(), b.lobes_size());
  for (int i = 0; i < a.lobes_size(); ++i) {
    EXPECT_NEAR(a.lobes(i).cxy(), b.lobes(i).cxy(), tol) << "lobe " << i;
    EXPECT_NEAR(a.lobes(i).cz(), b.lobes(i).cz(), tol) << "lobe " << i;
    EXPECT_NEAR(a.lobes(i).n(), b.lobes(i).n(), tol * std::max(1.0, a.lobes(i).n())) << "lobe " << i;
  }
  EXPECT_NEAR(a.diffuse().cd(), b.diffuse().cd(), tol);
  EXPECT_NEAR(a.diffuse().n(), b.diffuse().n(), tol);
}

TEST(LocalFrame, IsOrthonormalAndMapsTheNormalToZ) {
  LocalFrame f;
  ASSERT_TRUE(MakeLocalFrame({0, 0, 2}, {1, 0, 0}, &f));
  const V3 n = ToLocal(f, {0, 0, 1});
  EXPECT_NEAR(n.x, 0, 1e-12);
  EXPECT_NEAR(n.y, 0, 1e-12);
  EXPECT_NEAR(n.z, 1, 1e-12);
  // b = n x e, t = b x n (eq. 6.7): for n = z, e = x: b = y, t = x.
  EXPECT_NEAR(f.b.y, 1, 1e-12);
  EXPECT_NEAR(f.t.x, 1, 1e-12);
  ASSERT_TRUE(MakeLocalFrame({1, 2, 3}, {0.3, -1, 0.2}, &f));
  EXPECT_NEAR(Dot(f.b, f.t), 0, 1e-12);
  EXPECT_NEAR(Dot(f.b, f.n), 0, 1e-12);
  EXPECT_NEAR(Dot(f.t, f.n), 0, 1e-12);
  EXPECT_NEAR(Norm(f.b), 1, 1e-12);
  EXPECT_NEAR(Norm(f.t), 1, 1e-12);
  // A direction keeps its length and its angle to the normal.
  const V3 w = Normalized({0.2, 0.5, 0.9});
  const V3 l = ToLocal(f, w);
  EXPECT_NEAR(Norm(l), 1, 1e-12);
  EXPECT_NEAR(l.z, Dot(w, f.n), 1e-12);
}

TEST(LocalFrame, RejectsDegenerateInput) {
  LocalFrame f;
  EXPECT_FALSE(MakeLocalFrame({0, 0, 0}, {1, 0, 0}, &f));
  EXPECT_FALSE(MakeLocalFrame({0, 0, 1}, {0, 0, 5}, &f));  // edge along the normal
  EXPECT_FALSE(MakeLocalFrame({0, 0, 1}, {0, 0, 0}, &f));
  EXPECT_FALSE(MakeLocalFrame({std::nan(""), 0, 1}, {1, 0, 0}, &f));
}

TEST(Model, RadiometricFormMatchesTheFormula) {
  const Signature s = MakeSignature({0.5, 0.4, 0.3}, {0.2, 0.1, 0.05}, {{-1, 0.9, 20}}, 1.5, 0.3);
  const BrdfParams p = ToBrdf(s, RADIOMETRIC);
  const V3 u = Normalized({0.3, 0.1, 0.8}), v = Normalized({-0.25, -0.05, 0.9});
  const double a = u.x * v.x + u.y * v.y, b = u.z * v.z;
  const double fs = std::pow(-1 * a + 0.9 * b, 20), fd = 1.5 * std::pow(b, 0.3);
  const Color c = PredictColor(p, u, v, 2.0);
  EXPECT_NEAR(c[0], 2.0 * u.z * (fs * 0.5 + fd * 0.2), 1e-12);
  EXPECT_NEAR(c[2], 2.0 * u.z * (fs * 0.3 + fd * 0.05), 1e-12);
  // Below the horizon nothing is lit or seen.
  EXPECT_EQ(PredictColor(p, {0.1, 0, -0.2}, v, 2.0)[0], 0);
  EXPECT_EQ(PredictColor(p, u, {0.1, 0, -0.2}, 2.0)[0], 0);
}

TEST(Model, BlendFormIsTheThesisEquation) {
  const Signature s = MakeSignature({0.9, 0.9, 0.9}, {0.2, 0.4, 0.6}, {{-1, 1, 10}}, 0.7, 0.2);
  const BrdfParams p = ToBrdf(s, BLEND);
  const V3 u = Normalized({0.3, 0.1, 0.8}), v = Normalized({-0.3, -0.1, 0.8});
  const double a = u.x * v.x + u.y * v.y, b = u.z * v.z;
  const double fs = std::pow(b - a, 10), fd = 0.7 * std::pow(b, 0.2);
  const Color c = PredictColor(p, u, v, 123.0);  // irradiance plays no part
  EXPECT_NEAR(c[1], (fs * 0.9 + fd * 0.4) / (fs + fd), 1e-12);
}

TEST(Canonical, EqualBrdfsGiveEqualSignatures) {
  // The same BRDF written four ways: lobe scale folded differently,
  // lobes in another order, one lobe split into two identical halves, Cd vs colour.
  const Signature a = MakeSignature({0.4, 0.4, 0.5}, {0.1, 0.2, 0.3}, {{-1, 1, 50}, {0.5, 0.8, 4}});
  // Every lobe's weight times K (direction scaled by K^(1/n)), the specular
  // colour divided by K; the diffuse colour halved with cd = 2; lobes swapped.
  const double k = 0.3, k4 = std::pow(k, 1.0 / 4), k50 = std::pow(k, 1.0 / 50);
  const Signature b = MakeSignature({0.4 / k, 0.4 / k, 0.5 / k}, {0.05, 0.1, 0.15},
                                    {{0.5 * k4, 0.8 * k4, 4}, {-k50, k50, 50}}, 2.0);
  // One lobe split into two identical halves.
  const double half = std::pow(0.5, 1.0 / 50);
  const Signature c = MakeSignature({0.4, 0.4, 0.5}, {0.1, 0.2, 0.3},
                                    {{-half, half, 50}, {0.5, 0.8, 4}, {-half, half, 50}});
  const Signature ca = CanonicalSignature(a, RADIOMETRIC);
  ExpectSameSignature(ca, CanonicalSignature(b, RADIOMETRIC));
  ExpectSameSignature(ca, CanonicalSignature(c, RADIOMETRIC));
  // And they are the same BRDF.
  EXPECT_NEAR(BrdfDistance(ResponseTable(ToBrdf(a, RADIOMETRIC)),
                           ResponseTable(ToBrdf(ca, RADIOMETRIC))),
              0, 1e-9);
  // Canonical form is idempotent, has three lobes, sharpest first.
  ExpectSameSignature(ca, CanonicalSignature(ca, RADIOMETRIC));
  ASSERT_EQ(ca.lobes_size(), 3);
  EXPECT_GT(ca.lobes(0).n(), ca.lobes(1).n());
  EXPECT_EQ(ca.lobes(2).cxy(), 0);  // padded dead lobe
  EXPECT_EQ(ca.diffuse().cd(), 1);
}

TEST(Canonical, DeadLobesAndMissingTermsBecomeCanonicalZeros) {
  // A lobe that is never positive (cxy = 0, cz < 0) and a material with no specular colour.
  const Signature s = MakeSignature({0, 0, 0}, {0.2, 0.2, 0.2}, {{0, -0.5, 10}, {-1, 1, 30}});
  const Signature c = CanonicalSignature(s, RADIOMETRIC);
  for (const Lobe& l : c.lobes()) {
    EXPECT_EQ(l.cxy(), 0);
    EXPECT_EQ(l.cz(), 0);
    EXPECT_EQ(l.n(), 1);
  }
  EXPECT_EQ(c.specular_color().r(), 0);
  // No diffuse term: its exponent is meaningless and reads 0.
  const Signature d = CanonicalSignature(MakeSignature({1, 1, 1}, {0, 0, 0}, {{-1, 1, 30}}, 1, 2.5), RADIOMETRIC);
  EXPECT_EQ(d.diffuse().n(), 0);
}

TEST(Canonical, BlendFormNormalisesTheTotalWeight) {
  const Signature a = MakeSignature({0.9, 0.9, 0.9}, {0.2, 0.3, 0.4}, {{-1, 1, 20}}, 0.5);
  // Scaling every weight (lobes and cd) by k leaves the blend unchanged.
  const double k = 3.0;
  const double s = std::pow(k, 1.0 / 20);
  const Signature b = MakeSignature({0.9, 0.9, 0.9}, {0.2, 0.3, 0.4}, {{-s, s, 20}}, 0.5 * k);
  ExpectSameSignature(CanonicalSignature(a, BLEND), CanonicalSignature(b, BLEND));
  const Signature c = CanonicalSignature(a, BLEND);
  EXPECT_NEAR(c.diffuse().cd(), 0.5 / 1.5, 1e-12);
}

TEST(Canonical, InvalidSignaturesAreRejectedWithTheField) {
  auto message = [](const Signature& s) {
    try {
      CanonicalSignature(s, RADIOMETRIC);
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string();
  };
  EXPECT_NE(message(MakeSignature({std::nan(""), 0, 0}, {0, 0, 0}, {})).find("specular_color"), std::string::npos);
  EXPECT_NE(message(MakeSignature({0, 0, 0}, {-0.1, 0, 0}, {})).find("diffuse_color"), std::string::npos);
  EXPECT_NE(message(MakeSignature({1, 1, 1}, {0, 0, 0}, {{-1, 1, 0}})).find("lobes[0].n"), std::string::npos);
  EXPECT_NE(message(MakeSignature({1, 1, 1}, {0, 0, 0}, {{-1, 1, 1}, {-1, 1, 2}, {-1, 1, 3}, {-1, 1, 4}})).find("lobes"),
            std::string::npos);
  EXPECT_NE(message(MakeSignature({1, 1, 1}, {0, 0, 0}, {{-1, std::numeric_limits<double>::infinity(), 2}})).find("lobes[0]"),
            std::string::npos);
  EXPECT_NE(message(MakeSignature({1, 1, 1}, {0, 0, 0}, {}, -1)).find("diffuse.cd"), std::string::npos);
  // Overflow in canonical form is reported, not returned as inf.
  EXPECT_NE(message(MakeSignature({1, 1, 1}, {0, 0, 0}, {{-1000, 1000, 5000}})).find("out of range"),
            std::string::npos);
}

TEST(Distance, IsZeroForEqualAndGrowsWithDifference) {
  const Signature a = MakeSignature({0.4, 0.4, 0.4}, {0.1, 0.2, 0.3}, {{-1, 1, 30}});
  const Signature b = MakeSignature({0.4, 0.4, 0.4}, {0.11, 0.22, 0.33}, {{-1, 1, 30}});
  const Signature c = MakeSignature({0.4, 0.4, 0.4}, {0.2, 0.4, 0.6}, {{-1, 1, 30}});
  const auto ta = ResponseTable(ToBrdf(a, RADIOMETRIC));
  const auto tb = ResponseTable(ToBrdf(b, RADIOMETRIC));
  const auto tc = ResponseTable(ToBrdf(c, RADIOMETRIC));
  EXPECT_EQ(BrdfDistance(ta, ta), 0);
  const double dab = BrdfDistance(ta, tb), dac = BrdfDistance(ta, tc);
  EXPECT_GT(dab, 0.01);
  EXPECT_LT(dab, 0.1);  // a 10% brighter diffuse term is about 0.1 in log units at most
  EXPECT_GT(dac, dab);
  EXPECT_NEAR(BrdfDistance(ta, tc), BrdfDistance(tc, ta), 1e-15);
  EXPECT_NEAR(RelativeBrdfRmse(ta, ta), 0, 1e-15);
  EXPECT_GT(RelativeBrdfRmse(ta, tc), 0.1);
  EXPECT_GT(ParameterDistance(CanonicalSignature(a, RADIOMETRIC), CanonicalSignature(c, RADIOMETRIC)), 0);
  EXPECT_EQ(ParameterDistance(CanonicalSignature(a, RADIOMETRIC), CanonicalSignature(a, RADIOMETRIC)), 0);
}

TEST(DefaultTrainingSet, HasTheThesisMaterialsInCanonicalForm) {
  const TrainingSet& set = DefaultTrainingSet();
  ASSERT_EQ(set.materials_size(), 13);
  int fabrics = 0, tiles = 0;
  for (const Material& m : set.materials()) {
    EXPECT_FALSE(m.source().empty()) << m.name();
    ASSERT_EQ(m.samples_size(), 1) << m.name();
    EXPECT_EQ(ValidateSignature(m.samples(0).signature()), "") << m.name();
    fabrics += m.family() == "fabric";
    tiles += m.family() == "tile";
  }
  EXPECT_EQ(fabrics, 6);
  EXPECT_EQ(tiles, 7);
}

}  // namespace
}  // namespace matscan
