#pragma once
// The reflectance model of ARCHITECTURE.md ("The reflectance model", thesis ch. 6):
// the local frame of eq. 6.7, Lafortune cosine lobes, the radiometric and the
// blend (eq. 6.6) forms, the canonical form of a signature, and distances
// between signatures measured in BRDF space.

#include <array>
#include <string>
#include <vector>

#include "observations.pb.h"
#include "signature.pb.h"
#include "worker/reflectance/vec3.h"

namespace matscan {

using Color = std::array<double, 3>;

// The local frame at a surface point (thesis §6.1.3): bitangent
// b = normalize(n x e), tangent t = b x n, normal n.
struct LocalFrame {
  V3 b, t, n;
};

// Builds the frame from a normal and an adjacent mesh edge. Returns false when
// the normal is zero or non-finite, or the edge is (nearly) parallel to it.
bool MakeLocalFrame(V3 normal, V3 edge, LocalFrame* frame);
// Local coordinates (w.b, w.t, w.n) of a world direction (eq. 6.7).
V3 ToLocal(const LocalFrame& frame, V3 world);

struct LobeParams {
  double cxy = 0, cz = 0, n = 1;
};

// A signature unpacked for fast evaluation.
struct BrdfParams {
  ReflectanceModel model = RADIOMETRIC;
  Color specular{}, diffuse{};
  std::vector<LobeParams> lobes;
  double cd = 1, nd = 0;
};

BrdfParams ToBrdf(const Signature& signature, ReflectanceModel model);
Signature ToSignature(const BrdfParams& brdf);

// Empty when every field is usable; otherwise one line naming the field and
// what is wrong (non-finite values, negative colours or cd, a lobe exponent
// <= 0, more than three lobes).
std::string ValidateSignature(const Signature& signature);

// f_s for a = ux vx + uy vy and b = uz vz.
double SpecularTerm(const BrdfParams& brdf, double a, double b);
// f_d for b = uz vz.
double DiffuseTerm(const BrdfParams& brdf, double b);

// The colour the model predicts for local light direction u, local view
// direction v (both unit) and irradiance E (ignored by the blend form).
// Zero when the light or the camera is below the surface.
Color PredictColor(const BrdfParams& brdf, V3 u, V3 v, double irradiance);
// The colour from the two terms: the blend form (fs c_spec + fd c_diff) /
// (fs + fd), or the radiometric scale (fs c_spec + fd c_diff) with scale =
// E u_z.
Color CombineTerms(const BrdfParams& brdf, double fs, double fd, double scale);

// Appends one observation (directions local and unit, colour, irradiance).
void AddObservation(V3 light, V3 view, const Color& color, double irradiance, RegionObservations* out);

// The canonical form: lobe directions normalised so that each lobe peaks at
// most at 1 over the hemisphere, with the scale folded into the colours
// (radiometric) or the diffuse weight (blend); dead lobes (zero everywhere or
// negligible) replaced by {0, 0, 1}; identical lobes merged; lobes sorted by
// exponent, sharpest first; at least three lobes. Equal BRDFs give equal
// signatures. Throws std::invalid_argument with ValidateSignature's message.
Signature CanonicalSignature(const Signature& signature, ReflectanceModel model);

// The fixed set of (light, view) direction pairs, local frame, over which
// signatures are compared: a grid over the hemisphere up to 70 degrees plus
// dense samples around the mirror direction for sharp lobes.
struct DirectionPair {
  V3 u, v;
};
const std::vector<DirectionPair>& ComparisonDirections();

// PredictColor at irradiance 1 over ComparisonDirections(), r g b per pair.
std::vector<double> ResponseTable(const BrdfParams& brdf);

// The floor added before taking logs in BrdfDistance (sensor units at E = 1).
inline constexpr double kBrdfLogFloor = 0.002;

// RMS over pairs and channels of ln(floor + x) - ln(floor + y): about the
// typical relative difference of the two reflectances, 0 for equal BRDFs.
double BrdfDistance(const std::vector<double>& table_a, const std::vector<double>& table_b);

// RMS difference relative to the RMS of `reference`: the recovery measure of
// the tests ("RMSE in BRDF space within 2% of the signal").
double RelativeBrdfRmse(const std::vector<double>& reference, const std::vector<double>& other);

// Euclidean distance between canonical parameter vectors (log colours, lobe
// directions, log exponents, diffuse exponent), divided by sqrt(#terms).
double ParameterDistance(const Signature& canonical_a, const Signature& canonical_b);

}  // namespace matscan
