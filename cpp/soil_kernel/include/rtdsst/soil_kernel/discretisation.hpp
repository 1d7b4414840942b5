// Exact discretisation of a continuous-time state-space model.
#pragma once

#include <Eigen/Core>
#include <string>

namespace rtdsst {

/// How the input is held between samples.
enum class HoldMethod {
  zoh,       ///< zero-order hold: u constant over each step
  foh,       ///< first-order hold: u linear between samples (non-causal, Franklin-Powell)
  discrete,  ///< matrices were given already discrete
};

/// Name used in messages and the Python API ("zoh", "foh", "discrete").
std::string hold_method_name(HoldMethod method);

/// Parse "zoh" or "foh"; throws ModelInvalid naming the argument otherwise.
HoldMethod parse_hold_method(const std::string& name);

/// Discrete matrices with the conventions of ``scipy.signal.cont2discrete``.
struct DiscreteMatrices {
  Eigen::MatrixXd Ad, Bd, Cd, Dd;
};

/// Discretise (A, B, C, D) with time step dt [s] by the augmented-matrix exponential.
///
/// ZOH: expm([[A, B], [0, 0]] dt) gives Ad and Bd; Cd = C, Dd = D.
/// FOH: expm([[A dt, B dt, 0], [0, 0, I], [0, 0, 0]]) gives the blocks
/// Phi, Gamma1, Gamma2 and Ad = Phi, Bd = Gamma1 - Gamma2 + Phi Gamma2,
/// Cd = C, Dd = D + C Gamma2: the state is then xi_k = x(t_k) - Gamma2 u_k,
/// exactly as scipy returns it, so the output equals cont2discrete + dlsim.
/// Shapes are assumed already checked (see validate_state_space).
DiscreteMatrices discretise(const Eigen::MatrixXd& A, const Eigen::MatrixXd& B,
                            const Eigen::MatrixXd& C, const Eigen::MatrixXd& D,
                            double dt, HoldMethod method);

}  // namespace rtdsst
