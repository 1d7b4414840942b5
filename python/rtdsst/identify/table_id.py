"""Table identification: sweep the table, estimate H1, fit a 4th-order G (the paper's procedure)."""

from __future__ import annotations

import numpy as np

from rtdsst.identify.fit import FittedTransferFunction, fit_transfer_function
from rtdsst.identify.frf import FrequencyResponse, h1_estimate


def drive_table(table, commands) -> np.ndarray:
    """Step a table block (``reset()``, ``step(u) -> measured``) through ``commands``; return readings."""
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
    commands, measured
        Drive commands held over each sample and the readings [m/s^2], equal length.
    dt
        Sample time [s].
    measurement_shift
        ``measured[k]`` is the reading at t[k + measurement_shift] (1 for the emulated
        table and the loop: the reading at the end of the sample). Together with the
        zero-order hold's half sample this is a known delay (0.5 - shift) dt that the fit
        takes out.
    n_poles, n_zeros, band, method
        As :func:`fit_transfer_function`.
    segment, min_coherence
        H1 Welch segment [s]; points below the coherence are not fitted.
    """
    frf = h1_estimate(commands, measured, dt, segment=segment)
    delay = (0.5 - measurement_shift) * dt
    fit = fit_transfer_function(
        frf, n_poles=n_poles, n_zeros=n_zeros, band=band, delay=delay, min_coherence=min_coherence, method=method
    )
    return fit, frf
