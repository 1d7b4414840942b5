"""Single hexahedron against properties every correct element has (independent of this code)."""

import numpy as np
import pytest

from rtdsst.errors import ModelError
from rtdsst.models.hexahedra import NODE_XI, element_matrices, isotropic_elasticity

E, NU, RHO = 2.0e7, 0.3, 1800.0


def _affine_hex():
    A = np.array([[1.2, 0.3, 0.1], [0.0, 0.9, 0.2], [0.1, 0.0, 0.7]])
    return NODE_XI @ A.T + np.array([3.0, -1.0, 2.0]), 8.0 * abs(np.linalg.det(A))


def _distorted_hex():
    X = 0.5 * (NODE_XI + 1.0) * np.array([2.0, 1.5, 1.0])
    X[6] += [0.3, 0.2, 0.15]   # non-affine: one corner pulled out
    X[1] += [0.1, -0.1, 0.0]
    return X


@pytest.mark.parametrize("coords", [_affine_hex()[0], _distorted_hex()])
def test_six_rigid_body_modes_have_zero_energy(coords):
    K, _ = element_matrices(coords[None], E, NU, RHO)
    w = np.linalg.eigvalsh(K[0])
    scale = w.max()
    assert np.all(np.abs(w[:6]) < 1e-10 * scale)
    assert w[6] > 1e-4 * scale      # exactly six: no spurious zero-energy (hourglass) mode
    # the six rigid motions themselves: translations and small rotations
    c = coords - coords.mean(axis=0)
    rigid = [np.tile(np.eye(3)[i], 8) for i in range(3)]
    for axis in range(3):
        omega = np.eye(3)[axis]
        rigid.append(np.cross(omega, c).ravel())
    for u in rigid:
        assert np.linalg.norm(K[0] @ u) < 1e-9 * scale * np.linalg.norm(u)


def test_patch_test_uniform_strain_energy():
    coords, volume = _affine_hex()
    strain = np.array([1e-3, -2e-4, 5e-4, 3e-4, -1e-4, 2e-4])      # xx yy zz, engineering yz xz xy
    e = strain
    grad = np.array([[e[0], e[5] / 2, e[4] / 2], [e[5] / 2, e[1], e[3] / 2], [e[4] / 2, e[3] / 2, e[2]]])
    u = (coords @ grad.T).ravel()        # linear displacement field u = eps x
    K, _ = element_matrices(coords[None], E, NU, RHO)
    lam, mu = E * NU / ((1 + NU) * (1 - 2 * NU)), E / (2 * (1 + NU))
    sigma = lam * np.trace(grad) * np.eye(3) + 2 * mu * grad            # Hooke's law, by hand
    energy_exact = volume * np.sum(sigma * grad)                       # 2 x strain energy
    assert u @ K[0] @ u == pytest.approx(energy_exact, rel=1e-10)


def test_mass_sums_to_rho_v_consistent_and_lumped():
    coords, volume = _affine_hex()
    for lumped in (False, True):
        _, M = element_matrices(coords[None], E, NU, RHO, lumped_mass=lumped)
        ux = np.tile([1.0, 0.0, 0.0], 8)
        assert ux @ M[0] @ ux == pytest.approx(RHO * volume, rel=1e-12)
        assert np.all(np.linalg.eigvalsh(M[0]) > 0.0)
    _, M = element_matrices(coords[None], E, NU, RHO, lumped_mass=True)
    assert np.count_nonzero(M[0] - np.diag(np.diag(M[0]))) == 0


def test_cube_under_uniaxial_stress_matches_youngs_modulus():
    # unit cube, base nodes held on rollers, a uniform pressure p on top: strain = p / E
    coords = 0.5 * (NODE_XI + 1.0)
    K = element_matrices(coords[None], E, NU, RHO)[0][0]
    p = 1.0e4
    f = np.zeros(24)
    top = np.flatnonzero(coords[:, 2] == 1.0)
    f[3 * top + 2] = -p / 4
    fixed = [3 * 0, 3 * 0 + 1, 3 * 0 + 2, 3 * 1 + 1, 3 * 1 + 2, 3 * 3 + 2, 3 * 2 + 2, 3 * 3 + 0]
    free = np.setdiff1d(np.arange(24), fixed)
    u = np.zeros(24)
    u[free] = np.linalg.solve(K[np.ix_(free, free)], f[free])
    assert u[3 * top + 2] == pytest.approx(np.full(4, -p / E), rel=1e-10)
    assert u[3 * 1 + 0] == pytest.approx(NU * p / E, rel=1e-10)     # lateral expansion


def test_elasticity_matrix_shear_entry_is_g():
    D = isotropic_elasticity(E, NU)[0]
    assert D[3, 3] == pytest.approx(E / (2 * (1 + NU)))


def test_inverted_element_is_rejected():
    coords = 0.5 * (NODE_XI + 1.0)
    with pytest.raises(ModelError, match="inverted"):
        element_matrices(coords[None, [4, 5, 6, 7, 0, 1, 2, 3]], E, NU, RHO)
