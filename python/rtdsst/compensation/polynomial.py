"""Constant-delay compensation by polynomial extrapolation (Horiuchi et al. 1999).

The table is treated as a pure delay tau; the command is the reference extrapolated tau
ahead by the Lagrange polynomial of degree ``order`` through the last order + 1 reference
samples spaced ``stride`` samples apart. Phase only: the table's amplitude error stays.
``feedback_gain`` is not used by this method.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rtdsst.compensation.base import Compensator, finite_or_zero, parse_params
from rtdsst.errors import ConfigError
from rtdsst.table.model import TableModel


@dataclass(frozen=True)
class PolynomialParams:
    """``compensator.params`` of ``polynomial``.

    Attributes
    ----------
    delay
        Delay to compensate [s]; 0 means the table model's low-frequency group delay.
    order
        Degree of the extrapolating polynomial (1-5).
    window
        Time spanned by the fitted samples [s]; 0 means equal to ``delay``.
    """

    delay: float = 0.0
    order: int = 1
    window: float = 0.0

    def check(self):
        problems = []
        if self.delay < 0.0:
            problems.append(("delay", "a delay >= 0 s (0: from the table model)"))
        if not 1 <= self.order <= 5:
            problems.append(("order", "an integer from 1 to 5"))
        if self.window < 0.0:
            problems.append(("window", "a duration >= 0 s (0: equal to the delay)"))
        return problems


def lagrange_extrapolation_weights(order: int, horizon: float) -> np.ndarray:
    """Weights w_i with p(horizon) = sum_i w_i p(-i), i = 0..order, for any polynomial p of that degree.

    Nodes are at 0, -1, ..., -order (in strides); ``horizon`` is in strides.
    """
    nodes = -np.arange(order + 1, dtype=float)
    weights = np.ones(order + 1)
    for i in range(order + 1):
        for j in range(order + 1):
            if j != i:
                weights[i] *= (horizon - nodes[j]) / (nodes[i] - nodes[j])
    return weights


class PolynomialExtrapolation(Compensator):
    """command(k) = sum_i w_i reference(k - i * stride)."""

    name = "polynomial"

    def __init__(self, table_model: TableModel, dt: float, params: PolynomialParams) -> None:
        super().__init__(dt)
        self.params = params
        self.delay = params.delay or table_model.low_frequency_delay
        window = params.window or self.delay
        self.stride = max(1, int(round(window / (params.order * self.dt))))
        horizon = self.delay / (self.stride * self.dt)
        if horizon > 50.0:
            raise ConfigError(
                f"compensator.params.window: extrapolating {horizon:.0f} strides ahead is unstable; "
                "expected a window of at least delay / 50"
            )
        self._weights = lagrange_extrapolation_weights(params.order, horizon)
        self._weights.setflags(write=False)
        self._history = np.zeros(params.order * self.stride + 1)
        self._head = 0

    def reset(self) -> None:
        self._history.fill(0.0)
        self._head = 0

    def step(self, reference: float, measured: float) -> float:
        size = self._history.shape[0]
        self._head = (self._head + 1) % size
        self._history[self._head] = finite_or_zero(reference)
        total = 0.0
        for i in range(self._weights.shape[0]):
            total += self._weights[i] * self._history[(self._head - i * self.stride) % size]
        return total


def make_polynomial(spec, table, dt):
    params = parse_params("polynomial", PolynomialParams, spec.params)
    return PolynomialExtrapolation(TableModel.from_spec(table), dt, params)
