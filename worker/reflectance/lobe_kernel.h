#pragma once
// The transcendental inner loops of the fit, in their own translation unit:
// it is compiled with -ffast-math so GCC calls glibc's vector exp/log
// (libmvec), and cloned for AVX2 with run-time dispatch. Inputs must be
// finite; nothing here checks for NaN.

namespace matscan::kernel {

// For k < m, with base = cxy a[k] + cz b[k]:
//   lobe[k]     = base^n          (0 where base <= 0)
//   log_base[k] = ln(base)        (0 where base <= 0)
//   slope[k]    = n base^(n - 1)  (0 where base <= 0), skipped when null.
void Lobe(const double* a, const double* b, int m, double cxy, double cz, double n, double* lobe,
          double* log_base, double* slope);

// out[k] = exp(e * log_x[k]) for k < m.
void Power(const double* log_x, int m, double e, double* out);

// The radiometric model's prediction error of a region's observations, in
// single precision (classification needs no more; 8 lanes instead of 4):
// for k < m, with fs = sum over the lobes of max(0, cxy[l] a[k] + cz[l] b[k])^n[l]
// and fd = cd b[k]^nd (from log_b[k] = ln b[k]), the prediction
// p_c = factor_c[k] scale[k] (fs spec[c] + fd diff[c]) against the observed
// o_c = obs_c[k]:
//   error[k] = |o - p| / (|o| + |p| + floor).
struct RadiometricLobes {
  int count = 0;
  float cxy[3] = {0, 0, 0}, cz[3] = {0, 0, 0}, n[3] = {1, 1, 1};
  float cd = 1, nd = 0;
  float spec[3] = {0, 0, 0}, diff[3] = {0, 0, 0};
};
void RadiometricErrors(const float* a, const float* b, const float* log_b, const float* scale, const float* obs_r,
                       const float* obs_g, const float* obs_b, const float* factor_r, const float* factor_g,
                       const float* factor_b, int m, const RadiometricLobes& model, float floor, float* error);

}  // namespace matscan::kernel
