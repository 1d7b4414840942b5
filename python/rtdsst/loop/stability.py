"""Linearised real-time loop: closed-loop eigenvalues of soil + compensation + table + ES.

The loop of :mod:`rtdsst.loop.blocks` is linear for a linear specimen and a noise-free
table, so it is one discrete system x(k+1) = A_cl x(k) (ground motion off). Cutting it
at the table reference r gives three discrete pieces in series, closed with unity
feedback (r is the soil's output):

    r --[compensation + table]--> a_table --[ES]--> (V, M) --[soil, one sample later]--> r

Comparing the damping of its eigenvalues with the continuous ``ess-eq`` system (the
idealisation the loop approximates, poles mapped by z = exp(s dt)) shows how the
loop's delays and the table's lag move the modes: a mode that loses damping is one the
test amplifies. Used by docs/fidelity.md; see :func:`loop_modes`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rtdsst.errors import ConfigError
from rtdsst.lti import discretize


@dataclass(frozen=True)
class DiscreteSystem:
    """x(k+1) = A x + B u, y = C x + D u."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray


def series(first: DiscreteSystem, second: DiscreteSystem) -> DiscreteSystem:
    """``second`` driven by the output of ``first``."""
    n1, n2 = first.A.shape[0], second.A.shape[0]
    A = np.block([[first.A, np.zeros((n1, n2))], [second.B @ first.C, second.A]])
    B = np.vstack([first.B, second.B @ first.D])
    C = np.hstack([second.D @ first.C, second.C])
    return DiscreteSystem(A, B, C, second.D @ first.D)


def parallel(first: DiscreteSystem, second: DiscreteSystem) -> DiscreteSystem:
    """y = y_first + y_second, both driven by the same inputs."""
    n1, n2 = first.A.shape[0], second.A.shape[0]
    A = np.block([[first.A, np.zeros((n1, n2))], [np.zeros((n2, n1)), second.A]])
    return DiscreteSystem(A, np.vstack([first.B, second.B]), np.hstack([first.C, second.C]), first.D + second.D)


def close_unity(system: DiscreteSystem) -> np.ndarray:
    """A of the loop closed by u = y (positive unity feedback)."""
    m = system.D.shape[0]
    gain = np.linalg.solve(np.eye(m) - system.D, system.C)
    return system.A + system.B @ gain


def linearise(step, n_state: int, n_input: int) -> DiscreteSystem:
    """Matrices of a linear ``step(state, input) -> (next_state, output)`` by unit vectors."""
    cols_x, cols_u = [], []
    for j in range(n_state):
        e = np.zeros(n_state)
        e[j] = 1.0
        cols_x.append(step(e, np.zeros(n_input)))
    for j in range(n_input):
        e = np.zeros(n_input)
        e[j] = 1.0
        cols_u.append(step(np.zeros(n_state), e))
    A = np.column_stack([c[0] for c in cols_x])
    C = np.column_stack([np.atleast_1d(c[1]) for c in cols_x])
    B = np.column_stack([c[0] for c in cols_u])
    D = np.column_stack([np.atleast_1d(c[1]) for c in cols_u])
    return DiscreteSystem(A, B, C, D)


def table_system(compensator, table_block) -> DiscreteSystem:
    """Reference -> true table acceleration at the end of the sample (table = nominal model).

    ``compensator``: an :class:`rtdsst.compensation.idcs.IdcsCompensator` (the model
    matches the table, so the physical loop sees no error) or None (no compensation).
    """
    phi, gamma, c = table_block.phi, table_block.gamma, table_block.c
    if compensator is None:
        A, B = phi, gamma[:, None]
    else:
        k = np.asarray(compensator._gain)
        n_gain = float(compensator._prefilter)
        A, B = phi - np.outer(gamma, k), n_gain * gamma[:, None]
    return DiscreteSystem(A, B, c[None, :] @ A, c[None, :] @ B)


def es_system(es, dt: float, interface: str) -> DiscreteSystem:
    """True table acceleration a_t(k) (ramp from a_t(k-1)) -> (V, M) of measurement k."""
    from rtdsst.models.es import foh_discretise

    if interface not in ("relative", "absolute"):
        raise ConfigError(f"interface must be 'relative' or 'absolute', got {interface!r}")
    A, B, Cout, _ = es.state_space()
    n = es.n_dofs
    Ad, G0, G1 = foh_discretise(A, B, dt)
    c_abs = Cout[2 * n : 3 * n]
    m, h = np.asarray(es.masses), np.asarray(es.heights)
    W = np.vstack([m, m * h])
    rigid = np.array([[m.sum()], [m @ h]]) if interface == "relative" else np.zeros((2, 1))
    # state [x(t_k); a_t(k-1)]
    A_s = np.block([[Ad, G0], [np.zeros((1, 2 * n)), np.zeros((1, 1))]])
    B_s = np.vstack([G1, [[1.0]]])
    C_s = W @ c_abs @ np.hstack([Ad, G0])
    D_s = W @ c_abs @ G1 - rigid
    return DiscreteSystem(A_s, B_s, C_s, D_s)


def zoh_soil_system(state_space, dt: float) -> DiscreteSystem:
    """The original soil block: ZOH kernel, (V, M) of measurement k-1, r = u_eq(t_k)."""
    Ad, Bd, Cd, Dd = discretize(state_space.A, state_space.B, state_space.C, state_space.D, dt, "zoh")
    hrow = np.array([[1.0, state_space.h_bar]])
    n = Ad.shape[0]
    # state [x; w held from the previous measurement]; input w of this measurement
    A = np.block([[Ad, Bd[:, 1:]], [np.zeros((2, n)), np.zeros((2, 2))]])
    B = np.vstack([np.zeros((n, 2)), np.eye(2)])
    C = hrow @ np.hstack([Cd, Dd[:, 1:]])
    return DiscreteSystem(A, B, C, np.zeros((1, 2)))


def predictive_soil_system(stepper, h_bar: float) -> DiscreteSystem:
    """:class:`rtdsst.loop.soil_foh.FohSoil` (ground motion zero) with the held measurement.

    State [held w (2); z]; input w of this measurement; output r = uh + h_bar uphi.
    """
    Ad, Bd, Cd, Dd = stepper.discrete_matrices()
    nz = Ad.shape[0]
    Bw, Dw = Bd[:, -2:], Dd[:, -2:]
    hrow = np.array([[1.0, h_bar]])
    A = np.block([[np.zeros((2, 2)), np.zeros((2, nz))], [Bw, Ad]])
    B = np.vstack([np.eye(2), np.zeros((nz, 2))])
    C = hrow @ np.hstack([Dw, Cd])
    return DiscreteSystem(A, B, C, np.zeros((1, 2)))


def continuous_ess_eq_poles(reduced) -> np.ndarray:
    """Poles [1/s] of the continuous ess-eq system (the loop's idealisation)."""
    import scipy.linalg

    from rtdsst.models.coupling import coupled_matrices

    M, C, K, _ = coupled_matrices(reduced.soil_block, reduced.es, es_base="equivalent")
    n = M.shape[0]
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-np.linalg.solve(M, K), -np.linalg.solve(M, C)]])
    return scipy.linalg.eigvals(A)


def modes(z: np.ndarray, dt: float, f_max: float = 30.0) -> list[tuple[float, float]]:
    """(frequency [Hz], damping ratio) of discrete eigenvalues up to ``f_max``, via s = ln(z) / dt."""
    z = z[np.abs(z) > 1e-12]
    s = np.log(z.astype(complex)) / dt
    out = []
    for si in s[s.imag > 1e-6]:
        w = abs(si)
        f = si.imag / (2 * np.pi)
        if f <= f_max:
            out.append((float(f), float(-si.real / w)))
    return sorted(out)


def loop_eigenvalues(soil: DiscreteSystem, table: DiscreteSystem, es: DiscreteSystem) -> np.ndarray:
    """Eigenvalues of the closed loop r -> table -> ES -> soil -> r."""
    return np.linalg.eigvals(close_unity(series(series(table, es), soil)))


def delay_system(samples: int) -> DiscreteSystem:
    """A pure delay of ``samples`` (>= 1) samples, SISO: y(k) = u(k - samples)."""
    n = int(samples)
    if n < 1:
        raise ConfigError(f"a delay of {samples} samples: expected >= 1 (no delay: leave the system out)")
    A = np.eye(n, k=-1)
    B = np.zeros((n, 1))
    B[0, 0] = 1.0
    C = np.zeros((1, n))
    C[0, -1] = 1.0
    return DiscreteSystem(A, B, C, np.zeros((1, 1)))


def scaled_output(system: DiscreteSystem, gain: float) -> DiscreteSystem:
    """``system`` with its output multiplied by ``gain``."""
    return DiscreteSystem(system.A, system.B, gain * system.C, gain * system.D)


def spectral_radius(z: np.ndarray) -> float:
    """Largest |eigenvalue|: below 1, the loop is stable."""
    return float(np.max(np.abs(z)))


def gain_margin(soil: DiscreteSystem, table: DiscreteSystem, es: DiscreteSystem, upper: float = 100.0,
                tolerance: float = 1e-3) -> float:
    """The factor on the interface load at which the loop becomes unstable (bisection; ``upper`` if beyond).

    The load path (ES -> soil) is the loop's coupling: its gain is what a heavier
    specimen or a stiffer soil raises. 1 or less: the loop is unstable as it is.
    """
    def stable(gain: float) -> bool:
        return spectral_radius(loop_eigenvalues(soil, table, scaled_output(es, gain))) < 1.0

    if not stable(1.0):
        return 1.0
    if stable(upper):
        return float(upper)
    low, high = 1.0, float(upper)
    while high - low > tolerance * low:
        mid = 0.5 * (low + high)
        low, high = (mid, high) if stable(mid) else (low, mid)
    return low
