"""Processing of ground motions: baseline correction, band-pass, PGA scaling, resampling.

Each function returns a new :class:`GroundMotion` whose metadata ``history`` gains
one entry naming the step and its parameters, so a test record states how its input
was made.
"""

from __future__ import annotations

import math

import numpy as np

from rtdsst.errors import ConfigError
from rtdsst.motion.record import GroundMotion

RESAMPLE_METHODS = ("linear", "cubic", "bandlimited")


def integrate(acceleration: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Velocity and displacement [m/s, m] from rest, exact for piecewise-linear a.

    Parameters
    ----------
    acceleration : array_like
        Acceleration samples [m/s^2].
    dt : float
        Sample time [s].

    Returns
    -------
    ndarray
        Velocity at each sample [m/s], 0 at the first.
    ndarray
        Displacement at each sample [m], 0 at the first.
    """
    a = np.asarray(acceleration, dtype=float)
    vel = np.concatenate(([0.0], np.cumsum(0.5 * (a[1:] + a[:-1]) * dt)))
    # d[i+1] = d[i] + v[i] dt + (2 a[i] + a[i+1]) dt^2 / 6
    inc = vel[:-1] * dt + (2.0 * a[:-1] + a[1:]) * dt * dt / 6.0
    disp = np.concatenate(([0.0], np.cumsum(inc)))
    return vel, disp


#: Highest polynomial degree of a baseline fit: beyond it the least-squares fit is ill-conditioned
#: and removes signal, not drift.
MAX_BASELINE_ORDER = 10


def baseline_correct(motion: GroundMotion, order: int = 1, displacement_order: int | None = None) -> GroundMotion:
    """Remove a polynomial baseline.

    Parameters
    ----------
    motion : GroundMotion
        The record to correct.
    order : int
        Degree of the least-squares polynomial subtracted from the acceleration
        (0 = mean, 1 = linear trend, ... up to MAX_BASELINE_ORDER); -1 skips this part.
    displacement_order : int, optional
        If given (>= 2), the displacement integrated from the corrected acceleration is
        fitted by least squares with c2 t^2 + ... + cn t^n (no constant or linear term,
        which the record's start from rest excludes) and the polynomial's second
        derivative is subtracted from the acceleration, which removes that drift from
        the displacement exactly.

    Returns
    -------
    GroundMotion
        The corrected record, the step added to its history.
    """
    if not -1 <= order <= MAX_BASELINE_ORDER:
        raise ConfigError(
            f"baseline order {order}: expected -1 (no acceleration detrend) to {MAX_BASELINE_ORDER}"
        )
    if displacement_order is not None and not 2 <= displacement_order <= MAX_BASELINE_ORDER:
        raise ConfigError(
            f"baseline displacement_order {displacement_order}: expected 2 to {MAX_BASELINE_ORDER} (or none)"
        )
    t = motion.time
    # Scaled abscissa keeps the polynomial fits well conditioned.
    x = t / max(t[-1], motion.dt)
    acc = np.array(motion.acceleration)
    if order >= 0:
        acc = acc - np.polynomial.polynomial.polyval(x, np.polynomial.polynomial.polyfit(x, acc, order))
    if displacement_order is not None:
        _, disp = integrate(acc, motion.dt)
        # Only t^2 ... t^n: the correction then starts from rest (zero displacement and
        # velocity at t = 0), so subtracting its second derivative from the acceleration
        # subtracts exactly the fitted polynomial from the displacement.
        basis = np.stack([x**k for k in range(2, displacement_order + 1)], axis=1)
        coef, *_ = np.linalg.lstsq(basis, disp, rcond=None)
        second = sum(c * k * (k - 1) * x ** (k - 2) for c, k in zip(coef, range(2, displacement_order + 1)))
        acc = acc - second / max(t[-1], motion.dt) ** 2
    step = {"step": "baseline", "acceleration_order": order, "displacement_order": displacement_order}
    return motion.with_step(acc, step)


def bandpass(motion: GroundMotion, low: float | None = 0.1, high: float | None = 25.0, order: int = 4) -> GroundMotion:
    """Zero-phase Butterworth filter (forward-backward, ``scipy.signal.sosfiltfilt``).

    Parameters
    ----------
    motion : GroundMotion
        The record to filter.
    low, high : float or None
        Corner frequencies [Hz]; None drops that side (high-pass or low-pass only).
        ``high`` must be below the Nyquist frequency 1 / (2 dt).
    order : int
        Butterworth order of one pass (the forward-backward pass doubles the roll-off
        and squares the gain: -6 dB at the corners).

    Returns
    -------
    GroundMotion
        The filtered record, the step added to its history.
    """
    nyquist = 0.5 / motion.dt
    if low is None and high is None:
        raise ConfigError("band-pass: give at least one corner frequency (low or high)")
    if low is not None and not 0.0 < low < nyquist:
        raise ConfigError(f"band-pass low corner {low} Hz: expected 0 < low < Nyquist {nyquist:g} Hz")
    if high is not None and not 0.0 < high < nyquist:
        raise ConfigError(f"band-pass high corner {high} Hz: expected 0 < high < Nyquist {nyquist:g} Hz")
    if low is not None and high is not None and not low < high:
        raise ConfigError(f"band-pass corners {low} Hz, {high} Hz: expected low < high")
    if not (isinstance(order, int) and 1 <= order <= 10):
        raise ConfigError(f"band-pass order {order!r}: expected a whole number 1-10")
    from scipy import signal  # here, not at the top: the real-time nodes import this module, not the filter

    if low is not None and high is not None:
        sos = signal.butter(order, [low, high], btype="bandpass", fs=1.0 / motion.dt, output="sos")
    elif low is not None:
        sos = signal.butter(order, low, btype="highpass", fs=1.0 / motion.dt, output="sos")
    else:
        sos = signal.butter(order, high, btype="lowpass", fs=1.0 / motion.dt, output="sos")
    try:
        acc = signal.sosfiltfilt(sos, motion.acceleration)
    except ValueError as exc:  # record shorter than the filter's padding
        raise ConfigError(f"band-pass of {motion.name!r} ({motion.npts} samples): {exc}") from None
    step = {"step": "bandpass", "low_hz": low, "high_hz": high, "order": order, "zero_phase": True}
    return motion.with_step(acc, step)


def scale_to_pga(motion: GroundMotion, pga: float, *, reason: str = "") -> GroundMotion:
    """Scale the record so its peak |a| equals ``pga``.

    Parameters
    ----------
    motion : GroundMotion
        The record to scale (not all zeros).
    pga : float
        The target peak acceleration [m/s^2], > 0.
    reason : str
        The preset the target came from (e.g. ``8-frequent``), recorded in the step's history.

    Returns
    -------
    GroundMotion
        The scaled record, the step added to its history.
    """
    if not (math.isfinite(pga) and pga > 0):
        raise ConfigError(f"target PGA {pga!r}: expected a finite acceleration > 0 m/s^2")
    if motion.pga == 0.0:
        where = motion.source or motion.name
        raise ConfigError(
            f"motion {where!r} is all zeros and cannot be scaled to a PGA: expected a record with a non-zero peak"
        )
    factor = pga / motion.pga
    step = {"step": "scale", "target_pga": pga, "factor": factor}
    if reason:
        step["preset"] = reason
    return motion.with_step(motion.acceleration * factor, step)


#: Band-limited resampling: stop-band attenuation of the Kaiser-windowed sinc [dB] and its
#: transition width as a fraction of the cut-off (the kernel is as long as that needs).
BANDLIMITED_ATTENUATION_DB = 80.0
BANDLIMITED_TRANSITION = 0.1
#: Outputs evaluated per block (bounds the memory of the kernel matrix).
_BLOCK = 8192


def bandlimited_kernel(cutoff_hz: float, attenuation_db: float = BANDLIMITED_ATTENUATION_DB,
                       transition: float = BANDLIMITED_TRANSITION):
    """The continuous low-pass kernel of band-limited resampling: ``(k(tau), half_length)``.

    k(tau) = 2 fc sinc(2 fc tau) w(tau / H) for |tau| <= H, a Kaiser-windowed ideal
    low-pass of cut-off fc (-6 dB there), zero-phase. H follows from Kaiser's design
    rule for the stop-band ``attenuation_db`` and a transition of ``transition * fc``
    centred on fc: 2 H = (A - 7.95) / (2.285 * 2 pi * transition * fc).
    A record sampled every dt is filtered by sum_i a_i k(t - t_i) dt.
    """
    fc = float(cutoff_hz)
    a = float(attenuation_db)
    beta = 0.1102 * (a - 8.7) if a > 50.0 else (0.5842 * (a - 21.0) ** 0.4 + 0.07886 * (a - 21.0) if a > 21.0 else 0.0)
    half = 0.5 * (a - 7.95) / (2.285 * 2.0 * math.pi * transition * fc)
    norm = np.i0(beta)

    def kernel(tau: np.ndarray) -> np.ndarray:
        x = np.clip(tau / half, -1.0, 1.0)
        window = np.i0(beta * np.sqrt(1.0 - x * x)) / norm
        return np.where(np.abs(tau) <= half, 2.0 * fc * np.sinc(2.0 * fc * tau) * window, 0.0)

    return kernel, half


def _bandlimited(acc: np.ndarray, dt_in: float, t_new: np.ndarray, cutoff_hz: float) -> np.ndarray:
    """sum_i acc_i k(t - i dt_in) dt_in at the times ``t_new`` (the record at rest outside its samples).

    Output j sits at ``phase`` samples from its nearest input sample c_j; the weights
    depend on the phase only, so they are computed once per distinct phase (a whole
    ratio of the steps has as many phases as the ratio).
    """
    kernel, half = bandlimited_kernel(cutoff_hz)
    reach = int(math.ceil(half / dt_in)) + 1
    padded = np.concatenate((np.zeros(reach), acc, np.zeros(reach + 1)))
    offsets = np.arange(-reach, reach + 1)
    position = t_new / dt_in
    centre = np.floor(position + 0.5).astype(np.int64)
    phase = position - centre
    keys, which = np.unique(np.round(phase * 1e9).astype(np.int64), return_inverse=True)
    which = which.ravel()
    out = np.empty(t_new.size)
    if keys.size <= _BLOCK:  # a few phases (a whole ratio of the steps): one correlation of the record each
        weights = kernel((keys[:, None] * 1e-9 - offsets[None, :]) * dt_in) * dt_in
        for k in range(keys.size):
            sel = np.flatnonzero(which == k)
            # correlate(...)[m] = sum_o w[o] padded[m + o]: output j needs m = centre_j (the taps run -reach..reach)
            out[sel] = np.correlate(padded, weights[k], mode="valid")[centre[sel]]
        return out
    # an irrational-looking ratio: every output its own weights
    rows = lambda sel: kernel((phase[sel, None] - offsets[None, :]) * dt_in) * dt_in  # noqa: E731
    for lo in range(0, t_new.size, _BLOCK):
        sel = slice(lo, lo + _BLOCK)
        index = centre[sel, None] + offsets[None, :] + reach
        out[sel] = np.sum(rows(sel) * padded[index], axis=1)
    return out


def resample(motion: GroundMotion, dt: float, method: str = "linear", cutoff_hz: float | None = None) -> GroundMotion:
    """Resample to the time step ``dt`` [s] over the same duration.

    Parameters
    ----------
    motion : GroundMotion
        The record to resample.
    dt : float
        New time step [s]; the new samples are at 0, dt, 2 dt, ... up to the duration.
    method : {"linear", "cubic", "bandlimited"}
        ``linear`` joins the samples by straight lines (a kink at every sample: an
        inverse table model turns each into a drive spike); ``cubic`` is a not-a-knot
        cubic spline; ``bandlimited`` is the record's band-limited reconstruction: a
        zero-phase Kaiser-windowed sinc low-pass (:func:`bandlimited_kernel`) evaluated
        at the new times, for any ratio of the steps. Its cut-off is the lower of the
        two Nyquist frequencies (no images of the record's spectrum, no aliasing) and
        ``cutoff_hz``. The record is taken at rest before its first and after its last
        sample. What the real-time loop uses.
    cutoff_hz : float, optional
        ``bandlimited`` only: a lower band edge [Hz] (e.g. the compensator's bandwidth);
        the record is then low-passed even at its own time step.

    Returns
    -------
    GroundMotion
        The resampled record, the step added to its history (``motion`` itself when
        there is nothing to do: the same step, and no lower cut-off).
    """
    if not (math.isfinite(dt) and dt > 0):
        raise ConfigError(f"resample time step {dt!r}: expected a number > 0 s")
    if method not in RESAMPLE_METHODS:
        raise ConfigError(f"resample method {method!r} unknown; expected one of {', '.join(RESAMPLE_METHODS)}")
    if cutoff_hz is not None and method != "bandlimited":
        raise ConfigError(f"resample cut-off {cutoff_hz!r} Hz: only the 'bandlimited' method has one")
    if cutoff_hz is not None and not (math.isfinite(cutoff_hz) and cutoff_hz > 0):
        raise ConfigError(f"resample cut-off {cutoff_hz!r}: expected a frequency > 0 Hz")
    nyquist = 0.5 / max(dt, motion.dt)
    cutoff = nyquist if cutoff_hz is None else min(nyquist, float(cutoff_hz))
    same_step = math.isclose(dt, motion.dt, rel_tol=1e-12)
    if same_step and (method != "bandlimited" or cutoff >= nyquist):
        return motion
    npts = int(math.floor(motion.duration / dt + 1e-9)) + 1
    if npts < 2:
        raise ConfigError(f"resample to dt = {dt} s leaves fewer than 2 samples of {motion.name!r}")
    t_new = np.arange(npts) * dt
    step = {"step": "resample", "from_dt": motion.dt, "to_dt": dt, "method": method}
    if method == "linear":
        acc = np.interp(t_new, motion.time, motion.acceleration)
    elif method == "cubic":
        from scipy import interpolate

        acc = interpolate.CubicSpline(motion.time, motion.acceleration)(t_new)
    else:
        acc = _bandlimited(np.asarray(motion.acceleration), motion.dt, t_new, cutoff)
        step["cutoff_hz"] = cutoff
    return motion.with_step(acc, step, dt=dt)
