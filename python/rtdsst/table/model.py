"""Continuous-time transfer-function model of a shaking table (acceleration in, acceleration out).

The paper identified G(s) = 2.611e8 / (s^4 + 913.6 s^3 + 9.525e4 s^2 + 1.245e7 s + 2.613e8)
(its eq. 11). :class:`TableModel` holds such a G, validated once (finite, proper, stable),
and answers the questions the compensators and the reports ask: poles, DC gain, frequency
response, low-frequency delay, a well-scaled state-space realisation.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from rtdsst.errors import ModelError
from rtdsst.lti import tf2ss


def _readonly(values: Sequence[float] | np.ndarray) -> np.ndarray:
    array = np.array(values, dtype=float)
    array.setflags(write=False)
    return array


@dataclass(frozen=True)
class TableModel:
    """A stable, proper SISO transfer function G(s) = num(s) / den(s).

    Parameters
    ----------
    numerator, denominator : array_like
        Polynomial coefficients in descending powers of s (s in rad/s). Stored normalised
        so that the leading denominator coefficient is 1, as read-only arrays.

    Raises
    ------
    ModelError
        If a coefficient is not finite, the model is improper, the numerator is zero or
        a pole has a non-negative real part.
    """

    numerator: np.ndarray
    denominator: np.ndarray

    def __post_init__(self) -> None:
        num = np.trim_zeros(np.atleast_1d(np.asarray(self.numerator, dtype=float)), "f")
        den = np.trim_zeros(np.atleast_1d(np.asarray(self.denominator, dtype=float)), "f")
        if not (np.all(np.isfinite(num)) and np.all(np.isfinite(den))):
            raise ModelError(f"table model: coefficients must be finite, got num={num}, den={den}")
        if den.size < 2:
            raise ModelError(f"table model: denominator {den} must be at least first order")
        if num.size == 0:
            raise ModelError("table model: numerator is zero (the table would not move)")
        if num.size > den.size:
            raise ModelError(
                f"table model: improper transfer function (numerator order {num.size - 1} > "
                f"denominator order {den.size - 1}); expected a proper G(s)"
            )
        num, den = num / den[0], den / den[0]
        poles = np.roots(den)
        if np.any(poles.real >= 0.0):
            raise ModelError(
                f"table model: unstable or marginal poles {np.round(poles, 3)} (den={den}); "
                "a shaking-table model must be stable"
            )
        object.__setattr__(self, "numerator", _readonly(num))
        object.__setattr__(self, "denominator", _readonly(den))

    # ----------------------------------------------------------------- construction
    @classmethod
    def from_spec(cls, spec) -> TableModel:
        """Build from a :class:`rtdsst.config.schema.TableSpec`."""
        return cls(np.asarray(spec.numerator, float), np.asarray(spec.denominator, float))

    def perturbed(self, denominator_errors: Sequence[float] = (), gain_error: float = 0.0) -> TableModel:
        """The model with relative errors on the denominator coefficients and on the gain.

        Parameters
        ----------
        denominator_errors
            Relative error per denominator coefficient, highest power first (so the first
            applies to the leading coefficient). An empty sequence means none. A sequence
            one shorter than the denominator skips the (normalised) leading coefficient.
        gain_error
            Relative error on the numerator (``num * (1 + gain_error)``).
        """
        den = self.denominator.copy()
        errors = np.asarray(tuple(denominator_errors), dtype=float)
        if errors.size == den.size - 1:
            errors = np.concatenate(([0.0], errors))
        if errors.size not in (0, den.size):
            raise ModelError(
                f"emulator.denominator_errors: {errors.size} values given, expected "
                f"{den.size} (one per denominator coefficient) or {den.size - 1} (all but the leading one)"
            )
        if errors.size:
            den = den * (1.0 + errors)
        return TableModel(self.numerator * (1.0 + gain_error), den)

    # ----------------------------------------------------------------- properties
    @property
    def order(self) -> int:
        """Denominator order."""
        return self.denominator.size - 1

    @property
    def relative_degree(self) -> int:
        return self.denominator.size - self.numerator.size

    @property
    def poles(self) -> np.ndarray:
        """Poles [rad/s], sorted by increasing magnitude."""
        poles = np.roots(self.denominator)
        return poles[np.argsort(np.abs(poles), kind="stable")]

    @property
    def zeros(self) -> np.ndarray:
        return np.roots(self.numerator) if self.numerator.size > 1 else np.zeros(0, complex)

    @property
    def dc_gain(self) -> float:
        """G(0)."""
        return float(self.numerator[-1] / self.denominator[-1])

    @property
    def low_frequency_delay(self) -> float:
        """Group delay at DC [s]: -d(phase)/d(omega) at 0 = den1/den0 - num1/num0 (trailing coefficients)."""
        num, den = self.numerator, self.denominator
        num_term = num[-2] / num[-1] if num.size > 1 else 0.0
        return float(den[-2] / den[-1] - num_term)

    def frequency_response(self, frequencies: np.ndarray | Sequence[float]) -> np.ndarray:
        """G(j 2 pi f) for frequencies f [Hz] (complex array)."""
        s = 2j * np.pi * np.asarray(frequencies, dtype=float)
        return np.polyval(self.numerator, s) / np.polyval(self.denominator, s)

    def state_space(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """A balanced (diagonally scaled) state-space realisation (A, B, C, D).

        The controllable canonical form of this G has entries from 1 to 2.6e8; a diagonal
        similarity (LAPACK balancing) brings them to comparable size before the matrix
        exponential of the discretisation.
        """
        a, b, c, d = tf2ss(self.numerator, self.denominator)
        n = a.shape[0]
        big = np.zeros((n + 1, n + 1))
        big[:n, :n], big[:n, n:], big[n:, :n] = a, b, c
        _, (scale, _perm) = scipy.linalg.matrix_balance(big, permute=False, separate=True)
        t = scale[:n]
        a = a * (1.0 / t)[:, None] * t[None, :]
        b = b / t[:, None]
        c = c * t[None, :]
        return a, b, c, np.atleast_2d(d).astype(float)

    def impulse_l1_norm(self) -> float:
        """The L1 norm of the impulse response, integral |g(t)| dt.

        It bounds the output: sup|y| <= ||g||_1 sup|u| for any input, which is how the
        emulated table keeps its true motion inside its limits. Computed by exact
        discretisation on a fine grid until the response has decayed.
        """
        a, b, c, d = self.state_space()
        slowest = float(np.min(np.abs(self.poles.real)))
        fastest = float(np.max(np.abs(self.poles)))
        horizon = 25.0 / slowest  # e^-25: the tail is negligible
        h = max(0.05 / fastest, horizon / 200_000)  # at most 2e5 steps, however slow a pole
        n_steps = int(np.ceil(horizon / h))
        phi = scipy.linalg.expm(a * h)
        x = b[:, 0].copy()
        total = 0.0
        previous = abs(float(c[0] @ x))
        for _ in range(n_steps):
            x = phi @ x
            current = abs(float(c[0] @ x))
            total += 0.5 * (previous + current) * h
            previous = current
        return total + abs(float(d[0, 0]))  # a direct term adds a Dirac of weight |D|
