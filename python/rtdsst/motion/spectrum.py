"""Linear elastic response spectra by the exact piecewise-linear recurrence.

For an SDOF oscillator  u'' + 2 z w u' + w^2 u = -a_g(t)  with a_g linear between samples,
the state (u, u') at step i+1 follows exactly from the state at i and a_g at i and
i+1 (Nigam & Jennings 1969; coefficients as in Chopra, *Dynamics of Structures*,
Table 5.2.1). The recurrence runs in the C++ extension, one oscillator at a time over the
whole record (``rtdsst._soil_kernel.sdof_peaks``, ``sdof_histories``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rtdsst._soil_kernel import sdof_histories, sdof_peaks
from rtdsst.errors import ConfigError
from rtdsst.motion.record import GroundMotion

#: Default periods [s]: 0.02-6 s, log-spaced, plus the decades in between.
DEFAULT_PERIODS = np.geomspace(0.02, 6.0, 120)


@dataclass(frozen=True, eq=False)
class ResponseSpectrum:
    """Peak responses of SDOF oscillators to one motion.

    Attributes
    ----------
    periods : ndarray
        Natural periods T [s].
    damping : float
        Damping ratio [-].
    sd : ndarray
        Peak relative displacement [m].
    psa : ndarray
        Pseudo-spectral acceleration w^2 Sd [m/s^2].
    sa : ndarray
        Peak absolute acceleration [m/s^2].
    """

    periods: np.ndarray
    damping: float
    sd: np.ndarray
    psa: np.ndarray
    sa: np.ndarray

    def __post_init__(self) -> None:
        for name in ("periods", "sd", "psa", "sa"):
            array = np.array(getattr(self, name), dtype=float)
            array.setflags(write=False)
            object.__setattr__(self, name, array)

    @property
    def psv(self) -> np.ndarray:
        """Pseudo-spectral velocity w Sd [m/s]."""
        return 2.0 * np.pi / self.periods * self.sd


def recurrence_coefficients(omega: np.ndarray, damping: float, dt: float) -> tuple[np.ndarray, ...]:
    """Coefficients (A, B, C, D, A', B', C', D') of the exact recurrence for unit mass.

    ``u[i+1] = A u[i] + B v[i] + C p[i] + D p[i+1]`` and likewise v with the primed
    ones, for the force per unit mass p = -a_g.
    """
    z = damping
    w = np.asarray(omega, dtype=float)
    k = w**2
    sq = np.sqrt(1.0 - z * z)
    wd = w * sq
    e = np.exp(-z * w * dt)
    s = np.sin(wd * dt)
    c = np.cos(wd * dt)
    a = e * (z / sq * s + c)
    b = e * s / wd
    cc = (2 * z / (w * dt) + e * (((1 - 2 * z * z) / (wd * dt) - z / sq) * s - (1 + 2 * z / (w * dt)) * c)) / k
    d = (1 - 2 * z / (w * dt) + e * ((2 * z * z - 1) / (wd * dt) * s + 2 * z / (w * dt) * c)) / k
    a1 = -e * w / sq * s
    b1 = e * (c - z / sq * s)
    c1 = (-1 / dt + e * ((w / sq + z / (dt * sq)) * s + c / dt)) / k
    d1 = (1 - e * (z / sq * s + c)) / (k * dt)
    return a, b, cc, d, a1, b1, c1, d1


def sdof_history(acceleration: np.ndarray, dt: float, periods, damping: float = 0.05) -> tuple[np.ndarray, np.ndarray]:
    """Relative displacement and velocity histories, shape (npts, nperiods) [m, m/s].

    Starts at rest. Memory grows with npts x nperiods: meant for checks and short
    records; :func:`response_spectrum` keeps only the peaks.
    """
    periods = _check_periods(periods)
    _check_damping(damping)
    coef = np.array(recurrence_coefficients(2 * np.pi / periods, damping, dt))
    return sdof_histories(-np.asarray(acceleration, dtype=float), coef)


def response_spectrum(motion: GroundMotion, periods=None, damping: float = 0.05) -> ResponseSpectrum:
    """Elastic response spectrum of ``motion`` (5 % damping by default).

    Parameters
    ----------
    motion : GroundMotion
        The base motion.
    periods : array_like, optional
        Natural periods [s], > 0; default :data:`DEFAULT_PERIODS`.
    damping : float
        Damping ratio, 0 <= z < 1.

    Returns
    -------
    ResponseSpectrum
        Sd, PSa and Sa at each period.
    """
    periods = DEFAULT_PERIODS if periods is None else periods
    sd, sa = peak_responses(motion.acceleration, motion.dt, periods, damping)
    periods = _check_periods(periods)
    w = 2 * np.pi / periods
    return ResponseSpectrum(periods=periods, damping=float(damping), sd=sd, psa=w**2 * sd, sa=sa)


def peak_responses(
    acceleration: np.ndarray, dt: float, periods, damping: float = 0.05, *, absolute: bool = True
) -> tuple[np.ndarray, np.ndarray | None]:
    """(peak |u| [m], peak |absolute acceleration| [m/s^2] or None) for each period."""
    periods = _check_periods(periods)
    _check_damping(damping)
    w = 2 * np.pi / periods
    coef = np.array(recurrence_coefficients(w, damping, dt))
    # absolute acceleration = u'' + a_g = -(2 z w v + w^2 u)
    return sdof_peaks(-np.asarray(acceleration, dtype=float), coef, 2 * damping * w, w**2, absolute)


def _check_periods(periods) -> np.ndarray:
    t = np.atleast_1d(np.asarray(periods, dtype=float))
    if t.ndim != 1 or t.size == 0 or not np.all(np.isfinite(t)) or np.any(t <= 0):
        raise ConfigError("spectrum periods must be finite numbers > 0 s")
    return t


def _check_damping(damping: float) -> None:
    if not 0.0 <= float(damping) < 1.0:
        raise ConfigError(f"damping ratio {damping!r}: expected 0 <= damping < 1 (e.g. 0.05)")
