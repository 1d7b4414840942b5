#include "rtdsst/soil_kernel/sdof_recurrence.hpp"

#include <algorithm>
#include <cmath>

namespace rtdsst {

namespace {

// One oscillator's recurrence and state: the one place the step is written (a local object:
// its coefficients and state stay in registers over the whole record).
struct Oscillator {
  double a, b, c, d, a1, b1, c1, d1;
  double u = 0.0, v = 0.0;

  Oscillator(const SdofCoefficients& k, Eigen::Index j)
      : a(k(0, j)), b(k(1, j)), c(k(2, j)), d(k(3, j)), a1(k(4, j)), b1(k(5, j)), c1(k(6, j)), d1(k(7, j)) {}

  void step(double p0, double p1) {
    const double un = a * u + b * v + c * p0 + d * p1;
    v = a1 * u + b1 * v + c1 * p0 + d1 * p1;
    u = un;
  }
};

}  // namespace

// One oscillator at a time over the whole record.
void sdof_histories(const SdofCoefficients& k, const double* p, Eigen::Index n, double* u, double* v) {
  const Eigen::Index m = k.cols();
  for (Eigen::Index j = 0; j < m; ++j) {
    Oscillator osc(k, j);
    if (n > 0) u[j] = v[j] = 0.0;
    for (Eigen::Index i = 0; i + 1 < n; ++i) {
      osc.step(p[i], p[i + 1]);
      u[(i + 1) * m + j] = osc.u;
      v[(i + 1) * m + j] = osc.v;
    }
  }
}

void sdof_peaks(const SdofCoefficients& k, const double* p, Eigen::Index n, const double* cv, const double* ck,
                double* peak_u, double* peak_abs) {
  const Eigen::Index m = k.cols();
  for (Eigen::Index j = 0; j < m; ++j) {
    Oscillator osc(k, j);
    double top_u = 0.0, top_abs = n > 0 ? std::abs(p[0]) : 0.0;
    for (Eigen::Index i = 0; i + 1 < n; ++i) {
      osc.step(p[i], p[i + 1]);
      top_u = std::max(top_u, std::abs(osc.u));
      if (peak_abs != nullptr) top_abs = std::max(top_abs, std::abs(cv[j] * osc.v + ck[j] * osc.u));
    }
    peak_u[j] = top_u;
    if (peak_abs != nullptr) peak_abs[j] = top_abs;
  }
}

}  // namespace rtdsst
