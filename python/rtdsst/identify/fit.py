"""Fit a rational transfer function to a measured frequency response.

The paper fitted a 4th-order G with MATLAB's fminsearch. Here: a linear least-squares
start (Levy's method, in a frequency-normalised variable so the coefficients are of order
one), refined by nonlinear least squares (:func:`scipy.optimize.least_squares`) on the
complex logarithm of model / measurement (log-magnitude and phase errors weigh every
frequency alike), or by Nelder-Mead on the same cost (``method="nelder-mead"``, the
fminsearch algorithm). Denominator coefficients are fitted as logarithms: every
coefficient of a stable polynomial is positive.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.optimize

from rtdsst.errors import ModelError
from rtdsst.identify.frf import FrequencyResponse
from rtdsst.table.model import TableModel


@dataclass(frozen=True)
class FittedTransferFunction:
    """Result of :func:`fit_transfer_function`.

    Attributes
    ----------
    numerator, denominator : ndarray
        Coefficients in descending powers of s [rad/s], denominator monic.
    delay : float
        The known delay that was part of the fitted model [s] (not part of G).
    cost : float
        Final RMS of the complex log error.
    """

    numerator: np.ndarray
    denominator: np.ndarray
    delay: float
    cost: float

    @property
    def poles(self) -> np.ndarray:
        p = np.roots(self.denominator)
        return p[np.argsort(np.abs(p), kind="stable")]

    @property
    def dc_gain(self) -> float:
        return float(self.numerator[-1] / self.denominator[-1])

    def frequency_response(self, frequency) -> np.ndarray:
        """G(j 2 pi f), without the delay."""
        s = 2j * np.pi * np.asarray(frequency, float)
        return np.polyval(self.numerator, s) / np.polyval(self.denominator, s)

    def model(self) -> TableModel:
        """As a validated :class:`TableModel` (raises ModelError if the fit is unstable)."""
        return TableModel(self.numerator, self.denominator)


def _levy(s: np.ndarray, h: np.ndarray, n_poles: int, n_zeros: int,
          weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Linear LS for N(s) - H D(s) = 0 with monic D (ascending coefficients, normalised s)."""
    cols = [s**j for j in range(n_zeros + 1)] + [-h * s**i for i in range(n_poles)]
    a = np.stack(cols, axis=1) * weights[:, None]
    rhs = h * s**n_poles * weights
    a_ri = np.concatenate([a.real, a.imag])
    b_ri = np.concatenate([rhs.real, rhs.imag])
    sol, *_ = np.linalg.lstsq(a_ri, b_ri, rcond=None)
    num = sol[: n_zeros + 1]
    den = np.concatenate([sol[n_zeros + 1 :], [1.0]])
    return num, den


def _stabilise(den_ascending: np.ndarray) -> np.ndarray:
    """Reflect right-half-plane roots into the left half plane (ascending, monic)."""
    roots = np.roots(den_ascending[::-1])
    roots = np.where(roots.real > 0, -roots.real + 1j * roots.imag, roots)
    roots = np.where(np.abs(roots.real) < 1e-6, roots - 1e-3, roots)
    return np.real(np.poly(roots))[::-1]


def fit_transfer_function(
    response: FrequencyResponse,
    n_poles: int = 4,
    n_zeros: int = 0,
    band: tuple[float, float] = (0.5, 40.0),
    delay: float = 0.0,
    min_coherence: float = 0.0,
    method: str = "least-squares",
    initial: TableModel | None = None,
) -> FittedTransferFunction:
    """Fit G(s) = N(s)/D(s) (deg N = ``n_zeros``, deg D = ``n_poles``) to a measured H(f).

    The fitted model is H(j w) = G(j w) exp(-j w ``delay``), with ``delay`` [s] known (e.g.
    the half sample of the zero-order hold, and the sample shift of the measurement).

    Parameters
    ----------
    response : FrequencyResponse
        Measured frequency response (e.g. :func:`h1_estimate`).
    n_poles : int
        Degree of D, >= 1.
    n_zeros : int
        Degree of N, <= ``n_poles``.
    band : tuple of float
        Frequencies used, (low, high) [Hz].
    delay : float
        The known delay of the measurement [s], fitted as exp(-j w ``delay``) beside G.
    min_coherence : float
        Points with lower coherence are dropped.
    method : {'least-squares', 'nelder-mead'}
        ``"least-squares"`` (trust-region reflective) or ``"nelder-mead"``.
    initial : TableModel or None
        Starting model, of the orders ``n_poles`` and ``n_zeros``; None: Levy's linear fit.

    Returns
    -------
    FittedTransferFunction
        The fitted G, with the delay it was fitted with.
    """
    if n_zeros > n_poles or n_poles < 1:
        raise ModelError(f"transfer-function fit: need 0 <= n_zeros <= n_poles, n_poles >= 1; got {n_zeros}, {n_poles}")
    keep = (response.frequency >= band[0]) & (response.frequency <= band[1]) & (response.coherence >= min_coherence)
    keep &= np.abs(response.response) > 0
    f = response.frequency[keep]
    if f.size < n_poles + n_zeros + 2:
        raise ModelError(
            f"transfer-function fit: {f.size} usable frequency points in {band} Hz; expected at least "
            f"{n_poles + n_zeros + 2} (widen the band or lengthen the record)"
        )
    w = 2.0 * np.pi * f
    w0 = float(np.sqrt(w[0] * w[-1]))  # normalise s by the band's geometric mean
    sigma = 1j * w / w0
    h = response.response[keep] * np.exp(1j * w * delay)
    if initial is None:
        num_a, den_a = _levy(sigma, h, n_poles, n_zeros, 1.0 / np.abs(h))
    else:
        num_d = np.asarray(initial.numerator, float)
        den_d = np.asarray(initial.denominator, float)
        if den_d.size != n_poles + 1 or num_d.size != n_zeros + 1:
            raise ModelError("transfer-function fit: the initial model's orders differ from n_poles / n_zeros")
        # descending coefficients of s -> ascending coefficients of sigma = s / w0
        den_a = den_d[::-1] * w0 ** np.arange(n_poles + 1)
        num_a = num_d[::-1] * w0 ** np.arange(n_zeros + 1) / den_a[-1]
        den_a = den_a / den_a[-1]
    den_a = _stabilise(den_a)
    log_h = np.log(h)

    def unpack(p):
        num = p[: n_zeros + 1]
        den = np.concatenate([np.exp(p[n_zeros + 1 :]), [1.0]])
        return num, den

    def residual(p):
        num, den = unpack(p)
        model = np.polyval(num[::-1], sigma) / np.polyval(den[::-1], sigma)
        with np.errstate(divide="ignore", invalid="ignore"):
            e = np.log(model) - log_h
        e = e.real + 1j * ((e.imag + np.pi) % (2 * np.pi) - np.pi)
        out = np.concatenate([e.real, e.imag])
        return np.where(np.isfinite(out), out, 1e3)

    p0 = np.concatenate([num_a, np.log(np.abs(den_a[:-1]))])
    if method == "least-squares":
        sol = scipy.optimize.least_squares(residual, p0, method="trf", x_scale="jac", max_nfev=5000)
        p = sol.x
    elif method == "nelder-mead":
        sol = scipy.optimize.minimize(
            lambda q: float(np.sum(residual(q) ** 2)), p0, method="Nelder-Mead",
            options={"maxiter": 40000, "maxfev": 40000, "xatol": 1e-10, "fatol": 1e-14, "adaptive": True},
        )
        p = sol.x
    else:
        raise ModelError(f"transfer-function fit: method {method!r}; expected 'least-squares' or 'nelder-mead'")
    num_a, den_a = unpack(p)
    cost = float(np.sqrt(np.mean(residual(p) ** 2)))
    # back to s: sigma = s / w0
    num = (num_a / w0 ** np.arange(n_zeros + 1))[::-1]
    den = (den_a / w0 ** np.arange(n_poles + 1))[::-1]
    lead = den[0]
    num, den = num / lead, den / lead
    for a in (num, den):
        a.setflags(write=False)
    return FittedTransferFunction(num, den, float(delay), cost)


@dataclass(frozen=True)
class ModelComparison:
    """A fitted model against a reference one (:func:`compare_models`).

    Attributes
    ----------
    fitted_poles : ndarray
        The fitted poles [rad/s], each matched to the reference pole in the same place.
    reference_poles : ndarray
        The reference poles [rad/s].
    pole_errors_percent : ndarray
        Relative error of each matched pole [%].
    dc_gain_error_percent : float
        Relative error of the DC gain [%].
    max_magnitude_error_percent : float
        Largest relative magnitude difference over the band [%].
    max_phase_error_deg : float
        Largest phase difference over the band [deg].
    """

    fitted_poles: np.ndarray
    reference_poles: np.ndarray
    pole_errors_percent: np.ndarray
    dc_gain_error_percent: float
    max_magnitude_error_percent: float
    max_phase_error_deg: float


def compare_models(fitted, reference: TableModel, band: tuple[float, float] = (0.5, 40.0),
                   points: int = 400) -> ModelComparison:
    """Compare poles (matched nearest-first), DC gain, magnitude and phase with a reference G.

    Parameters
    ----------
    fitted : FittedTransferFunction or TableModel
        The model to judge (anything with ``poles``, ``dc_gain`` and ``frequency_response``).
    reference : TableModel
        The model it should be.
    band : tuple of float
        Frequencies of the magnitude and phase comparison, (low, high) [Hz].
    points : int
        Number of frequencies, evenly spaced over the band.

    Returns
    -------
    ModelComparison
        The pole, gain, magnitude and phase errors.
    """
    ref = list(reference.poles)
    got = list(fitted.poles)
    if len(ref) != len(got):
        raise ModelError(f"compare models: {len(got)} fitted poles vs {len(ref)} reference poles")
    matched = []
    for p in ref:
        j = int(np.argmin([abs(q - p) for q in got]))
        matched.append(got.pop(j))
    matched = np.array(matched)
    ref_arr = np.array(ref)
    errors = 100.0 * np.abs(matched - ref_arr) / np.abs(ref_arr)
    f = np.linspace(band[0], band[1], points)
    hf, hr = fitted.frequency_response(f), reference.frequency_response(f)
    mag = 100.0 * np.max(np.abs(np.abs(hf) / np.abs(hr) - 1.0))
    phase = float(np.max(np.abs(np.angle(hf / hr, deg=True))))
    dc = 100.0 * (fitted.dc_gain / reference.dc_gain - 1.0)
    return ModelComparison(matched, ref_arr, errors, float(dc), float(mag), phase)
