#include "rtdsst/soil_kernel/modal_structure.hpp"

#include <algorithm>
#include <cmath>
#include <numeric>

namespace rtdsst {

namespace {

// Union-find root with path halving.
Eigen::Index find_root(std::vector<Eigen::Index>& parent, Eigen::Index i) {
  while (parent[i] != i) {
    parent[i] = parent[parent[i]];
    i = parent[i];
  }
  return i;
}

}  // namespace

std::optional<std::vector<StateBlock>> find_small_blocks(const Eigen::MatrixXd& matrix) {
  const Eigen::Index n = matrix.rows();
  std::vector<Eigen::Index> parent(n), size(n, 1);
  std::iota(parent.begin(), parent.end(), Eigen::Index{0});
  for (Eigen::Index j = 0; j < n; ++j) {
    for (Eigen::Index i = 0; i < n; ++i) {
      if (i == j || matrix(i, j) == 0.0) continue;
      Eigen::Index ri = find_root(parent, i), rj = find_root(parent, j);
      if (ri == rj) continue;
      if (size[ri] + size[rj] > 2) return std::nullopt;  // a group of 3+: not modal
      parent[rj] = ri;
      size[ri] += size[rj];
    }
  }
  std::vector<StateBlock> blocks;
  std::vector<Eigen::Index> block_of_root(n, -1);
  for (Eigen::Index i = 0; i < n; ++i) {
    const Eigen::Index root = find_root(parent, i);
    if (block_of_root[root] < 0) {
      block_of_root[root] = static_cast<Eigen::Index>(blocks.size());
      blocks.push_back({i, -1});
    } else {
      blocks[block_of_root[root]].second = i;
    }
  }
  return blocks;
}

double block_spectral_radius(const Eigen::MatrixXd& matrix,
                             const std::vector<StateBlock>& blocks) {
  double radius = 0.0;
  for (const StateBlock& block : blocks) {
    const Eigen::Index i = block.first;
    if (block.second < 0) {
      radius = std::max(radius, std::abs(matrix(i, i)));
      continue;
    }
    const Eigen::Index j = block.second;
    const double half_trace = 0.5 * (matrix(i, i) + matrix(j, j));
    const double det = matrix(i, i) * matrix(j, j) - matrix(i, j) * matrix(j, i);
    const double discriminant = half_trace * half_trace - det;
    if (discriminant < 0.0) {
      radius = std::max(radius, std::sqrt(det));  // complex pair: |lambda|^2 = det
    } else {
      const double root = std::sqrt(discriminant);
      radius = std::max({radius, std::abs(half_trace + root), std::abs(half_trace - root)});
    }
  }
  return radius;
}

}  // namespace rtdsst
