#include "worker/reflectance/lobe_kernel.h"

#include <algorithm>
#include <cmath>

namespace matscan::kernel {

__attribute__((target_clones("avx2", "default"))) void Lobe(const double* a, const double* b,
                                                            int m, double cxy, double cz, double n,
                                                            double* lobe, double* log_base,
                                                            double* slope) {
  for (int k = 0; k < m; ++k) {
    const double base = cxy * a[k] + cz * b[k];
    const bool positive = base > 1e-300;
    const double safe = positive ? base : 1.0;
    const double lb = std::log(safe);
    const double value = positive ? std::exp(n * lb) : 0.0;
    lobe[k] = value;
    log_base[k] = positive ? lb : 0.0;
    if (slope) slope[k] = n * value / safe;
  }
}

__attribute__((target_clones("avx2", "default"))) void Power(const double* log_x, int m, double e,
                                                             double* out) {
  for (int k = 0; k < m; ++k) out[k] = std::exp(e * log_x[k]);
}

namespace {

// error[k] += max(0, cxy a[k] + cz b[k])^n: one lobe over all observations
// (a loop GCC vectorises, with libmvec's expf and logf).
__attribute__((target_clones("avx2", "default"))) void AddLobe(const float* a, const float* b, int m, float cxy,
                                                               float cz, float n, float* sum) {
  for (int k = 0; k < m; ++k) {
    const float base = cxy * a[k] + cz * b[k];
    const bool positive = base > 1e-37f;  // a normal float: logf's fast path
    // The exponent within [-80, 80]: e^-80 is below anything observable and
    // above float's underflow (which sends the vector expf down a slow scalar
    // path lane by lane); e^80 is finite (a lobe never exceeds 1, so only a
    // corrupt signature reaches it).
    const float value = std::exp(std::clamp(n * std::log(positive ? base : 1.0f), -80.0f, 80.0f));
    sum[k] += positive ? value : 0.0f;
  }
}

// With fs[k] in error[k], the rest of the prediction and its error.
__attribute__((target_clones("avx2", "default"))) void Finish(const float* log_b, const float* scale,
                                                              const float* obs_r, const float* obs_g,
                                                              const float* obs_b, const float* factor_r,
                                                              const float* factor_g, const float* factor_b, int m,
                                                              const RadiometricLobes& model, float floor,
                                                              float* error) {
  const float cd = model.cd, nd = model.nd;
  const float s0 = model.spec[0], s1 = model.spec[1], s2 = model.spec[2];
  const float d0 = model.diff[0], d1 = model.diff[1], d2 = model.diff[2];
  for (int k = 0; k < m; ++k) {
    const float fs = error[k];
    // A negative nd (allowed, if rare) at a small b must not overflow.
    const float fd = cd * std::exp(std::clamp(nd * log_b[k], -80.0f, 80.0f));
    const float pr = factor_r[k] * scale[k] * (fs * s0 + fd * d0);
    const float pg = factor_g[k] * scale[k] * (fs * s1 + fd * d1);
    const float pb = factor_b[k] * scale[k] * (fs * s2 + fd * d2);
    const float dr = obs_r[k] - pr, dg = obs_g[k] - pg, db = obs_b[k] - pb;
    const float d = std::sqrt(dr * dr + dg * dg + db * db);
    const float o = std::sqrt(obs_r[k] * obs_r[k] + obs_g[k] * obs_g[k] + obs_b[k] * obs_b[k]);
    const float p = std::sqrt(pr * pr + pg * pg + pb * pb);
    const float e = d / (o + p + floor);
    error[k] = std::isfinite(e) ? e : 1.0f;  // no prediction at all: as far as the loss goes
  }
}

}  // namespace

void RadiometricErrors(const float* a, const float* b, const float* log_b, const float* scale, const float* obs_r,
                       const float* obs_g, const float* obs_b, const float* factor_r, const float* factor_g,
                       const float* factor_b, int m, const RadiometricLobes& model, float floor, float* error) {
  for (int k = 0; k < m; ++k) error[k] = 0.0f;
  for (int l = 0; l < model.count; ++l) AddLobe(a, b, m, model.cxy[l], model.cz[l], model.n[l], error);
  Finish(log_b, scale, obs_r, obs_g, obs_b, factor_r, factor_g, factor_b, m, model, floor, error);
}

}  // namespace matscan::kernel
