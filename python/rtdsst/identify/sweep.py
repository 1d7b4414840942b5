"""Sine-sweep excitation for table and specimen identification (the paper: 0-40 Hz)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rtdsst.errors import ConfigError


@dataclass(frozen=True)
class SineSweep:
    """A sampled sweep (:func:`sine_sweep`), as read-only arrays.

    Attributes
    ----------
    time : ndarray
        Sample times [s].
    acceleration : ndarray
        Table acceleration [m/s^2].
    displacement : ndarray
        Table displacement [m].
    frequency : ndarray
        Instantaneous frequency [Hz].
    dt : float
        Sample time [s].
    """

    time: np.ndarray
    acceleration: np.ndarray
    displacement: np.ndarray
    frequency: np.ndarray
    dt: float


def sine_sweep(
    duration: float,
    dt: float,
    f_start: float = 0.0,
    f_end: float = 40.0,
    amplitude: float = 1.0,
    corner_frequency: float = 1.0,
    taper: float = 1.0,
) -> SineSweep:
    """Linear sine sweep from ``f_start`` to ``f_end`` [Hz] as a table acceleration.

    The sweep is built as a displacement and differenced twice, so its double integral
    is bounded (a pure acceleration sweep from 0 Hz would need an unbounded stroke):
    constant acceleration ``amplitude`` [m/s^2] above ``corner_frequency`` [Hz], constant
    displacement well below it (smooth blend), ``taper`` [s] cosine fades at both ends.

    Parameters
    ----------
    duration, dt : float
        Length and sample time [s].
    f_start, f_end : float
        Sweep band [Hz], 0 <= f_start < f_end < Nyquist.
    amplitude : float
        Acceleration amplitude above the corner [m/s^2].
    corner_frequency : float
        Below it the displacement amplitude is held at amplitude / (2 pi f_c)^2 [Hz].
    taper : float
        Fade-in / fade-out length [s].

    Returns
    -------
    SineSweep
        The sampled sweep.
    """
    if not (dt > 0 and duration > 2 * taper >= 0):
        raise ConfigError(f"sine sweep: need dt > 0 and duration > 2 * taper, "
                          f"got dt={dt}, duration={duration}, taper={taper}")
    if not (0.0 <= f_start < f_end < 0.5 / dt):
        raise ConfigError(
            f"sine sweep: need 0 <= f_start < f_end < Nyquist ({0.5 / dt:g} Hz), got {f_start} to {f_end} Hz"
        )
    if not (amplitude > 0 and corner_frequency > 0):
        raise ConfigError("sine sweep: amplitude and corner_frequency must be positive")
    n = int(round(duration / dt))
    t = np.arange(n + 2) * dt - dt  # one sample either side for the differences
    rate = (f_end - f_start) / duration
    frequency = f_start + rate * np.clip(t, 0.0, duration)
    phase = 2.0 * math.pi * (f_start * t + 0.5 * rate * t * t)
    # smooth blend of constant displacement (low f) and constant acceleration (high f)
    w2 = (2.0 * math.pi) ** 2 * (frequency**2 + corner_frequency**2)
    envelope = np.ones_like(t)
    if taper > 0:
        rise = np.clip(t / taper, 0.0, 1.0)
        fall = np.clip((duration - t) / taper, 0.0, 1.0)
        envelope = 0.5 * (1 - np.cos(math.pi * rise)) * 0.5 * (1 - np.cos(math.pi * fall))
    displacement = -amplitude * envelope * np.sin(phase) / w2
    acceleration = (displacement[2:] - 2.0 * displacement[1:-1] + displacement[:-2]) / (dt * dt)
    arrays = [t[1:-1], acceleration, displacement[1:-1], frequency[1:-1]]
    for a in arrays:
        a.setflags(write=False)
    return SineSweep(*arrays, dt=float(dt))
