#include "rtdsst/soil_kernel/sdof_recurrence.hpp"

#include <algorithm>
#include <cmath>

namespace rtdsst {

// One oscillator at a time over the whole record: its state stays in registers.
void sdof_histories(const SdofCoefficients& k, const double* p, Eigen::Index n, double* u, double* v) {
  const Eigen::Index m = k.cols();
  for (Eigen::Index j = 0; j < m; ++j) {
    const double a = k(0, j), b = k(1, j), c = k(2, j), d = k(3, j);
    const double a1 = k(4, j), b1 = k(5, j), c1 = k(6, j), d1 = k(7, j);
    double uj = 0.0, vj = 0.0;
    if (n > 0) u[j] = v[j] = 0.0;
    for (Eigen::Index i = 0; i + 1 < n; ++i) {
      const double un = a * uj + b * vj + c * p[i] + d * p[i + 1];
      vj = a1 * uj + b1 * vj + c1 * p[i] + d1 * p[i + 1];
      uj = un;
      u[(i + 1) * m + j] = uj;
      v[(i + 1) * m + j] = vj;
    }
  }
}

void sdof_peaks(const SdofCoefficients& k, const double* p, Eigen::Index n, const double* cv, const double* ck,
                double* peak_u, double* peak_abs) {
  const Eigen::Index m = k.cols();
  for (Eigen::Index j = 0; j < m; ++j) {
    const double a = k(0, j), b = k(1, j), c = k(2, j), d = k(3, j);
    const double a1 = k(4, j), b1 = k(5, j), c1 = k(6, j), d1 = k(7, j);
    double uj = 0.0, vj = 0.0, top_u = 0.0, top_abs = n > 0 ? std::abs(p[0]) : 0.0;
    for (Eigen::Index i = 0; i + 1 < n; ++i) {
      const double un = a * uj + b * vj + c * p[i] + d * p[i + 1];
      vj = a1 * uj + b1 * vj + c1 * p[i] + d1 * p[i + 1];
      uj = un;
      top_u = std::max(top_u, std::abs(uj));
      if (peak_abs != nullptr) top_abs = std::max(top_abs, std::abs(cv[j] * vj + ck[j] * uj));
    }
    peak_u[j] = top_u;
    if (peak_abs != nullptr) peak_abs[j] = top_abs;
  }
}

}  // namespace rtdsst
