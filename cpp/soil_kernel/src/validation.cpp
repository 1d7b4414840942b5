#include "rtdsst/soil_kernel/validation.hpp"

#include <cmath>
#include <sstream>

#include "rtdsst/soil_kernel/errors.hpp"

namespace rtdsst {

std::string shape_text(Eigen::Index rows, Eigen::Index cols) {
  std::ostringstream text;
  text << "(" << rows << ", " << cols << ")";
  return text.str();
}

bool all_finite(const double* values, Eigen::Index count) noexcept {
  for (Eigen::Index i = 0; i < count; ++i) {
    if (!std::isfinite(values[i])) return false;
  }
  return true;
}

namespace {

void require_finite(const Eigen::MatrixXd& matrix, const std::string& name) {
  for (Eigen::Index j = 0; j < matrix.cols(); ++j) {
    for (Eigen::Index i = 0; i < matrix.rows(); ++i) {
      if (!std::isfinite(matrix(i, j))) {
        std::ostringstream text;
        text << name << " must hold finite numbers; found " << matrix(i, j) << " at [" << i
             << ", " << j << "]";
        throw ModelInvalid(text.str());
      }
    }
  }
}

void require_shape(const Eigen::MatrixXd& matrix, const std::string& name,
                   const std::string& expected_symbolic, Eigen::Index rows, Eigen::Index cols,
                   const std::string& reason) {
  if (matrix.rows() == rows && matrix.cols() == cols) return;
  throw ModelInvalid(name + " must have shape " + expected_symbolic + " = " +
                     shape_text(rows, cols) + reason + "; got shape " +
                     shape_text(matrix.rows(), matrix.cols()));
}

}  // namespace

void validate_state_space(const Eigen::MatrixXd& A, const Eigen::MatrixXd& B,
                          const Eigen::MatrixXd& C, const Eigen::MatrixXd& D,
                          const std::string& suffix) {
  const std::string a = "A" + suffix, b = "B" + suffix, c = "C" + suffix, d = "D" + suffix;
  if (A.rows() == 0 || A.rows() != A.cols()) {
    throw ModelInvalid(a + " must be a non-empty square array of shape (n_states, n_states); got shape " +
                       shape_text(A.rows(), A.cols()));
  }
  const Eigen::Index n = A.rows();
  if (B.rows() != n || B.cols() == 0) {
    throw ModelInvalid(b + " must have shape (n_states, n_inputs) = (" + std::to_string(n) +
                       ", n_inputs >= 1) to match " + a + "; got shape " +
                       shape_text(B.rows(), B.cols()));
  }
  if (C.cols() != n || C.rows() == 0) {
    throw ModelInvalid(c + " must have shape (n_outputs, n_states) = (n_outputs >= 1, " +
                       std::to_string(n) + ") to match " + a + "; got shape " +
                       shape_text(C.rows(), C.cols()));
  }
  require_shape(D, d, "(n_outputs, n_inputs)", C.rows(), B.cols(),
                " to match " + c + " and " + b);
  require_finite(A, a);
  require_finite(B, b);
  require_finite(C, c);
  require_finite(D, d);
}

void validate_time_step(double dt) {
  if (!(std::isfinite(dt) && dt > 0.0)) {
    std::ostringstream text;
    text << "dt (the sample time, s) must be a finite number > 0; got " << dt;
    throw ModelInvalid(text.str());
  }
}

}  // namespace rtdsst
