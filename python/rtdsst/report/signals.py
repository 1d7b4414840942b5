"""Signal processing behind the report's figures: spectra, the tracking transfer function, storeys.

Each function is a textbook estimate computed with numpy/scipy; the report only plots
what they return.
"""

from __future__ import annotations

import numpy as np

#: Length of one Welch segment for the tracking transfer function [s]: 0.25 Hz resolution.
TRANSFER_SEGMENT_S = 4.0
#: Periods of the response spectra [s] and their damping ratio.
SPECTRUM_PERIODS = np.geomspace(0.02, 5.0, 120)
SPECTRUM_DAMPING = 0.05


#: Share of the record tapered (cosine, half at each end) before the Fourier transform.
FOURIER_TAPER = 0.05


def fourier_amplitude(x, dt: float, taper: float = FOURIER_TAPER) -> tuple[np.ndarray, np.ndarray]:
    """(frequency [Hz], Fourier amplitude |X(f)| = |sum w_k x_k e^(-i 2 pi f k dt)| dt) of ``x``.

    For an acceleration in m/s^2 the amplitude is in m/s, the unit of the Fourier
    amplitude spectra of strong-motion records. ``w`` is a Tukey window over
    ``taper`` of the record: a record cut while it still moves (a window of a
    longer motion, an aborted run) would otherwise leak a 1/f tail over every
    frequency.
    """
    import scipy.signal

    x = np.asarray(x, dtype=float)
    w = scipy.signal.windows.tukey(x.size, taper) if x.size > 2 else np.ones(x.size)
    return np.fft.rfftfreq(x.size, dt), np.abs(np.fft.rfft(w * x)) * dt


def tracking_transfer(desired, achieved, dt: float, segment_s: float = TRANSFER_SEGMENT_S):
    """H1 estimate of achieved / desired and the coherence (Welch, Hann segments, half overlap).

    Returns
    -------
    (freq [Hz], H complex, coherence) : ndarrays
        H = P_da / P_dd (cross spectrum over the desired signal's power spectrum).
    """
    import scipy.signal

    x = np.asarray(desired, dtype=float)
    y = np.asarray(achieved, dtype=float)
    nperseg = int(min(x.size, max(16, round(segment_s / dt))))
    f, p_xy = scipy.signal.csd(x, y, fs=1.0 / dt, nperseg=nperseg)
    _, p_xx = scipy.signal.welch(x, fs=1.0 / dt, nperseg=nperseg)
    _, coh = scipy.signal.coherence(x, y, fs=1.0 / dt, nperseg=nperseg)
    with np.errstate(divide="ignore", invalid="ignore"):
        h = np.where(p_xx > 0, p_xy / p_xx, np.nan)
    return f, h, coh


def response_spectrum_psa(acceleration, dt: float, periods=SPECTRUM_PERIODS,
                          damping: float = SPECTRUM_DAMPING) -> np.ndarray:
    """Pseudo-spectral acceleration [m/s^2] of ``acceleration`` (``rtdsst.motion.spectrum``)."""
    from rtdsst.motion.spectrum import peak_responses

    sd, _sa = peak_responses(np.asarray(acceleration, dtype=float), dt, periods, damping, absolute=False)
    return (2.0 * np.pi / np.asarray(periods)) ** 2 * sd


def strongest_window(time: np.ndarray, x: np.ndarray, width: float) -> tuple[float, float]:
    """A window of ``width`` seconds around the peak of |x|, inside the record."""
    t = np.asarray(time, dtype=float)
    if t.size == 0:
        return 0.0, width
    start, end = float(t[0]), float(t[-1])
    if end - start <= width:
        return start, end
    centre = float(t[int(np.argmax(np.abs(x)))])
    t0 = min(max(start, centre - 0.4 * width), end - width)
    return t0, t0 + width


def storey_shear_and_drift(masses, absolute_acc: np.ndarray, displacement: np.ndarray, parents=None):
    """Shear and drift of every spring of a chain or a tree of masses (spring i below mass i).

    Parameters
    ----------
    masses : (n,) [kg]
    absolute_acc : (nt, n) [m/s^2]
        Absolute accelerations of the masses.
    displacement : (nt, n) [m]
        Displacements relative to the base.
    parents : (n,) int, optional
        0-based DOF each spring joins (-1: the base), each before its own
        (:attr:`rtdsst.models.es.ESModel.parents`); None: the chain (DOF i - 1).

    Returns
    -------
    shear, drift : (nt, n)
        Shear of spring i = -sum m_j a_j over mass i and the masses it carries [N] (the
        inertia forces it carries), drift of spring i = d_i - d_parent [m] (d = 0 at the base).
    """
    m = np.asarray(masses, dtype=float)
    inertia = absolute_acc * m
    if parents is None:
        shear = -np.cumsum(inertia[:, ::-1], axis=1)[:, ::-1]
        drift = np.diff(np.hstack([np.zeros((displacement.shape[0], 1)), displacement]), axis=1)
        return shear, drift
    parents = np.asarray(parents)
    carried = np.array(inertia, dtype=float)
    for i in range(m.size - 1, -1, -1):  # each DOF after the one it hangs from: leaves first
        if parents[i] >= 0:
            carried[:, parents[i]] += carried[:, i]
    below = np.where(parents[None, :] >= 0, displacement[:, np.maximum(parents, 0)], 0.0)
    return -carried, displacement - below
