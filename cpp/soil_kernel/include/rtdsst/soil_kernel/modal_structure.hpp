// Detection of a state matrix that is block-diagonal with blocks of size <= 2.
#pragma once

#include <Eigen/Core>
#include <optional>
#include <vector>

namespace rtdsst {

/// One diagonal block of the state matrix: states ``first`` and ``second``
/// (``second == -1`` for a 1x1 block).
struct StateBlock {
  Eigen::Index first;
  Eigen::Index second;
};

/// Partition the states into coupled groups from the exact non-zero pattern of
/// ``matrix`` (entry (i, j) != 0 couples i and j). Returns the blocks if every
/// group has at most two states (a modal model, in any state ordering, e.g.
/// [q; qdot] or interleaved), otherwise nothing.
std::optional<std::vector<StateBlock>> find_small_blocks(const Eigen::MatrixXd& matrix);

/// Spectral radius of a matrix that is block-diagonal on ``blocks`` (2x2 closed form).
double block_spectral_radius(const Eigen::MatrixXd& matrix,
                             const std::vector<StateBlock>& blocks);

}  // namespace rtdsst
