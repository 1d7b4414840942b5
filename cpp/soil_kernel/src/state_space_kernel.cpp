#include "rtdsst/soil_kernel/state_space_kernel.hpp"

#include <Eigen/Eigenvalues>
#include <Eigen/LU>
#include <Eigen/SVD>
#include <cmath>
#include <limits>
#include <sstream>
#include <utility>

#include "rtdsst/soil_kernel/errors.hpp"
#include "rtdsst/soil_kernel/validation.hpp"

namespace rtdsst {

namespace {

double dense_spectral_radius(const Eigen::MatrixXd& Ad) {
  Eigen::EigenSolver<Eigen::MatrixXd> solver(Ad, /*computeEigenvectors=*/false);
  if (solver.info() != Eigen::Success) {
    throw ModelInvalid("the eigenvalues of Ad could not be computed (QR iteration did not converge)");
  }
  return solver.eigenvalues().cwiseAbs().maxCoeff();
}

void require_finite_result(const DiscreteMatrices& m, double dt) {
  const bool finite = all_finite(m.Ad.data(), m.Ad.size()) && all_finite(m.Bd.data(), m.Bd.size()) &&
                      all_finite(m.Dd.data(), m.Dd.size());
  if (!finite) {
    std::ostringstream text;
    text << "the discretised matrices overflowed (exp(A dt) is not finite) with dt = " << dt
         << " s: A has eigenvalues with a very large positive real part, or dt is far too long";
    throw ModelInvalid(text.str());
  }
}

// Blocks to use for the O(n) path, or nullptr for the dense path.
const std::vector<StateBlock>* choose_blocks(const std::optional<std::vector<StateBlock>>& found,
                                             const KernelOptions& options, const char* matrix_name) {
  const ModalMode mode = options.modal;
  if (mode == ModalMode::dense) {
    if (options.diagonalize) {
      throw ModelInvalid("diagonalize=True steps in modal coordinates and cannot be combined with modal=False");
    }
    return nullptr;
  }
  if (!found) {
    if (mode == ModalMode::required && !options.diagonalize) {
      throw ModelInvalid(std::string("modal=True needs ") + matrix_name +
                         " block-diagonal with 1x1 or 2x2 blocks (modal coordinates, in any "
                         "state order); some state is coupled to two or more others (diagonalize=True "
                         "would transform it to modal coordinates)");
    }
    return nullptr;
  }
  return &*found;
}

}  // namespace

StateSpaceKernel StateSpaceKernel::from_continuous(const Eigen::MatrixXd& A,
                                                   const Eigen::MatrixXd& B,
                                                   const Eigen::MatrixXd& C,
                                                   const Eigen::MatrixXd& D, double dt,
                                                   HoldMethod method,
                                                   const KernelOptions& options) {
  validate_state_space(A, B, C, D, "");
  validate_time_step(dt);
  if (method == HoldMethod::discrete) {
    throw ModelInvalid("method must be 'zoh' or 'foh' for continuous matrices; use from_discrete");
  }
  DiscreteMatrices matrices = discretise(A, B, C, D, dt, method);
  require_finite_result(matrices, dt);
  // The block pattern comes from the exact zeros of A: exp(A dt) has the same
  // block structure, so entries outside the blocks are exactly zero in theory
  // and any round-off there is dropped (only when the block path is used).
  const auto found = find_small_blocks(A);
  const std::vector<StateBlock>* blocks = choose_blocks(found, options, "A");
  return StateSpaceKernel(std::move(matrices), dt, method, blocks, options);
}

StateSpaceKernel StateSpaceKernel::from_discrete(const Eigen::MatrixXd& Ad,
                                                 const Eigen::MatrixXd& Bd,
                                                 const Eigen::MatrixXd& Cd,
                                                 const Eigen::MatrixXd& Dd, double dt,
                                                 const KernelOptions& options) {
  validate_state_space(Ad, Bd, Cd, Dd, "d");
  validate_time_step(dt);
  const auto found = find_small_blocks(Ad);
  const std::vector<StateBlock>* blocks = choose_blocks(found, options, "Ad");
  return StateSpaceKernel(DiscreteMatrices{Ad, Bd, Cd, Dd}, dt, HoldMethod::discrete, blocks,
                          options);
}

StateSpaceKernel::StateSpaceKernel(DiscreteMatrices matrices, double dt, HoldMethod method,
                                   const std::vector<StateBlock>* blocks,
                                   const KernelOptions& options)
    : Ad_(std::move(matrices.Ad)),
      Bd_(std::move(matrices.Bd)),
      Cd_(std::move(matrices.Cd)),
      Dd_(std::move(matrices.Dd)),
      dt_(dt),
      method_(method) {
  step_B_ = Bd_;
  step_C_ = Cd_;
  if (blocks != nullptr) {
    // Keep only the blocks: what is reported is what is stepped.
    Eigen::MatrixXd structured = Eigen::MatrixXd::Zero(Ad_.rows(), Ad_.cols());
    for (const StateBlock& block : *blocks) {
      const Eigen::Index i = block.first;
      const Eigen::Index j = block.second < 0 ? i : block.second;
      structured(i, i) = Ad_(i, i);
      structured(i, j) = Ad_(i, j);
      structured(j, i) = Ad_(j, i);
      structured(j, j) = Ad_(j, j);
    }
    Ad_ = std::move(structured);
    store_blocks(Ad_, *blocks);
    spectral_radius_ = block_spectral_radius(Ad_, *blocks);
  } else if (options.diagonalize) {
    diagonalize();
  } else {
    spectral_radius_ = dense_spectral_radius(Ad_);
  }
  if (!options.allow_unstable && spectral_radius_ >= 1.0) {
    std::ostringstream text;
    text.precision(12);
    text << "the discrete system is unstable: spectral radius of Ad = " << spectral_radius_
         << " >= 1 (dt = " << dt_ << " s, method " << hold_method_name(method_)
         << "), so its response does not decay; check that every eigenvalue of A has a "
            "negative real part (damping, boundary dashpots, no rigid-body mode)";
    throw ModelInvalid(text.str());
  }
  x_ = Eigen::VectorXd::Zero(Ad_.rows());
  x_next_ = Eigen::VectorXd::Zero(Ad_.rows());
  u_work_ = Eigen::VectorXd::Zero(Bd_.cols());
}

void StateSpaceKernel::store_blocks(const Eigen::MatrixXd& matrix,
                                    const std::vector<StateBlock>& blocks) {
  for (const StateBlock& block : blocks) {
    const Eigen::Index i = block.first, j = block.second;
    block_first_.push_back(i);
    block_second_.push_back(j);
    block_a11_.push_back(matrix(i, i));
    block_a12_.push_back(j < 0 ? 0.0 : matrix(i, j));
    block_a21_.push_back(j < 0 ? 0.0 : matrix(j, i));
    block_a22_.push_back(j < 0 ? 0.0 : matrix(j, j));
  }
  modal_ = true;
}

void StateSpaceKernel::diagonalize() {
  // Real pseudo-eigendecomposition Ad T = T Lambda, Lambda block-diagonal (1x1, 2x2).
  Eigen::EigenSolver<Eigen::MatrixXd> solver(Ad_, /*computeEigenvectors=*/true);
  if (solver.info() != Eigen::Success) {
    throw ModelInvalid("diagonalize=True: the eigenvectors of Ad could not be computed");
  }
  const Eigen::MatrixXd lambda = solver.pseudoEigenvalueMatrix();
  Eigen::MatrixXd basis = solver.pseudoEigenvectors();
  const auto blocks = find_small_blocks(lambda);
  if (!blocks) throw ModelInvalid("diagonalize=True: the eigenvalue matrix is not block-diagonal");
  for (const StateBlock& block : *blocks) {  // unit columns (pairs scaled together)
    const Eigen::Index i = block.first, j = block.second;
    double norm = basis.col(i).squaredNorm() + (j < 0 ? 0.0 : basis.col(j).squaredNorm());
    norm = std::sqrt(j < 0 ? norm : 0.5 * norm);
    if (norm > 0.0) {
      basis.col(i) /= norm;
      if (j >= 0) basis.col(j) /= norm;
    }
  }
  const Eigen::BDCSVD<Eigen::MatrixXd> svd(basis);  // singular values only
  const Eigen::VectorXd sigma = svd.singularValues();
  modal_condition_ = sigma(sigma.size() - 1) > 0.0 ? sigma(0) / sigma(sigma.size() - 1)
                                                   : std::numeric_limits<double>::infinity();
  constexpr double kMaxCondition = 1e6;  // amplifies round-off by about this much
  if (!(modal_condition_ <= kMaxCondition)) {
    std::ostringstream text;
    text << "diagonalize=True: the eigenvectors of Ad are nearly dependent (condition number "
         << modal_condition_ << " > " << kMaxCondition
         << "), so modal coordinates would lose accuracy; use diagonalize=False";
    throw ModelInvalid(text.str());
  }
  to_original_ = basis;
  to_modal_ = basis.partialPivLu().inverse();
  step_B_ = to_modal_ * Bd_;
  step_C_ = Cd_ * to_original_;
  store_blocks(lambda, *blocks);
  spectral_radius_ = block_spectral_radius(lambda, *blocks);
  diagonalized_ = true;
}

Eigen::VectorXd StateSpaceKernel::state() const {
  if (diagonalized_) return to_original_ * x_;
  return x_;
}

void StateSpaceKernel::propagate_blocks() noexcept {
  const std::size_t count = block_first_.size();
  for (std::size_t b = 0; b < count; ++b) {
    const Eigen::Index i = block_first_[b];
    const Eigen::Index j = block_second_[b];
    if (j < 0) {
      x_next_[i] = block_a11_[b] * x_[i];
    } else {
      const double xi = x_[i], xj = x_[j];
      x_next_[i] = block_a11_[b] * xi + block_a12_[b] * xj;
      x_next_[j] = block_a21_[b] * xi + block_a22_[b] * xj;
    }
  }
}

void StateSpaceKernel::step(const double* u, double* y) noexcept {
  // Copy u first: y may alias u, and a contiguous copy keeps the products simple.
  u_work_ = Eigen::Map<const Eigen::VectorXd>(u, u_work_.size());
  Eigen::Map<Eigen::VectorXd> y_out(y, Cd_.rows());
  y_out.noalias() = step_C_ * x_;
  y_out.noalias() += Dd_ * u_work_;
  if (modal_) {
    propagate_blocks();
  } else {
    x_next_.noalias() = Ad_ * x_;
  }
  x_next_.noalias() += step_B_ * u_work_;
  x_.swap(x_next_);  // swaps buffers, no copy, no allocation
}

void StateSpaceKernel::run(const double* U, Eigen::Index n_steps, double* Y) noexcept {
  const Eigen::Index m = n_inputs(), p = n_outputs();
  for (Eigen::Index k = 0; k < n_steps; ++k) {
    step(U + k * m, Y + k * p);
  }
}

void StateSpaceKernel::reset() noexcept { x_.setZero(); }

void StateSpaceKernel::set_state(const Eigen::Ref<const Eigen::VectorXd>& x) {
  if (x.size() != x_.size()) {
    throw ArgumentInvalid("state must have shape (n_states,) = (" + std::to_string(x_.size()) +
                          ",); got " + std::to_string(x.size()) + " values");
  }
  for (Eigen::Index i = 0; i < x.size(); ++i) {
    if (!std::isfinite(x[i])) {
      throw ArgumentInvalid("state must hold finite numbers; found " + std::to_string(x[i]) +
                            " at [" + std::to_string(i) + "]");
    }
  }
  if (diagonalized_) {
    x_.noalias() = to_modal_ * x;
  } else {
    x_ = x;
  }
}

}  // namespace rtdsst
