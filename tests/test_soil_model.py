"""The built soil model: boundary totals, mesh rule, rigid foundation, SoilModel validation."""

import numpy as np
import pytest
import scipy.sparse as sp

from rtdsst.config.schema import BoundarySpec, FoundationSpec, MeshSpec, SoilLayer, SoilSpec
from rtdsst.errors import ModelError
from rtdsst.models.boundaries import viscoelastic_boundary
from rtdsst.models.soil_fe import build_soil_model, material_table
from rtdsst.models.soil_mesh import build_grid
from rtdsst.models.soil_model import SoilModel


def small_soil(**kw):
    layers = (SoilLayer("a", 2.0, 2.0e7, 1800.0, 0.3), SoilLayer("b", 4.0, 8.0e7, 1900.0, 0.35))
    args = dict(length_x=12.0, width_y=8.0, layers=layers, rayleigh_frequencies=(3.0, 15.0),
                mesh=MeshSpec(max_frequency=8.0, max_element_size=2.0))
    args.update(kw)
    return SoilSpec(**args), FoundationSpec(length_x=2.0, width_y=2.0, height=0.5)


@pytest.fixture(scope="module")
def small_model():
    return build_soil_model(*small_soil())


def test_boundary_totals_equal_formula_times_face_area():
    soil, fnd = small_soil()
    grid = build_grid(soil, fnd)
    mats = material_table(soil, fnd)
    aN, aT = 1.33, 0.67
    k, c = viscoelastic_boundary(grid, mats, aN, aT)
    Lx, Wy = soil.length_x, soil.width_y
    Rx, Ry = Lx / 2, Wy / 2
    kx = ky = kz = cx = cy = cz = 0.0
    for layer in soil.layers:
        E, nu, rho, h = layer.youngs_modulus, layer.poisson_ratio, layer.density, layer.thickness
        G = E / (2 * (1 + nu))
        cs = np.sqrt(G / rho)
        cp = np.sqrt(E * (1 - nu) / ((1 + nu) * (1 - 2 * nu)) / rho)
        Ax, Ay = Wy * h, Lx * h        # one x face, one y face
        kx += 2 * aN * G / Rx * Ax + 2 * aT * G / Ry * Ay
        ky += 2 * aT * G / Rx * Ax + 2 * aN * G / Ry * Ay
        kz += 2 * aT * G / Rx * Ax + 2 * aT * G / Ry * Ay
        cx += 2 * rho * cp * Ax + 2 * rho * cs * Ay
        cy += 2 * rho * cs * Ax + 2 * rho * cp * Ay
        cz += 2 * rho * cs * (Ax + Ay)
    assert k[0::3].sum() == pytest.approx(kx, rel=1e-12)
    assert k[1::3].sum() == pytest.approx(ky, rel=1e-12)
    assert k[2::3].sum() == pytest.approx(kz, rel=1e-12)
    assert c[0::3].sum() == pytest.approx(cx, rel=1e-12)
    assert c[1::3].sum() == pytest.approx(cy, rel=1e-12)
    assert c[2::3].sum() == pytest.approx(cz, rel=1e-12)
    # only boundary nodes carry springs
    coords = grid.node_coordinates()
    interior = ((coords[:, 0] > 0) & (coords[:, 0] < Lx) & (coords[:, 1] > 0) & (coords[:, 1] < Wy))
    assert np.all(k.reshape(-1, 3)[interior] == 0.0)


def test_mesh_follows_the_element_size_rule_and_interfaces():
    soil, fnd = small_soil()
    grid = build_grid(soil, fnd)
    vs = [np.sqrt(l.youngs_modulus / (2 * (1 + l.poisson_ratio)) / l.density) for l in soil.layers]
    h = [min(0.2 * v / 8.0, 2.0) for v in vs]
    dx, dy, dz = np.diff(grid.x), np.diff(grid.y), np.diff(grid.z)
    assert max(dx.max(), dy.max()) <= min(h) + 1e-12
    for z_interface in (0.0, -0.5, -2.0, -6.0):       # surface, foundation base, layer interface, base
        assert np.min(np.abs(grid.z - z_interface)) < 1e-9
    for x_edge in (5.0, 7.0):
        assert np.min(np.abs(grid.x - x_edge)) < 1e-9
    for y_edge in (3.0, 5.0):
        assert np.min(np.abs(grid.y - y_edge)) < 1e-9
    zc = 0.5 * (grid.z[1:] + grid.z[:-1])
    for k, z in enumerate(zc):
        layer_h = h[0] if z > -2.0 else h[1]
        assert dz[k] <= layer_h + 1e-12
    sizes = np.stack(np.meshgrid(dx, dy, dz, indexing="ij"), axis=-1).reshape(-1, 3)
    assert (sizes.max(axis=1) / sizes.min(axis=1)).max() <= soil.mesh.max_aspect_ratio + 1e-9


def test_built_model_structure(small_model):
    m = small_model
    n = m.n_dofs
    assert m.K.shape == m.M.shape == m.C.shape == (n, n)
    assert abs(m.K - m.K.T).max() <= 1e-9 * abs(m.K).max()
    assert m.iota[m.dof_h] == 1.0 and m.iota[m.dof_phi] == 0.0
    assert m.iota.sum() == (n - 6) / 3 + 1
    assert m.metadata["claimed_frequency_hz"] >= 8.0
    with pytest.raises(ValueError):
        m.iota[0] = 5.0
    with pytest.raises(ValueError):
        m.K.data[0] = 1.0


def test_rigid_foundation_master_kinematics(small_model):
    """Mass of the foundation block seen by the master: rigid translation and rocking about the pivot.

    The master's mass rows hold the foundation block (rho V) plus the consistent-mass share of
    the neighbouring soil elements; for a lumped model the foundation's own part is exact:
    M[h, h] >= rho_f V_f and the rocking inertia >= the block's moment of inertia about the
    top edge line, I = m (a^2 + h^2 / 3 ...) computed by hand below.
    """
    soil, fnd = small_soil()
    m = build_soil_model(soil, fnd, lumped_mass=True)
    mass_f = fnd.density * fnd.length_x * fnd.width_y * fnd.height
    I_f = mass_f * (fnd.length_x ** 2 / 12 + fnd.height ** 2 / 3)    # about y through the top centre
    assert m.M[m.dof_h, m.dof_h] >= mass_f
    assert m.M[m.dof_phi, m.dof_phi] >= I_f
    # coupling term: a rocking of the block moves its centre of mass by -h/2 phi in x
    assert m.M[m.dof_h, m.dof_phi] < 0.0


def test_rocking_sign_convention(small_model):
    """A positive moment about +y at the pivot rocks the foundation with positive phi."""
    import scipy.sparse.linalg as sla
    m = small_model
    f = np.zeros(m.n_dofs)
    f[m.dof_phi] = 1.0e6
    u = sla.spsolve(sp.csc_matrix(m.K), f)
    assert u[m.dof_phi] > 0.0
    f = np.zeros(m.n_dofs)
    f[m.dof_h] = 1.0e6
    u = sla.spsolve(sp.csc_matrix(m.K), f)
    assert u[m.dof_h] > 0.0
    # a push at the top of the embedded block: its base is held by the soil, the top leads:
    # u_x(z) = u_h + phi (z - 0) is larger at z = 0 than at the base (z < 0), so phi > 0
    assert u[m.dof_phi] > 0.0


def test_fixed_lateral_boundary_is_stiffer(small_model):
    soil, fnd = small_soil(boundary=BoundarySpec(kind="fixed"))
    fixed = build_soil_model(soil, fnd)
    assert fixed.n_dofs < small_model.n_dofs
    f1 = sp.linalg.spsolve(sp.csc_matrix(fixed.K), fixed.M @ fixed.iota)[fixed.dof_h]
    f2 = sp.linalg.spsolve(sp.csc_matrix(small_model.K), small_model.M @ small_model.iota)[small_model.dof_h]
    assert 0.0 < f1 < f2


def test_progress_callback_reaches_one():
    calls = []
    build_soil_model(*small_soil(), progress=lambda stage, fraction: calls.append((stage, fraction)))
    fractions = [f for _, f in calls]
    assert fractions == sorted(fractions) and fractions[-1] == 1.0


def _tiny(**over):
    K = np.array([[4.0, -2.0, 0.0], [-2.0, 4.0, -1.0], [0.0, -1.0, 3.0]])
    args = dict(K=K, M=np.eye(3), C=0.01 * K, iota=[1.0, 1.0, 0.0], dof_h=1, dof_phi=2)
    args.update(over)
    return args


@pytest.mark.parametrize("over, message", [
    ({"K": np.ones((3, 2))}, "square"),
    ({"M": np.eye(4)}, "shape"),
    ({"K": np.array([[4.0, -1.0, 0.0], [-2.0, 4.0, -1.0], [0.0, -1.0, 3.0]])}, "not symmetric"),
    ({"M": np.diag([1.0, 0.0, 1.0])}, "positive diagonal"),
    ({"K": np.diag([1.0, np.nan, 1.0])}, "NaN"),
    ({"iota": [1.0, 1.0]}, "iota"),
    ({"dof_h": 3}, "dof_h"),
    ({"dof_phi": 1}, "same DOF"),
    ({"iota": [1.0, 0.0, 0.0]}, "expected 1"),
])
def test_soil_model_rejects_bad_input(over, message):
    with pytest.raises(ModelError, match=message):
        SoilModel(**_tiny(**over))


def test_soil_model_accepts_tiny_model():
    m = SoilModel(**_tiny())
    assert m.n_dofs == 3 and m.total_x_mass == pytest.approx(2.0)


def test_nested_dissection_order_is_a_permutation_with_separator_last():
    from rtdsst.models.ordering import grid_nested_dissection
    order = grid_nested_dissection(9, 5, 4, leaf=8)
    assert np.array_equal(np.sort(order), np.arange(9 * 5 * 4))
    # the first separator is the middle x plane (i = 4): its nodes come last
    last = order[-5 * 4:]
    assert np.all(last % 9 == 4)
