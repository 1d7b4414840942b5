"""How playable a table drive is: its peak against the reference, its energy above the band, its jumps.

A servo-hydraulic table follows a drive that stays within its bandwidth; a drive with
spikes excites the oil column and the specimen's high modes, and trips the
controller's limits. Three numbers describe it:

* **peak ratio**: max |drive| / max |reference| (an inverse table model needs a little
  more than the reference in the band; a ratio of several means amplified noise or
  kinks);
* **energy above the band**: the fraction of the drive's energy (sum of squares, by
  Parseval from the one-sided discrete Fourier transform) at frequencies above
  ``bandwidth_hz``;
* **largest step**: max |drive[k+1] - drive[k]| [m/s^2], and the time where it happens;
* **the floor of the peak ratio** (given the table model): the peak of the table's exact,
  non-causal inverse applied to the reference within the band (:func:`inverse_peak_ratio`).
  A drive that reproduces the reference cannot peak lower; a ratio at the floor is the
  table's physics, not the compensator's.

:func:`drive_quality` takes the two signals; :func:`trace_drive_quality` takes a loop
trace (the command's ``drive`` against the soil's reference ``u_eq``).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from rtdsst.analysis.metrics import MetricError


@dataclass(frozen=True)
class DriveQuality:
    """The drive figures of one run (accelerations in m/s^2, frequencies in Hz, times in s).

    Attributes
    ----------
    peak_drive, peak_reference
        max |drive| and max |reference|.
    peak_ratio
        peak_drive / peak_reference.
    bandwidth_hz
        The band the energy fraction is taken above.
    energy_above_band
        Fraction (0-1) of the drive's energy above ``bandwidth_hz``.
    max_step
        Largest |drive[k+1] - drive[k]|.
    max_step_time
        Time of the sample k + 1 where it happens.
    floor_ratio
        :func:`inverse_peak_ratio` of the reference through the table model (None: no
        model given).
    """

    peak_drive: float
    peak_reference: float
    peak_ratio: float
    bandwidth_hz: float
    energy_above_band: float
    max_step: float
    max_step_time: float
    floor_ratio: float | None = None

    def as_dict(self) -> dict:
        """Plain data (for JSON)."""
        return asdict(self)

    def summary(self) -> str:
        """One line for a console."""
        floor = "" if self.floor_ratio is None else f" (the table's exact inverse: {self.floor_ratio:.2f} x)"
        return (f"drive peak {self.peak_drive:.3g} m/s^2 = {self.peak_ratio:.2f} x the reference's{floor}, "
                f"{100 * self.energy_above_band:.3g} % of its energy above {self.bandwidth_hz:g} Hz, "
                f"largest step {self.max_step:.3g} m/s^2 at {self.max_step_time:.3f} s")


def energy_fraction_above(signal, dt: float, frequency_hz: float) -> float:
    """Fraction of the energy of ``signal`` (sampled every ``dt`` s) above ``frequency_hz``.

    The energy of each frequency is |X_f|^2 of the one-sided DFT, counted twice except
    at 0 Hz and at the Nyquist frequency (so the total is sum x^2 times n). A signal of
    zero energy gives 0.
    """
    x = np.asarray(signal, dtype=float).ravel()
    if x.size < 2 or not np.all(np.isfinite(x)):
        raise MetricError(f"drive energy: at least 2 finite samples expected, got {x.size}")
    spectrum = np.abs(np.fft.rfft(x)) ** 2
    weight = np.full(spectrum.size, 2.0)
    weight[0] = 1.0
    if x.size % 2 == 0:
        weight[-1] = 1.0
    energy = weight * spectrum
    total = float(energy.sum())
    if total == 0.0:
        return 0.0
    freq = np.fft.rfftfreq(x.size, dt)
    return float(energy[freq > frequency_hz].sum() / total)


def inverse_peak_ratio(reference, dt: float, numerator, denominator, bandwidth_hz: float) -> float:
    """Peak of the exact inverse of G = num(s) / den(s) applied to ``reference`` within the band, over its peak.

    The reference is taken at rest before and after its samples (zero-padded to twice its
    length), transformed, divided by G(j 2 pi f) up to ``bandwidth_hz`` and zeroed above,
    and transformed back: the drive that would reproduce the reference's band exactly,
    without regard to causality. No compensator's drive that tracks the reference peaks
    lower.

    Raises
    ------
    MetricError
        A non-finite or all-zero reference, or G with a zero inside the band.
    """
    r = np.asarray(reference, dtype=float).ravel()
    if r.size < 2 or not np.all(np.isfinite(r)) or not np.any(r):
        raise MetricError("inverse peak ratio: at least 2 finite samples of a non-zero reference expected")
    n = 1 << int(np.ceil(np.log2(2 * r.size)))
    f = np.fft.rfftfreq(n, dt)
    s = 2j * np.pi * f
    g = np.polyval(np.asarray(numerator, dtype=float), s) / np.polyval(np.asarray(denominator, dtype=float), s)
    band = f <= bandwidth_hz
    if np.any(g[band] == 0.0):
        raise MetricError("inverse peak ratio: the table model has a zero inside the band")
    spectrum = np.fft.rfft(r, n)
    spectrum[band] /= g[band]
    spectrum[~band] = 0.0
    inverse = np.fft.irfft(spectrum, n)[: r.size]
    return float(np.max(np.abs(inverse)) / np.max(np.abs(r)))


def drive_quality(drive, reference, dt: float, bandwidth_hz: float, table=None) -> DriveQuality:
    """The drive figures of ``drive`` against ``reference`` (equal length, sampled every ``dt`` s).

    Parameters
    ----------
    drive, reference
        The table drive and the reference it answers [m/s^2].
    dt
        Sample time [s].
    bandwidth_hz
        Band of the drive [Hz]: the energy fraction is taken above it.
    table
        The table model (``numerator``, ``denominator``: a ``TableSpec``) for the floor of
        the peak ratio (:func:`inverse_peak_ratio`); None: no floor.

    Raises
    ------
    MetricError
        Signals of different length, shorter than 2 samples, non-finite, or an all-zero
        reference.
    """
    u = np.asarray(drive, dtype=float).ravel()
    r = np.asarray(reference, dtype=float).ravel()
    if u.size != r.size:
        raise MetricError(f"drive quality: drive and reference of equal length expected, got {u.size} and {r.size}")
    if u.size < 2 or not (np.all(np.isfinite(u)) and np.all(np.isfinite(r))):
        raise MetricError("drive quality: at least 2 finite samples of drive and reference expected")
    peak_reference = float(np.max(np.abs(r)))
    if peak_reference == 0.0:
        raise MetricError("drive quality: the reference is identically zero")
    peak_drive = float(np.max(np.abs(u)))
    steps = np.abs(np.diff(u))
    k = int(np.argmax(steps))
    return DriveQuality(
        peak_drive=peak_drive,
        peak_reference=peak_reference,
        peak_ratio=peak_drive / peak_reference,
        bandwidth_hz=float(bandwidth_hz),
        energy_above_band=energy_fraction_above(u, dt, bandwidth_hz),
        max_step=float(steps[k]),
        max_step_time=float((k + 1) * dt),
        floor_ratio=None if table is None else inverse_peak_ratio(r, dt, table.numerator, table.denominator,
                                                                  bandwidth_hz),
    )


def trace_drive_quality(trace, bandwidth_hz: float, table=None) -> DriveQuality:
    """:func:`drive_quality` of a :class:`rtdsst.loop.trace.LoopTrace`: command ``drive`` vs reference ``u_eq``."""
    return drive_quality(trace.column("command", "drive"), trace.column("reference", "u_eq"), trace.dt, bandwidth_hz,
                         table)
