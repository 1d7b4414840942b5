"""Table identification: sweep the table, estimate H1, fit a 4th-order G (the paper's procedure)."""

from __future__ import annotations

import numpy as np

from rtdsst.identify.fit import FittedTransferFunction, fit_transfer_function
from rtdsst.identify.frf import FrequencyResponse, h1_estimate


def drive_table(table, commands) -> np.ndarray:
    """Step a table block through ``commands`` from rest; return its readings.

    Parameters
    ----------
    table : object
        A table block: ``reset()`` and ``step(u) -> measured`` [m/s^2], e.g. :class:`~rtdsst.table.EmulatedTable`.
    commands : array_like
        Drive commands, one per sample [m/s^2].

    Returns
    -------
    ndarray
        The table's reading after each command [m/s^2].
    """
    table.reset()
    out = np.empty(len(commands))
    for k, u in enumerate(commands):
        out[k] = table.step(float(u))
    return out


def identify_table(
    commands,
    measured,
    dt: float,
    measurement_shift: int = 1,
    n_poles: int = 4,
    n_zeros: int = 0,
    band: tuple[float, float] = (0.5, 40.0),
    segment: float = 8.0,
    method: str = "least-squares",
    min_coherence: float = 0.9,
) -> tuple[FittedTransferFunction, FrequencyResponse]:
    """Fit G(s) from a command record and the measured table acceleration.

    Parameters
    ----------
    commands, measured : array_like
        Drive commands held over each sample and the readings [m/s^2], equal length.
    dt : float
        Sample time [s].
    measurement_shift : int
        ``measured[k]`` is the reading at t[k + measurement_shift] (1 for the emulated
        table and the loop: the reading at the end of the sample). Together with the
        zero-order hold's half sample this is a known delay (0.5 - shift) dt that the fit
        takes out.
    n_poles, n_zeros : int
        Degrees of D and N, as :func:`fit_transfer_function`.
    band : tuple of float
        Frequencies fitted, (low, high) [Hz].
    segment : float
        H1 Welch segment [s].
    method : {'least-squares', 'nelder-mead'}
        As :func:`fit_transfer_function`.
    min_coherence : float
        Points below this coherence are not fitted.

    Returns
    -------
    FittedTransferFunction
        The fitted G.
    FrequencyResponse
        The H1 estimate it was fitted to.
    """
    frf = h1_estimate(commands, measured, dt, segment=segment)
    delay = (0.5 - measurement_shift) * dt
    fit = fit_transfer_function(
        frf, n_poles=n_poles, n_zeros=n_zeros, band=band, delay=delay, min_coherence=min_coherence, method=method
    )
    return fit, frf
