"""Build the soil + foundation FE model (:class:`SoilModel`) from the config.

Layered 3-D box of 8-node hexahedra (:mod:`.hexahedra`, full 2x2x2 Gauss integration,
consistent mass by default) on the structured graded grid of :mod:`.soil_mesh`,
fixed base, viscoelastic lateral boundaries (:mod:`.boundaries`), fixed or free lateral
faces, rigid foundation slaved to a 6-DOF master at its top centre
(:mod:`.constraints`), optional kinematic constraints S (``soil.kinematics = "xz"``:
u_y = 0 everywhere; ``"x-only"``: u_y = u_z = 0 at every soil node, the foundation keeps
U_x and theta_y;
``soil.boundary.tie = "x-per-depth"``: the lateral-face nodes of each grid plane share
u_x), Rayleigh soil damping::

    K = S^T T^T (K_el + K_b) T S      M = S^T T^T M_el T S
    C = S^T T^T (a0 M_el + a1 K_el + C_b) T S

(K_el: elements, K_b, C_b: boundary springs and dashpots; the Rayleigh term leaves the
boundary springs out: they have their own dashpots).

Assembly is vectorised: element matrices are computed once per distinct element
(size in x, y, z and material; a graded structured grid has few) and scattered
with one COO assembly; there is no Python loop over elements.
"""

from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp

from rtdsst.errors import ModelError
from rtdsst.models.boundaries import viscoelastic_boundary
from rtdsst.models.constraints import (
    MASTER_RX,
    MASTER_RY,
    MASTER_RZ,
    MASTER_UX,
    MASTER_UY,
    MASTER_UZ,
    dof_selection,
    reduction_transformation,
)
from rtdsst.models.hexahedra import NODE_XI, element_matrices
from rtdsst.models.ordering import grid_nested_dissection
from rtdsst.models.soil_mesh import FOUNDATION_ID, SoilGrid, build_grid, layer_properties
from rtdsst.models.soil_model import MirrorSymmetry, Progress, SoilModel, rayleigh_coefficients

__all__ = [
    "build_soil_model",
]


def layer_damping_ratios(soil) -> np.ndarray:
    """Each layer's Rayleigh damping ratio: its own ``damping_ratio``, or the soil's where that is 0."""
    return np.array([layer.damping_ratio if layer.damping_ratio > 0 else soil.damping_ratio
                     for layer in soil.layers], dtype=float)


def material_table(soil, foundation) -> dict[str, np.ndarray]:
    """Arrays indexed by material id (0: foundation, i + 1: layer i): E, nu, rho, G, cs, cp."""
    solids = [foundation] + list(soil.layers)
    table = {
        "E": np.array([s.youngs_modulus for s in solids], dtype=float),
        "nu": np.array([s.poisson_ratio for s in solids], dtype=float),
        "rho": np.array([s.density for s in solids], dtype=float),
    }
    props = [layer_properties(s) for s in solids]
    for key in ("G", "cs", "cp"):
        table[key] = np.array([p[key] for p in props])
    return table


def _unique_elements(grid: SoilGrid) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Distinct (dx, dy, dz, material) of the grid: their sizes (u, 3), materials (u,) and each element's id."""
    nx, ny, nz = grid.shape
    codes = []
    for axis_lines in (grid.x, grid.y, grid.z):
        _, code = np.unique(np.round(np.diff(axis_lines), 9), return_inverse=True)
        codes.append(code)
    K, J, I = np.meshgrid(np.arange(nz), np.arange(ny), np.arange(nx), indexing="ij")
    key = np.stack([codes[0][I.ravel()], codes[1][J.ravel()], codes[2][K.ravel()],
                    grid.material.ravel()], axis=1)
    ukeys, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    i, j, k = I.ravel()[first], J.ravel()[first], K.ravel()[first]
    sizes = np.column_stack([np.diff(grid.x)[i], np.diff(grid.y)[j], np.diff(grid.z)[k]])
    return sizes, ukeys[:, 3], inverse.reshape(-1)


def assemble_grid(grid: SoilGrid, materials: dict, *, lumped_mass: bool = False, rayleigh=None):
    """Element stiffness and mass of the whole grid, full 3 DOF a node (no boundary conditions).

    ``rayleigh = (a0, a1)``, arrays by material id: also the element Rayleigh damping
    ``sum_e (a0[mat_e] M_e + a1[mat_e] K_e)`` (layers with their own damping ratio).

    Returns
    -------
    K_el, M_el : scipy.sparse.csr_matrix (3 n_nodes, 3 n_nodes) [N/m], [kg]
    n_unique : number of distinct element matrices computed
    C_el : (only with ``rayleigh``) scipy.sparse.csr_matrix [N s/m]
    """
    sizes, mats, uid = _unique_elements(grid)
    box = 0.5 * (NODE_XI + 1.0)                                   # unit cube corners
    coords = box[None, :, :] * sizes[:, None, :]
    Ke, Me = element_matrices(coords, materials["E"][mats], materials["nu"][mats], materials["rho"][mats],
                              lumped_mass=lumped_mass)
    conn = grid.element_connectivity()
    dofs = (3 * conn[:, :, None] + np.arange(3)[None, None, :]).reshape(-1, 24).astype(np.int64)
    rows = np.broadcast_to(dofs[:, :, None], (dofs.shape[0], 24, 24)).ravel()
    cols = np.broadcast_to(dofs[:, None, :], (dofs.shape[0], 24, 24)).ravel()
    n = 3 * grid.n_nodes
    K_el = sp.csr_matrix((Ke[uid].ravel(), (rows, cols)), shape=(n, n))
    M_el = sp.csr_matrix((Me[uid].ravel(), (rows, cols)), shape=(n, n))
    if rayleigh is None:
        return K_el, M_el, sizes.shape[0]
    a0, a1 = (np.asarray(a)[mats][:, None, None] for a in rayleigh)
    C_el = sp.csr_matrix(((a0 * Me + a1 * Ke)[uid].ravel(), (rows, cols)), shape=(n, n))
    return K_el, M_el, sizes.shape[0], C_el


def claimed_frequency(grid: SoilGrid, materials: dict, wavelength_fraction: float) -> float:
    """Highest frequency [Hz] at which every soil element is <= wavelength_fraction * lambda_s."""
    dx, dy, dz = np.diff(grid.x), np.diff(grid.y), np.diff(grid.z)
    h = np.maximum(np.maximum(dx[None, None, :], dy[None, :, None]), dz[:, None, None])
    soil = grid.material != FOUNDATION_ID
    return float(np.min(wavelength_fraction * materials["cs"][grid.material[soil]] / h[soil]))


def _sym(a: sp.spmatrix) -> sp.csr_matrix:
    return (0.5 * (a + a.T)).tocsr()


def _dof_order(grid: SoilGrid, fixed: np.ndarray, rigid: np.ndarray, master: int,
               node_order: np.ndarray | None = None) -> np.ndarray:
    """Nested-dissection order of the model DOFs (free node DOFs as numbered by T, masters last).

    ``node_order``: the grid's nodes in another order (default: the nested dissection of the grid).
    """
    free = ~fixed & ~rigid
    reduced = np.full(grid.n_nodes, -1)
    reduced[free] = np.arange(np.count_nonzero(free))
    if node_order is None:
        node_order = grid_nested_dissection(len(grid.x), len(grid.y), len(grid.z))
    nodes = reduced[node_order]
    nodes = nodes[nodes >= 0]
    return np.concatenate([(3 * nodes[:, None] + np.arange(3)).ravel(), master + np.arange(6)])


def _constrained_order(order: np.ndarray, S: sp.csr_matrix, representative: np.ndarray,
                       tied: np.ndarray, n_master: int) -> np.ndarray:
    """The fill order of the constrained DOFs: ``order`` mapped through S, tied DOFs just before the masters.

    A tied DOF couples a whole ring of boundary nodes, so it goes with the separators (last).
    """
    n_new = S.shape[1]
    column = np.full(S.shape[0], -1)
    column[representative] = np.arange(n_new)
    mapped = column[order]
    mapped = mapped[mapped >= 0]
    is_master = np.zeros(n_new, dtype=bool)
    is_master[n_new - n_master:] = True
    is_tied = np.zeros(n_new, dtype=bool)
    is_tied[tied] = True
    body = mapped[~is_master[mapped] & ~is_tied[mapped]]
    return np.concatenate([body, np.flatnonzero(is_tied), np.flatnonzero(is_master)])


def kinematic_constraints(soil, grid: SoilGrid, fixed: np.ndarray, rigid: np.ndarray, lateral: np.ndarray,
                          master: int) -> tuple[sp.csr_matrix, np.ndarray, np.ndarray, int]:
    """S of ``soil.kinematics`` and ``soil.boundary.tie`` on the DOFs of T (free node DOFs, then 6 masters).

    Returns
    -------
    S, representative : see :func:`rtdsst.models.constraints.dof_selection`.
    tied : new indices of the tied DOFs (one per tied plane).
    n_master : number of foundation master DOFs kept (6; xz: 3, U_x, U_z, theta_y; x-only: 2, U_x, theta_y).
    """
    n = master + 6
    free = ~fixed & ~rigid
    free_nodes = np.flatnonzero(free)
    removed = np.zeros(n, dtype=bool)
    if soil.kinematics == "x-only":
        removed[:master] = (np.arange(master) % 3) != 0
        removed[master + np.array([MASTER_UY, MASTER_UZ, MASTER_RX, MASTER_RZ])] = True
        n_master = 2
    elif soil.kinematics == "xz":
        removed[:master] = (np.arange(master) % 3) == 1
        removed[master + np.array([MASTER_UY, MASTER_RX, MASTER_RZ])] = True
        n_master = 3
    elif soil.kinematics == "3d":
        n_master = 6
    else:
        raise ModelError(f"soil model: unknown kinematics {soil.kinematics!r} (expected '3d', 'xz' or 'x-only')")
    groups = []
    if soil.boundary.tie == "x-per-depth":
        position = np.full(grid.n_nodes, -1)
        position[free_nodes] = np.arange(free_nodes.size)
        k_of_node = np.arange(grid.n_nodes) // (len(grid.x) * len(grid.y))
        for k in range(len(grid.z)):
            members = position[np.flatnonzero(lateral & free & (k_of_node == k))]
            if members.size > 1:
                groups.append(3 * members)             # the x DOF of each member node
    elif soil.boundary.tie != "none":
        raise ModelError(f"soil model: unknown boundary tie {soil.boundary.tie!r} (expected 'none' or 'x-per-depth')")
    S, representative = dof_selection(n, removed, groups)
    column = np.full(n, -1)
    column[representative] = np.arange(representative.size)
    tied = np.array([column[g[0]] for g in groups], dtype=np.int64)
    return S, representative, tied, n_master


#: The loads' parity in the mirror normal to x and to y: the x ground motion, the x force and the
#: moment about y are reversed by the first and kept by the second.
_PARITY = {0: -1.0, 1: 1.0}


def _reflection_signs(axis: int) -> tuple[np.ndarray, np.ndarray]:
    """Signs of a node's (u_x, u_y, u_z) and of the masters (U_x, U_y, U_z, theta_x, theta_y, theta_z) in
    the reflection normal to ``axis``: the normal translation reverses, and the rotations about the two
    other axes (a rotation is a pseudo-vector)."""
    node = np.ones(3)
    node[axis] = -1.0
    rotation = -np.ones(3)
    rotation[axis] = 1.0
    return node, np.concatenate([node, rotation])


def mirror_symmetry(grid: SoilGrid, axis: int, free: np.ndarray, master: int, S: sp.csr_matrix,
                    representative: np.ndarray, pivot: np.ndarray) -> MirrorSymmetry | None:
    """The reflection in the plane normal to ``axis`` (0: x, 1: y) through the foundation's centre.

    None when the grid is not its own mirror image there (the foundation off the centre, or an
    uneven grading), or when the constraints do not map onto themselves. The caller checks that
    K, M, C and iota are unchanged by it (:class:`MirrorSymmetry`).
    """
    line = (grid.x, grid.y)[axis]
    if not np.allclose(line + line[::-1], 2.0 * pivot[axis], rtol=0.0, atol=1e-9 * max(1.0, float(np.ptp(line)))):
        return None
    nxp, nyp = len(grid.x), len(grid.y)
    node = np.arange(grid.n_nodes)
    i, j, k = node % nxp, (node // nxp) % nyp, node // (nxp * nyp)
    if axis == 0:
        i = nxp - 1 - i
    else:
        j = nyp - 1 - j
    mirrored = i + nxp * (j + nyp * k)
    if not np.array_equal(free[mirrored], free):
        return None
    position = np.full(grid.n_nodes, -1)
    position[free] = np.arange(np.count_nonzero(free))
    free_nodes = np.flatnonzero(free)
    node_sign, master_sign = _reflection_signs(axis)
    # on the DOFs before the constraints (3 per free node, then the 6 masters)
    t_perm = np.concatenate([(3 * position[mirrored[free_nodes]][:, None] + np.arange(3)).ravel(),
                             master + np.arange(6)])
    t_sign = np.concatenate([np.tile(node_sign, free_nodes.size), master_sign])
    # through the constraints: each kept DOF to the DOF its mirror follows
    rows = S.tocsr()
    counts = np.diff(rows.indptr)
    follows = np.full(rows.shape[0], -1)
    follows[counts == 1] = rows.indices[rows.indptr[:-1][counts == 1]]
    perm = follows[t_perm[representative]]
    if np.any(perm < 0):
        return None
    try:
        return MirrorSymmetry(perm=perm, sign=t_sign[representative], parity=_PARITY[axis])
    except ModelError:
        return None


def _quarter_node_order(grid: SoilGrid, axes) -> np.ndarray:
    """The nodes with the nested dissection of the grid's part on one side of each mirror plane first.

    Taken through the mirrors (:func:`rtdsst.models.soil_model.symmetric_part`), it orders the
    kept fields as the dissection of that part of the grid: for both planes a grid a quarter the
    size, about a sixteenth of the flops of the whole.
    """
    nxp, nyp, nzp = len(grid.x), len(grid.y), len(grid.z)
    nxq = (nxp + 1) // 2 if 0 in axes else nxp
    nyq = (nyp + 1) // 2 if 1 in axes else nyp
    q = grid_nested_dissection(nxq, nyq, nzp)
    i, j, k = q % nxq, (q // nxq) % nyq, q // (nxq * nyq)
    first = i + nxp * (j + nyp * k)
    rest = np.setdiff1d(np.arange(grid.n_nodes), first)
    return np.concatenate([first, rest])


def build_soil_model(soil, foundation, *, progress: Progress | None = None, lumped_mass: bool = False,
                     foundation_divisions: int = 4, growth: float = 1.3) -> SoilModel:
    """Build the layered soil box with its embedded rigid foundation.

    Parameters
    ----------
    soil : rtdsst.config.schema.SoilSpec
        The ``[soil]`` section: size, layers, mesh, damping, boundary, kinematics.
    foundation : rtdsst.config.schema.FoundationSpec
        The ``[foundation]`` section: the rigid block's size and density.
    progress : callable(stage, fraction), optional
        Told each stage of the build.
    lumped_mass : bool
        Row-sum lumped instead of consistent element mass.
    foundation_divisions : int
        Minimum number of elements across the foundation in x and y.
    growth : float
        Largest ratio of neighbouring element sizes in the graded parts of the grid.

    Returns
    -------
    SoilModel
        DOFs: 3 per free node (x, y, z), then the foundation master
        [U_x, U_y, U_z, theta_x, theta_y, theta_z]; ``dof_h`` = U_x, ``dof_phi`` = theta_y,
        pivot at the top centre of the foundation (x = length_x / 2, y = width_y / 2, z = 0).
        Its ``mirrors``: the reflections in the x-z and y-z planes through the foundation's
        centre that leave the model unchanged.
    """
    report = progress or (lambda stage, fraction: None)
    t0 = time.perf_counter()
    report("mesh", 0.0)
    grid = build_grid(soil, foundation, foundation_divisions=foundation_divisions, growth=growth)
    materials = material_table(soil, foundation)
    report("assembly", 0.1)
    a0, a1 = rayleigh_coefficients(soil.damping_ratio, *soil.rayleigh_frequencies)
    ratios = layer_damping_ratios(soil)
    if np.all(ratios == soil.damping_ratio):
        K_el, M_el, n_unique = assemble_grid(grid, materials, lumped_mass=lumped_mass)
        C_el = a0 * M_el + a1 * K_el
    else:   # layers with their own damping (strain-compatible soil); the foundation keeps the soil's
        per_material = [(a0, a1)] + [rayleigh_coefficients(r, *soil.rayleigh_frequencies) if r > 0 else (0.0, 0.0)
                                     for r in ratios]
        K_el, M_el, n_unique, C_el = assemble_grid(grid, materials, lumped_mass=lumped_mass,
                                                   rayleigh=tuple(np.array(c) for c in zip(*per_material)))
    report("boundaries", 0.6)
    coords = grid.node_coordinates()
    depth = soil.depth
    base = np.isclose(coords[:, 2], -depth)
    lateral = (np.isclose(coords[:, 0], grid.x[0]) | np.isclose(coords[:, 0], grid.x[-1])
               | np.isclose(coords[:, 1], grid.y[0]) | np.isclose(coords[:, 1], grid.y[-1]))
    kind = soil.boundary.kind
    n_full = 3 * grid.n_nodes
    if kind == "viscoelastic":
        k_b, c_b = viscoelastic_boundary(grid, materials, soil.boundary.alpha_normal,
                                         soil.boundary.alpha_tangential, soil.boundary.source_distance)
        fixed = base
    elif kind == "fixed":
        k_b, c_b = np.zeros(n_full), np.zeros(n_full)
        fixed = base | lateral
    elif kind == "free":
        k_b, c_b = np.zeros(n_full), np.zeros(n_full)
        fixed = base
    else:
        raise ModelError(f"soil model: unknown boundary kind {kind!r} (expected 'viscoelastic', 'fixed' or 'free')")
    (ix0, ix1), (iy0, iy1), (kz0, kz1) = grid.foundation_index
    eps = 1e-9
    rigid = ((coords[:, 0] >= grid.x[ix0] - eps) & (coords[:, 0] <= grid.x[ix1] + eps)
             & (coords[:, 1] >= grid.y[iy0] - eps) & (coords[:, 1] <= grid.y[iy1] + eps)
             & (coords[:, 2] >= grid.z[kz0] - eps))
    pivot = np.array([0.5 * (grid.x[ix0] + grid.x[ix1]), 0.5 * (grid.y[iy0] + grid.y[iy1]), 0.0])
    report("rigid foundation", 0.7)
    T, master = reduction_transformation(coords, fixed, rigid, pivot)
    S, representative, tied, n_master = kinematic_constraints(soil, grid, fixed, rigid & ~fixed, lateral, master)
    iota_t = np.zeros(master + 6)
    iota_t[0:master:3] = 1.0          # free nodes: x is direction 0 of each
    iota_t[master + MASTER_UX] = 1.0
    iota = iota_t[representative]
    order = _dof_order(grid, fixed, rigid, master)
    constrained = S.shape[1] != S.shape[0]
    if constrained:
        order = _constrained_order(order, S, representative, tied, n_master)
        T = (T @ S).tocsr()
    new_index = np.full(master + 6, -1)
    new_index[representative] = np.arange(representative.size)
    dof_h, dof_phi = int(new_index[master + MASTER_UX]), int(new_index[master + MASTER_RY])
    Tt = T.T.tocsr()
    K_full = K_el + sp.diags(k_b)
    C_full = C_el + sp.diags(c_b)
    K = _sym(Tt @ K_full @ T)
    M = _sym(Tt @ M_el @ T)
    C = _sym(Tt @ C_full @ T)
    report("checks", 0.95)
    # a rigid x translation of the model must move every unconstrained grid x DOF by 1
    moving = np.repeat(~fixed, 3) & (np.arange(n_full) % 3 == 0)
    if not np.allclose((T @ iota)[moving], 1.0):
        raise ModelError("soil model: the influence vector is not a rigid x translation (constraint bug)")
    dx, dy, dz = np.diff(grid.x), np.diff(grid.y), np.diff(grid.z)
    boundary_text = {
        "viscoelastic": (f"Liu et al. 2006: K_N = {soil.boundary.alpha_normal:g} G/R A, "
                         f"K_T = {soil.boundary.alpha_tangential:g} G/R A, C_N = rho c_p A, "
                         f"C_T = rho c_s A; R = perpendicular distance foundation centre -> face "
                         f"(x faces {0.5 * soil.length_x:g} m, y faces {0.5 * soil.width_y:g} m)"),
        "fixed": "lateral faces fixed",
        "free": "lateral faces free (no springs, no dashpots)",
    }[kind]
    if kind == "viscoelastic" and soil.boundary.source_distance > 0.0:
        boundary_text = boundary_text.split("; R =")[0] + f"; R = {soil.boundary.source_distance:g} m on every face"
    metadata = {
        "source": "built",
        "element": "hex8, full 2x2x2 Gauss integration",
        "mass": "lumped (row sum)" if lumped_mass else "consistent",
        "n_elements": grid.n_elements,
        "n_foundation_elements": int(np.count_nonzero(grid.material == FOUNDATION_ID)),
        "n_nodes": grid.n_nodes,
        "n_distinct_element_matrices": int(n_unique),
        "grid_shape": grid.shape,
        "element_size_range_m": {"x": (float(dx.min()), float(dx.max())), "y": (float(dy.min()), float(dy.max())),
                                 "z": (float(dz.min()), float(dz.max()))},
        "h_max_rule": (f"h_max = {soil.mesh.wavelength_fraction:g} * V_s / {soil.mesh.max_frequency:g} Hz "
                       f"per layer, capped at {soil.mesh.max_element_size:g} m; plan size = smallest layer h_max"),
        "h_layers_m": grid.h_layers,
        "h_plan_m": grid.h_plan,
        "claimed_frequency_hz": claimed_frequency(grid, materials, soil.mesh.wavelength_fraction),
        "boundary": boundary_text,
        "rayleigh": {"a0": a0, "a1": a1, "damping_ratio": soil.damping_ratio,
                     "layer_damping_ratios": ratios.tolist(),
                     "frequencies_hz": tuple(soil.rayleigh_frequencies),
                     "applied_to": "M and element K (not boundary springs)"},
        "pivot_m": tuple(float(p) for p in pivot),
        "kinematics": soil.kinematics,
        "constraints": {
            "kinematics": {"x-only": "x-only: soil nodes u_y = u_z = 0, foundation masters U_x, theta_y",
                           "xz": "xz: u_y = 0 at every node, foundation masters U_x, U_z, theta_y",
                           "3d": "3d: x, y, z at every node"}[soil.kinematics],
            "tie": soil.boundary.tie,
            "n_tied_planes": int(tied.size),
            "n_dofs_before_constraints": int(master + 6),
        },
        "master_dofs": {name: int(new_index[master + off]) for name, off in
                        (("ux", MASTER_UX), ("uy", MASTER_UY), ("uz", MASTER_UZ), ("rx", MASTER_RX),
                         ("ry", MASTER_RY), ("rz", MASTER_RZ)) if new_index[master + off] >= 0},
        "foundation_mass_kg": float(foundation.density * foundation.length_x * foundation.width_y
                                    * foundation.height),
        "build_time_s": None,
    }
    mirrors = []
    for axis in (0, 1):
        mirror = mirror_symmetry(grid, axis, ~fixed & ~rigid, master, S, representative, pivot)
        # a grid that looks symmetric but whose matrices are not (materials, boundaries) keeps none
        if mirror is not None and mirror.keeps(iota) and all(mirror.leaves_unchanged(A) for A in (K, M, C)):
            mirrors.append((axis, mirror))
    symmetric_order = None
    if mirrors:
        symmetric_order = _dof_order(grid, fixed, rigid, master, _quarter_node_order(grid, [a for a, _m in mirrors]))
        if constrained:
            symmetric_order = _constrained_order(symmetric_order, S, representative, tied, n_master)
    metadata["mirrors"] = [f"the {'yx'[axis]}-z plane through the foundation centre" for axis, _m in mirrors]
    model = SoilModel(K=K, M=M, C=C, iota=iota, dof_h=dof_h, dof_phi=dof_phi, metadata=metadata,
                      fill_order=order, mirrors=tuple(m for _a, m in mirrors), symmetric_order=symmetric_order)
    model.metadata["build_time_s"] = time.perf_counter() - t0
    report("done", 1.0)
    return model
