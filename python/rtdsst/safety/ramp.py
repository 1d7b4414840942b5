"""Ramp-down: a smooth acceleration command that brings the table from its state to rest.

The command is an acceleration held over each sample. From the commanded state
(x0, v0, a0) the ramp follows the quartic

    x(t) = x0 + v0 t + a0 t^2 / 2 + c3 t^3 + c4 t^4,   v(T) = 0, a(T) = 0,

the minimum-jerk stop with a free end position (Euler-Lagrange of the integral of
jerk^2 gives a quintic; a free x(T) adds x'''''(T) = 0, so a quartic). Its
acceleration starts at a0 (no step from the last command) and reaches 0 with v = 0
at T: no step in displacement, velocity or acceleration. Sample j commands the mean
acceleration over [j dt, (j+1) dt], (v(t_{j+1}) - v(t_j)) / dt, so the commanded
velocity is exactly v(t_j) at the sample instants and exactly 0 at the end.

The command part lasts ``COMMAND_FRACTION`` of the ramp-down time (the platen
lags its command through the table's dynamics and delay) and is shortened when the
quartic would leave the stroke, velocity or acceleration limits; zeros fill the
rest of ``ramp_down``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: Share of ``ramp_down`` used by the command; the rest lets the platen settle.
COMMAND_FRACTION = 0.6
#: Shortening factor tried when a ramp would leave the limits.
SHORTEN = 0.8


def quartic_stop(x0: float, v0: float, a0: float, T: float):
    """Coefficients (c3, c4) of the quartic stop from (x0, v0, a0) to v = a = 0 at ``T`` [s]."""
    c4 = (v0 + 0.5 * a0 * T) / (2.0 * T**3)
    c3 = -(2.0 * a0 / 3.0 + v0 / T) / T
    return c3, c4


def _commands(v0: float, a0: float, T: float, dt: float) -> np.ndarray:
    n = max(2, int(round(T / dt)))
    T = n * dt
    c3, c4 = quartic_stop(0.0, v0, a0, T)
    t = np.arange(n + 1) * dt
    v = v0 + a0 * t + 3.0 * c3 * t**2 + 4.0 * c4 * t**3
    v[-1] = 0.0
    return np.diff(v) / dt


def _kinematics(x0: float, v0: float, u: np.ndarray, dt: float):
    """Commanded (x, v) at the sample instants under held accelerations ``u`` (the governor's integrator)."""
    v = v0 + np.concatenate(([0.0], np.cumsum(u) * dt))
    x = x0 + np.concatenate(([0.0], np.cumsum(v[:-1] * dt + 0.5 * u * dt * dt)))
    return x, v


@dataclass(frozen=True)
class RampDown:
    """A planned ramp-down: the acceleration commands, one per sample [m/s^2].

    Attributes
    ----------
    commands : ndarray
        Read-only; ``n_command`` ramp samples, then zeros up to ``ramp_down``.
    dt : float
        Sample time [s].
    n_command : int
        Samples of the quartic part.
    start : tuple of float
        Commanded (x0 [m], v0 [m/s], a0 [m/s^2]) it starts from.
    within_limits : bool
        False if no ramp inside ``ramp_down`` keeps the limits (the governor then clips).
    """

    commands: np.ndarray
    dt: float
    n_command: int
    start: tuple
    within_limits: bool

    @property
    def duration(self) -> float:
        """Total ramp-down time [s]."""
        return self.commands.size * self.dt

    def __len__(self) -> int:
        return int(self.commands.size)


def plan_ramp(x0: float, v0: float, a0: float, dt: float, ramp_down: float,
              stroke: float = math.inf, velocity: float = math.inf, acceleration: float = math.inf) -> RampDown:
    """Plan the ramp from the commanded state (x0 [m], v0 [m/s], a0 [m/s^2]) to rest within ``ramp_down`` [s].

    Non-finite start values are taken as 0 (a diverged command must not drive the ramp).
    """
    x0, v0, a0 = (float(s) if math.isfinite(s) else 0.0 for s in (x0, v0, a0))
    n_total = max(2, int(round(ramp_down / dt)))
    T = COMMAND_FRACTION * n_total * dt
    best, best_excess = None, math.inf
    while True:
        u = _commands(v0, a0, T, dt)
        x, v = _kinematics(x0, v0, u, dt)
        excess = max(np.max(np.abs(x)) / stroke, np.max(np.abs(v)) / velocity, np.max(np.abs(u)) / acceleration)
        if excess < best_excess:
            best, best_excess = u, excess
        if excess <= 1.0 or T <= 2 * dt:
            break
        T *= SHORTEN
    u = best
    commands = np.zeros(max(n_total, u.size))
    commands[: u.size] = u
    commands.setflags(write=False)
    return RampDown(commands, float(dt), int(u.size), (x0, v0, a0), bool(best_excess <= 1.0))
