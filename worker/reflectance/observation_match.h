#pragma once
// Comparing a material with what a capture saw (the observation-space metric
// of classification): every usable observation of a region is predicted with
// a material's signature at its own light and view directions and
// irradiance, and compared with the colour that was observed.
//
// Why not compare signatures: a turntable capture with six lights sees a
// small part of the (light, view) domain, and a fitted signature is a guess
// outside it (a sharp clear-coat lobe that no observation reached comes out
// as a broad one). Comparing signatures over fixed directions compares those
// guesses; comparing predictions of the observations compares only what was
// seen.
//
// The loss, per observation: r = |o - p| / (|o| + |p| + floor), o and p the
// observed and predicted RGB (Euclidean norms), bounded in [0, 1]: 0 for a
// perfect prediction, 1 for light where the other has none. A region's error
// against a material is the mean of r over the region's inliers. Inliers are
// decided once per region, by the region's own fitted signature: an
// observation the region's own best fit misses by far (a cast shadow, a
// crease whose normal is wrong, a pixel of the neighbouring part) is no
// evidence about which material this is, and is left out for every material
// alike. A highlight that was observed is fitted by the region's own fit and
// so stays in, and there the mean (unlike a median) lets the few
// observations near the mirror direction count. Saturated, grazing and
// invalid observations never enter (as in the fit); dark ones do (a black
// material is told by its darkness).

#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "observations.pb.h"
#include "signature.pb.h"
#include "worker/reflectance/brdf.h"

namespace matscan {

struct ObservationMatchOptions {
  // Observations with any channel at or above this are saturated: left out.
  double saturation_threshold = 0.98;
  // Light or view this close to grazing (local z at or below): left out.
  double min_cos_light = 0.1;
  double min_cos_view = 0.1;
  // Added to the denominator of r (sensor units): two dark colours that
  // differ by the sensor's noise are not "100% apart".
  double error_floor = 0.01;
  // An observation is an outlier when the region's own fit misses it by more
  // than max(outlier_factor x the median of the own fit's r, outlier_min).
  double outlier_factor = 3.0;
  double outlier_min = 0.1;
  // Observations used (a deterministic stride subsample of the usable ones
  // when there are more): bounds the time per region.
  int max_observations = 20000;

  // Empty when valid, else one line naming the field and the constraint.
  std::string Check() const;
};

// How much of the hemisphere of half-vector directions a region's usable
// observations cover (HemisphereCell).
struct Coverage {
  // Cells with at least one usable observation, of kHemisphereCells.
  int observed_cells = 0;
  double fraction = 0;
  // The smallest half-vector angle observed (0 = the mirror direction seen).
  double min_half_angle_deg = 90;
};

// The usable observations of a region, reduced to what predictions need.
struct PreparedObservations {
  // Per observation, in columns: a = ux vx + uy vy, b = uz vz and its log,
  // the radiometric scale E u_z, the observed colour (r, g, b), the direction
  // bin (ObservationBin).
  std::vector<float> a, b, log_b, scale, r, g, bl;
  std::vector<uint16_t> bin;  // empty unless asked for (PrepareObservations)
  // Of every usable observation (before any subsample).
  Coverage coverage;
  size_t saturated = 0, grazing = 0, invalid = 0;  // left out
  size_t size() const { return a.size(); }
};

// `with_bins`: also each observation's direction bin, which only corrected
// (scanned) training samples and summaries need; binning is a good part of
// the preparation's time.
PreparedObservations PrepareObservations(const RegionObservations& observations,
                                         const ObservationMatchOptions& options, bool with_bins = true);

// Per-bin correction of a training sample's signature by the sample's own
// observations (ObservationSummary): a factor per channel where the swatch
// was observed, 1 elsewhere. Empty = no correction.
struct BinCorrection {
  std::vector<std::array<float, 3>> factor;  // kObservationBins entries, or empty
};
BinCorrection CorrectionOf(const ObservationSummary& summary);

// r per prepared observation for the prediction of `brdf` (corrected per bin
// when `correction` has factors: `obs` must then have its bins).
void ObservationErrors(const BrdfParams& brdf, const PreparedObservations& obs, const BinCorrection& correction,
                       double error_floor, std::vector<float>* errors);

// The inlier mask of a region from the errors of its own fit (see above).
std::vector<uint8_t> InlierMask(const std::vector<float>& own_errors, const ObservationMatchOptions& options);

// Mean of `errors` over the inliers (0 when there are none).
double MeanError(const std::vector<float>& errors, const std::vector<uint8_t>& inlier);

// --- Direction bins -------------------------------------------------------
// An isotropic BRDF is a function of three angles of the (light, view) pair
// (Rusinkiewicz's half-difference coordinates): the half vector's angle from
// the normal theta_h, the difference angle theta_d and its azimuth phi_d
// (folded to [0, 180) degrees by reciprocity). The bins: 12 in theta_h
// (square-root spaced, fine near the mirror direction) x 6 in theta_d x 6 in
// phi_d.
inline constexpr int kObservationBins = 12 * 6 * 6;
int ObservationBin(V3 light, V3 view);

// --- Coverage of the hemisphere --------------------------------------------
// The hemisphere of half-vector directions in 128 cells of equal solid angle
// (8 rings equal in cos theta_h, 16 sectors each).
inline constexpr int kHemisphereCells = 128;
int HemisphereCell(V3 light, V3 view);

Coverage CoverageOf(const RegionObservations& observations, const ObservationMatchOptions& options);

// A picture of the observed half-vector directions (`size` pixels square):
// the hemisphere seen from above (centre = the normal, rim = grazing), each
// observation a dot, the cells with observations shaded. RGB, 8 bit.
struct CoveragePicture {
  int size = 0;
  std::vector<uint16_t> rgb;
};
CoveragePicture DrawCoverage(const RegionObservations& observations, const ObservationMatchOptions& options,
                             int size = 256);

// --- Summaries of a training sample's own observations ----------------------
// What a scanned swatch saw, per direction bin: the number of usable
// observations (less the shadows: those its fit misses by far and that are
// darker than it predicts) and the ratio of their summed observed colour to their summed
// prediction by the swatch's fitted signature, per channel. Bins with fewer
// than `min_count` observations are not kept.
ObservationSummary SummariseObservations(const RegionObservations& observations, const Signature& fitted,
                                         ReflectanceModel model, const ObservationMatchOptions& options,
                                         int min_count = 5);

}  // namespace matscan
