"""Soil columns of hexahedra against the analytic shear-beam frequencies (independent references)."""

import numpy as np
import pytest
import scipy.linalg as la
from scipy.optimize import brentq

from rtdsst.models.soil_fe import assemble_grid
from rtdsst.models.soil_mesh import SoilGrid


def _column(thicknesses, n_per_layer, materials):
    """A one-element-wide column (1 m x 1 m), layers top down, as a SoilGrid."""
    dz = np.concatenate([np.full(n, t / n) for t, n in zip(thicknesses, n_per_layer)])   # top down
    z = np.concatenate([[0.0], -np.cumsum(dz)])[::-1].copy()
    mat_top_down = np.concatenate([np.full(n, i + 1) for i, n in enumerate(n_per_layer)])
    material = mat_top_down[::-1].reshape(-1, 1, 1)
    return SoilGrid(np.array([0.0, 1.0]), np.array([0.0, 1.0]), z, material,
                    ((0, 0), (0, 0), (len(z) - 1, len(z) - 1)), 1.0, tuple(thicknesses))


def _table(layers):
    E = np.array([0.0] + [l[0] for l in layers])
    nu = np.array([0.3] + [l[1] for l in layers])
    rho = np.array([1.0] + [l[2] for l in layers])
    return {"E": E, "nu": nu, "rho": rho}


def _laterally_constrained_frequencies(grid, table, k=3):
    """Lowest frequencies [Hz] with a fixed base and only x motion (u_y = u_z = 0): simple shear."""
    K, M, _ = assemble_grid(grid, table)
    n_nodes = grid.n_nodes
    base = np.arange(4)             # z index 0 is the bottom (node numbers 0..3)
    x_dofs = 3 * np.setdiff1d(np.arange(n_nodes), base)
    Kx = K[x_dofs][:, x_dofs].toarray()
    Mx = M[x_dofs][:, x_dofs].toarray()
    w2 = la.eigh(Kx, Mx, eigvals_only=True)
    return np.sqrt(w2[:k]) / (2 * np.pi)


def test_homogeneous_column_matches_vs_over_4h():
    E, nu, rho, H = 5.0e7, 0.35, 1900.0, 15.0
    grid = _column([H], [40], None)
    f = _laterally_constrained_frequencies(grid, _table([(E, nu, rho)]))
    vs = np.sqrt(E / (2 * (1 + nu)) / rho)
    f_exact = vs / (4 * H) * np.array([1, 3, 5])
    assert f[0] == pytest.approx(f_exact[0], rel=0.005)
    assert f[1] == pytest.approx(f_exact[1], rel=0.01)


def _layered_shear_frequencies(layers, thicknesses, f_max):
    """Roots of the 1-D layered shear column (free top, fixed base), by the transfer matrix."""
    def base_displacement(f):
        w = 2 * np.pi * f
        state = np.array([1.0, 0.0])            # (u, tau) at the free surface
        for (E, nu, rho), h in zip(layers, thicknesses):
            G = E / (2 * (1 + nu))
            k = w / np.sqrt(G / rho)
            state = np.array([[np.cos(k * h), np.sin(k * h) / (G * k)],
                              [-G * k * np.sin(k * h), np.cos(k * h)]]) @ state
        return state[0]
    fs = np.linspace(0.05, f_max, 4000)
    v = np.array([base_displacement(f) for f in fs])
    return np.array([brentq(base_displacement, fs[i], fs[i + 1]) for i in np.flatnonzero(v[:-1] * v[1:] < 0)])


def test_layered_column_matches_transfer_matrix_roots():
    # the paper's three layers (Table 1) with the assumed Poisson's ratios
    layers = [(2.11e7, 0.35, 1730.0), (5.64e7, 0.35, 1950.0), (3.37e8, 0.30, 2030.0)]
    thicknesses = [3.6, 8.4, 3.0]
    grid = _column(thicknesses, [24, 40, 12], None)
    f = _laterally_constrained_frequencies(grid, _table(layers))
    exact = _layered_shear_frequencies(layers, thicknesses, 8.0)
    assert f[0] == pytest.approx(exact[0], rel=0.005)
    assert f[1] == pytest.approx(exact[1], rel=0.01)
