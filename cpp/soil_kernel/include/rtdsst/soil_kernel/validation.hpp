// Checks of model matrices, done once at construction.
#pragma once

#include <Eigen/Core>
#include <string>

namespace rtdsst {

/// Text of a shape, e.g. "(3, 4)".
std::string shape_text(Eigen::Index rows, Eigen::Index cols);

/// Check that A is square, B/C/D match it, everything is finite and non-empty.
///
/// ``suffix`` is "" for continuous matrices and "d" for discrete ones, so that
/// messages name the argument the user passed ("A" or "Ad").
/// Throws ModelInvalid with the argument, what was found and what was expected.
void validate_state_space(const Eigen::MatrixXd& A, const Eigen::MatrixXd& B,
                          const Eigen::MatrixXd& C, const Eigen::MatrixXd& D,
                          const std::string& suffix);

/// Check that dt [s] is finite and > 0; throws ModelInvalid.
void validate_time_step(double dt);

/// True if every entry is finite (no NaN, no inf).
bool all_finite(const double* values, Eigen::Index count) noexcept;

}  // namespace rtdsst
