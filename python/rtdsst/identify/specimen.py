"""Specimen identification: natural frequencies from a sine sweep, by FFT peak picking.

The paper swept the equipment-structure on the table (0-40 Hz) and read the first two
frequencies off the FFT of the equipment-top acceleration. :func:`natural_frequencies`
does that on measured signals: the spectrum of the top acceleration, or better, if the
table (base) acceleration is given, the H1 transmissibility top / base, and the largest
peaks refined between bins by a parabola through the log magnitude.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.signal

from rtdsst.errors import ConfigError
from rtdsst.identify.frf import h1_estimate


@dataclass(frozen=True)
class SpecimenFrequencies:
    """The natural frequencies picked from a spectrum (:func:`natural_frequencies`).

    Attributes
    ----------
    frequencies : ndarray
        The picked peaks, ascending [Hz].
    spectrum_frequency : ndarray
        Frequencies of the spectrum, in the search band [Hz].
    spectrum : ndarray
        The amplitude the peaks were picked from: |H1(top / base)|, or the FFT amplitude
        of the top acceleration.
    """

    frequencies: np.ndarray
    spectrum_frequency: np.ndarray
    spectrum: np.ndarray


def natural_frequencies(
    top_acceleration,
    dt: float,
    base_acceleration=None,
    n_modes: int = 2,
    band: tuple[float, float] = (0.5, 20.0),
    segment: float | None = None,
) -> SpecimenFrequencies:
    """The first ``n_modes`` natural frequencies [Hz] of a specimen from sweep records.

    Parameters
    ----------
    top_acceleration : array_like
        Measured acceleration at the top (e.g. the equipment) [m/s^2].
    dt : float
        Sample time [s].
    base_acceleration : array_like or None
        Table acceleration [m/s^2]; if given, peaks of |H1(top / base)| are picked,
        otherwise peaks of the FFT amplitude of the top acceleration.
    n_modes : int
        Number of peaks (the lowest-frequency among the most prominent ones).
    band : tuple of float
        Search band, (low, high) [Hz].
    segment : float or None
        Welch segment [s] for H1; default the whole record (finest resolution).

    Returns
    -------
    SpecimenFrequencies
        The picked frequencies and the spectrum they were picked from.
    """
    top = np.asarray(top_acceleration, float).ravel()
    if top.size < 64 or not np.all(np.isfinite(top)):
        raise ConfigError(f"specimen identification: need >= 64 finite samples, got {top.size}")
    if base_acceleration is None:
        window = scipy.signal.windows.hann(top.size)
        spectrum = np.abs(np.fft.rfft(top * window))
        freq = np.fft.rfftfreq(top.size, dt)
    else:
        seg = segment if segment is not None else top.size * dt
        frf = h1_estimate(base_acceleration, top, dt, segment=seg, overlap=0.5)
        freq, spectrum = frf.frequency, np.abs(frf.response)
    keep = (freq >= band[0]) & (freq <= band[1])
    f, a = freq[keep], spectrum[keep]
    peaks, props = scipy.signal.find_peaks(a, prominence=0.0)
    if peaks.size < n_modes:
        raise ConfigError(
            f"specimen identification: found {peaks.size} peaks in {band} Hz, expected {n_modes}; "
            "check the sweep band and the record length"
        )
    strongest = peaks[np.argsort(props["prominences"])[::-1][: 3 * n_modes]]
    chosen = np.sort(strongest[np.argsort(a[strongest])[::-1][:n_modes]])
    refined = []
    log_a = np.log(np.maximum(a, 1e-300))
    df = f[1] - f[0]
    for i in chosen:
        shift = 0.0
        if 0 < i < f.size - 1:
            l, m, r = log_a[i - 1], log_a[i], log_a[i + 1]
            curvature = l - 2 * m + r
            if curvature < 0:
                shift = 0.5 * (l - r) / curvature
        refined.append(f[i] + shift * df)
    out = np.array(refined)
    for x in (out, f, a):
        x.setflags(write=False)
    return SpecimenFrequencies(out, f, a)
