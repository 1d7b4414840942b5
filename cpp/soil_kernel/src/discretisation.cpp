#include "rtdsst/soil_kernel/discretisation.hpp"

#include <unsupported/Eigen/MatrixFunctions>

#include "rtdsst/soil_kernel/errors.hpp"

namespace rtdsst {

std::string hold_method_name(HoldMethod method) {
  switch (method) {
    case HoldMethod::zoh: return "zoh";
    case HoldMethod::foh: return "foh";
    case HoldMethod::discrete: return "discrete";
  }
  return "unknown";
}

HoldMethod parse_hold_method(const std::string& name) {
  if (name == "zoh") return HoldMethod::zoh;
  if (name == "foh") return HoldMethod::foh;
  throw ModelInvalid("method must be 'zoh' (zero-order hold) or 'foh' (first-order hold); got '" +
                     name + "'");
}

DiscreteMatrices discretise(const Eigen::MatrixXd& A, const Eigen::MatrixXd& B,
                            const Eigen::MatrixXd& C, const Eigen::MatrixXd& D,
                            double dt, HoldMethod method) {
  const Eigen::Index n = A.rows();
  const Eigen::Index m = B.cols();
  DiscreteMatrices out;
  if (method == HoldMethod::zoh) {
    // expm([[A, B], [0, 0]] dt) = [[Ad, Bd], [0, I]].
    Eigen::MatrixXd augmented = Eigen::MatrixXd::Zero(n + m, n + m);
    augmented.topLeftCorner(n, n) = A * dt;
    augmented.topRightCorner(n, m) = B * dt;
    const Eigen::MatrixXd exponential = augmented.exp();
    out.Ad = exponential.topLeftCorner(n, n);
    out.Bd = exponential.topRightCorner(n, m);
    out.Cd = C;
    out.Dd = D;
  } else if (method == HoldMethod::foh) {
    // expm([[A dt, B dt, 0], [0, 0, I], [0, 0, 0]]) upper rows = [Phi, Gamma1, Gamma2].
    Eigen::MatrixXd augmented = Eigen::MatrixXd::Zero(n + 2 * m, n + 2 * m);
    augmented.block(0, 0, n, n) = A * dt;
    augmented.block(0, n, n, m) = B * dt;
    augmented.block(n, n + m, m, m).setIdentity();
    const Eigen::MatrixXd exponential = augmented.exp();
    const Eigen::MatrixXd phi = exponential.block(0, 0, n, n);
    const Eigen::MatrixXd gamma1 = exponential.block(0, n, n, m);
    const Eigen::MatrixXd gamma2 = exponential.block(0, n + m, n, m);
    out.Ad = phi;
    out.Bd = gamma1 - gamma2 + phi * gamma2;
    out.Cd = C;
    out.Dd = D + C * gamma2;
  } else {
    throw ModelInvalid("discretise: method must be 'zoh' or 'foh'");
  }
  return out;
}

}  // namespace rtdsst
