"""The equipment-structure (ES) model: a shear chain, a tree of springs, or matrices from files.

DOF ``i`` is the horizontal displacement of one mass (a storey or an equipment item)
relative to the ES base. In a shear model, spring/dashpot ``i`` joins DOF ``i`` to the DOF
it hangs from (``attached_to``; the base for the first storeys): by default each DOF hangs
from the one before it, the paper's chain of 4 storeys and the equipment on the 4th.
A tree puts equipment items (or whole wings) on any storey. A model from matrix files
gives M, K (C) directly; its ``attached_to`` only says which DOF each drift is measured from.

:class:`ESModel` holds M, K, C [kg, N/m, N s/m], the heights above the rocking pivot
[m], which DOFs are equipment and the modal properties. :class:`ESStepper` advances the
ES under a base acceleration sample by sample (the emulator's specimen): linear path by
the exact first-order-hold discretisation (exact for a base acceleration that varies
linearly over the sample), nonlinear path by Newmark + Newton on ``n_substeps`` substeps.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla

from rtdsst.errors import ModelError
from rtdsst.models.hysteresis import HystereticSprings, yield_drifts_from_strain
from rtdsst.models.soil_model import SYMMETRY_TOL  # a matrix is symmetric by the soil's rule


def _frozen(a) -> np.ndarray:
    arr = np.array(a, dtype=float, copy=True)
    arr.setflags(write=False)
    return arr


def _frozen_index(a) -> np.ndarray:
    arr = np.array(a, dtype=np.intp, copy=True)
    arr.setflags(write=False)
    return arr


def parents_of(attached_to, n: int) -> np.ndarray:
    """0-based parent of each DOF (-1: the base) from 1-based ``attached_to`` (empty: the chain).

    Raises ModelError unless each DOF hangs from the base or from a DOF listed before it.
    """
    if not len(attached_to):
        return np.arange(n) - 1
    if len(attached_to) != n:
        raise ModelError(f"ES model: attached_to has {len(attached_to)} values, expected {n} (one per DOF)")
    parents = np.asarray(attached_to, dtype=np.intp) - 1
    bad = [i for i in range(n) if not -1 <= parents[i] < i]
    if bad:
        i = bad[0]
        raise ModelError(f"ES model: DOF {i + 1} is attached to {int(attached_to[i])}, not to 0 (the base) or "
                         f"a DOF listed before it (1 to {i})")
    return parents


def incidence(parents: np.ndarray) -> np.ndarray:
    """T with spring ``i`` deforming by ``q_i - q_parent(i)`` (``q_i`` alone on the base)."""
    n = parents.size
    T = np.eye(n)
    hung = np.flatnonzero(parents >= 0)
    T[hung, parents[hung]] = -1.0
    return T


def classical_damping(M: np.ndarray, K: np.ndarray, ratios) -> np.ndarray:
    """C = M Phi diag(2 zeta_j omega_j) Phi^T M (mass-normalised Phi): modal damping ``ratios``.

    ``ratios``: one per mode (lowest first) or one value for every mode.
    """
    w2, phi = sla.eigh(K, M)
    zeta = np.broadcast_to(np.asarray(ratios, dtype=float), w2.shape)
    MPhi = M @ phi
    return (MPhi * (2.0 * zeta * np.sqrt(w2))) @ MPhi.T


def _square(a, n: int, what: str) -> np.ndarray:
    """``a`` as a finite symmetric n x n array (ModelError naming ``what`` otherwise)."""
    A = np.array(a, dtype=float)
    if A.shape != (n, n) or not np.all(np.isfinite(A)):
        raise ModelError(f"ES model: the {what} is {'x'.join(map(str, A.shape))}; expected a finite {n} x {n} matrix")
    if np.abs(A - A.T).max() > SYMMETRY_TOL * max(np.abs(A).max(), np.finfo(float).tiny):
        raise ModelError(f"ES model: the {what} is not symmetric")
    return A


def height_problem(heights, parents: np.ndarray) -> str:
    """What is wrong with the heights of a tree ("" if nothing): each DOF above the one it hangs from."""
    heights = np.asarray(heights, dtype=float)
    for i, p in enumerate(parents):
        if p < 0 and heights[i] < 0:
            return f"DOF {i + 1} (on the base) at {heights[i]:g} m, below the pivot"
        if p >= 0 and not heights[i] > heights[p]:
            return (f"DOF {i + 1} at {heights[i]:g} m is not above DOF {p + 1} ({heights[p]:g} m), which it is "
                    "attached to")
    return ""


@dataclass(frozen=True)
class ESModel:
    """Linear shear model of the ES (a chain or a tree of springs), or M, K, C as given; read-only arrays.

    Parameters
    ----------
    masses, heights : array_like (n,)
        kg; m above the rocking pivot (each DOF above the DOF it is attached to).
    stiffnesses, dampings : array_like (n,) or None
        N/m, N s/m of the spring and dashpot below each DOF. ``stiffnesses`` None: K is
        ``stiffness_matrix``. ``dampings`` None: C is ``damping_matrix`` or classical
        damping with ``modal_damping``.
    labels : tuple of str
    yield_strains : array_like (n,), optional
        fy / E of each spring's member (for the nonlinear option).
    nonlinear : NonlinearSpec or None
    attached_to : tuple of int
        1-based DOF each DOF's spring joins (0: the base); empty: the chain (DOF i to DOF i - 1).
    equipment : tuple of int
        1-based DOFs that are equipment; empty: the last DOF.
    modal_damping : tuple of float
        Damping ratio per mode (or one for all): C classical, instead of ``dampings``.
    stiffness_matrix, damping_matrix : array_like (n, n), optional
        K and C as given (a model from matrix files); M is then ``diag(masses)``.
    """

    masses: np.ndarray
    stiffnesses: np.ndarray | None
    dampings: np.ndarray | None
    heights: np.ndarray
    labels: tuple[str, ...] = ()
    yield_strains: np.ndarray | None = None
    nonlinear: object | None = None
    attached_to: tuple[int, ...] = ()
    equipment: tuple[int, ...] = ()
    modal_damping: tuple[float, ...] = ()
    stiffness_matrix: np.ndarray | None = field(default=None, repr=False)
    damping_matrix: np.ndarray | None = field(default=None, repr=False)
    M: np.ndarray = field(init=False, repr=False)
    K: np.ndarray = field(init=False, repr=False)
    C: np.ndarray = field(init=False, repr=False)
    T: np.ndarray = field(init=False, repr=False)
    parents: np.ndarray = field(init=False, repr=False)
    equipment_dofs: np.ndarray = field(init=False)
    storey_dofs: np.ndarray = field(init=False)
    frequencies_hz: np.ndarray = field(init=False)
    modes: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        m = _frozen(self.masses)
        n = m.size
        arrays = {"masses": m, "heights": _frozen(self.heights)}
        for name in ("stiffnesses", "dampings"):
            if getattr(self, name) is not None:
                arrays[name] = _frozen(getattr(self, name))
        for name, arr in arrays.items():
            if arr.shape != (n,):
                raise ModelError(f"ES model: {name} has {arr.size} values, expected {n} (one per DOF)")
        if n < 1 or np.any(~(m > 0)) or np.any(~(arrays.get("stiffnesses", m) > 0)):
            raise ModelError("ES model: masses and stiffnesses must be positive")
        if "dampings" in arrays and (np.any(arrays["dampings"] < 0) or not np.all(np.isfinite(arrays["dampings"]))):
            raise ModelError("ES model: dampings must be finite and >= 0")
        parents = parents_of(self.attached_to, n)
        if not len(self.attached_to):  # the chain: the rule as it always read
            if np.any(np.diff(arrays["heights"]) <= 0) or arrays["heights"][0] < 0:
                raise ModelError(f"ES model: heights must increase from >= 0, got {list(arrays['heights'])}")
        elif problem := height_problem(arrays["heights"], parents):
            raise ModelError(f"ES model: heights: {problem}; expected each DOF higher than the DOF it hangs from")
        for name, arr in arrays.items():
            object.__setattr__(self, name, arr)
        labels = tuple(self.labels) or tuple(f"DOF {i + 1}" for i in range(n))
        if len(labels) != n:
            raise ModelError(f"ES model: {len(labels)} labels for {n} DOFs")
        object.__setattr__(self, "labels", labels)
        for name in ("yield_strains", "stiffness_matrix", "damping_matrix"):
            if getattr(self, name) is not None:
                object.__setattr__(self, name, _frozen(getattr(self, name)))
        self._set_equipment(n)
        T = incidence(parents)
        object.__setattr__(self, "parents", _frozen_index(parents))
        object.__setattr__(self, "T", _frozen(T))
        object.__setattr__(self, "M", _frozen(np.diag(m)))
        object.__setattr__(self, "K", _frozen(self._stiffness(T, n)))
        object.__setattr__(self, "C", _frozen(self._damping(T, n)))
        w2, phi = sla.eigh(self.K, self.M)
        phi = phi / np.sqrt(np.einsum("ij,i,ij->j", phi, m, phi))  # mass-normalised
        sign = np.sign(phi[-1])  # the last DOF's component positive, else the largest one's
        still = sign == 0
        sign[still] = np.sign(phi[np.argmax(np.abs(phi[:, still]), axis=0), np.flatnonzero(still)])
        phi = phi * sign
        object.__setattr__(self, "frequencies_hz", _frozen(np.sqrt(w2) / (2 * np.pi)))
        object.__setattr__(self, "modes", _frozen(phi))

    def _set_equipment(self, n: int) -> None:
        equipment = np.asarray(self.equipment or (n,), dtype=np.intp) - 1
        if np.any((equipment < 0) | (equipment >= n)) or np.unique(equipment).size != equipment.size:
            raise ModelError(f"ES model: equipment {list(self.equipment)}; expected distinct DOF numbers 1 to {n}")
        is_equipment = np.zeros(n, dtype=bool)
        is_equipment[equipment] = True
        object.__setattr__(self, "equipment_dofs", _frozen_index(np.flatnonzero(is_equipment)))
        object.__setattr__(self, "storey_dofs", _frozen_index(np.flatnonzero(~is_equipment)))

    def _stiffness(self, T: np.ndarray, n: int) -> np.ndarray:
        if self.stiffnesses is not None:
            if self.stiffness_matrix is not None:
                raise ModelError("ES model: stiffnesses and a stiffness matrix given; expected one of them")
            return T.T @ (self.stiffnesses[:, None] * T)
        K = _square(self.stiffness_matrix, n, "stiffness matrix")
        try:
            np.linalg.cholesky(K)
        except np.linalg.LinAlgError:
            raise ModelError("ES model: the stiffness matrix is not positive definite") from None
        return K

    def _damping(self, T: np.ndarray, n: int) -> np.ndarray:
        given = [name for name, v in (("dampings", self.dampings), ("damping matrix", self.damping_matrix),
                                      ("damping ratios", self.modal_damping or None)) if v is not None]
        if len(given) != 1:
            raise ModelError(f"ES model: damping given as {' and '.join(given) or 'nothing'}; expected exactly one "
                             "of dampings, a damping matrix or damping ratios")
        if self.dampings is not None:
            return T.T @ (self.dampings[:, None] * T)
        if self.damping_matrix is not None:
            C = _square(self.damping_matrix, n, "damping matrix")
            if np.linalg.eigvalsh(C).min() < -1e-12 * max(np.abs(C).max(), np.finfo(float).tiny):
                raise ModelError("ES model: the damping matrix is not positive semidefinite")
            return C
        ratios = np.asarray(self.modal_damping, dtype=float)
        if ratios.size not in (1, n) or np.any(~(ratios >= 0)) or np.any(~(ratios < 1)):
            raise ModelError(f"ES model: damping ratios {list(ratios)}; expected one or {n} values in [0, 1)")
        return classical_damping(np.diag(self.masses), self._stiffness(T, n), ratios)

    # --- construction -----------------------------------------------------------------
    @classmethod
    def from_spec(cls, spec) -> ESModel:
        """Build from a :class:`rtdsst.config.schema.StructureSpec` (its files are read when it has them)."""
        if spec.source == "files":
            from rtdsst.models.specimen_files import read_specimen_files

            return read_specimen_files(spec)
        return cls(
            masses=spec.masses,
            stiffnesses=spec.stiffnesses,
            dampings=None if spec.damping_ratios else spec.dampings,
            heights=spec.heights,
            labels=spec.labels,
            yield_strains=spec.steel_yield_strains or None,
            nonlinear=spec.nonlinear,
            attached_to=spec.attached_to,
            equipment=spec.equipment,
            modal_damping=spec.damping_ratios,
        )

    # --- derived ----------------------------------------------------------------------
    @property
    def n_dofs(self) -> int:
        return int(self.masses.size)

    @property
    def has_springs(self) -> bool:
        """A shear model (storey springs), not K as given by a matrix."""
        return self.stiffnesses is not None

    @property
    def top_storey_dof(self) -> int:
        """0-based index of the structure's (not equipment's) highest DOF: the 'structure top'."""
        if not self.storey_dofs.size:
            raise ModelError("ES model: every DOF is equipment; no structure top")
        return int(self.storey_dofs[np.argmax(self.heights[self.storey_dofs])])

    @property
    def top_equipment_dof(self) -> int:
        """0-based index of the highest equipment DOF: the 'equipment top'."""
        return int(self.equipment_dofs[np.argmax(self.heights[self.equipment_dofs])])

    def scaled(self, factor: float) -> ESModel:
        """This model with M, K and C scaled by ``factor``: the same frequencies, modes shapes and damping ratios."""
        def times(a):
            return None if a is None else np.asarray(a) * factor

        return dataclasses.replace(self, masses=self.masses * factor, stiffnesses=times(self.stiffnesses),
                                   dampings=times(self.dampings), stiffness_matrix=times(self.stiffness_matrix),
                                   damping_matrix=times(self.damping_matrix))

    @property
    def total_mass(self) -> float:
        return float(self.masses.sum())

    @property
    def equivalent_height(self) -> float:
        """h-bar = sum m_i h_i / sum m_i [m] (the equivalent translation of eq. [9])."""
        return float(self.masses @ self.heights / self.masses.sum())

    @property
    def spring_heights(self) -> np.ndarray:
        """Clear height of each spring [m]: h_i - h_parent (h_i on the base)."""
        below = np.where(self.parents >= 0, self.heights[np.maximum(self.parents, 0)], 0.0)
        return self.heights - below

    @property
    def damping_ratios(self) -> np.ndarray:
        """Modal damping ratios phi_j^T C phi_j / (2 omega_j) (mass-normalised modes)."""
        w = 2 * np.pi * self.frequencies_hz
        return np.einsum("ij,ik,kj->j", self.modes, self.C, self.modes) / (2 * w)

    @property
    def participation_factors(self) -> np.ndarray:
        """Gamma_j = phi_j^T M 1 (mass-normalised modes) [kg^0.5]."""
        return self.modes.T @ self.masses

    def drifts(self, q: np.ndarray) -> np.ndarray:
        """Spring deformations (storey drifts) from relative displacements, last axis DOFs."""
        return np.asarray(q) @ self.T.T

    def yield_displacements(self) -> np.ndarray:
        """Yield drift of each spring [m]: given, or from the steel's yield strain."""
        self._need_springs()
        spec = self.nonlinear
        given = tuple(getattr(spec, "yield_displacements", ()) or ())
        if given:
            return np.array(given, dtype=float)
        if self.yield_strains is None:
            raise ModelError("ES model: nonlinear springs need yield displacements or yield strains")
        return yield_drifts_from_strain(self.yield_strains, self.spring_heights, cantilevers=self.equipment_dofs)

    def _need_springs(self) -> None:
        if not self.has_springs:
            raise ModelError("ES model: a specimen from matrix files has no storey springs (to yield, or to step "
                             "on the nonlinear path); expected a shear model (structure.source = 'shear')")

    @property
    def is_nonlinear(self) -> bool:
        return getattr(self.nonlinear, "model", "linear") != "linear"

    def springs(self, model: str | None = None) -> HystereticSprings:
        """A fresh set of storey springs with this model's hysteresis law (or ``model``)."""
        spec = self.nonlinear
        model = model or getattr(spec, "model", "linear")
        self._need_springs()
        if model == "linear":
            return HystereticSprings(self.stiffnesses, model="linear")
        return HystereticSprings(
            self.stiffnesses,
            self.yield_displacements(),
            model=model,
            post_yield_ratio=getattr(spec, "post_yield_ratio", 0.05),
            bw_n=getattr(spec, "bouc_wen_n", 2.0),
            bw_beta=getattr(spec, "bouc_wen_beta", 0.5),
            bw_gamma=getattr(spec, "bouc_wen_gamma", 0.5),
        )

    def state_space(self):
        """Continuous ES under base acceleration: x = [q; q_dot], u = a_base.

        Returns ``(A, B, C, D)`` with outputs ``[q (n); q_dot (n); absolute acc (n); base shear]``.
        """
        n = self.n_dofs
        Minv = 1.0 / self.masses
        A = np.block([[np.zeros((n, n)), np.eye(n)], [-Minv[:, None] * self.K, -Minv[:, None] * self.C]])
        B = np.concatenate([np.zeros(n), -np.ones(n)])[:, None]
        # absolute acceleration = q_ddot + a_base = -M^-1 (K q + C q_dot)
        Cabs = np.hstack([-Minv[:, None] * self.K, -Minv[:, None] * self.C])
        Cout = np.vstack([np.eye(2 * n), Cabs, self.masses @ Cabs])
        return A, B, Cout, np.zeros((Cout.shape[0], 1))


def foh_discretise(A: np.ndarray, B: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact step for an input linear over [0, h]: ``x1 = Ad x0 + G0 u0 + G1 u1``."""
    n, m = B.shape
    E = np.zeros((n + 2 * m, n + 2 * m))
    E[:n, :n] = A * h
    E[:n, n : n + m] = B * h
    E[n : n + m, n + m :] = np.eye(m)
    X = sla.expm(E)
    Ad, F1, F2 = X[:n, :n], X[:n, n : n + m], X[:n, n + m :]
    return Ad, F1 - F2, F2


class ESStepper:
    """Sample-by-sample ES response to a base (table) acceleration, allocation-free outputs.

    Parameters
    ----------
    model : ESModel
    dt : float
        Sample time [s] of :meth:`step`.
    n_substeps : int
        Newmark substeps per sample on the nonlinear path (the linear path is exact).
    nonlinear : bool, optional
        Use the hysteretic springs of ``model.nonlinear`` (default: when it is not linear).

    Attributes (preallocated, updated in place by :meth:`step`)
    ----------
    displacement, velocity : ndarray (n,)
        Relative to the base [m, m/s].
    relative_acceleration, absolute_acceleration : ndarray (n,) [m/s^2]
    base_shear : ndarray (1,)
        Sum m_i * absolute acceleration_i [N] (= storey-1 spring + dashpot force).
    """

    def __init__(self, model: ESModel, dt: float, n_substeps: int = 10, *, nonlinear: bool | None = None) -> None:
        if not dt > 0 or int(n_substeps) < 1:
            raise ModelError(f"ES stepper: dt must be > 0 and n_substeps >= 1, got {dt}, {n_substeps}")
        self.model = model
        self.dt = float(dt)
        self.n_substeps = int(n_substeps)
        self.nonlinear = model.is_nonlinear if nonlinear is None else bool(nonlinear)
        n = model.n_dofs
        self._masses = np.asarray(model.masses)
        if self.nonlinear:
            self._init_nonlinear(model, n)
        else:
            self._init_linear(model, n)

    def _init_nonlinear(self, model: ESModel, n: int) -> None:
        """Newmark-Newton with the hysteretic springs in C++, one call per sample.

        The algorithm of :class:`rtdsst.sim.newmark.NewmarkNewton` (the reference runs'
        integrator); in Python it cost 60-230 us per substep (linear to Bouc-Wen springs),
        600-2300 us per sample at the default 10 substeps, too slow for the real-time emulator.
        """
        from rtdsst.kernel import HystereticStepper

        springs = model.springs()
        self._native = HystereticStepper(
            model.M, model.C, np.zeros((n, n)), model.T, self._masses, springs.model, springs.k0,
            None if springs.is_linear else springs.d_y, springs.alpha, springs.bw_n, springs.bw_beta,
            springs.bw_gamma, dt=self.dt, n_substeps=self.n_substeps)
        self._state = np.zeros(3 * n)  # [u; v; a_rel], written by the native step
        self.displacement = self._state[:n]
        self.velocity = self._state[n : 2 * n]
        self.relative_acceleration = self._state[2 * n :]
        self.absolute_acceleration = np.zeros(n)
        self.base_shear = np.zeros(1)

    def _init_linear(self, model: ESModel, n: int) -> None:
        """The exact FOH step as one C++ kernel call (a dozen numpy calls cost ~15 us per sample).

        u = [a_start, a_end]; x_(k+1) = Ad x_k + [G0 G1] u. The outputs are wanted at
        the END of the sample, y = P x_(k+1) + Q u = (P Ad) x_k + (P [G0 G1] + Q) u,
        which is the kernel's y_k = Cd x_k + Dd u_k; y = [q; q_dot; absolute acc;
        relative acc = absolute - a_end; base shear] and the output attributes are views of it.
        """
        from rtdsst.kernel import StateSpaceKernel

        A, B, Cout, _ = model.state_space()
        Ad, G0, G1 = foh_discretise(A, B, self.dt)
        Bd = np.hstack([G0, G1])
        Cabs = Cout[2 * n : 3 * n]
        P = np.vstack([np.eye(2 * n), Cabs, Cabs, self._masses @ Cabs])
        Q = np.zeros((4 * n + 1, 2))
        Q[3 * n : 4 * n, 1] = -1.0
        self._kernel = StateSpaceKernel.from_discrete(Ad, Bd, P @ Ad, P @ Bd + Q, self.dt, on_unstable="raise")
        self._u = np.zeros(2)
        self._y = np.zeros(4 * n + 1)
        self.displacement = self._y[:n]
        self.velocity = self._y[n : 2 * n]
        self.absolute_acceleration = self._y[2 * n : 3 * n]
        self.relative_acceleration = self._y[3 * n : 4 * n]
        self.base_shear = self._y[4 * n :]

    def discrete_matrices(self):
        """(Ad, Bd, Cd, Dd) of the linear step (copies): inputs [a_start, a_end], outputs
        [q; q_dot; absolute acc; relative acc; base shear] at the end of the sample."""
        if self.nonlinear:
            raise ModelError("ES stepper: a nonlinear ES has no discrete state space")
        k = self._kernel
        return k.Ad, k.Bd, k.Cd, k.Dd

    def reset(self) -> None:
        """At rest, springs unloaded."""
        outputs = (self.displacement, self.velocity, self.relative_acceleration, self.absolute_acceleration)
        for a in (*outputs, self.base_shear):
            a.fill(0.0)
        if self.nonlinear:
            self._native.reset()
        else:
            self._kernel.reset()

    def step(self, base_acc_start: float, base_acc_end: float) -> None:
        """Advance one sample with the base acceleration linear from start to end [m/s^2]."""
        if self.nonlinear:
            if not self._native.step_into(base_acc_start, base_acc_end, self._state):
                raise ModelError(
                    f"Newmark-Newton: no convergence in a substep (last correction "
                    f"{self._native.last_correction:.3g} m); raise emulator.substeps for a shorter substep")
            np.add(self.relative_acceleration, base_acc_end, out=self.absolute_acceleration)
            self.base_shear[0] = self._masses @ self.absolute_acceleration
        else:  # every output attribute is a view of the kernel's output row
            u = self._u
            u[0], u[1] = base_acc_start, base_acc_end
            self._kernel.step_into(u, self._y)
