#pragma once
// Synthetic observations of a material swatch on the turntable rig, for the
// tests, the benchmark and the demo until the simulated rig renders real
// frames: a curved swatch (a spherical cap, so its normals spread) turned
// through the views in front of a fixed camera and six fixed lights; every
// (point, view, light) gives one observation with the model's colour plus
// camera noise, clipped at white like a sensor.

#include <cstdint>

#include "observations.pb.h"
#include "signature.pb.h"

namespace matscan {

struct SwatchCaptureOptions {
  // Turntable angles, evenly spaced over a turn, starting at angle_offset_deg.
  int views = 8;
  double angle_offset_deg = 0;
  // Lights on a circle around the table; 1..8.
  int lights = 6;
  // Surface points sampled on the swatch.
  int points = 150;
  // The swatch's normals lie within this angle of its axis.
  double curvature_deg = 40;
  // The swatch's axis, tilted from vertical towards the camera at angle 0.
  double tilt_deg = 30;
  // Relative Gaussian noise per channel (0.02 = 2%) and additive read noise.
  double noise = 0.02;
  double read_noise = 0.001;
  // Scales every light's intensity.
  double exposure = 1.0;
  // Moves the lights a little (up to +-8 degrees) and rotates the sampling
  // pattern: a different seed is a different angle set.
  uint64_t seed = 1;
  // Include the observations a real capture would have but the fit must
  // exclude (light behind the surface: dark, shadowed).
  bool include_shadowed = true;
};

RegionObservations SimulateSwatchCapture(const Signature& signature, ReflectanceModel model,
                                         const SwatchCaptureOptions& options);

// Observations with light and view directions drawn uniformly over the
// hemisphere (up to max_theta_deg from the normal) and irradiance in [0.5, 2]:
// the densest sampling a fit can get, for recovery tests.
RegionObservations SimulateHemisphere(const Signature& signature, ReflectanceModel model,
                                      int count, double max_theta_deg, double noise,
                                      uint64_t seed);

}  // namespace matscan
