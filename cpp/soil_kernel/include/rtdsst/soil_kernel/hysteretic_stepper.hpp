// One sample of the hysteretic equipment-structure: the emulator's nonlinear specimen.
//
// Newmark average acceleration on n_substeps substeps per sample (base acceleration
// linear over the sample), Newton iterations with the consistent tangent at each, for
//   M a + C v + K_lin u + T^T f_s(T u) = -m a_g,
// f_s one spring law per spring (linear; bilinear with kinematic hardening; Bouc-Wen by
// backward Euler over the step's deformation increment). The same algorithm, step for
// step, as rtdsst.sim.newmark.NewmarkNewton with rtdsst.models.hysteresis, which cost
// 60-230 us per substep in Python: too slow for a real-time emulator.
// Built once; step() allocates nothing and throws nothing: it returns a status.
#pragma once

#include <Eigen/Core>
#include <Eigen/LU>

namespace rtdsst {

enum class SpringLaw { linear = 0, bilinear = 1, bouc_wen = 2 };

struct SpringParams {
  SpringLaw law = SpringLaw::linear;
  Eigen::VectorXd k0;   ///< initial stiffness of each spring [N/m]
  Eigen::VectorXd d_y;  ///< yield displacement of each spring [m] (unused when linear)
  double alpha = 0.05;  ///< post-yield stiffness ratio, [0, 1)
  double bw_n = 2.0, bw_beta = 0.5, bw_gamma = 0.5;
};

enum class StepStatus { ok = 0, not_converged = 1 };

class HystereticStepper {
 public:
  /// M, C, K_lin (n x n), T (n_springs x n), masses (n): the base load is -masses * a_g.
  /// Throws ModelInvalid on inconsistent shapes or parameters.
  HystereticStepper(const Eigen::MatrixXd& M, const Eigen::MatrixXd& C, const Eigen::MatrixXd& K_lin,
                    const Eigen::MatrixXd& T, const Eigen::VectorXd& masses, SpringParams springs, double dt,
                    int n_substeps, double tol = 1e-10, int max_iter = 30);

  /// Advance one sample, the base acceleration linear from a_start to a_end [m/s^2].
  /// not_converged: a substep's Newton did not converge; the state is that of the last
  /// converged substep.
  StepStatus step(double a_start, double a_end) noexcept;

  /// At rest, springs virgin and unloaded.
  void reset() noexcept;

  /// Relative to the base: displacement [m], velocity [m/s], acceleration [m/s^2].
  const Eigen::VectorXd& displacement() const noexcept { return u_; }
  const Eigen::VectorXd& velocity() const noexcept { return v_; }
  const Eigen::VectorXd& relative_acceleration() const noexcept { return a_; }
  /// Largest Newton correction of the last substep that failed [m] (0 after success).
  double last_correction() const noexcept { return last_correction_; }
  Eigen::Index n_dofs() const noexcept { return u_.size(); }
  int n_substeps() const noexcept { return n_substeps_; }
  double dt() const noexcept { return dt_; }

 private:
  void internal(const Eigen::VectorXd& u) noexcept;  // f_, Kt_ at trial u (from the committed springs)
  void trial(const Eigen::VectorXd& d) noexcept;     // spring forces fs_ and tangents ks_
  void commit() noexcept;
  void start(double a_g) noexcept;
  bool substep(double a_g) noexcept;

  Eigen::MatrixXd M_, C_, K_lin_, T_, meff_, Kt_, Tks_, system_;
  Eigen::VectorXd masses_;
  SpringParams sp_;
  double dt_, h_, tol_, scale_;
  int n_substeps_, max_iter_;
  double c0_, c1_, c2_, c3_, c4_, c5_;
  Eigen::PartialPivLU<Eigen::MatrixXd> lu_;
  // state and work vectors, all sized once
  Eigen::VectorXd u_, v_, a_, f_, p_, pm_, u_try_, r_, du_, d_, fs_, ks_;
  Eigen::VectorXd d_c_, f_c_, z_c_, z_t_;  // committed spring state; trial z
  bool started_ = false;
  double last_correction_ = 0.0;
};

}  // namespace rtdsst
