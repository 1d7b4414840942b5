"""The soil + foundation model as the rest of rtdsst sees it: K, M, C and the interface DOFs.

A :class:`SoilModel` is built from the config (:func:`build_soil_model`, a layered
hexahedral FE box) or imported from matrices written by another FE code
(:func:`load_soil_model`). Either way it is validated once here and immutable.

Equation of motion (displacements u relative to the rigid bedrock, SI units)::

    M u'' + C u' + K u = -M iota a_g + f_interface

with ``a_g`` the x-direction ground (bedrock) acceleration [m/s^2].
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.sparse as sp

from rtdsst.errors import ModelError

__all__ = [
    "MirrorSymmetry",
    "Progress",
    "SoilModel",
    "build_soil_model",
    "load_soil_model",
    "rayleigh_coefficients",
    "symmetric_part",
]

#: ``progress(stage, fraction)``: optional callback for long builds and reductions.
Progress = Callable[[str, float], None]

#: Relative tolerance of the symmetry check, relative to the largest entry.
SYMMETRY_TOL = 1e-9


def _canonical(a: sp.csr_matrix) -> sp.csr_matrix:
    """``a`` in canonical form, in place (duplicates summed, indices sorted, stored zeros dropped):
    every model's matrices are, so scipy sorts nothing in place later."""
    a.sum_duplicates()
    a.sort_indices()
    a.eliminate_zeros()
    return a


def _read_only(*arrays: np.ndarray) -> None:
    for array in arrays:
        array.flags.writeable = False


def _frozen_csr(name: str, matrix: Any, n: int | None) -> sp.csr_matrix:
    """A canonical CSR copy of ``matrix`` with read-only arrays; checks shape and finiteness."""
    try:
        a = sp.csr_matrix(matrix, dtype=float, copy=True)
    except (TypeError, ValueError) as exc:
        raise ModelError(f"soil model: {name} is not a real matrix ({exc})") from exc
    if a.ndim != 2 or a.shape[0] != a.shape[1]:
        raise ModelError(f"soil model: {name} must be square, got shape {a.shape}")
    if n is not None and a.shape != (n, n):
        raise ModelError(f"soil model: {name} has shape {a.shape}, expected ({n}, {n}) like K")
    _canonical(a)
    if not np.all(np.isfinite(a.data)):
        raise ModelError(f"soil model: {name} holds NaN or infinite entries")
    scale = float(np.max(np.abs(a.data))) if a.nnz else 0.0
    asym = abs(a - a.T)
    if asym.nnz and float(asym.max()) > SYMMETRY_TOL * max(scale, 1e-300):
        raise ModelError(
            f"soil model: {name} is not symmetric (largest |A - A^T| = {float(asym.max()):.3g}, "
            f"largest |A| = {scale:.3g}); FE stiffness, mass and damping matrices must be symmetric"
        )
    _read_only(a.data, a.indices, a.indptr)
    return a


def _frozen_permutation(name: str, order, n: int) -> np.ndarray | None:
    """A read-only int64 copy of ``order`` after checking it is a permutation of 0..n-1 (None stays None)."""
    if order is None:
        return None
    order = np.array(order, dtype=np.int64, copy=True).reshape(-1)
    if order.size != n or not np.array_equal(np.sort(order), np.arange(n)):
        raise ModelError(f"soil model: {name} must be a permutation of 0..{n - 1}")
    order.flags.writeable = False
    return order


@dataclass(frozen=True, eq=False)
class MirrorSymmetry:
    """A reflection of the model onto itself: DOF d moves to ``perm[d]`` with the factor ``sign[d]`` (+1 or -1).

    The soil box built from the test description is its own mirror image in the x-z plane
    and in the y-z plane through the foundation's centre. A reflection reverses the
    displacements normal to its plane and the rotations about the two axes in it (a
    rotation is a pseudo-vector). K, M and C are unchanged by it, and the x ground motion
    and both interface loads are each its own mirror image times ``parity``: +1 for the x-z
    plane, -1 for the y-z plane (checked when the model is built). So is the whole
    response to them, which therefore lies in the subspace :func:`symmetric_part` spans.

    Parameters
    ----------
    perm : ndarray of int (n,)
        Where each DOF goes; its own inverse.
    sign : ndarray (n,)
        The factor each DOF takes, +1 or -1 (the same for a DOF and its image).
    parity : float
        The factor the loads of a test take in this mirror: +1 symmetric, -1 antisymmetric.
    """

    perm: np.ndarray
    sign: np.ndarray
    #: The factor the loads of a test take in this mirror: +1 symmetric, -1 antisymmetric.
    parity: float = 1.0

    def __post_init__(self) -> None:
        perm = np.array(self.perm, dtype=np.int64, copy=True).reshape(-1)
        sign = np.array(self.sign, dtype=float, copy=True).reshape(-1)
        n = perm.size
        if (sign.shape != (n,) or not np.array_equal(np.sort(perm), np.arange(n))
                or not np.array_equal(perm[perm], np.arange(n)) or not np.all(np.abs(sign) == 1.0)
                or not np.array_equal(sign[perm], sign) or self.parity not in (1.0, -1.0)):
            raise ModelError("soil model: a mirror must be a signed permutation that is its own inverse, "
                             "with parity +1 or -1")
        for name, a in (("perm", perm), ("sign", sign)):
            a.flags.writeable = False
            object.__setattr__(self, name, a)
        object.__setattr__(self, "parity", float(self.parity))

    def reflect(self, x: np.ndarray) -> np.ndarray:
        """The mirror image of the field(s) ``x`` (n,) or (n, k)."""
        s = self.sign if x.ndim == 1 else self.sign[:, None]
        out = np.empty_like(x)
        out[self.perm] = s * x
        return out

    def keeps(self, x: np.ndarray, rtol: float = 1e-12) -> bool:
        """Whether the field(s) ``x`` equal their mirror image times :attr:`parity` (to ``rtol`` of the largest)."""
        scale = float(np.max(np.abs(x))) if x.size else 0.0
        return bool(np.max(np.abs(self.reflect(x) - self.parity * x), initial=0.0) <= rtol * scale)

    def leaves_unchanged(self, matrix: sp.csr_matrix, rtol: float = SYMMETRY_TOL) -> bool:
        """Whether the reflection maps ``matrix`` onto itself: ``A R x = R A x`` for random fields x,
        to ``rtol`` of the products' scale (two matrix-vector products instead of forming R^T A R)."""
        x = np.random.default_rng(0).standard_normal((self.perm.size, 2))
        scale = float(np.max(abs(matrix) @ np.abs(x), initial=0.0))
        return bool(np.max(np.abs(matrix @ self.reflect(x) - self.reflect(matrix @ x)), initial=0.0)
                    <= rtol * max(scale, 1e-300))

    def kept_basis(self, order: np.ndarray | None = None) -> sp.csc_matrix:
        """Orthonormal P (n, n_s) spanning the fields this mirror keeps (R x = parity x): one column per
        pair of mirrored DOFs, (e_d + parity sign_d e_perm[d]) / sqrt 2, and one per DOF on the mirror plane
        with sign = parity (e_d; the others are zero in every kept field).

        The columns follow ``order`` (default 0..n-1), each at the first DOF of its pair.
        """
        n = self.perm.size
        order = np.arange(n) if order is None else np.asarray(order)
        position = np.empty(n, dtype=np.int64)
        position[order] = np.arange(n)
        first = (position <= position[self.perm]) & ~((self.perm == np.arange(n)) & (self.sign != self.parity))
        first_dofs = np.flatnonzero(first)
        first_dofs = first_dofs[np.argsort(position[first_dofs], kind="stable")]
        partner = self.perm[first_dofs]
        paired = partner != first_dofs
        column = np.arange(first_dofs.size)
        half = 1.0 / np.sqrt(2.0)
        rows = np.concatenate([first_dofs, partner[paired]])
        cols = np.concatenate([column, column[paired]])
        vals = np.concatenate([np.where(paired, half, 1.0), half * self.parity * self.sign[first_dofs[paired]]])
        return sp.csc_matrix((vals, (rows, cols)), shape=(n, first_dofs.size))

    def on(self, P: sp.csc_matrix) -> MirrorSymmetry:
        """This reflection on the coordinates of P's columns (P: the kept basis of a mirror it commutes with)."""
        P = sp.csc_matrix(P)
        first = P.indices[P.indptr[:-1]]                    # a DOF of each column
        column_of = np.full(self.perm.size, -1)
        column_of[P.indices] = np.repeat(np.arange(P.shape[1]), np.diff(P.indptr))
        image = self.perm[first]
        perm = column_of[image]
        if np.any(perm < 0):
            raise ModelError("soil model: the mirrors do not commute")
        coefficient = P[image, perm].A1                      # P[image, c'] against P[first, c]
        sign = self.sign[first] * np.sign(coefficient) * np.sign(P[first, np.arange(P.shape[1])].A1)
        return MirrorSymmetry(perm=perm, sign=sign, parity=self.parity)


def symmetric_part(mirrors, order: np.ndarray | None = None) -> sp.csc_matrix:
    """The orthonormal basis of the fields every mirror in ``mirrors`` keeps (their kept bases, composed).

    Parameters
    ----------
    mirrors : sequence of MirrorSymmetry
        Reflections of one model that commute.
    order : ndarray of int (n,), optional
        The columns follow it, each at the first DOF of its orbit (default 0..n-1): with
        :attr:`SoilModel.symmetric_order`, 0..n_s-1 is a fill-reducing order of ``P^T K P``.

    Returns
    -------
    scipy.sparse.csc_matrix (n, n_s)
        P, with ``P^T P = I``.
    """
    mirrors = tuple(mirrors)
    P = mirrors[0].kept_basis(order)
    for mirror in mirrors[1:]:
        P = (P @ mirror.on(P).kept_basis()).tocsc()
    return P


@dataclass(frozen=True)
class SoilModel:
    """Soil + rigid foundation: sparse matrices and the two interface DOFs.

    Parameters
    ----------
    K : scipy.sparse.csr_matrix, (n, n)
        Stiffness, boundary springs included [N/m, N/rad, N m/rad].
    M : scipy.sparse.csr_matrix, (n, n)
        Mass, symmetric positive definite [kg, kg m, kg m^2].
    C : scipy.sparse.csr_matrix, (n, n)
        Damping: Rayleigh soil damping plus boundary dashpots [N s/m, ...].
    iota : numpy.ndarray, (n,)
        Influence vector of the x ground acceleration: 1 on every x translation DOF
        (the foundation's master translation included), 0 elsewhere (rocking included).
    dof_h : int
        Index of the foundation's x translation master DOF [m].
    dof_phi : int
        Index of the foundation's rocking master DOF [rad]: rotation about y through
        the top centre of the foundation, ``u_x = u_h + phi * (z - z_top)`` (z upward).
    metadata : dict
        How the model was made (mesh, boundary formula, source files, ...).
    fill_order : numpy.ndarray or None
        Optional fill-reducing permutation of the DOFs for sparse factorisations of K
        (the builder gives a nested-dissection order of its grid); None: the solver's own.
    mirrors : tuple of MirrorSymmetry
        Reflections that leave the model unchanged (the builder finds the soil box's two), or
        none. The Ritz reduction then works on the fields they keep: a quarter of the DOFs.
    symmetric_order : numpy.ndarray or None
        With ``mirrors``: a DOF order whose first DOF of each orbit orders the kept fields for
        factorisation (the nested dissection of the grid's quarter); None: ``fill_order``.
    """

    K: sp.csr_matrix
    M: sp.csr_matrix
    C: sp.csr_matrix
    iota: np.ndarray
    dof_h: int
    dof_phi: int
    metadata: dict = field(default_factory=dict)
    fill_order: np.ndarray | None = None
    mirrors: tuple = ()
    symmetric_order: np.ndarray | None = None

    def __post_init__(self) -> None:
        K = _frozen_csr("K", self.K, None)
        n = K.shape[0]
        M = _frozen_csr("M", self.M, n)
        C = _frozen_csr("C", self.C, n)
        if n < 2:
            raise ModelError(f"soil model: needs at least 2 DOFs (h and phi), got {n}")
        diag = M.diagonal()
        if not np.all(diag > 0.0):
            bad = int(np.flatnonzero(~(diag > 0.0))[0])
            raise ModelError(
                f"soil model: M must have a positive diagonal; M[{bad}, {bad}] = {diag[bad]:.6g}"
            )
        if not np.all(K.diagonal() > 0.0):
            bad = int(np.flatnonzero(~(K.diagonal() > 0.0))[0])
            raise ModelError(
                f"soil model: K must have a positive diagonal (a DOF without stiffness is a "
                f"mechanism); K[{bad}, {bad}] = {K.diagonal()[bad]:.6g}"
            )
        if np.any(C.diagonal() < 0.0):
            raise ModelError("soil model: C has a negative diagonal entry (negative damping)")
        iota = np.array(self.iota, dtype=float, copy=True).reshape(-1)
        if iota.shape != (n,):
            raise ModelError(f"soil model: iota has {iota.size} entries, expected {n} (one per DOF)")
        if not np.all(np.isfinite(iota)):
            raise ModelError("soil model: iota holds NaN or infinite entries")
        for name in ("dof_h", "dof_phi"):
            value = getattr(self, name)
            if isinstance(value, bool) or int(value) != value or not 0 <= int(value) < n:
                raise ModelError(f"soil model: {name} = {value!r} is not a DOF index in [0, {n})")
        dof_h, dof_phi = int(self.dof_h), int(self.dof_phi)
        if dof_h == dof_phi:
            raise ModelError(f"soil model: dof_h and dof_phi are the same DOF ({dof_h})")
        if iota[dof_h] != 1.0:
            raise ModelError(f"soil model: iota[dof_h={dof_h}] = {iota[dof_h]:g}, expected 1 (x translation)")
        if iota[dof_phi] != 0.0:
            raise ModelError(f"soil model: iota[dof_phi={dof_phi}] = {iota[dof_phi]:g}, expected 0 (rotation)")
        iota.flags.writeable = False
        object.__setattr__(self, "fill_order", _frozen_permutation("fill_order", self.fill_order, n))
        mirrors = tuple(self.mirrors)
        for mirror in mirrors:
            if not isinstance(mirror, MirrorSymmetry) or mirror.perm.size != n:
                raise ModelError(f"soil model: each mirror must be a MirrorSymmetry of the model's {n} DOFs")
            for d in (dof_h, dof_phi):
                if mirror.perm[d] != d or mirror.sign[d] != mirror.parity:
                    raise ModelError(f"soil model: a mirror moves interface DOF {d}, or does not give it its parity")
            if not mirror.keeps(iota) or not all(mirror.leaves_unchanged(A) for A in (K, M, C)):
                raise ModelError("soil model: a mirror does not leave K, M, C and iota unchanged")
        x = np.random.default_rng(0).standard_normal(n)
        for a, b in zip(mirrors, mirrors[1:]):
            if not np.allclose(a.reflect(b.reflect(x)), b.reflect(a.reflect(x)), rtol=0.0, atol=1e-12):
                raise ModelError("soil model: the mirrors do not commute")
        object.__setattr__(self, "mirrors", mirrors)
        object.__setattr__(self, "symmetric_order", _frozen_permutation("symmetric_order", self.symmetric_order, n))
        meta = dict(self.metadata)
        meta.setdefault("n_dofs", n)
        for name, value in (("K", K), ("M", M), ("C", C), ("iota", iota), ("dof_h", dof_h),
                            ("dof_phi", dof_phi), ("metadata", meta)):
            object.__setattr__(self, name, value)

    @classmethod
    def derived(cls, K, M, C, iota, dof_h: int, dof_phi: int, metadata: dict, fill_order=None) -> SoilModel:
        """A model computed from a validated one by a congruence (``P^T A P`` with P orthonormal), kept
        without checking again: symmetry, a positive mass and stiffness diagonal and the interface
        DOFs carry over. The matrices are taken as given (CSR, read-only from here on)."""
        model = object.__new__(cls)
        fields = dict(K=sp.csr_matrix(K), M=sp.csr_matrix(M), C=sp.csr_matrix(C),
                      iota=np.array(iota, dtype=float).reshape(-1), dof_h=int(dof_h), dof_phi=int(dof_phi),
                      metadata=dict(metadata, n_dofs=int(K.shape[0])),
                      fill_order=None if fill_order is None else np.array(fill_order, dtype=np.int64),
                      mirrors=(), symmetric_order=None)
        for name in ("K", "M", "C"):
            a = _canonical(fields[name])
            _read_only(a.data, a.indices, a.indptr)
        _read_only(*(fields[name] for name in ("iota", "fill_order") if fields[name] is not None))
        for name, value in fields.items():
            object.__setattr__(model, name, value)
        return model

    @property
    def n_dofs(self) -> int:
        """Number of DOFs n."""
        return int(self.K.shape[0])

    @property
    def total_x_mass(self) -> float:
        """iota^T M iota [kg]: the mass moving with a rigid x translation."""
        return float(self.iota @ (self.M @ self.iota))


def build_soil_model(soil, foundation, *, progress: Progress | None = None, **options) -> SoilModel:
    """Build the layered hexahedral soil model from the config.

    Parameters
    ----------
    soil : rtdsst.config.schema.SoilSpec
        The ``[soil]`` section.
    foundation : rtdsst.config.schema.FoundationSpec
        The ``[foundation]`` section.
    progress : callable(stage, fraction), optional
        Told each stage of the build.
    **options
        ``lumped_mass``, ``foundation_divisions``, ``growth``: see
        :func:`rtdsst.models.soil_fe.build_soil_model`.

    Returns
    -------
    SoilModel
        The box with its rigid foundation, and its mirrors.
    """
    from rtdsst.models.soil_fe import build_soil_model as _build

    return _build(soil, foundation, progress=progress, **options)


def load_soil_model(matrices, dof_map, **options) -> SoilModel:
    """Import K, M (C) written by another FE code, and a DOF map.

    Parameters
    ----------
    matrices : mapping, path or None
        ``{"K": path, "M": path, "C": path (optional)}``, one ``.npz`` archive holding them, or
        None to take the files from the DOF map's ``[matrices]`` table.
    dof_map : path or dict
        A TOML/JSON DOF map, or its content: which DOFs are the foundation's translation and
        rocking, and which move with the ground.
    **options
        Passed on to :func:`rtdsst.models.matrix_import.load_soil_model`.

    Returns
    -------
    SoilModel
        The imported soil (no mirrors).
    """
    from rtdsst.models.matrix_import import load_soil_model as _load

    return _load(matrices, dof_map, **options)


def rayleigh_coefficients(damping_ratio: float, f1: float, f2: float) -> tuple[float, float]:
    """Rayleigh coefficients of ``C = a0 M + a1 K`` that give ``damping_ratio`` at two frequencies.

    Parameters
    ----------
    damping_ratio : float
        The damping ratio at ``f1`` and ``f2`` [-].
    f1, f2 : float
        The two frequencies, 0 < f1 < f2 [Hz].

    Returns
    -------
    tuple of float
        (a0 [1/s], a1 [s]).
    """
    if not (0.0 < f1 < f2) or not np.isfinite(f2):
        raise ModelError(f"Rayleigh damping: need two increasing positive frequencies, got {f1!r}, {f2!r}")
    w1, w2 = 2.0 * np.pi * f1, 2.0 * np.pi * f2
    return 2.0 * damping_ratio * w1 * w2 / (w1 + w2), 2.0 * damping_ratio / (w1 + w2)
