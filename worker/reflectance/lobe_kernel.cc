#include "worker/reflectance/lobe_kernel.h"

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

}  // namespace matscan::kernel
