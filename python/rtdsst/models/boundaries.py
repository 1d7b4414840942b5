"""Viscoelastic (spring-dashpot) artificial boundary on the lateral faces of the soil box.

Liu Jingbo et al. (2006), 3-D viscous-spring boundary: per boundary node with
tributary area A (a quarter of each adjacent element face, so interfaces between
layers get the right mix of materials)::

    K_N = alpha_N * G / R * A      K_T = alpha_T * G / R * A      [N/m]
    C_N = rho * c_p * A            C_T = rho * c_s * A            [N s/m]

N is the face normal, T the two in-plane directions. R is the distance from the wave
source to the boundary: here the perpendicular distance from the foundation centre
(the scatterer) to the face, i.e. length_x / 2 for the x faces and width_y / 2 for
the y faces. The springs and dashpots tie the boundary to the bedrock frame (the
motion is relative to the base).
"""

from __future__ import annotations

import numpy as np

from rtdsst.models.soil_mesh import SoilGrid


def lateral_faces(grid: SoilGrid):
    """Yield (normal axis, side 0/1, element indices (k, j, i) on the face, quad node numbers (f, 4), areas (f,))."""
    nx, ny, nz = grid.shape
    dx, dy, dz = np.diff(grid.x), np.diff(grid.y), np.diff(grid.z)
    K, J = np.meshgrid(np.arange(nz), np.arange(ny), indexing="ij")
    K, J = K.ravel(), J.ravel()
    for side, i_el, i_node in ((0, 0, 0), (1, nx - 1, nx)):
        nodes = np.column_stack([grid.node_index(i_node, J + b, K + c) for b in (0, 1) for c in (0, 1)])
        yield 0, side, (K, J, np.full_like(K, i_el)), nodes, dy[J] * dz[K]
    K, I = np.meshgrid(np.arange(nz), np.arange(nx), indexing="ij")
    K, I = K.ravel(), I.ravel()
    for side, j_el, j_node in ((0, 0, 0), (1, ny - 1, ny)):
        nodes = np.column_stack([grid.node_index(I + a, j_node, K + c) for a in (0, 1) for c in (0, 1)])
        yield 1, side, (K, np.full_like(K, j_el), I), nodes, dx[I] * dz[K]


def source_distances(grid: SoilGrid) -> dict[tuple[int, int], float]:
    """R [m] for each face (axis, side): perpendicular distance from the foundation centre."""
    xc, yc = 0.5 * (grid.x[0] + grid.x[-1]), 0.5 * (grid.y[0] + grid.y[-1])
    return {
        (0, 0): xc - grid.x[0], (0, 1): grid.x[-1] - xc,
        (1, 0): yc - grid.y[0], (1, 1): grid.y[-1] - yc,
    }


def viscoelastic_boundary(grid: SoilGrid, materials: dict, alpha_normal: float, alpha_tangential: float,
                          source_distance: float = 0.0):
    """Diagonal springs and dashpots of the lateral boundary, per DOF of the full grid.

    Parameters
    ----------
    grid : the soil grid.
    materials : dict with arrays indexed by material id: ``G`` [Pa], ``rho`` [kg/m^3],
        ``cp``, ``cs`` [m/s].
    alpha_normal, alpha_tangential : Liu et al. coefficients (3-D: 1.33, 0.67).
    source_distance : R [m] for every face; 0: the perpendicular distance from the
        foundation centre to each face (:func:`source_distances`).

    Returns
    -------
    k_diag, c_diag : (3 * n_nodes,) spring stiffness [N/m] and dashpot [N s/m] per DOF
        (DOF 3 * node + direction).
    """
    n = 3 * grid.n_nodes
    k_diag, c_diag = np.zeros(n), np.zeros(n)
    R = source_distances(grid)
    if source_distance > 0.0:
        R = {face: float(source_distance) for face in R}
    for axis, side, (K, J, I), nodes, area in lateral_faces(grid):
        mat = grid.material[K, J, I]
        G, rho = materials["G"][mat], materials["rho"][mat]
        quarter = 0.25 * area
        for direction in range(3):
            if direction == axis:
                k = alpha_normal * G / R[axis, side] * quarter
                c = rho * materials["cp"][mat] * quarter
            else:
                k = alpha_tangential * G / R[axis, side] * quarter
                c = rho * materials["cs"][mat] * quarter
            dofs = 3 * nodes + direction
            np.add.at(k_diag, dofs, k[:, None])
            np.add.at(c_diag, dofs, c[:, None])
    return k_diag, c_diag
