"""Eight-node hexahedron (trilinear, 3 DOF a node): batched element matrices.

Full 2 x 2 x 2 Gauss integration. Node order: the usual one of the reference cube
[-1, 1]^3, bottom face (zeta = -1) counter-clockwise then the top face::

    0 (-1,-1,-1)  1 (+1,-1,-1)  2 (+1,+1,-1)  3 (-1,+1,-1)
    4 (-1,-1,+1)  5 (+1,-1,+1)  6 (+1,+1,+1)  7 (-1,+1,+1)

Element DOF ``3 a + c`` is node ``a``, direction ``c`` (x, y, z). Everything is
vectorised over elements (leading axis ``e``) with :func:`numpy.einsum`.
"""

from __future__ import annotations

import numpy as np

from rtdsst.errors import ModelError

#: Natural coordinates of the 8 nodes, (8, 3).
NODE_XI = np.array(
    [[-1, -1, -1], [1, -1, -1], [1, 1, -1], [-1, 1, -1],
     [-1, -1, 1], [1, -1, 1], [1, 1, 1], [-1, 1, 1]],
    dtype=float,
)

_G = 1.0 / np.sqrt(3.0)
#: The 8 Gauss points (all weights 1), (8, 3).
GAUSS_XI = NODE_XI * _G


def shape_functions(xi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Shape functions and their natural derivatives at points ``xi`` (g, 3).

    Returns
    -------
    N : (g, 8)
    dN : (g, 8, 3), dN[g, a, i] = dN_a / dxi_i
    """
    xi = np.atleast_2d(xi)
    f = 1.0 + xi[:, None, :] * NODE_XI[None, :, :]          # (g, 8, 3): 1 + xi_i xi_a,i
    N = 0.125 * f.prod(axis=2)
    dN = np.empty(f.shape)
    for i in range(3):
        others = [j for j in range(3) if j != i]
        dN[:, :, i] = 0.125 * NODE_XI[None, :, i] * f[:, :, others[0]] * f[:, :, others[1]]
    return N, dN


def isotropic_elasticity(youngs_modulus: np.ndarray, poisson_ratio: np.ndarray) -> np.ndarray:
    """Isotropic elasticity matrices (e, 6, 6), Voigt order xx, yy, zz, yz, xz, xy (engineering shear) [Pa]."""
    E = np.asarray(youngs_modulus, dtype=float).reshape(-1)
    nu = np.asarray(poisson_ratio, dtype=float).reshape(-1)
    lam = E * nu / ((1.0 + nu) * (1.0 - 2.0 * nu))
    mu = E / (2.0 * (1.0 + nu))
    D = np.zeros((E.size, 6, 6))
    D[:, :3, :3] = lam[:, None, None]
    idx = np.arange(6)
    D[:, idx, idx] += np.where(idx < 3, 2.0, 1.0)[None, :] * mu[:, None]
    return D


def strain_displacement(dNdx: np.ndarray) -> np.ndarray:
    """B matrices (..., 6, 24) from physical shape-function derivatives (..., 8, 3)."""
    B = np.zeros(dNdx.shape[:-2] + (6, 24))
    nx, ny, nz = dNdx[..., 0], dNdx[..., 1], dNdx[..., 2]
    B[..., 0, 0::3] = nx
    B[..., 1, 1::3] = ny
    B[..., 2, 2::3] = nz
    B[..., 3, 1::3] = nz
    B[..., 3, 2::3] = ny
    B[..., 4, 0::3] = nz
    B[..., 4, 2::3] = nx
    B[..., 5, 0::3] = ny
    B[..., 5, 1::3] = nx
    return B


def element_matrices(
    coords: np.ndarray,
    youngs_modulus: np.ndarray,
    poisson_ratio: np.ndarray,
    density: np.ndarray,
    *,
    lumped_mass: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """Stiffness and mass of many hexahedra at once.

    Parameters
    ----------
    coords : (e, 8, 3) node coordinates [m], node order as in the module docstring.
    youngs_modulus, poisson_ratio, density : (e,) or scalars [Pa], [-], [kg/m^3].
    lumped_mass : bool
        False: consistent mass. True: row-sum lumped (diagonal; positive for the trilinear hexahedron).

    Returns
    -------
    Ke : (e, 24, 24) [N/m]
    Me : (e, 24, 24) [kg]
    """
    X = np.asarray(coords, dtype=float)
    if X.ndim != 3 or X.shape[1:] != (8, 3):
        raise ModelError(f"hexahedra: coords must have shape (e, 8, 3), got {X.shape}")
    ne = X.shape[0]
    E = np.broadcast_to(np.asarray(youngs_modulus, dtype=float), (ne,))
    nu = np.broadcast_to(np.asarray(poisson_ratio, dtype=float), (ne,))
    rho = np.broadcast_to(np.asarray(density, dtype=float), (ne,))
    N, dN = shape_functions(GAUSS_XI)                      # (g, 8), (g, 8, 3)
    J = np.einsum("gai,eaj->egij", dN, X)                  # J_ij = dx_j / dxi_i
    detJ = np.linalg.det(J)                                # (e, g)
    if np.any(detJ <= 0.0):
        bad = int(np.flatnonzero((detJ <= 0.0).any(axis=1))[0])
        raise ModelError(f"hexahedra: element {bad} is inverted or degenerate (det J <= 0)")
    dNdx = np.einsum("egij,gaj->egai", np.linalg.inv(J), dN)
    B = strain_displacement(dNdx)                          # (e, g, 6, 24)
    D = isotropic_elasticity(E, nu)
    Ke = np.einsum("egki,ekl,eglj,eg->eij", B, D, B, detJ, optimize=True)
    Ms = np.einsum("ga,gb,eg,e->eab", N, N, detJ, rho)     # scalar mass (e, 8, 8)
    if lumped_mass:
        Ms = np.einsum("eab,ab->eab", Ms.sum(axis=2)[:, :, None] * np.ones((1, 1, 8)), np.eye(8))
    Me = np.einsum("eab,cd->eacbd", Ms, np.eye(3)).reshape(ne, 24, 24)
    Ke = 0.5 * (Ke + Ke.transpose(0, 2, 1))
    return Ke, Me
