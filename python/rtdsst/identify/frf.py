"""Frequency response from measured input/output: the H1 estimator (Welch-averaged)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.signal

from rtdsst.errors import ConfigError


@dataclass(frozen=True)
class FrequencyResponse:
    """A measured frequency response, read-only (:func:`h1_estimate`).

    Attributes
    ----------
    frequency : ndarray
        Frequencies [Hz].
    response : ndarray
        Complex H(f) at each frequency.
    coherence : ndarray
        Coherence at each frequency (0-1).
    """

    frequency: np.ndarray
    response: np.ndarray
    coherence: np.ndarray

    def band(self, f_low: float, f_high: float) -> FrequencyResponse:
        keep = (self.frequency >= f_low) & (self.frequency <= f_high)
        return FrequencyResponse(self.frequency[keep], self.response[keep], self.coherence[keep])


def h1_estimate(
    excitation, response, dt: float, segment: float = 8.0, overlap: float = 0.5, window: str = "hann"
) -> FrequencyResponse:
    """H1 = S_xy / S_xx with Welch averaging (unbiased by output noise).

    Parameters
    ----------
    excitation, response : array_like
        Equal-length input x and output y sampled every ``dt`` [s].
    dt : float
        Sample time [s].
    segment : float
        Segment length [s] (frequency resolution 1 / segment).
    overlap : float
        Fraction of overlap between segments.
    window : str
        Window name for :func:`scipy.signal.get_window`.

    Returns
    -------
    FrequencyResponse
        H1 and the coherence from 0 Hz to Nyquist, read-only.
    """
    x = np.asarray(excitation, float).ravel()
    y = np.asarray(response, float).ravel()
    if x.size != y.size:
        raise ConfigError(f"H1 estimate: input and output lengths differ ({x.size} vs {y.size} samples)")
    nperseg = int(round(segment / dt))
    if nperseg < 16 or nperseg > x.size:
        raise ConfigError(
            f"H1 estimate: segment of {segment} s is {nperseg} samples; expected 16 to {x.size} (the record length)"
        )
    noverlap = int(overlap * nperseg)
    kw = dict(fs=1.0 / dt, window=window, nperseg=nperseg, noverlap=noverlap, detrend=False)
    f, sxy = scipy.signal.csd(x, y, **kw)  # scipy: S_xy = E[conj(X) Y]
    _, sxx = scipy.signal.welch(x, **kw)
    _, syy = scipy.signal.welch(y, **kw)
    with np.errstate(divide="ignore", invalid="ignore"):
        h = np.where(sxx > 0, sxy / sxx, 0.0)
        coh = np.where((sxx > 0) & (syy > 0), np.abs(sxy) ** 2 / (sxx * syy), 0.0)
    for a in (f, h, coh):
        a.setflags(write=False)
    return FrequencyResponse(f, h, coh)
