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

}  // namespace matscan::kernel
