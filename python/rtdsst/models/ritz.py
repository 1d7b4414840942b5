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
from contextlib import contextmanager
from dataclasses import dataclass, field
from itertools import islice

import numpy as np
import scipy.linalg as la
import scipy.sparse as sp
import scipy.sparse.linalg as sla

from rtdsst.errors import ModelError
from rtdsst.models.soil_model import Progress, SoilModel, symmetric_part

# factorize_dynamic is used through this module by the frequency response
from rtdsst.models.sparse_direct import (  # noqa: F401
    DynamicStiffness,
    default_backend,
    factorize_dynamic,
    factorize_spd,
    single_threaded_blas,
)

__all__ = [
    "ExactModes",
    "RITZ_METHOD_VERSION",
    "RitzBasis",
    "exact_modes",
    "load_dependent_ritz",
    "ritz_basis_from_spec",
]

#: Version of the generation algorithm, part of the reduced model's cache key
#: (2: damped frequency-shifted blocks, ``shifts_hz``; 3: block Gram-Schmidt and the
#: PARDISO factorisations; 4: on the fields the mirrors of the model keep - 3 and 4
#: span the same space, with other rounding). Bump it with any change that changes the vectors.
RITZ_METHOD_VERSION = 4

#: Without PARDISO's flop counts: one SuperLU factorisation of the real equivalent of
#: K - w^2 M + i w C costs about this many of K (measured on the default soil: 96 s vs 31 s).
SUPERLU_SHIFT_COST = 3.0

#: PARDISO's single-precision complex factorisation of Z runs at about this many times the flop
#: rate of K's analysis and double-precision Cholesky (default soil: 32 G flops in 1.45 CPU-s
#: against 8.1 G in 1.43): the estimate of a mixed-precision shift divides the flop ratio by it.
MIXED_SHIFT_RATE = 4.0

#: A new vector whose M-norm after orthogonalisation is below this fraction of its norm before is dropped.
DEPENDENCE_TOL = 1e-8


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float, copy=True)
    a.flags.writeable = False
    return a


@dataclass(frozen=True)
class RitzBasis:
    """M-orthonormal load-dependent Ritz vectors, rotated to the reduced eigenvectors.

    Parameters
    ----------
    Phi : ndarray (n, m)
        The vectors (read-only): ``Phi^T M Phi = I``, ``Phi^T K Phi = diag((2 pi f)^2)``.
    frequencies_hz : ndarray (m,)
        Ritz frequencies, increasing [Hz].
    participation : ndarray (m,)
        x mass participation of each vector [-].
    cumulative_participation : ndarray (m,)
        Running sum of ``participation``.
    generation_time_s : float
        Wall time of the generation, the factorisations included [s].
    n_dropped : int
        Vectors dropped as linearly dependent.
    stop : str
        ``"count"`` or ``"participation"``: what ended the generation (:func:`load_dependent_ritz`).
    target : float
        The participation target of ``stop = "participation"``.
    start_loads : tuple of str
        What the start loads were.
    info : dict
        How the vectors were made: the shifts used, the backend, the timings of each part.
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


class _Stopwatch:
    """Wall and CPU time per named part of the generation, exclusive: a part entered inside another
    pauses it. The CPU time (all threads of the process) is what a part costs on a shared machine,
    where the wall time also counts the other processes' share of the cores."""

    def __init__(self) -> None:
        self.totals: dict[str, float] = {}
        self.cpu_totals: dict[str, float] = {}
        self._stack: list[str] = []
        self._t = time.perf_counter()
        self._cpu = time.process_time()

    def _switch(self) -> None:
        now, cpu = time.perf_counter(), time.process_time()
        if self._stack:
            part = self._stack[-1]
            self.totals[part] = self.totals.get(part, 0.0) + now - self._t
            self.cpu_totals[part] = self.cpu_totals.get(part, 0.0) + cpu - self._cpu
        self._t, self._cpu = now, cpu

    @contextmanager
    def part(self, name: str):
        self._switch()
        self._stack.append(name)
        try:
            yield
        finally:
            self._switch()
            self._stack.pop()


class _MOrthonormal:
    """Columns kept M-orthonormal by classical Gram-Schmidt done twice (re-orthogonalisation), by blocks.

    A new block is projected out of the columns already held (two passes of matrix products),
    then each of its columns out of those of the block added before it; a column whose
    remaining M-norm is at most ``DEPENDENCE_TOL`` of its own is dropped as linearly dependent.
    """

    def __init__(self, M: sp.spmatrix, n: int, capacity: int):
        self.M = M
        self.V = np.zeros((n, capacity), order="F")
        self.MV = np.zeros((n, capacity), order="F")   # M @ V, kept to save products
        self.m = 0
        self.dropped = 0

    def copy_from(self, other: _MOrthonormal, k: int) -> list[int]:
        """Append the next ``k`` columns of ``other`` as they are (already M-orthonormal to ours:
        while this basis holds ``other``'s first columns, nothing else)."""
        m = self.m
        self.V[:, m:m + k], self.MV[:, m:m + k] = other.V[:, m:m + k], other.MV[:, m:m + k]
        self.m = m + k
        return list(range(m, m + k))

    def add(self, X: np.ndarray, limit: int | None = None) -> list[int]:
        """Append the columns of ``X`` in order until ``limit`` columns are held; returns the new column indices."""
        limit = self.V.shape[1] if limit is None else min(int(limit), self.V.shape[1])
        X = np.array(X, dtype=float, order="F", copy=True).reshape(self.V.shape[0], -1)
        norm0 = np.sqrt(np.abs(np.einsum("ij,ij->j", X, self.M @ X)))
        m0 = self.m
        if m0:
            V, MV = self.V[:, :m0], self.MV[:, :m0]
            for _ in range(2):
                X -= V @ (MV.T @ X)
        new = []
        for j in range(X.shape[1]):
            if self.m >= limit:
                break
            x = X[:, j]
            if self.m > m0:
                B, MB = self.V[:, m0:self.m], self.MV[:, m0:self.m]
                for _ in range(2):
                    x -= B @ (MB.T @ x)
            Mx = self.M @ x
            norm = np.sqrt(max(float(x @ Mx), 0.0))
            if not norm > DEPENDENCE_TOL * norm0[j]:
                self.dropped += 1
                continue
            self.V[:, self.m], self.MV[:, self.m] = x / norm, Mx / norm
            new.append(self.m)
            self.m += 1
        return new


def _recursion(model: SoilModel, solve, start: np.ndarray, n_vectors: int, damping_vectors: bool,
               watch: _Stopwatch, basis: _MOrthonormal):
    """The 0 Hz recursion's vectors, M-orthonormal among themselves (``basis``): kept apart from the
    shifted ones so that its blocks stay a Krylov sequence of K^-1 M (and K^-1 C)."""
    n_loads = start.shape[1]
    with watch.part("solves with K"):
        block = solve(start)
    while basis.m < n_vectors:
        with watch.part("orthogonalisation"):
            new = basis.add(block)
        for i in new:
            yield basis.V[:, i]
        if not new:
            return                    # Krylov space exhausted
        head = new[:n_loads]
        with watch.part("damping and inertia loads"):
            rhs = (basis.MV[:, new] if not damping_vectors
                   else np.column_stack([basis.MV[:, head], model.C @ basis.V[:, head]]))
        with watch.part("solves with K"):
            block = solve(rhs)


class _Outlook:
    """Progress of the generation and the time it still needs, from what the factorisations cost so far.

    The factorisations dominate: one of K, then one of Z per shift, each predicted from
    PARDISO's flop count of the analysis at the rate K was factorised at (in mixed precision
    ``MIXED_SHIFT_RATE`` times that rate; SuperLU: a shift costs about ``SUPERLU_SHIFT_COST``
    factorisations of K), then from the shifts measured.
    """

    def __init__(self, report: Progress, n_shifts: int):
        self.report = report
        self.n_shifts = n_shifts
        self.t0 = time.perf_counter()
        self.t_K = None
        self.shift_times: list[float] = []
        self.shift_guess = None
        self.fraction = 0.0

    def factorised_K(self, seconds: float, mflop_K: float | None, mflop_Z: float | None, *,
                     rate_Z: float = 1.0) -> None:
        """K took ``seconds``; a shift is guessed at the flop ratio Z/K over ``rate_Z`` (Z's flop
        rate relative to K's) times that."""
        self.t_K = max(seconds, 1e-3)
        ratio = mflop_Z / mflop_K / rate_Z if mflop_K and mflop_Z else SUPERLU_SHIFT_COST
        self.shift_guess = ratio * self.t_K

    def factorised_shift(self, seconds: float) -> None:
        self.shift_times.append(seconds)

    def seconds_left(self) -> float:
        per_shift = np.mean(self.shift_times) if self.shift_times else (self.shift_guess or 0.0)
        # the 0 Hz recursion's solves and the rest: about one more factorisation of K
        return per_shift * (self.n_shifts - len(self.shift_times)) + (self.t_K or 0.0)

    def __call__(self, stage: str) -> None:
        elapsed = time.perf_counter() - self.t0
        left = self.seconds_left()
        text = f"{stage} (about {left:.0f} s left)" if self.t_K is not None and left >= 1.0 else stage
        if self.t_K is not None:      # before that there is no estimate: 0 %; never backwards after
            self.fraction = max(self.fraction, min(elapsed / max(elapsed + left, 1e-9), 0.99))
        self.report(text, self.fraction)


@single_threaded_blas()
def load_dependent_ritz(model: SoilModel, n_vectors: int = 60, *, stop: str = "count",
                        participation_target: float = 0.90, extra_loads: np.ndarray | None = None,
                        damping_vectors: bool = True, shifts_hz=(), backend: str | None = None,
                        progress: Progress | None = None) -> RitzBasis:
    """Generate load-dependent Ritz vectors of ``model``, optionally with frequency-shifted blocks.

    Without ``shifts_hz`` this is the classic recursion of Wilson, Yuan and Dickens at 0 Hz
    (module docstring). Each shift frequency ``f_s > 0`` first adds the real and imaginary
    parts of the damped response to the start loads ``L = [M iota, e_h, e_phi]``::

        X_s = (K - w_s^2 M + i w_s C)^-1 L,    w_s = 2 pi f_s

    (one numeric factorisation each, of a pattern analysed once:
    :class:`rtdsst.models.sparse_direct.DynamicStiffness`; ``2 len(L)`` vectors per shift);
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

    A model with mirrors (:attr:`SoilModel.mirrors`, the built soil box's two) is reduced on
    the fields they keep when every start load is kept by them: the same space, from a
    quarter of the DOFs (``info["symmetric_dofs"]``; docs/reduction.md).

    Parameters
    ----------
    model : SoilModel
        The soil model (K must be nonsingular: fixed base).
    n_vectors : the number of vectors (stop="count") or the most vectors (stop="participation").
        The 0 Hz recursion gets at least ``2 len(L)`` of them: the shifts above the
        ``(n_vectors - 2 len(L)) // (2 len(L))`` lowest are left out (``info["omitted_shifts_hz"]``).
    stop : "count": exactly ``n_vectors`` (fewer only if the Krylov space is exhausted);
        "participation": the 0 Hz recursion up to the first vector where the cumulative x
        mass participation reaches ``participation_target``, then the shifted vectors.
    participation_target : float
        The cumulative x mass participation that ends ``stop="participation"``, in (0, 1].
    extra_loads : ndarray (n, k), optional
        Further starting load patterns.
    damping_vectors : also take ``K^-1 C X_j`` into each block of the 0 Hz recursion
        (second-order Krylov), so the basis can represent the non-proportional boundary
        dashpots (default). False: the classic WYD recursion ``K^-1 M X_j``; its basis
        depends on K and M only, which is enough for proportional damping but misses the
        dashpot-dominated response (on a small test box: 14 % vs 1 % transfer-function
        error with 30 vectors).
    shifts_hz : shift frequencies [Hz], each > 0, distinct (a 0 is ignored: the 0 Hz
        recursion is always there); empty: classic.
    backend : sparse solver, "pardiso", "superlu" or None (the default:
        :func:`rtdsst.models.sparse_direct.default_backend`); the same vectors either way.
    progress : optional ``progress(stage, fraction)`` callback; once K is factorised the
        stages say how many seconds are still needed.

    Returns
    -------
    RitzBasis
        ``info["timings_s"]``, ``info["cpu_timings_s"]``: wall and CPU time of each part of the
        generation; ``info["cpu_s"]``: its CPU time in all.
    """
    if stop not in ("count", "participation"):
        raise ModelError(f"Ritz reduction: stop = {stop!r}, expected 'count' or 'participation'")
    options = dict(n_vectors=n_vectors, stop=stop, participation_target=participation_target,
                   damping_vectors=damping_vectors, shifts_hz=shifts_hz, backend=backend, progress=progress)
    extra = None if extra_loads is None else np.asarray(extra_loads, dtype=float).reshape(model.n_dofs, -1)
    if model.mirrors and (extra is None or all(m.keeps(extra) for m in model.mirrors)):
        return _on_the_symmetric_part(model, extra, options)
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
    t0, cpu0 = time.perf_counter(), time.process_time()
    watch = _Stopwatch()
    M = model.M
    Miota = M @ model.iota
    total = float(model.iota @ Miota)
    loads = [Miota, np.eye(1, n, model.dof_h).ravel(), np.eye(1, n, model.dof_phi).ravel()]
    if extra is not None:
        loads += list(extra.T)
    start = np.column_stack(loads)
    # the 0 Hz recursion keeps at least one block with its damping vectors (the static
    # response and its first correction); higher shifts that do not fit are left out
    per = 2 * start.shape[1]
    n_fit = max(0, (n_vectors - per) // per)
    shifts, omitted = shifts[:n_fit], shifts[n_fit:]
    outlook = _Outlook(progress or (lambda stage, fraction: None), len(shifts))
    basis = _MOrthonormal(M, n, n_vectors)
    captured = [0.0]   # participation of span(basis): rotation-invariant
    only_recursion = [True]   # the basis holds the recursion's first vectors, in order, and nothing else

    def target_reached() -> bool:
        return stop == "participation" and captured[0] >= participation_target

    def take(source, limit: int, *, until_target: bool) -> int:
        """Add vectors of ``source`` until the basis holds ``limit`` (or, with ``until_target``, the
        participation target is reached: one vector at a time then); returns how many were added."""
        added = 0
        while basis.m < limit and not (until_target and target_reached()):
            chunk = list(islice(source, 1 if stop == "participation" else limit - basis.m))
            if not chunk:
                break
            with watch.part("orthogonalisation"):
                if only_recursion[0]:     # the recursion's next vectors: orthonormal to all held
                    new = basis.copy_from(recursion, len(chunk))
                else:
                    new = basis.add(np.column_stack(chunk), limit)
            captured[0] += float(np.sum((basis.MV[:, new].T @ model.iota) ** 2)) / total
            added += len(new)
        return added

    with watch.part("factorising K"):
        backend = backend or default_backend()    # loads MKL: not part of the time K takes
    outlook("factorising K")
    with watch.part("factorising K"):
        t = time.perf_counter()
        solve = factorize_spd(model.K, model.fill_order, backend=backend)
        t_K = time.perf_counter() - t
    dynamic = None
    if shifts:
        with watch.part("analysing K - w^2 M + i w C"):
            dynamic = DynamicStiffness.of(model, backend=backend)
    outlook.factorised_K(t_K, getattr(solve, "mflop", None), dynamic.factor_mflop if dynamic else None,
                         rate_Z=MIXED_SHIFT_RATE if dynamic is not None and dynamic.precision == "mixed" else 1.0)
    recursion = _MOrthonormal(M, n, n_vectors)
    static = _recursion(model, solve, start, n_vectors, damping_vectors, watch, recursion)
    outlook("Ritz vectors: 0 Hz recursion")
    # the 0 Hz recursion first (its share), then the shifted vectors, then the recursion again
    # for any shifted vector dropped as dependent
    n_static = take(static, n_vectors - per * len(shifts), until_target=True)
    per_shift = []
    for k, shift in enumerate(shifts):
        if basis.m == n_vectors:
            per_shift.append(0)
            continue
        outlook(f"Ritz vectors: factorising K - w^2 M + i w C at {shift:g} Hz ({k + 1}/{len(shifts)})")
        with watch.part("factorising K - w^2 M + i w C"):
            t = time.perf_counter()
            solve_Z = dynamic.factor(shift)
            outlook.factorised_shift(time.perf_counter() - t)
        with watch.part("solves with K - w^2 M + i w C"):
            X = solve_Z(start)
        with watch.part("orthogonalisation"):
            new = basis.add(np.column_stack([X.real, X.imag]), n_vectors)
        only_recursion[0] = False
        per_shift.append(len(new))
        captured[0] += float(np.sum((basis.MV[:, new].T @ model.iota) ** 2)) / total
    if not target_reached():
        n_static += take(static, n_vectors, until_target=False)
    static.close()
    m = basis.m
    outlook("Ritz vectors: reduced eigenproblem")
    with watch.part("reduced eigenproblem"):
        V = basis.V[:, :m]
        Kr = V.T @ (model.K @ V)
        Mr = basis.MV[:, :m].T @ V
        w2, Q = la.eigh(0.5 * (Kr + Kr.T), 0.5 * (Mr + Mr.T))
        Phi = V @ Q
    freqs = np.sqrt(np.clip(w2, 0.0, None)) / (2.0 * np.pi)
    part = _participation(Phi, Miota, total)
    elapsed = time.perf_counter() - t0
    outlook.report("done", 1.0)
    return RitzBasis(Phi=Phi, frequencies_hz=freqs, participation=part,
                     cumulative_participation=np.cumsum(part), generation_time_s=elapsed,
                     n_dropped=basis.dropped + recursion.dropped, stop=stop, target=participation_target,
                     info={"n_dofs": n, "requested": n_vectors, "damping_vectors": damping_vectors,
                           "shifts_hz": shifts, "vectors_per_shift": per_shift, "omitted_shifts_hz": omitted,
                           "static_recursion_vectors": n_static,
                           "backend": backend,
                           "shift_precision": dynamic.precision if dynamic is not None else None,
                           "shifts_refactorised_in_double": dynamic.n_double_fallbacks if dynamic is not None else 0,
                           "timings_s": dict(watch.totals), "cpu_timings_s": dict(watch.cpu_totals),
                           "cpu_s": time.process_time() - cpu0})


def _on_the_symmetric_part(model: SoilModel, extra_loads, options: dict) -> RitzBasis:
    """The Ritz vectors of a mirror-symmetric model, generated on the fields its mirrors keep.

    Every start load is kept by each mirror (``R L = parity L``) and K, M and C commute with
    the reflections, so every vector the generation makes is kept too: with P the orthonormal
    basis of the kept fields, ``Z(w)^-1 L = P (P^T Z(w) P)^-1 P^T L``, and likewise for K
    and for the M-inner products. The generation on ``P^T K P``, ``P^T M P``, ``P^T C P``
    (a quarter of the DOFs with the soil box's two mirrors) therefore spans the same space
    as on the whole model; the vectors are ``P Phi_s``.
    """
    t0, cpu0 = time.perf_counter(), time.process_time()
    order = model.symmetric_order if model.symmetric_order is not None else model.fill_order
    P = symmetric_part(model.mirrors, order)
    Pt = P.T.tocsr()
    column = np.full(model.n_dofs, -1)
    column[P.indices[P.indptr[:-1]]] = np.arange(P.shape[1])  # a DOF of each column (the interface DOFs: theirs)
    part = SoilModel.derived(K=Pt @ model.K @ P, M=Pt @ model.M @ P, C=Pt @ model.C @ P, iota=Pt @ model.iota,
                             dof_h=int(column[model.dof_h]), dof_phi=int(column[model.dof_phi]),
                             metadata={"source": "the fields the model's mirrors keep"},
                             fill_order=None if order is None else np.arange(P.shape[1]))
    projection_s, projection_cpu_s = time.perf_counter() - t0, time.process_time() - cpu0
    basis = load_dependent_ritz(part, extra_loads=None if extra_loads is None else Pt @ extra_loads, **options)
    info = dict(basis.info, n_dofs=model.n_dofs, symmetric_dofs=part.n_dofs,
                mirrors=list(model.metadata.get("mirrors", [])))
    info["timings_s"] = {"symmetric part": projection_s, **info["timings_s"]}
    info["cpu_timings_s"] = {"symmetric part": projection_cpu_s, **info["cpu_timings_s"]}
    info["cpu_s"] = time.process_time() - cpu0
    return RitzBasis(Phi=np.asarray(P @ basis.Phi), frequencies_hz=basis.frequencies_hz,
                     participation=basis.participation, cumulative_participation=basis.cumulative_participation,
                     generation_time_s=time.perf_counter() - t0, n_dropped=basis.n_dropped, stop=basis.stop,
                     target=basis.target, info=info)


def ritz_basis_from_spec(model: SoilModel, reduction, *, damping_vectors: bool | None = None,
                         progress: Progress | None = None) -> RitzBasis:
    """:func:`load_dependent_ritz` with the settings of a ``[reduction]`` section.

    Parameters
    ----------
    model : rtdsst.models.soil_model.SoilModel
        The soil model.
    reduction : rtdsst.config.schema.ReductionSpec
        ``n_vectors``, ``shifts_hz`` and ``damping_vectors``.
    damping_vectors : bool, optional
        Overrides the spec's ``damping_vectors`` when given.
    progress : callable(stage, fraction), optional
        Told each stage of the generation.

    Returns
    -------
    RitzBasis
        The vectors, as :func:`load_dependent_ritz` returns them.
    """
    dv = getattr(reduction, "damping_vectors", True) if damping_vectors is None else damping_vectors
    return load_dependent_ritz(model, reduction.n_vectors, stop=reduction.stop,
                               participation_target=reduction.mass_participation_target,
                               damping_vectors=dv, shifts_hz=getattr(reduction, "shifts_hz", ()),
                               progress=progress)


@dataclass(frozen=True)
class ExactModes:
    """The lowest exact eigenmodes of a model (M-normalised shapes, increasing frequencies).

    Parameters
    ----------
    shapes : ndarray (n, k)
        Mode shapes, ``shapes^T M shapes = I``.
    frequencies_hz : ndarray (k,)
        Natural frequencies, increasing [Hz].
    participation : ndarray (k,)
        Each mode's x mass participation [-].
    solve_time_s : float
        Wall time of the solution [s].
    solve_cpu_s : float
        Its CPU time, all threads [s].
    """

    shapes: np.ndarray
    frequencies_hz: np.ndarray
    participation: np.ndarray
    solve_time_s: float
    solve_cpu_s: float = 0.0        # CPU time, all threads [s]

    def __post_init__(self) -> None:
        for name in ("shapes", "frequencies_hz", "participation"):
            object.__setattr__(self, name, _readonly(getattr(self, name)))


@single_threaded_blas()
def exact_modes(model: SoilModel, n_modes: int, *, backend: str | None = None,
                progress: Progress | None = None) -> ExactModes:
    """The first ``n_modes`` eigenmodes by shift-invert Lanczos (scipy eigsh, sigma = 0).

    The shift-invert operator uses the same sparse factorisation of K as the Ritz
    generation (``backend``: :mod:`rtdsst.models.sparse_direct`), so the two are timed on
    equal terms. It always works on the whole model (the modes the loads do not excite too).

    Parameters
    ----------
    model : rtdsst.models.soil_model.SoilModel
        The soil model (K nonsingular: a fixed base).
    n_modes : int
        How many of the lowest modes.
    backend : str, optional
        ``"pardiso"``, ``"superlu"`` or None (:func:`rtdsst.models.sparse_direct.default_backend`).
    progress : callable(stage, fraction), optional
        Told when the solution starts and ends.

    Returns
    -------
    ExactModes
        The modes, with the solution's wall and CPU time.
    """
    n = model.n_dofs
    if not 1 <= n_modes < n - 1:
        raise ModelError(f"exact modes: n_modes = {n_modes!r}, expected 1..{n - 2}")
    report = progress or (lambda stage, fraction: None)
    t0, cpu0 = time.perf_counter(), time.process_time()
    report("factorising K", 0.0)
    solve = factorize_spd(model.K, model.fill_order, backend=backend)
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
                      participation=part, solve_time_s=time.perf_counter() - t0,
                      solve_cpu_s=time.process_time() - cpu0)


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
