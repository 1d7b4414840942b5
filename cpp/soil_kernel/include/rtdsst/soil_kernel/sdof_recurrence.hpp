// Linear SDOF oscillators under a ground acceleration linear between samples: the exact
// piecewise-linear recurrence behind the response spectra (rtdsst.motion.spectrum).
#pragma once

#include <Eigen/Core>

namespace rtdsst {

/// The recurrence's eight coefficients, one column per oscillator (rows a, b, c, d, a', b', c', d'):
/// u[i+1] = a u[i] + b v[i] + c p[i] + d p[i+1], v[i+1] = a' u[i] + b' v[i] + c' p[i] + d' p[i+1],
/// for the force per unit mass p = -a_g. rtdsst.motion.spectrum.recurrence_coefficients computes them.
using SdofCoefficients = Eigen::Ref<const Eigen::Array<double, 8, Eigen::Dynamic>>;

/// Histories from rest: u and v are (n, P) row-major [m, m/s], P = coefficients.cols().
void sdof_histories(const SdofCoefficients& coefficients, const double* p, Eigen::Index n, double* u,
                    double* v);

/// Peaks from rest: peak_u[j] = max |u|, and, unless peak_abs is null, peak_abs[j] = max of |p[0]| and of
/// |cv[j] v + ck[j] u| over the steps after the first (the absolute acceleration, -(2 z w v + w^2 u)).
void sdof_peaks(const SdofCoefficients& coefficients, const double* p, Eigen::Index n, const double* cv,
                const double* ck, double* peak_u, double* peak_abs);

}  // namespace rtdsst
