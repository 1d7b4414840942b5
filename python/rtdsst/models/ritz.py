"""Load-dependent Ritz vectors of the soil model (Wilson, Yuan and Dickens 1982).

Block generation from the seismic load pattern ``M iota`` and the two interface loads
(unit force at ``dof_h``, unit moment at ``dof_phi``), with one sparse factorisation
of K::

    X_1 = K^-1 [M iota, e_h, e_phi]          (static responses)
    X_j+1 = K^-1 M X_j                       (inertia loads of the last block)

each new vector M-orthogonalised against all previous ones (classical Gram-Schmidt,
done twice: re-orthogonalisation) and M-normalised; vectors whose remaining M-norm is
below a tolerance (linearly dependent: the Krylov space is exhausted) are dropped.
The reduced eigenproblem ``(Phi^T K Phi) Q = (Phi^T M Phi) Q W^2`` (scipy.linalg.eigh)
rotates the vectors to its eigenvectors: ``Phi^T M Phi = I``,
``Phi^T K Phi = diag(omega^2)``, and gives the Ritz frequencies.

With ``damping_vectors`` (default) each block also holds ``K^-1 C X_j`` for the
newest vectors, so the space follows the damped (non-proportional: boundary dashpots)
response too.

With ``shifts_hz`` (the default reduction: 3, 6, 9, 12, 15 Hz) the basis also holds,
for each shift frequency w_s, the real and imaginary parts of the damped response
``(K - w_s^2 M + i w_s C)^-1 [M iota, e_h, e_phi]``: the reduced model then reproduces the
full model's foundation response exactly at the shifts (multi-point moment matching,
rational Krylov), which the 0 Hz recursion alone does not reach above ~5 Hz on the
default soil (docs/reduction.md).

Mass participation in x of vector i: ``(phi_i^T M iota)^2 / (iota^T M iota)``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as la
import scipy.sparse as sp
import scipy.sparse.linalg as sla

from rtdsst.errors import ModelError
from rtdsst.models.soil_model import Progress, SoilModel

#: Version of the generation algorithm, part of the reduced model's cache key
#: (2: damped frequency-shifted blocks, ``shifts_hz``).
RITZ_METHOD_VERSION = 2

#: A new vector whose M-norm after orthogonalisation is below this fraction of its norm before is dropped.
DEPENDENCE_TOL = 1e-8


def factorize_spd(A: sp.spmatrix, order: np.ndarray | None = None, name: str = "K"):
    """Sparse LU of a symmetric positive definite matrix, symmetric ordering, no pivoting.

    ``order``: a fill-reducing permutation (e.g. ``SoilModel.fill_order``); None: SuperLU's
    minimum degree on A^T + A. Returns ``solve(b)`` for b of shape (n,) or (n, k).
    """
    A = sp.csc_matrix(A)
    try:
        if order is None:
            lu = sla.splu(A, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True})
            return lu.solve
        p = np.asarray(order)
        lu = sla.splu(sp.csc_matrix(A[p][:, p]), permc_spec="NATURAL", diag_pivot_thresh=0.0,
                      options={"SymmetricMode": True})
    except RuntimeError as exc:  # SuperLU: "Factor is exactly singular"
        raise ModelError(f"soil model: {name} is singular ({exc}); is the base fixed?") from exc
    inverse = np.empty_like(p)
    inverse[p] = np.arange(p.size)

    def solve(b: np.ndarray) -> np.ndarray:
        return lu.solve(np.ascontiguousarray(b[p]))[inverse]

    return solve


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float, copy=True)
    a.flags.writeable = False
    return a


@dataclass(frozen=True)
class RitzBasis:
    """M-orthonormal load-dependent Ritz vectors, rotated to the reduced eigenvectors.

    Attributes
    ----------
    Phi : (n, m) read-only; ``Phi^T M Phi = I``, ``Phi^T K Phi = diag((2 pi f)^2)``.
    frequencies_hz : (m,) Ritz frequencies, increasing [Hz].
    participation : (m,) x mass participation of each vector [-].
    cumulative_participation : (m,) running sum of ``participation``.
    generation_time_s : wall time of the generation incl. the factorisation [s].
    n_dropped : vectors dropped as linearly dependent.
    stop : "count" or "participation"; target : the participation target.
    """

    Phi: np.ndarray
    frequencies_hz: np.ndarray
    participation: np.ndarray
    cumulative_participation: np.ndarray
    generation_time_s: float
    n_dropped: int = 0
    stop: str = "count"
    target: float = 0.90
    start_loads: tuple[str, ...] = ("M iota", "unit force at dof_h", "unit moment at dof_phi")
    info: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        for name in ("Phi", "frequencies_hz", "participation", "cumulative_participation"):
            object.__setattr__(self, name, _readonly(getattr(self, name)))

    @property
    def n_vectors(self) -> int:
        return int(self.Phi.shape[1])

    @property
    def participation_sum(self) -> float:
        """Sum of the x mass participation of all vectors [-]."""
        return float(self.participation.sum())

    @property
    def target_reached(self) -> bool:
        return self.participation_sum >= self.target

    def project(self, matrix: sp.spmatrix) -> np.ndarray:
        """Dense ``Phi^T A Phi`` (m, m)."""
        return np.asarray(self.Phi.T @ (matrix @ self.Phi))


def _participation(Phi: np.ndarray, Miota: np.ndarray, total: float) -> np.ndarray:
    return (Phi.T @ Miota) ** 2 / total


def factorize_dynamic(model: SoilModel, frequency_hz: float):
    """``solve(b)`` with the dynamic stiffness ``Z = K - w^2 M + i w C`` (w = 2 pi f), b complex (n,) or (n, k).

    SuperLU is far slower on complex matrices, so this factorises the real equivalent
    ``[[K - w^2 M, -w C], [w C, K - w^2 M]]`` in the model's fill-reducing order with the
    real and imaginary parts of each DOF side by side (threshold pivoting: the matrix is
    indefinite above the first frequency).
    """
    n = model.n_dofs
    w = 2.0 * np.pi * float(frequency_hz)
    p = model.fill_order if model.fill_order is not None else np.arange(n)
    p2 = np.column_stack([p, p + n]).ravel()
    Ar = model.K - (w * w) * model.M
    Ai = w * model.C
    B = sp.bmat([[Ar, -Ai], [Ai, Ar]], format="csc")[p2][:, p2].tocsc()
    try:
        lu = sla.splu(B, permc_spec="NATURAL", diag_pivot_thresh=0.1, options={"SymmetricMode": True})
    except RuntimeError as exc:
        raise ModelError(f"soil model: K - w^2 M + i w C at {frequency_hz:g} Hz is singular ({exc})") from exc

    def solve(b: np.ndarray) -> np.ndarray:
        b = np.asarray(b, dtype=complex)
        flat = b.ndim == 1
        b2 = b.reshape(n, -1)
        x = np.empty((2 * n, b2.shape[1]))
        x[p2] = lu.solve(np.ascontiguousarray(np.vstack([b2.real, b2.imag])[p2]))
        out = x[:n] + 1j * x[n:]
        return out[:, 0] if flat else out

    return solve


def load_dependent_ritz(model: SoilModel, n_vectors: int = 60, *, stop: str = "count",
                        participation_target: float = 0.90, extra_loads: np.ndarray | None = None,
                        damping_vectors: bool = True, shifts_hz=(),
                        progress: Progress | None = None) -> RitzBasis:
    """Generate load-dependent Ritz vectors of ``model``, optionally with frequency-shifted blocks.

    Without ``shifts_hz`` this is the classic recursion of Wilson, Yuan and Dickens at 0 Hz
    (module docstring). Each shift frequency ``f_s > 0`` first adds the real and imaginary
    parts of the damped response to the start loads ``L = [M iota, e_h, e_phi]``::

        X_s = (K - w_s^2 M + i w_s C)^-1 L,    w_s = 2 pi f_s

    (one factorisation each: :func:`factorize_dynamic`; ``2 len(L)`` vectors per shift);
    the 0 Hz recursion gives the other ``n_vectors - 2 len(L) k``. The recursion is kept
    M-orthonormal among itself, so its blocks remain a Krylov sequence; the shifted vectors
    are M-orthogonalised against it (a dependent one is replaced by a further recursion
    vector). Since ``X_s`` lies in the basis, the Galerkin-reduced model
    reproduces the full model's response to every start load at every shift *exactly*,
    damping included (the dashpots are non-proportional, so the undamped shift-invert
    ``(K - w_s^2 M)^-1`` would not): a rational Krylov space, i.e. multi-point moment
    matching over the band the shifts span, where the 0 Hz recursion only matches at 0 Hz
    and converges from the lowest frequency up - missing the foundation's 5-15 Hz response
    of the default soil with 60 vectors.

    Parameters
    ----------
    model : the soil model (K must be nonsingular: fixed base).
    n_vectors : the number of vectors (stop="count") or the most vectors (stop="participation").
        The 0 Hz recursion gets at least ``2 len(L)`` of them: the shifts above the
        ``(n_vectors - 2 len(L)) // (2 len(L))`` lowest are left out (``info["omitted_shifts_hz"]``).
    stop : "count": exactly ``n_vectors`` (fewer only if the Krylov space is exhausted);
        "participation": the 0 Hz recursion up to the first vector where the cumulative x
        mass participation reaches ``participation_target``, then the shifted vectors.
    participation_target : in (0, 1].
    extra_loads : optional (n, k) further starting load patterns.
    damping_vectors : also take ``K^-1 C X_j`` into each block of the 0 Hz recursion
        (second-order Krylov), so the basis can represent the non-proportional boundary
        dashpots (default). False: the classic WYD recursion ``K^-1 M X_j``; its basis
        depends on K and M only, which is enough for proportional damping but misses the
        dashpot-dominated response (on a small test box: 14 % vs 1 % transfer-function
        error with 30 vectors).
    shifts_hz : shift frequencies [Hz], each > 0, distinct (a 0 is ignored: the 0 Hz
        recursion is always there); empty: classic.
    progress : optional ``progress(stage, fraction)`` callback.

    Returns
    -------
    RitzBasis
    """
    if stop not in ("count", "participation"):
        raise ModelError(f"Ritz reduction: stop = {stop!r}, expected 'count' or 'participation'")
    n = model.n_dofs
    if not 1 <= int(n_vectors) <= n:
        raise ModelError(f"Ritz reduction: n_vectors = {n_vectors!r}, expected 1..{n} (the model's DOFs)")
    if not 0.0 < participation_target <= 1.0:
        raise ModelError(f"Ritz reduction: participation target {participation_target!r} not in (0, 1]")
    given = [float(f) for f in np.atleast_1d(np.asarray(shifts_hz, dtype=float))]
    if not all(np.isfinite(f) and f >= 0.0 for f in given) or len(set(given)) != len(given):
        raise ModelError(f"Ritz reduction: shifts_hz = {given!r}, expected distinct frequencies >= 0 Hz")
    shifts = sorted(f for f in given if f > 0.0)
    n_vectors = int(n_vectors)
    report = progress or (lambda stage, fraction: None)
    t0 = time.perf_counter()
    M = model.M
    Miota = M @ model.iota
    total = float(model.iota @ Miota)
    loads = [Miota, np.eye(1, n, model.dof_h).ravel(), np.eye(1, n, model.dof_phi).ravel()]
    if extra_loads is not None:
        extra = np.asarray(extra_loads, dtype=float).reshape(n, -1)
        loads += list(extra.T)
    start = np.column_stack(loads)
    # the 0 Hz recursion keeps at least one block with its damping vectors (the static
    # response and its first correction); higher shifts that do not fit are left out
    per = 2 * start.shape[1]
    n_fit = max(0, (n_vectors - per) // per)
    shifts, omitted = shifts[:n_fit], shifts[n_fit:]
    V = np.zeros((n, n_vectors), order="F")      # the M-orthonormal basis
    MV = np.zeros((n, n_vectors), order="F")     # M @ V, kept to save products
    state = {"m": 0, "dropped": 0, "captured": 0.0}  # captured: participation of span(V), rotation-invariant

    def target_reached() -> bool:
        return stop == "participation" and state["captured"] >= participation_target

    def add(x: np.ndarray) -> bool:
        """M-orthogonalise ``x`` against V (classical Gram-Schmidt twice) and append it unless dependent."""
        m = state["m"]
        x = np.array(x)
        norm0 = np.sqrt(abs(x @ (M @ x)))
        for _ in range(2):
            if m:
                x -= V[:, :m] @ (MV[:, :m].T @ x)
        Mx = M @ x
        norm = np.sqrt(max(x @ Mx, 0.0))
        if not norm > DEPENDENCE_TOL * norm0:
            state["dropped"] += 1
            return False
        V[:, m], MV[:, m] = x / norm, Mx / norm
        state["captured"] += float(MV[:, m] @ model.iota) ** 2 / total
        state["m"] = m + 1
        report("Ritz vectors", state["m"] / n_vectors)
        return True

    def recursion():
        """The 0 Hz recursion's vectors, M-orthonormal among themselves: kept apart from the
        shifted ones so that its blocks stay a Krylov sequence of K^-1 M (and K^-1 C)."""
        solve = factorize_spd(model.K, model.fill_order)
        W = np.zeros((n, n_vectors), order="F")
        MW = np.zeros((n, n_vectors), order="F")
        k = 0
        block = solve(start)
        while k < n_vectors:
            new = []
            for x in block.T:
                x = np.array(x)
                norm0 = np.sqrt(abs(x @ (M @ x)))
                for _ in range(2):
                    if k:
                        x -= W[:, :k] @ (MW[:, :k].T @ x)
                Mx = M @ x
                norm = np.sqrt(max(x @ Mx, 0.0))
                if not norm > DEPENDENCE_TOL * norm0:
                    state["dropped"] += 1
                    continue
                W[:, k], MW[:, k] = x / norm, Mx / norm
                new.append(k)
                yield W[:, k]
                k += 1
                if k == n_vectors:
                    return
            if not new:
                return                    # Krylov space exhausted
            head = new[: len(loads)]
            rhs = MW[:, new] if not damping_vectors else np.column_stack([MW[:, head], model.C @ W[:, head]])
            block = solve(rhs)

    report("factorising K", 0.0)
    static = recursion()
    n_static = 0
    # the 0 Hz recursion first (its share), then the shifted vectors, then the recursion again
    # for any shifted vector dropped as dependent
    for x in static:
        n_static += add(x)
        if state["m"] >= n_vectors - per * len(shifts) or target_reached():
            break
    per_shift = []
    for k, shift in enumerate(shifts):
        if state["m"] == n_vectors:
            per_shift.append(0)
            continue
        report(f"factorising K - w^2 M + i w C at {shift:g} Hz", state["m"] / n_vectors)
        X = factorize_dynamic(model, shift)(start)
        kept = 0
        for x in np.column_stack([X.real, X.imag]).T:
            if state["m"] == n_vectors:
                break
            kept += add(x)
        per_shift.append(kept)
    if not target_reached():
        for x in static:
            if state["m"] == n_vectors:
                break
            n_static += add(x)
    static.close()
    m = state["m"]
    first = m - n_static
    V = V[:, :m]
    report("reduced eigenproblem", 0.99)
    Kr = V.T @ (model.K @ V)
    Mr = MV[:, :m].T @ V
    w2, Q = la.eigh(0.5 * (Kr + Kr.T), 0.5 * (Mr + Mr.T))
    Phi = V @ Q
    freqs = np.sqrt(np.clip(w2, 0.0, None)) / (2.0 * np.pi)
    part = _participation(Phi, Miota, total)
    elapsed = time.perf_counter() - t0
    report("done", 1.0)
    return RitzBasis(Phi=Phi, frequencies_hz=freqs, participation=part,
                     cumulative_participation=np.cumsum(part), generation_time_s=elapsed,
                     n_dropped=state["dropped"], stop=stop, target=participation_target,
                     info={"n_dofs": n, "requested": n_vectors, "damping_vectors": damping_vectors,
                           "shifts_hz": shifts, "vectors_per_shift": per_shift, "omitted_shifts_hz": omitted,
                           "static_recursion_vectors": m - first})


def ritz_basis_from_spec(model: SoilModel, reduction, *, damping_vectors: bool | None = None,
                         progress: Progress | None = None) -> RitzBasis:
    """:func:`load_dependent_ritz` with the settings of a :class:`rtdsst.config.schema.ReductionSpec`
    (``damping_vectors`` given here overrides the spec's)."""
    dv = getattr(reduction, "damping_vectors", True) if damping_vectors is None else damping_vectors
    return load_dependent_ritz(model, reduction.n_vectors, stop=reduction.stop,
                               participation_target=reduction.mass_participation_target,
                               damping_vectors=dv, shifts_hz=getattr(reduction, "shifts_hz", ()),
                               progress=progress)


@dataclass(frozen=True)
class ExactModes:
    """The lowest exact eigenmodes of a model (M-normalised shapes, increasing frequencies)."""

    shapes: np.ndarray
    frequencies_hz: np.ndarray
    participation: np.ndarray
    solve_time_s: float

    def __post_init__(self) -> None:
        for name in ("shapes", "frequencies_hz", "participation"):
            object.__setattr__(self, name, _readonly(getattr(self, name)))


def exact_modes(model: SoilModel, n_modes: int, *, progress: Progress | None = None) -> ExactModes:
    """The first ``n_modes`` eigenmodes by shift-invert Lanczos (scipy eigsh, sigma = 0).

    The shift-invert operator uses the same symmetric sparse factorisation of K as the Ritz
    generation, so the two are timed on equal terms.
    """
    n = model.n_dofs
    if not 1 <= n_modes < n - 1:
        raise ModelError(f"exact modes: n_modes = {n_modes!r}, expected 1..{n - 2}")
    report = progress or (lambda stage, fraction: None)
    t0 = time.perf_counter()
    report("factorising K", 0.0)
    solve = factorize_spd(model.K, model.fill_order)
    op = sla.LinearOperator((n, n), matvec=solve, dtype=float)
    report("eigsh", 0.1)
    w, v = sla.eigsh(model.K, k=n_modes, M=model.M, sigma=0.0, which="LM", OPinv=op)
    order = np.argsort(w)
    w, v = w[order], v[:, order]
    v = v / np.sqrt(np.einsum("ij,ij->j", v, model.M @ v))
    Miota = model.M @ model.iota
    part = _participation(v, Miota, float(model.iota @ Miota))
    report("done", 1.0)
    return ExactModes(shapes=v, frequencies_hz=np.sqrt(np.clip(w, 0, None)) / (2 * np.pi),
                      participation=part, solve_time_s=time.perf_counter() - t0)


@dataclass(frozen=True)
class RitzTableRow:
    """One row of the Ritz table (like Table 2 of the paper)."""

    order: int                      # 1-based Ritz vector order
    frequency_hz: float
    participation: float
    cumulative: float
    complete_mode: int | None = None   # 1-based index of the best-matching exact mode (MAC)
    mac: float | None = None
    complete_frequency_hz: float | None = None


def modal_assurance(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """MAC matrix (columns of A vs columns of B): (a^T b)^2 / ((a^T a)(b^T b))."""
    num = (A.T @ B) ** 2
    return num / np.outer(np.einsum("ij,ij->j", A, A), np.einsum("ij,ij->j", B, B))


def ritz_table(basis: RitzBasis, full_modes: ExactModes | None = None) -> list[RitzTableRow]:
    """Per Ritz vector: frequency, x mass participation, cumulative sum and, with ``full_modes``,
    the exact mode it matches best by MAC (only meaningful if enough exact modes are given)."""
    mac = modal_assurance(basis.Phi, full_modes.shapes) if full_modes is not None else None
    rows = []
    for i in range(basis.n_vectors):
        extra = {}
        if mac is not None:
            j = int(np.argmax(mac[i]))
            extra = {"complete_mode": j + 1, "mac": float(mac[i, j]),
                     "complete_frequency_hz": float(full_modes.frequencies_hz[j])}
        rows.append(RitzTableRow(i + 1, float(basis.frequencies_hz[i]), float(basis.participation[i]),
                                 float(basis.cumulative_participation[i]), **extra))
    return rows


def format_ritz_table(rows: list[RitzTableRow], *, min_participation: float = 0.0) -> str:
    """Plain-text table; rows below ``min_participation`` are skipped (the first and last always shown)."""
    with_modes = any(r.complete_mode is not None for r in rows)
    head = f"{'Ritz':>4} {'f [Hz]':>8} {'particip.':>10} {'cumul.':>7}"
    if with_modes:
        head += f" {'mode':>5} {'f_mode':>8} {'MAC':>5}"
    lines = [head]
    for k, r in enumerate(rows):
        if r.participation < min_participation and k not in (0, len(rows) - 1):
            continue
        line = f"{r.order:4d} {r.frequency_hz:8.3f} {r.participation:10.3e} {r.cumulative:7.4f}"
        if with_modes and r.complete_mode is not None:
            line += f" {r.complete_mode:5d} {r.complete_frequency_hz:8.3f} {r.mac:5.2f}"
        lines.append(line)
    lines.append(f"sum of mass participation: {rows[-1].cumulative if rows else 0.0:.4f}")
    return "\n".join(lines)
