#pragma once
// Fitting one region's observations to the cosine-lobe model (thesis ch. 7)
// with Ceres.
//
// The formulation is separable: for fixed lobe shapes the six colour values
// enter linearly, so they are solved in closed form (least squares, per
// channel; non-negative in the final answer) inside every evaluation, and
// Ceres only sees the lobe parameters (variable projection with Kaufman's
// Jacobian). All observations are reduced in one vectorised pass to the normal
// equations of that small problem, handed to Ceres as a single residual block
// of P + 1 residuals with the same normal equations and the exact cost, so a
// Levenberg-Marquardt step costs the same for 1,000 or 100,000 observations
// apart from that pass. Exponents are fitted as log n; lobe directions are
// bounded so that no lobe exceeds 1 anywhere on the hemisphere (pow can
// neither overflow nor see a non-positive base).
//
// Initialisation is matching pursuit on a subsample: lobes are placed one at
// a time from a dictionary of shapes (forward - the mirror lobe among them -,
// upward, retro-reflective and grazing, from broad to mirror-like), each
// scored with the colours solved exactly, polished by Levenberg-Marquardt and
// kept only if it earns its place; dead lobes never enter. The best start is
// refined on all observations; lobes that only a handful of observations
// support are pruned. A weak prior (virtual black observations at the
// comparison directions, 1e-6 of the data's weight) keeps the fit from
// inventing reflectance where the capture saw nothing.

#include <string>

#include "observations.pb.h"
#include "signature.pb.h"

namespace matscan {

struct FitOptions {
  // Which form of the model the observations follow.
  ReflectanceModel model = RADIOMETRIC;
  // Specular lobes to fit, 1..3 (the thesis uses 3).
  int num_lobes = 3;
  // An observation whose every channel is below this is dark: excluded.
  double dark_threshold = 0.004;
  // An observation with any channel at or above this is saturated: excluded.
  double saturation_threshold = 0.98;
  // Light or view direction with local z at or below this (about 84 degrees
  // from the normal) is an attached shadow / grazing view: excluded.
  double min_cos_light = 0.1;
  double min_cos_view = 0.1;
  // Fewer usable observations than this: insufficient data, no signature.
  int min_observations = 40;
  // Iteration limits of the starts (on the subsample) and of the refinement.
  int start_iterations = 25;
  int max_iterations = 200;
  // Observations used by the starts; all of them when there are fewer.
  int start_subsample = 2000;
  // Run several initialisations (off: only the forward-lobe start).
  bool multi_start = true;

  // Empty when valid, else one line naming the field and the constraint.
  std::string Check() const;
};

enum class FitStatus { kConverged, kNoConvergence, kInsufficientData, kFailed };
const char* FitStatusName(FitStatus status);

struct FitResult {
  FitStatus status = FitStatus::kFailed;
  // Canonical (CanonicalSignature); set when ok().
  Signature signature;
  // How the fit ended, with the observation counts.
  FitReport report;
  // A usable signature: converged, or stopped at the iteration limit.
  bool ok() const { return status == FitStatus::kConverged || status == FitStatus::kNoConvergence; }
};

// Fits one region. Never throws on bad observations: non-finite values, zero
// directions and negative irradiance are counted as invalid and skipped; too
// few usable observations give kInsufficientData. Throws std::invalid_argument
// only when `options` fails Check().
FitResult FitRegion(const RegionObservations& observations, const FitOptions& options = {});

// The objective FitRegion minimises, for a given signature: 1/2 the sum of
// squared colour residuals over the observations `options` keeps. Used to
// compare fits made different ways.
double FitCost(const RegionObservations& observations, const Signature& signature,
               const FitOptions& options);

// The lobe rule of FitRegion, public so that a fit made another way can be
// held to it: a lobe that reaches a tenth of its peak on fewer than
// MinLobeSupport(m) of a region's m usable observations fits noise (a needle
// on a few highlight pixels) and is dropped. LobeSupport counts those
// observations, each given by a = u_x v_x + u_y v_y and b = u_z v_z.
size_t MinLobeSupport(size_t usable_observations);
size_t LobeSupport(const double* a, const double* b, size_t m, double cxy, double cz, double n);

}  // namespace matscan
