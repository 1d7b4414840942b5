#include "rtdsst/soil_kernel/hysteretic_stepper.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <string>
#include <utility>

#include "rtdsst/soil_kernel/errors.hpp"

namespace rtdsst {

namespace {

// Newmark average acceleration.
constexpr double kGamma = 0.5;
constexpr double kBeta = 0.25;
// Bouc-Wen's inner backward-Euler solve (as rtdsst.models.hysteresis).
constexpr int kBoucWenIterations = 50;
constexpr double kBoucWenTolerance = 1e-13;

double sign(double x) noexcept { return static_cast<double>((x > 0.0) - (x < 0.0)); }

}  // namespace

HystereticStepper::HystereticStepper(const Eigen::MatrixXd& M, const Eigen::MatrixXd& C,
                                     const Eigen::MatrixXd& K_lin, const Eigen::MatrixXd& T,
                                     const Eigen::VectorXd& masses, SpringParams springs, double dt,
                                     int n_substeps, double tol, int max_iter)
    : M_(M), C_(C), K_lin_(K_lin), T_(T), masses_(masses), sp_(std::move(springs)), dt_(dt),
      tol_(tol), n_substeps_(n_substeps), max_iter_(max_iter) {
  const Eigen::Index n = M.rows();
  const Eigen::Index ns = T.rows();
  if (n < 1 || M.cols() != n || C.rows() != n || C.cols() != n || K_lin.rows() != n || K_lin.cols() != n) {
    throw ModelInvalid("hysteretic stepper: M, C and K_lin must be square and of one size");
  }
  if (T.cols() != n || ns < 1 || masses.size() != n) {
    throw ModelInvalid("hysteretic stepper: T must have n_dofs columns and masses n_dofs values");
  }
  if (sp_.k0.size() != ns || (sp_.law != SpringLaw::linear && sp_.d_y.size() != ns)) {
    throw ModelInvalid("hysteretic stepper: one k0 (and one d_y unless linear) per spring (row of T)");
  }
  if (!(dt > 0.0) || n_substeps < 1 || !(tol > 0.0) || max_iter < 1) {
    throw ModelInvalid("hysteretic stepper: dt > 0, n_substeps >= 1, tol > 0 and max_iter >= 1 expected");
  }
  if (!(sp_.alpha >= 0.0 && sp_.alpha < 1.0)) throw ModelInvalid("hysteretic stepper: alpha in [0, 1) expected");
  if (sp_.law == SpringLaw::linear) {
    sp_.d_y = Eigen::VectorXd::Constant(ns, std::numeric_limits<double>::infinity());
  } else if (!(sp_.d_y.array() > 0.0).all()) {
    throw ModelInvalid("hysteretic stepper: yield displacements must be > 0");
  }
  if (!M.allFinite() || !C.allFinite() || !K_lin.allFinite() || !T.allFinite() || !masses.allFinite() ||
      !sp_.k0.allFinite()) {
    throw ModelInvalid("hysteretic stepper: matrices and stiffnesses must be finite");
  }
  // The Newton tolerance's scale: the smallest yield displacement (as NewmarkNewton).
  scale_ = sp_.law == SpringLaw::linear ? 1e-3 : sp_.d_y.minCoeff();
  h_ = dt / n_substeps;
  c0_ = 1.0 / (kBeta * h_ * h_);
  c1_ = kGamma / (kBeta * h_);
  c2_ = 1.0 / (kBeta * h_);
  c3_ = 1.0 / (2.0 * kBeta) - 1.0;
  c4_ = kGamma / kBeta - 1.0;
  c5_ = h_ * (kGamma / (2.0 * kBeta) - 1.0);
  meff_ = c0_ * M_ + c1_ * C_;
  Kt_ = Eigen::MatrixXd::Zero(n, n);
  Tks_ = Eigen::MatrixXd::Zero(n, ns);
  system_ = Eigen::MatrixXd::Zero(n, n);
  lu_ = Eigen::PartialPivLU<Eigen::MatrixXd>(n);
  for (Eigen::VectorXd* x : {&u_, &v_, &a_, &f_, &p_, &pm_, &u_try_, &r_, &du_}) x->setZero(n);
  for (Eigen::VectorXd* x : {&d_, &fs_, &ks_, &d_c_, &f_c_, &z_c_, &z_t_}) x->setZero(ns);
  reset();
}

void HystereticStepper::reset() noexcept {
  for (Eigen::VectorXd* x : {&u_, &v_, &a_, &f_, &d_c_, &f_c_, &z_c_, &z_t_, &fs_}) x->setZero();
  ks_ = sp_.k0;
  started_ = false;
  last_correction_ = 0.0;
}

void HystereticStepper::trial(const Eigen::VectorXd& d) noexcept {
  const double a = sp_.alpha;
  for (Eigen::Index i = 0; i < d.size(); ++i) {
    const double k0 = sp_.k0[i];
    switch (sp_.law) {
      case SpringLaw::linear:
        fs_[i] = k0 * d[i];
        ks_[i] = k0;
        break;
      case SpringLaw::bilinear: {
        const double f_tr = f_c_[i] + k0 * (d[i] - d_c_[i]);
        const double half_band = (1.0 - a) * k0 * sp_.d_y[i];
        const double back = a * k0 * d[i];
        const double upper = back + half_band, lower = back - half_band;
        fs_[i] = std::min(std::max(f_tr, lower), upper);
        ks_[i] = (f_tr > upper || f_tr < lower) ? a * k0 : k0;
        break;
      }
      case SpringLaw::bouc_wen: {
        const double n = sp_.bw_n, beta = sp_.bw_beta, gamma = sp_.bw_gamma, dy = sp_.d_y[i];
        const double dd = (d[i] - d_c_[i]) / dy;
        double z = z_c_[i];
        auto phi_of = [&](double zz, double* dphi) {
          const double s = sign(dd * zz), absz = std::abs(zz);
          *dphi = -n * std::pow(absz, n - 1.0) * sign(zz) * (beta * s + gamma);
          return 1.0 - std::pow(absz, n) * (beta * s + gamma);
        };
        double dphi = 0.0;
        for (int it = 0; it < kBoucWenIterations; ++it) {  // g(z) = z - z0 - dd phi(z) = 0
          const double phi = phi_of(z, &dphi);
          const double step = (z - z_c_[i] - dd * phi) / (1.0 - dd * dphi);
          z -= step;
          if (std::abs(step) < kBoucWenTolerance) break;
        }
        const double phi = phi_of(z, &dphi);
        const double dz_dd = phi / (dy * (1.0 - dd * dphi));
        z_t_[i] = z;
        fs_[i] = a * k0 * d[i] + (1.0 - a) * k0 * dy * z;
        ks_[i] = a * k0 + (1.0 - a) * k0 * dy * dz_dd;
        break;
      }
    }
  }
}

void HystereticStepper::internal(const Eigen::VectorXd& u) noexcept {
  d_.noalias() = T_ * u;
  trial(d_);
  f_.noalias() = K_lin_ * u;
  f_.noalias() += T_.transpose() * fs_;
  Tks_.noalias() = T_.transpose() * ks_.asDiagonal();  // in two products: a triple one allocates
  Kt_ = K_lin_;
  Kt_.noalias() += Tks_ * T_;
}

void HystereticStepper::commit() noexcept {
  d_c_ = d_;
  f_c_ = fs_;
  z_c_ = z_t_;
}

void HystereticStepper::start(double a_g) noexcept {
  internal(u_);
  commit();
  p_ = -a_g * masses_;
  r_ = p_;
  r_.noalias() -= C_ * v_;
  r_ -= f_;
  lu_.compute(M_);
  a_.noalias() = lu_.solve(r_);
}

bool HystereticStepper::substep(double a_g) noexcept {
  p_ = -a_g * masses_;
  u_try_ = c0_ * u_ + c2_ * v_ + c3_ * a_;
  pm_.noalias() = M_ * u_try_;
  u_try_ = c1_ * u_ + c4_ * v_ + c5_ * a_;
  pm_.noalias() += C_ * u_try_;
  u_try_ = u_ + h_ * v_ + 0.25 * h_ * h_ * a_;  // predictor: constant acceleration
  bool converged = false;
  double correction = 0.0;
  for (int it = 0; it < max_iter_; ++it) {
    internal(u_try_);
    r_ = p_ + pm_ - f_;
    r_.noalias() -= meff_ * u_try_;
    system_ = meff_ + Kt_;
    lu_.compute(system_);
    du_.noalias() = lu_.solve(r_);
    u_try_ += du_;
    correction = du_.cwiseAbs().maxCoeff();
    if (correction <= tol_ * std::max(scale_, u_try_.cwiseAbs().maxCoeff())) {
      converged = true;
      break;
    }
  }
  if (!converged) {
    last_correction_ = correction;
    return false;
  }
  internal(u_try_);
  commit();
  // a_new = c0 (u - u0) - c2 v0 - c3 a0; v_new = v0 + h (a0 + a_new) / 2 (du_ as scratch)
  du_ = c0_ * (u_try_ - u_) - c2_ * v_ - c3_ * a_;
  v_ += h_ * (0.5 * a_ + 0.5 * du_);
  a_ = du_;
  u_ = u_try_;
  return true;
}

StepStatus HystereticStepper::step(double a_start, double a_end) noexcept {
  if (!started_) {
    start(a_start);
    started_ = true;
  }
  last_correction_ = 0.0;
  for (int j = 1; j <= n_substeps_; ++j) {
    const double a_g = a_start + (a_end - a_start) * j / n_substeps_;
    if (!substep(a_g)) return StepStatus::not_converged;
  }
  return StepStatus::ok;
}

}  // namespace rtdsst
