"""Adaptive time series (ATS) compensation (Chae, Ricles and Sause 2013), for acceleration.

The command is a linear combination of the reference and its first two derivatives,

    u = a0 r + a1 r' + a2 r'',

i.e. a second-order approximation of the table's inverse (a0 ~ 1 / DC gain, a1 ~ the
delay). The coefficients start from the nominal model's Taylor series of 1/G(s) and are
adapted on line by recursive least squares on the past data: the commands that were sent
are regressed on the measured acceleration and its derivatives. Both signals pass
through the same state-variable filter (a 3rd-order low-pass whose states are the
filtered signal and its first two derivatives), so no noisy differentiation is needed and
the relation between them is unchanged. Bounded: updates are skipped without excitation,
the covariance trace is capped and each coefficient is kept within [low, high] times its
nominal value. ``feedback_gain`` is not used by this method.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rtdsst.compensation.base import Compensator, finite_or_zero, parse_params
from rtdsst.table.discrete import zoh_matrices
from rtdsst.table.model import TableModel


@dataclass(frozen=True)
class AdaptiveParams:
    """``compensator.params`` of ``adaptive``.

    Attributes
    ----------
    memory
        RLS memory [s]: forgetting factor 1 - dt / memory (rate-independent).
    derivative_span
        Time step of the backward differences giving r' and r'' [s] (at least one
        sample; rate-independent smoothing of the reference's derivatives).
    filter_hz
        Corner of the state-variable filter used for the regression [Hz].
    initial_covariance
        Initial RLS covariance (diagonal, for normalised coefficients).
    max_covariance
        Cap on the covariance trace.
    min_excitation
        RMS-like size of the regressor [m/s^2] below which no update is made.
    low, high
        Bounds of each coefficient relative to its nominal value.
    adapt
        False: keep the nominal coefficients (a fixed ATS).
    """

    memory: float = 2.0
    derivative_span: float = 1.0e-3
    filter_hz: float = 15.0
    initial_covariance: float = 0.1
    max_covariance: float = 1.0
    min_excitation: float = 0.05
    low: float = 0.25
    high: float = 4.0
    adapt: bool = True

    def check(self):
        problems = []
        if not self.memory > 0.0:
            problems.append(("memory", "a positive duration in s"))
        if not 0.0 <= self.derivative_span <= 0.05:
            problems.append(("derivative_span", "a duration from 0 to 0.05 s"))
        if not self.filter_hz > 0.0:
            problems.append(("filter_hz", "a positive frequency in Hz"))
        if not self.initial_covariance > 0.0:
            problems.append(("initial_covariance", "a positive number"))
        if not self.max_covariance >= self.initial_covariance:
            problems.append(("max_covariance", "a number >= initial_covariance"))
        if self.min_excitation < 0.0:
            problems.append(("min_excitation", "an acceleration >= 0 m/s^2"))
        if not 0.0 < self.low <= 1.0 <= self.high:
            problems.append(("low", "0 < low <= 1 <= high"))
        return problems


def inverse_taylor_coefficients(model: TableModel, terms: int = 3) -> list[float]:
    """First ``terms`` Taylor coefficients of 1/G(s) = den(s)/num(s) about s = 0."""
    den = list(model.denominator[::-1]) + [0.0] * terms
    num = list(model.numerator[::-1]) + [0.0] * terms
    q: list[float] = []
    for k in range(terms):
        value = den[k] - sum(num[k - i] * q[i] for i in range(k))
        q.append(value / num[0])
    return q


class AdaptiveTimeSeries(Compensator):
    """ATS: u = a . [r, r', r''] with RLS-adapted, bounded a (see the module docstring)."""

    name = "adaptive"

    def __init__(self, table_model: TableModel, dt: float, params: AdaptiveParams) -> None:
        super().__init__(dt)
        self.params = params
        a0, a1, a2 = inverse_taylor_coefficients(table_model, 3)
        # normalise: theta = [a0, a1 / tau, a2 / tau^2] with tau the nominal delay scale
        self._tau = tau = max(abs(a1) / max(abs(a0), 1e-12), 10.0 * self.dt)
        self.nominal = (a0, a1 / tau, a2 / tau**2)
        self._low = [min(params.low * c, params.high * c) for c in self.nominal]
        self._high = [max(params.low * c, params.high * c) for c in self.nominal]
        w = 2.0 * math.pi * params.filter_hz
        a = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-(w**3), -3.0 * w**2, -3.0 * w]])
        b = np.array([[0.0], [0.0], [w**3]])
        phi, gamma, _c, _d = zoh_matrices(a, b, np.eye(3), np.zeros((3, 1)), dt)
        self._svf = np.ascontiguousarray(np.hstack([phi, gamma]))
        self._svf.setflags(write=False)
        self._forgetting = max(0.0, 1.0 - self.dt / params.memory)
        self._span = max(1, int(round(params.derivative_span / self.dt)))
        self._history = np.zeros(2 * self._span + 1)
        self._zu = np.zeros(4)
        self._zy = np.zeros(4)
        self._next = np.zeros(3)
        self.reset()

    @property
    def coefficients(self) -> tuple[float, float, float]:
        """Current (a0 [-], a1 [s], a2 [s^2])."""
        t, tau = self._theta, self._tau
        return (t[0], t[1] * tau, t[2] * tau * tau)

    def reset(self) -> None:
        self._theta = list(self.nominal)
        p0 = self.params.initial_covariance
        self._p = [[p0, 0.0, 0.0], [0.0, p0, 0.0], [0.0, 0.0, p0]]
        self._zu.fill(0.0)
        self._zy.fill(0.0)
        self._history.fill(0.0)
        self._head = 0
        self._previous_command = 0.0
        self.n_updates = 0

    def _filter(self, z: np.ndarray, value: float) -> None:
        z[3] = value
        np.dot(self._svf, z, out=self._next)
        z[0], z[1], z[2] = self._next[0], self._next[1], self._next[2]

    def _update(self) -> None:
        tau = self._tau
        phi = (self._zy[0], tau * self._zy[1], tau * tau * self._zy[2])
        if phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2] < self.params.min_excitation**2:
            return
        p, th, lam = self._p, self._theta, self._forgetting
        p_phi = [p[i][0] * phi[0] + p[i][1] * phi[1] + p[i][2] * phi[2] for i in range(3)]
        denom = lam + phi[0] * p_phi[0] + phi[1] * p_phi[1] + phi[2] * p_phi[2]
        err = self._zu[0] - (th[0] * phi[0] + th[1] * phi[1] + th[2] * phi[2])
        for i in range(3):
            g = p_phi[i] / denom
            value = th[i] + g * err
            th[i] = min(max(value, self._low[i]), self._high[i])
        trace = 0.0
        for i in range(3):
            for j in range(3):
                p[i][j] = (p[i][j] - p_phi[i] * p_phi[j] / denom) / lam
            trace += p[i][i]
        if trace > self.params.max_covariance:
            scale = self.params.max_covariance / trace
            for i in range(3):
                for j in range(3):
                    p[i][j] *= scale
        self.n_updates += 1

    def step(self, reference: float, measured: float) -> float:
        r = finite_or_zero(reference)
        if self.params.adapt:
            # the previous command produced (through the table) this measurement
            self._filter(self._zu, self._previous_command)
            self._filter(self._zy, finite_or_zero(measured))
            self._update()
        size, span = self._history.shape[0], self._span
        self._head = (self._head + 1) % size
        self._history[self._head] = r
        r1 = self._history[(self._head - span) % size]
        r2 = self._history[(self._head - 2 * span) % size]
        h = span * self.dt
        rd = (r - r1) / h
        rdd = (r - 2.0 * r1 + r2) / (h * h)
        th, tau = self._theta, self._tau
        u = th[0] * r + th[1] * tau * rd + th[2] * tau * tau * rdd
        self._previous_command = u
        return u


def make_adaptive(spec, table, dt):
    params = parse_params("adaptive", AdaptiveParams, spec.params)
    return AdaptiveTimeSeries(TableModel.from_spec(table), dt, params)
