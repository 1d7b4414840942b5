"""Structured, non-uniform hexahedral grid of the layered soil box with its embedded foundation.

Grid lines in x, y, z put every layer interface and the foundation's faces on element
boundaries. Element size follows the paper's rule (§3.2)::

    h_max(layer) = wavelength_fraction * V_s(layer) / max_frequency,  capped at max_element_size

Vertical spacing follows each layer's own h_max; the plan spacing, whose grid lines
run through every layer, follows the smallest h_max of all layers. In plan the grid is
graded: the foundation is divided into ``foundation_divisions`` elements a side and the
size grows geometrically (ratio ``growth``) away from it up to h_max. The layer just below
the foundation is graded the same way downward from the foundation's element height.

Coordinates [m]: x in [0, length_x], y in [0, width_y], z in [-depth, 0] (z upward,
ground surface z = 0). The foundation is centred at (length_x / 2, width_y / 2, 0).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rtdsst.errors import ModelError

#: Material id of foundation elements; soil layer i (top down) has id i + 1.
FOUNDATION_ID = 0


def layer_properties(layer) -> dict:
    """Shear modulus G [Pa], wave speeds c_s, c_p [m/s] of a SoilLayer-like object."""
    E, nu, rho = layer.youngs_modulus, layer.poisson_ratio, layer.density
    G = E / (2.0 * (1.0 + nu))
    lam = E * nu / ((1.0 + nu) * (1.0 - 2.0 * nu))
    return {"G": G, "cs": math.sqrt(G / rho), "cp": math.sqrt((lam + 2.0 * G) / rho)}


def graded_sizes(length: float, h_start: float, h_max: float, growth: float) -> np.ndarray:
    """Element sizes filling ``length``: from ``h_start`` growing by ``growth`` up to ``h_max``.

    All sizes are <= max(h_start, h_max) and sum to ``length`` exactly; the first one is
    the one next to the refined end.
    """
    if length <= 0.0:
        return np.zeros(0)
    if h_start >= h_max or growth <= 1.0:
        n = max(1, math.ceil(length / h_max - 1e-9))
        return np.full(n, length / n)
    sizes, total, h = [], 0.0, h_start
    while total < length - 1e-9 * length:
        sizes.append(h)
        total += h
        h = min(h * growth, h_max)
    sizes = np.array(sizes)
    return sizes * (length / sizes.sum())


def uniform_sizes(length: float, h_max: float) -> np.ndarray:
    n = max(1, math.ceil(length / h_max - 1e-9))
    return np.full(n, length / n)


@dataclass(frozen=True)
class SoilGrid:
    """Grid lines, element materials and the element-size rule that made them.

    Attributes
    ----------
    x, y, z : grid line coordinates [m], increasing (z from -depth to 0).
    material : (nz, ny, nx) int, element material ids (FOUNDATION_ID or layer index + 1).
    foundation_index : ((i0, i1), (j0, j1), (k0, k1)): the foundation occupies the elements
        i0 <= i < i1, j0 <= j < j1, k0 <= k < k1 (also its first/last grid line indices).
    h_plan, h_layers : element-size caps used [m].
    """

    x: np.ndarray
    y: np.ndarray
    z: np.ndarray
    material: np.ndarray
    foundation_index: tuple[tuple[int, int], tuple[int, int], tuple[int, int]]
    h_plan: float
    h_layers: tuple[float, ...]

    @property
    def shape(self) -> tuple[int, int, int]:
        """Elements along (x, y, z)."""
        return len(self.x) - 1, len(self.y) - 1, len(self.z) - 1

    @property
    def n_elements(self) -> int:
        nx, ny, nz = self.shape
        return nx * ny * nz

    @property
    def n_nodes(self) -> int:
        return len(self.x) * len(self.y) * len(self.z)

    def node_index(self, i, j, k):
        """Node number of grid point (i, j, k) (x, y, z indices)."""
        nx1, ny1 = len(self.x), len(self.y)
        return np.asarray(i) + nx1 * (np.asarray(j) + ny1 * np.asarray(k))

    def node_coordinates(self) -> np.ndarray:
        """(n_nodes, 3) coordinates [m], in node-number order."""
        Z, Y, X = np.meshgrid(self.z, self.y, self.x, indexing="ij")
        return np.column_stack([X.ravel(), Y.ravel(), Z.ravel()])

    def element_connectivity(self) -> np.ndarray:
        """(n_elements, 8) node numbers in hexahedron order; elements ordered (k, j, i), i fastest."""
        nx, ny, nz = self.shape
        K, J, I = np.meshgrid(np.arange(nz), np.arange(ny), np.arange(nx), indexing="ij")
        I, J, K = I.ravel(), J.ravel(), K.ravel()
        corners = [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0), (0, 0, 1), (1, 0, 1), (1, 1, 1), (0, 1, 1)]
        return np.column_stack([self.node_index(I + a, J + b, K + c) for a, b, c in corners])


def _axis_lines(length: float, a: float, n_f: int, h_max: float, growth: float) -> tuple[np.ndarray, int, int]:
    """Grid lines on [0, length] with a refined centre segment of width a split into n_f."""
    x0, x1 = 0.5 * (length - a), 0.5 * (length + a)
    h_f = a / n_f
    side = graded_sizes(x0, h_f, h_max, growth)
    sizes = np.concatenate([side[::-1], np.full(n_f, h_f), side])
    lines = np.concatenate([[0.0], np.cumsum(sizes)])
    lines[-1] = length
    i0 = len(side)
    lines[i0], lines[i0 + n_f] = x0, x1
    return lines, i0, i0 + n_f


#: Largest soil model built here [DOFs]: the half-size mesh of the paper's box (117k DOFs) needs
#: 2.7 GB and ~2.5 min for its Ritz vectors on a 2-core machine; 400k would need ~10 GB.
MAX_SOIL_DOFS = 400_000


def build_grid(soil, foundation, *, foundation_divisions: int = 4, growth: float = 1.3) -> SoilGrid:
    """Grid lines for a SoilSpec and a FoundationSpec; see the module docstring for the rules."""
    mesh = soil.mesh
    if not soil.layers:
        raise ModelError("soil mesh: the soil has no layers")
    if foundation.length_x >= soil.length_x or foundation.width_y >= soil.width_y:
        raise ModelError("soil mesh: the foundation must be smaller than the soil box in plan")
    if foundation.height >= soil.layers[0].thickness:
        raise ModelError("soil mesh: the foundation must be shallower than the first soil layer")
    h_layers = tuple(
        min(mesh.wavelength_fraction * layer_properties(layer)["cs"] / mesh.max_frequency, mesh.max_element_size)
        for layer in soil.layers
    )
    h_plan = min(h_layers)
    aspect = mesh.max_aspect_ratio
    # z segments from the surface down: foundation, rest of layer 1, the other layers.
    fh = foundation.height
    dz_found = uniform_sizes(fh, min(h_layers[0], h_plan))

    def vertical_sizes(cap: float) -> np.ndarray:
        below = graded_sizes(soil.layers[0].thickness - fh, dz_found[-1], min(h_layers[0], cap), growth)
        rest = [uniform_sizes(l.thickness, min(h, cap)) for l, h in zip(soil.layers[1:], h_layers[1:])]
        return np.concatenate([dz_found, below] + rest)

    dz = vertical_sizes(np.inf)
    # The thinnest element height limits the plan size (max aspect ratio, paper §3.2) ...
    h_plan = min(h_plan, aspect * float(dz.min()))
    n_fx = max(foundation_divisions, math.ceil(foundation.length_x / h_plan - 1e-9))
    n_fy = max(foundation_divisions, math.ceil(foundation.width_y / h_plan - 1e-9))
    x, ix0, ix1 = _axis_lines(soil.length_x, foundation.length_x, n_fx, h_plan, growth)
    y, iy0, iy1 = _axis_lines(soil.width_y, foundation.width_y, n_fy, h_plan, growth)
    # ... and the smallest plan size limits the element heights.
    dz = vertical_sizes(aspect * min(np.diff(x).min(), np.diff(y).min()))
    depth = soil.depth
    z = np.concatenate([[0.0], -np.cumsum(dz)])[::-1].copy()
    z[0] = -depth
    nz = len(z) - 1
    plan_min = min(np.diff(x).min(), np.diff(y).min())
    plan_max = max(np.diff(x).max(), np.diff(y).max())
    if dz.max() > aspect * plan_min * (1 + 1e-9) or plan_max > aspect * dz.min() * (1 + 1e-9):
        raise ModelError(
            f"soil mesh: cannot keep the element aspect ratio <= {aspect:g} (element heights "
            f"{dz.min():.3g}-{dz.max():.3g} m, plan sizes {plan_min:.3g}-{plan_max:.3g} m); "
            f"change soil.mesh or the foundation height"
        )
    n_dofs = 3 * len(x) * len(y) * len(z)
    if n_dofs > MAX_SOIL_DOFS:
        raise ModelError(
            f"soil mesh: soil.length_x = {soil.length_x:g} m, soil.width_y = {soil.width_y:g} m with "
            f"soil.mesh (max_frequency {mesh.max_frequency:g} Hz, max_element_size {mesh.max_element_size:g} m) "
            f"asks for about {n_dofs:,} DOFs; expected at most {MAX_SOIL_DOFS:,} (a smaller box, a lower "
            f"max_frequency or a larger max_element_size)"
        )
    # Material per element row: layer by element centroid depth, then the foundation block.
    zc = 0.5 * (z[1:] + z[:-1])
    tops = -np.concatenate([[0.0], np.cumsum([l.thickness for l in soil.layers])])
    layer_of_row = np.searchsorted(-tops[1:-1], -zc, side="right") + 1   # ids 1..n_layers
    material = np.broadcast_to(layer_of_row[:, None, None], (nz, len(y) - 1, len(x) - 1)).copy()
    kz0 = nz - len(dz_found)
    material[kz0:, iy0:iy1, ix0:ix1] = FOUNDATION_ID
    material.flags.writeable = False
    for arr in (x, y, z):
        arr.flags.writeable = False
    return SoilGrid(x, y, z, material, ((ix0, ix1), (iy0, iy1), (kz0, nz)), float(h_plan), h_layers)
