"""Kinematic constraints of the soil model (soil.kinematics, soil.boundary.tie) and the boundary options.

References: the 1-D layered shear column (transfer-matrix roots, independent of the FE code),
the analytic Liu et al. spring totals, and the plain 3-D model's matrices with the removed
DOFs struck out by hand.
"""

import dataclasses as dc

import numpy as np
import pytest
import scipy.sparse as sp

from _column import layered_column_f1
from _eigen import lowest_modes
from rtdsst.config.schema import BoundarySpec, FoundationSpec, MeshSpec, SoilLayer, SoilSpec
from rtdsst.models.boundaries import viscoelastic_boundary
from rtdsst.models.constraints import dof_selection
from rtdsst.models.soil_fe import build_soil_model, material_table
from rtdsst.models.soil_mesh import build_grid

LAYERS = (SoilLayer("a", 2.0, 2.0e7, 1800.0, 0.3), SoilLayer("b", 4.0, 8.0e7, 1900.0, 0.35))


def soil_spec(kinematics="3d", kind="viscoelastic", tie="none", source_distance=0.0, mesh=None, **kw):
    args = dict(length_x=12.0, width_y=8.0, layers=LAYERS, rayleigh_frequencies=(3.0, 15.0),
                mesh=mesh or MeshSpec(max_frequency=8.0, max_element_size=2.0), kinematics=kinematics,
                boundary=BoundarySpec(kind=kind, tie=tie, source_distance=source_distance))
    args.update(kw)
    return SoilSpec(**args)


FOUNDATION = FoundationSpec(length_x=2.0, width_y=2.0, height=0.5)


def lowest(model, k=4):
    w2, V = lowest_modes(model.K, model.M, k)
    Miota = model.M @ model.iota
    part = (V.T @ Miota) ** 2 / np.einsum("ij,ij->j", V, model.M @ V) / model.total_x_mass
    return np.sqrt(w2) / (2 * np.pi), part


# -- dof_selection ---------------------------------------------------------------------------


def test_dof_selection_removes_and_ties():
    removed = np.array([False, True, False, False, True, False])
    S, rep = dof_selection(6, removed, [np.array([5, 2])])
    S = S.toarray()
    assert S.shape == (6, 3)
    np.testing.assert_array_equal(rep, [0, 2, 3])
    np.testing.assert_array_equal(S[[1, 4]], 0.0)            # removed: u = 0
    np.testing.assert_array_equal(S[:, 1], [0, 0, 1, 0, 0, 1])  # the group shares one column
    np.testing.assert_array_equal(S[0], [1, 0, 0])
    np.testing.assert_array_equal(S[3], [0, 0, 1])


@pytest.mark.parametrize("groups", [[np.array([1, 2])], [np.array([0, 2]), np.array([2, 3])]])
def test_dof_selection_refuses_bad_groups(groups):
    with pytest.raises(ValueError):
        dof_selection(4, np.array([False, True, False, False]), groups)


# -- constrained DOFs are really removed -------------------------------------------------------


@pytest.fixture(scope="module")
def models():
    out = {}
    for name, kw in {"3d": {}, "xz": dict(kinematics="xz"), "x-only": dict(kinematics="x-only"),
                     "3d-free": dict(kind="free"), "x-only-free": dict(kinematics="x-only", kind="free"),
                     "3d-tie": dict(tie="x-per-depth")}.items():
        out[name] = build_soil_model(soil_spec(**kw), FOUNDATION)
    return out


def _free_node_count(spec):
    grid = build_grid(spec, FOUNDATION)
    coords = grid.node_coordinates()
    (ix0, ix1), (iy0, iy1), (kz0, _) = grid.foundation_index
    rigid = ((coords[:, 0] >= grid.x[ix0] - 1e-9) & (coords[:, 0] <= grid.x[ix1] + 1e-9)
             & (coords[:, 1] >= grid.y[iy0] - 1e-9) & (coords[:, 1] <= grid.y[iy1] + 1e-9)
             & (coords[:, 2] >= grid.z[kz0] - 1e-9))
    base = np.isclose(coords[:, 2], grid.z[0])
    return int(np.count_nonzero(~rigid & ~base)), grid


def test_dof_counts(models):
    n_free, grid = _free_node_count(soil_spec())
    assert models["3d"].n_dofs == 3 * n_free + 6
    assert models["xz"].n_dofs == 2 * n_free + 3
    assert models["x-only"].n_dofs == n_free + 2
    # tie: one u_x per grid plane above the base for the whole lateral ring
    nx, ny = len(grid.x), len(grid.y)
    ring = 2 * (nx + ny) - 4
    assert models["3d-tie"].n_dofs == 3 * n_free + 6 - (len(grid.z) - 1) * (ring - 1)


def _keep(model_3d, kinematics):
    """The 3-D model's DOFs that survive the kinematics, struck out by hand."""
    master = model_3d.metadata["master_dofs"]
    n_body = master["ux"]
    body = np.arange(n_body)
    direction = body % 3
    if kinematics == "x-only":
        keep = body[direction == 0]
        masters = [master["ux"], master["ry"]]
    else:
        keep = body[direction != 1]
        masters = [master["ux"], master["uz"], master["ry"]]
    return np.concatenate([keep, masters])


@pytest.mark.parametrize("kinematics", ["x-only", "xz"])
def test_constrained_matrices_are_the_3d_ones_without_the_removed_dofs(models, kinematics):
    full, con = models["3d"], models[kinematics]
    keep = _keep(full, kinematics)
    for name in ("K", "M", "C"):
        a = getattr(full, name)[keep][:, keep]
        b = getattr(con, name)
        assert abs(a - b).max() <= 1e-9 * abs(a).max()
    np.testing.assert_array_equal(con.iota, full.iota[keep])
    assert con.dof_h == keep.tolist().index(full.dof_h)
    assert con.dof_phi == keep.tolist().index(full.dof_phi)
    assert con.total_x_mass == pytest.approx(full.total_x_mass, rel=1e-12)


def test_tied_model_sums_the_tied_rows(models):
    """Tying = S^T K S with S summing each plane's lateral x DOFs: check on K of the 3-D model."""
    full, tied = models["3d"], models["3d-tie"]
    spec = soil_spec()
    n_free, grid = _free_node_count(spec)
    # rebuild the groups by hand from the node coordinates of the free nodes
    coords = grid.node_coordinates()
    (ix0, ix1), (iy0, iy1), (kz0, _) = grid.foundation_index
    rigid = ((coords[:, 0] >= grid.x[ix0] - 1e-9) & (coords[:, 0] <= grid.x[ix1] + 1e-9)
             & (coords[:, 1] >= grid.y[iy0] - 1e-9) & (coords[:, 1] <= grid.y[iy1] + 1e-9)
             & (coords[:, 2] >= grid.z[kz0] - 1e-9))
    base = np.isclose(coords[:, 2], grid.z[0])
    free_coords = coords[~rigid & ~base]
    lateral = (np.isclose(free_coords[:, 0], 0) | np.isclose(free_coords[:, 0], spec.length_x)
               | np.isclose(free_coords[:, 1], 0) | np.isclose(free_coords[:, 1], spec.width_y))
    n = full.n_dofs
    columns = {}
    col_of = np.arange(n)
    for i in np.flatnonzero(lateral):
        z = round(float(free_coords[i, 2]), 9)
        col_of[3 * i] = columns.setdefault(z, 3 * i)
    kept = np.unique(col_of)
    S = sp.csr_matrix((np.ones(n), (np.arange(n), np.searchsorted(kept, col_of))), shape=(n, kept.size))
    K_ref, M_ref = (S.T @ full.K @ S).tocsc(), (S.T @ full.M @ S).tocsc()
    w2 = lowest_modes(K_ref, M_ref, 3, return_eigenvectors=False)
    f_tied, _ = lowest(tied, 3)
    np.testing.assert_allclose(np.sort(f_tied), np.sort(np.sqrt(w2)) / (2 * np.pi), rtol=1e-8)
    assert tied.n_dofs == kept.size


# -- physics against the 1-D column ------------------------------------------------------------


@pytest.mark.slow  # a 3-D box against the column (~16 s loaded)
def test_x_only_free_sides_is_the_1d_column():
    """x-only kinematics with free sides: a laterally uniform box is a 1-D shear column.

    The embedded foundation perturbs the mode locally; on a 40 m x 20 m plan its effect on the
    first frequency is far below the mesh error. Refining the mesh converges to the analytic root.
    """
    f_exact = layered_column_f1(LAYERS)
    errors = []
    for mesh in (MeshSpec(max_frequency=8.0, max_element_size=2.0), MeshSpec(max_frequency=16.0, max_element_size=1.0)):
        model = build_soil_model(soil_spec("x-only", "free", mesh=mesh, length_x=40.0, width_y=20.0), FOUNDATION)
        f, part = lowest(model, 2)
        errors.append(abs(f[0] - f_exact) / f_exact)
        assert part[0] > 0.6            # 1-D column: 8/pi^2 = 0.81 homogeneous, less when layered
    assert errors[1] < errors[0]
    assert errors[1] < 0.005


def test_tie_does_not_constrain_the_free_field_mode():
    """Lateral nodes of one depth share u_x: the uniform shear mode of the column is unchanged."""
    f_exact = layered_column_f1(LAYERS)
    spec = soil_spec("x-only", "free", tie="x-per-depth", length_x=40.0, width_y=20.0)
    f, _ = lowest(build_soil_model(spec, FOUNDATION), 2)
    assert f[0] == pytest.approx(f_exact, rel=0.01)


def test_free_sides_3d_box_is_softer_than_the_column_and_springs_stiffen(models):
    """Free sides let the box bend (3-D) below the 1-D column; springs to the bedrock stiffen it."""
    f_exact = layered_column_f1(LAYERS)
    f_free, p_free = lowest(models["3d-free"], 6)
    f_visco, p_visco = lowest(models["3d"], 6)
    fx_free = f_free[np.argmax(p_free > 0.3)]
    fx_visco = f_visco[np.argmax(p_visco > 0.3)]
    assert fx_free < f_exact < fx_visco
    f_xo, _ = lowest(models["x-only-free"], 2)
    assert f_xo[0] == pytest.approx(f_exact, rel=0.03)     # coarse mesh of the 12 m x 8 m box


# -- boundary options --------------------------------------------------------------------------


def test_source_distance_scales_the_springs_not_the_dashpots():
    spec = soil_spec()
    grid = build_grid(spec, FOUNDATION)
    mats = material_table(spec, FOUNDATION)
    k0, c0 = viscoelastic_boundary(grid, mats, 1.33, 0.67)
    k1, c1 = viscoelastic_boundary(grid, mats, 1.33, 0.67, source_distance=20.0)
    np.testing.assert_array_equal(c0, c1)
    # x-direction total: normal springs on the x faces (R = 6 m), tangential on the y faces (R = 4 m)
    kx = sum(2 * 1.33 * G * 8.0 * t + 2 * 0.67 * G * 12.0 * t
             for G, t in ((l.youngs_modulus / (2 * (1 + l.poisson_ratio)), l.thickness) for l in LAYERS))
    assert k1[0::3].sum() == pytest.approx(kx / 20.0, rel=1e-12)
    assert k0[0::3].sum() == pytest.approx(sum(2 * 1.33 * G * 8.0 * t / 6.0 + 2 * 0.67 * G * 12.0 * t / 4.0
                                              for G, t in ((l.youngs_modulus / (2 * (1 + l.poisson_ratio)),
                                                            l.thickness) for l in LAYERS)), rel=1e-12)


def test_free_sides_have_no_boundary_terms(models):
    """kind = free: K and C are the viscoelastic model's minus the diagonal springs and dashpots."""
    spec = soil_spec()
    grid = build_grid(spec, FOUNDATION)
    k_b, c_b = viscoelastic_boundary(grid, material_table(spec, FOUNDATION), 1.33, 0.67)
    on_base = np.repeat(np.isclose(grid.node_coordinates()[:, 2], grid.z[0]), 3)
    k_b, c_b = k_b[~on_base], c_b[~on_base]                  # the base is fixed: its springs do nothing
    dK = (models["3d"].K - models["3d-free"].K)
    dC = (models["3d"].C - models["3d-free"].C)
    assert dK.sum() == pytest.approx(k_b.sum(), rel=1e-9)    # springs lie on free (non-foundation) nodes
    assert dC.sum() == pytest.approx(c_b.sum(), rel=1e-9)
    assert abs(dK - sp.diags(dK.diagonal())).max() <= 1e-9 * abs(models["3d"].K).max()


def test_kinematics_metadata(models):
    assert models["x-only"].metadata["kinematics"] == "x-only"
    assert set(models["x-only"].metadata["master_dofs"]) == {"ux", "ry"}
    assert set(models["xz"].metadata["master_dofs"]) == {"ux", "uz", "ry"}
    assert models["3d-tie"].metadata["constraints"]["n_tied_planes"] > 0


# -- the paper's Table 2 ---------------------------------------------------------------------


@pytest.mark.slow  # the paper's 3-D soil box eigenproblem (~29 s loaded)
def test_plane_motion_with_free_sides_gives_the_papers_table_2_modes():
    """u_y = 0 (kinematics xz) and sides without stiffness: the paper's box has its first mode, an x
    mode, at the paper's 1.83 Hz and its next x-participating mode near the paper's 3.72 Hz (Table 2).

    A finding, not a default: the Liu springs at R = 7.5 / 15 m give 2.5 Hz (docs/soil_model.md).
    """
    from rtdsst.config import load_config

    config = load_config()
    soil = dc.replace(config.soil, kinematics="xz", boundary=dc.replace(config.soil.boundary, kind="free"))
    f, part = lowest(build_soil_model(soil, config.foundation), 5)
    assert part[0] > 0.55                                  # paper: 0.59
    assert f[0] == pytest.approx(1.83, rel=0.015)
    second = f[1:][part[1:] > 0.02][0]
    assert second == pytest.approx(3.72, rel=0.03)
