"""Artificial ground motions compatible with the GB 50011 design spectrum.

Method
------
1. A stationary Gaussian process whose power spectral density follows from the target
   pseudo-acceleration spectrum by the Vanmarcke / Kaul relation
   ``G(w) = 2 z / (pi w) * Sa(w)^2 / r(w)^2`` (r: peak factor of an oscillator response
   over the strong-motion duration; high-passed at 1/6 Hz, below the code's range),
   made by shaping seeded white noise (numpy Generator) in the frequency domain.
2. Times an envelope: quadratic rise to ``rise * duration``, constant to
   ``strong_end * duration``, exponential decay to 5 % at the end.
3. Iterative frequency-domain matching: the Fourier amplitudes of the record are
   multiplied by the ratio target / computed 5 %-damped spectrum (interpolated in log
   period) over the whole code range (0.04-6 s). After every change the displacement
   drift is removed (t^2..t^5 least-squares fit, constrained so the record ends at
   rest), the first and last second are faded, and the PGA is held at the preset:
   peaks above it are clipped, a weaker record is scaled up.
4. When that stalls (it does at several per cent: a 20 s record's long-period
   response hangs on a few Fourier bins), time-domain refinement with reverse
   impulse-response wavelets (Lilhanand & Tseng 1988) moves each oscillator's peak.
5. The iterate closest to the target over the check range (default 0.1-3 s, checked
   on a dense grid) is kept; up to ``ATTEMPTS`` draws from the same Generator are
   tried until one is within 90 % of the tolerance.

PGA and spectrum are consistent by construction of the code: the code spectrum starts
at 0.45 alpha_max g at T = 0, which is the Table 5.1.2-2 PGA to 1 % (8-frequent:
0.45 x 0.16 g = 0.706 m/s^2 against 0.70), so the record is matched to alpha_max g on
the plateau and has exactly the preset PGA; no rescaling after matching is needed.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, fields

import numpy as np

from rtdsst.errors import ConfigError
from rtdsst.motion.gb50011 import SPECTRUM_MAX_PERIOD, DesignSpectrum
from rtdsst.motion.processing import integrate
from rtdsst.motion.record import GroundMotion
from rtdsst.motion.spectrum import peak_responses, sdof_history
from rtdsst.motion.units import parse_acceleration

#: Shortest period whose spectral value is corrected [s]; below it the record is free.
CORRECTION_MIN_PERIOD = 0.04
#: Zero padding of the FFT as a multiple of the record length: the correction filter's
#: long impulse response (fine gain changes near 3 s) must not wrap round.
PAD_FACTOR = 1.25
#: Exponent of the correction ratio (1 = full correction each iteration).
RELAXATION = 1.0
#: Periods of the correction grid (log-spaced over 0.04-6 s).
N_PERIODS = 150
#: Periods of the check grid (log-spaced over the check range, both ends included):
#: dense, because the spectrum of a 20 s record can change by several per cent
#: between periods 1 % apart.
N_CHECK = 400
#: Records drawn (from the same seeded Generator) until one is within the tolerance.
ATTEMPTS = 4
#: An attempt is accepted when its worst deviation is below this part of the tolerance
#: (a margin for periods between the check grid's).
ACCEPT_FRACTION = 0.9
#: Length of the fade-in and fade-out at the ends of the record [s].
END_TAPER = 1.0
#: Frequency-domain iterations without a new best before moving on.
STALL_ITERATIONS = 8


@dataclass(frozen=True)
class SynthSpec:
    """Everything that defines one artificial motion (same spec + seed = same record).

    Attributes
    ----------
    site, group, intensity, level, damping : str, int, str, str, float
        The target :class:`~rtdsst.motion.gb50011.DesignSpectrum`.
    seed : int
        Seed of the numpy Generator.
    duration : float
        Record length [s].
    dt : float
        Time step [s].
    tolerance : float
        Allowed relative deviation of the spectrum from the target over
        ``period_range`` (0.10 = +-10 %).
    period_range : (float, float)
        Periods [s] over which the match is checked.
    max_iterations : int
        Upper bound of matching iterations.
    rise, strong_end : float
        Envelope corners as fractions of the duration.
    pga : float or None
        PGA to hold [m/s^2]; None means the Table 5.1.2-2 preset of intensity and level.
    """

    site: str = "III"
    group: int = 1
    intensity: str = "8"
    level: str = "frequent"
    damping: float = 0.05
    seed: int = 0
    duration: float = 20.0
    dt: float = 0.01
    tolerance: float = 0.10
    period_range: tuple[float, float] = (0.1, 3.0)
    max_iterations: int = 40
    rise: float = 0.1
    strong_end: float = 0.5
    pga: float | None = None

    def __post_init__(self) -> None:
        spectrum = DesignSpectrum(self.site, self.group, self.intensity, self.level, self.damping)
        object.__setattr__(self, "site", spectrum.site)
        object.__setattr__(self, "group", spectrum.group)
        object.__setattr__(self, "intensity", spectrum.intensity)
        object.__setattr__(self, "level", spectrum.level)
        object.__setattr__(self, "damping", spectrum.damping)
        lo, hi = (float(v) for v in self.period_range)
        object.__setattr__(self, "period_range", (lo, hi))
        checks = [
            (isinstance(self.seed, int) and self.seed >= 0, f"seed {self.seed!r}: expected a whole number >= 0"),
            (math.isfinite(self.duration) and 2.0 <= self.duration <= 600.0,
             f"duration {self.duration!r}: expected 2-600 s"),
            (math.isfinite(self.dt) and 0.0005 <= self.dt <= 0.02, f"dt {self.dt!r}: expected 0.0005-0.02 s"),
            (0.0 < self.tolerance < 1.0, f"tolerance {self.tolerance!r}: expected a fraction in (0, 1), e.g. 0.1"),
            (
                CORRECTION_MIN_PERIOD <= lo < hi <= SPECTRUM_MAX_PERIOD,
                f"period range {self.period_range!r}: "
                f"expected {CORRECTION_MIN_PERIOD} <= low < high <= {SPECTRUM_MAX_PERIOD} s",
            ),
            (isinstance(self.max_iterations, int) and 1 <= self.max_iterations <= 500,
             "max_iterations: expected 1-500"),
            (0.0 < self.rise < self.strong_end < 1.0,
             f"envelope rise {self.rise}, strong_end {self.strong_end}: expected 0 < rise < strong_end < 1"),
            (self.pga is None or (math.isfinite(self.pga) and self.pga > 0), f"pga {self.pga!r}: expected > 0 m/s^2"),
            (2.0 * self.dt < CORRECTION_MIN_PERIOD, "dt too large for the code spectrum range"),
        ]
        for ok, message in checks:
            if not ok:
                raise ConfigError(f"synth: {message}")

    @property
    def spectrum(self) -> DesignSpectrum:
        return DesignSpectrum(self.site, self.group, self.intensity, self.level, self.damping)

    @property
    def target_pga(self) -> float:
        return self.spectrum.pga if self.pga is None else float(self.pga)

    def text(self) -> str:
        """The ``synth:`` specification that reproduces this motion."""
        parts = [
            f"site={self.site}", f"group={self.group}", f"intensity={self.intensity}", f"level={self.level}",
            f"seed={self.seed}", f"duration={self.duration:g}", f"dt={self.dt:g}",
        ]
        if self.damping != 0.05:
            parts.append(f"damping={self.damping:g}")
        if self.pga is not None:
            parts.append(f"pga={self.pga:g}")
        return "synth:" + ",".join(parts)


@dataclass(frozen=True, eq=False)
class MatchReport:
    """How well a synthetic record matches its target spectrum over the check range.

    Attributes
    ----------
    periods : ndarray
        The periods of the check [s].
    ratio : ndarray
        Computed / target pseudo-acceleration at ``periods``.
    tolerance : float
        Allowed relative deviation (0.10 = +-10 %).
    iterations : int
        Matching iterations of the record kept.
    pga : float
        The record's peak acceleration [m/s^2].
    target_pga : float
        The peak acceleration asked for [m/s^2].
    history : tuple of (float, float)
        Per iteration of all attempts: the worst |ratio - 1| and the mean ratio.
    final_velocity, final_displacement : float
        Velocity [m/s] and displacement [m] at the record's end.
    peak_velocity, peak_displacement : float
        Largest |velocity| [m/s] and |displacement| [m] over the record.
    """

    periods: np.ndarray
    ratio: np.ndarray
    tolerance: float
    iterations: int
    pga: float
    target_pga: float
    history: tuple[tuple[float, float], ...] = field(default=())
    final_velocity: float = 0.0
    final_displacement: float = 0.0
    peak_velocity: float = 0.0
    peak_displacement: float = 0.0

    def __post_init__(self) -> None:
        for name in ("periods", "ratio"):
            array = np.array(getattr(self, name), dtype=float)
            array.setflags(write=False)
            object.__setattr__(self, name, array)

    @property
    def min_ratio(self) -> float:
        return float(self.ratio.min())

    @property
    def max_ratio(self) -> float:
        return float(self.ratio.max())

    @property
    def mean_ratio(self) -> float:
        return float(self.ratio.mean())

    @property
    def worst_ratio(self) -> float:
        """The ratio farthest from 1."""
        return float(self.ratio[np.argmax(np.abs(self.ratio - 1.0))])

    @property
    def within_tolerance(self) -> bool:
        return bool(np.all(np.abs(self.ratio - 1.0) <= self.tolerance))

    def summary(self) -> str:
        verdict = "within" if self.within_tolerance else "NOT within"
        return (
            f"spectrum match over {self.periods[0]:g}-{self.periods[-1]:g} s after {self.iterations} iteration(s): "
            f"mean ratio {self.mean_ratio:.3f}, worst {self.worst_ratio:.3f} (min {self.min_ratio:.3f}, "
            f"max {self.max_ratio:.3f}), {verdict} +-{self.tolerance:.0%}; PGA {self.pga:.4g} m/s^2 "
            f"(target {self.target_pga:.4g}); peak velocity {self.peak_velocity:.4g} m/s, peak displacement "
            f"{self.peak_displacement:.4g} m; at the end {self.final_velocity:.2g} m/s, {self.final_displacement:.2g} m"
        )

    def as_dict(self) -> dict:
        return {
            "period_range_s": [float(self.periods[0]), float(self.periods[-1])],
            "mean_ratio": self.mean_ratio,
            "worst_ratio": self.worst_ratio,
            "min_ratio": self.min_ratio,
            "max_ratio": self.max_ratio,
            "tolerance": self.tolerance,
            "within_tolerance": self.within_tolerance,
            "iterations": self.iterations,
            "pga": self.pga,
            "target_pga": self.target_pga,
            "final_velocity_m_s": self.final_velocity,
            "final_displacement_m": self.final_displacement,
            "peak_velocity_m_s": self.peak_velocity,
            "peak_displacement_m": self.peak_displacement,
        }


def envelope(time: np.ndarray, duration: float, rise: float = 0.1, strong_end: float = 0.5) -> np.ndarray:
    """Amplitude envelope: (t/t1)^2, 1, then exp decay reaching 0.05 at ``duration``."""
    t1, t2 = rise * duration, strong_end * duration
    decay = math.log(20.0) / (duration - t2)
    return np.where(time < t1, (time / t1) ** 2, np.where(time <= t2, 1.0, np.exp(-decay * (time - t2))))


def target_psd(freq: np.ndarray, spectrum: DesignSpectrum, strong_duration: float) -> np.ndarray:
    """One-sided PSD [(m/s^2)^2 s] from the target spectrum (Vanmarcke/Kaul relation)."""
    psd = np.zeros_like(freq)
    ok = freq > 0
    w = 2 * np.pi * freq[ok]
    sa = spectrum.pseudo_acceleration(np.clip(1.0 / freq[ok], CORRECTION_MIN_PERIOD, SPECTRUM_MAX_PERIOD))
    cycles = np.maximum(w * strong_duration / (2 * np.pi), 1.5)
    r2 = 2.0 * np.log(2.0 * cycles)  # squared peak factor
    psd[ok] = 2.0 * spectrum.damping / (np.pi * w) * sa**2 / r2
    # The relation grows as 1/w below the code's range (T > 6 s), where the code asks
    # for nothing: a 4th-order high-pass at 1/6 Hz keeps the record free of drift.
    x = (freq[ok] * SPECTRUM_MAX_PERIOD) ** 4
    psd[ok] *= x / (1.0 + x)
    return psd


def parse_synth_spec(text: str) -> SynthSpec:
    """Read ``synth:site=III,group=1,intensity=8,level=frequent,seed=1,duration=20``.

    Parameters
    ----------
    text : str
        ``synth:`` then ``key=value`` items joined by commas. Keys: the fields of
        :class:`SynthSpec` (``period_range`` as ``0.1-3``); ``pga`` accepts unit suffixes (``0.3g``).

    Returns
    -------
    SynthSpec
        The validated spec.
    """
    body = text.split(":", 1)[1] if ":" in text else ""
    known = {f.name: f for f in fields(SynthSpec)}
    values: dict = {}
    for item in filter(None, (p.strip() for p in body.split(","))):
        if "=" not in item:
            raise ConfigError(f"motion spec {text!r}: item {item!r} is not key=value; keys: {', '.join(known)}")
        key, value = (s.strip() for s in item.split("=", 1))
        key = key.replace("-", "_")
        if key not in known:
            raise ConfigError(f"motion spec {text!r}: unknown key {key!r}; expected one of {', '.join(known)}")
        try:
            if key in ("seed", "max_iterations", "group"):
                values[key] = int(value)
            elif key in ("duration", "dt", "tolerance", "damping", "rise", "strong_end"):
                values[key] = float(value)
            elif key == "period_range":
                lo, hi = value.split("-")
                values[key] = (float(lo), float(hi))
            elif key == "pga":
                values[key] = parse_acceleration(value, what=f"motion spec {text!r}: pga")
            else:
                values[key] = value
        except ValueError as exc:
            if isinstance(exc, ConfigError):
                raise
            raise ConfigError(f"motion spec {text!r}: {key}={value!r} is not a valid value") from None
    try:
        return SynthSpec(**values)
    except ConfigError as exc:
        raise ConfigError(f"motion spec {text!r}: {exc}") from None


ProgressCallback = Callable[[int, float, float], None]


def synthesize(spec: SynthSpec, progress: ProgressCallback | None = None) -> tuple[GroundMotion, MatchReport]:
    """Generate the spectrum-compatible record of ``spec``.

    Up to :data:`ATTEMPTS` records are drawn from the seeded Generator in turn; the
    first one within 90 % of the tolerance (else the best) is returned, so the result depends
    on the seed only.

    Parameters
    ----------
    spec : SynthSpec
        What to synthesise.
    progress : callable, optional
        Called after each iteration with (iteration, worst |ratio - 1|, mean ratio).

    Returns
    -------
    (GroundMotion, MatchReport)
        The record (acceleration [m/s^2]) and its match over ``spec.period_range``
        (checked on :data:`N_CHECK` log-spaced periods including both ends).
    """
    target = spec.spectrum
    pga = spec.target_pga
    lo, hi = spec.period_range
    # One grid for correcting (the code's whole range) and checking (dense, in range).
    periods = np.union1d(
        np.geomspace(CORRECTION_MIN_PERIOD, SPECTRUM_MAX_PERIOD, N_PERIODS), np.geomspace(lo, hi, N_CHECK)
    )
    check = (periods >= lo * (1 - 1e-12)) & (periods <= hi * (1 + 1e-12))
    grid = _Grid(periods, check, target.pseudo_acceleration(periods))
    rng = np.random.default_rng(spec.seed)
    history: list[tuple[float, float]] = []
    best = None
    for attempt in range(1, ATTEMPTS + 1):
        found = _match(spec, grid, rng, pga, history, progress)
        if best is None or found[0] < best[0]:
            best = found + (attempt,)
        if best[0] <= ACCEPT_FRACTION * spec.tolerance:
            break
    worst, iteration, acc, ratio, attempt = best
    # The matching holds the PGA by clipping peaks, which leaves the record drifting:
    # bring it to rest at its end, then scale (not clip) back to the PGA.
    acc = settle(acc, spec.dt)
    acc = acc * (pga / float(np.max(np.abs(acc))))
    ratio = grid.ratio(acc, spec.dt, spec.damping)[check]
    vel, disp = integrate(acc, spec.dt)
    report = MatchReport(periods[check], ratio, spec.tolerance, iteration, float(np.max(np.abs(acc))), pga,
                         tuple(history),
                         final_velocity=float(vel[-1]), final_displacement=float(disp[-1]),
                         peak_velocity=float(np.max(np.abs(vel))), peak_displacement=float(np.max(np.abs(disp))))
    motion = GroundMotion(
        dt=spec.dt,
        acceleration=acc,
        name=f"synth-{target.site}-{target.group}-{target.intensity}-{target.level}-s{spec.seed}",
        source=spec.text(),
        metadata={
            "generator": "rtdsst.motion.synth",
            "target": target.label(),
            "spec": spec.text(),
            "attempt": attempt,
            "method": "Gaussian process (Vanmarcke PSD) x envelope; iterative Fourier-amplitude matching "
            "over 0.04-6 s, then reverse impulse-response wavelets; displacement detrend t^2..t^5 ending at "
            "rest; ends faded over 1 s; "
            "PGA held at the target (peaks clipped); finally brought to rest (t^3..t^7 displacement fit, "
            "zero acceleration at both ends) and scaled to the PGA",
            "match": report.as_dict(),
            "history": ({"step": "synth", "spec": spec.text()},),
        },
    )
    return motion, report


@dataclass(frozen=True)
class _Grid:
    """Periods [s], the mask of the checked ones, and the target Sa [m/s^2]."""

    periods: np.ndarray
    check: np.ndarray
    sa_target: np.ndarray

    def ratio(self, acc: np.ndarray, dt: float, damping: float) -> np.ndarray:
        sd, _ = peak_responses(acc, dt, self.periods, damping, absolute=False)
        return (2 * np.pi / self.periods) ** 2 * sd / self.sa_target


def _match(spec, grid, rng, pga, history, progress):
    """One attempt: new noise, frequency-domain matching, time-domain refinement.

    Returns (worst |ratio - 1| over the check range, iteration, record, ratios there).
    """
    n = int(round(spec.duration / spec.dt)) + 1
    npad = _fft_length(int(PAD_FACTOR * n))  # padding keeps the corrections from wrapping round
    time = np.arange(n) * spec.dt
    env = envelope(time, spec.duration, spec.rise, spec.strong_end)
    freq = np.fft.rfftfreq(npad, spec.dt)
    noise = np.fft.rfft(rng.standard_normal(npad)) / math.sqrt(npad)
    strong = (spec.strong_end - spec.rise) * spec.duration
    stationary = np.fft.irfft(noise * np.sqrt(target_psd(freq, spec.spectrum, strong) * freq[1] * npad), npad)[:n]
    acc = _finish(env * stationary, spec.dt, pga)

    periods, check = grid.periods, grid.check
    with np.errstate(divide="ignore"):
        log_period = np.log(np.clip(1.0 / np.where(freq > 0, freq, 1e-12), periods[0], periods[-1]))
    corrected = freq >= 1.0 / periods[-1]
    best = None
    for iteration in range(1, spec.max_iterations + 1):
        ratio = grid.ratio(acc, spec.dt, spec.damping)
        worst = float(np.max(np.abs(ratio[check] - 1.0)))
        history.append((worst, float(ratio[check].mean())))
        if progress is not None:
            progress(len(history), worst, float(ratio[check].mean()))
        if best is None or worst < best[0]:
            best = (worst, len(history), acc, ratio[check])
        if worst <= 0.5 * spec.tolerance or iteration == spec.max_iterations:
            break
        if len(history) - best[1] >= STALL_ITERATIONS:
            break  # no progress for a while: hand over to the time-domain stage
        gain = np.interp(log_period, np.log(periods), ratio**-RELAXATION)
        gain[~corrected] = 1.0
        gain[0] = 0.0  # no net velocity change over the record
        acc = np.fft.irfft(np.fft.rfft(acc, npad) * gain, npad)[:n]
        acc = _finish(acc, spec.dt, pga)
    if best[0] > 0.5 * spec.tolerance:
        # Frequency-domain matching stalls at several per cent; finish in the time domain.
        best = _refine(best, spec, grid, pga, history, progress)
    return best


#: Time-domain refinement: iterations, and the grid thinning (every k-th period).
REFINE_ITERATIONS = 12
REFINE_STRIDE = 2
REFINE_DAMPING = 1e-3
REFINE_GAIN = 0.7
#: Length of each refinement wavelet, in periods of its oscillator.
WAVELET_CYCLES = 4.0


def _refine(best, spec, grid, pga, history, progress):
    """Time-domain matching by reverse impulse-response wavelets (Lilhanand & Tseng 1988).

    For each oscillator the peak of its response (time t_j, sign s_j) is moved to the
    target by adding a wavelet -h_j(t_j - tau) (the oscillator's impulse response,
    time-reversed, tapered over ``WAVELET_CYCLES`` periods before t_j): the wavelet
    amplitudes solve the linear system of the peak changes, C b = s (Sd_target - |u|),
    where C_ij is oscillator i's response at t_i to wavelet j. Repeated because the
    peaks move; the PGA is held and the drift removed after each step.
    """
    lo, hi = spec.period_range
    periods = grid.periods
    band = (periods >= 0.8 * lo) & (periods <= min(1.25 * hi, SPECTRUM_MAX_PERIOD))
    chosen = np.flatnonzero(band)[::REFINE_STRIDE]
    t_sel = periods[chosen]
    sd_target = grid.sa_target[chosen] / (2 * np.pi / t_sel) ** 2
    acc = best[2]
    for _ in range(min(REFINE_ITERATIONS, spec.max_iterations)):
        u, _ = sdof_history(acc, spec.dt, t_sel, spec.damping)
        peak_index = np.argmax(np.abs(u), axis=0)
        peak = u[peak_index, np.arange(t_sel.size)]
        wavelets = _wavelets(t_sel, peak_index, spec.dt, spec.damping, acc.size)
        c = _responses_at(wavelets, t_sel, peak_index, spec.dt, spec.damping)
        # Relative peak changes (rows scaled by the target), solved by damped least
        # squares: neighbouring oscillators are nearly collinear.
        cw = c / sd_target[:, None]
        delta = np.sign(peak) * (sd_target - np.abs(peak)) / sd_target
        ctc = cw.T @ cw
        amp = np.linalg.solve(ctc + REFINE_DAMPING * np.trace(ctc) / ctc.shape[0] * np.eye(ctc.shape[0]), cw.T @ delta)
        # A partial step: the peaks move, so the linear prediction overshoots.
        acc = _finish(acc + REFINE_GAIN * (wavelets @ amp), spec.dt, pga)
        ratio = grid.ratio(acc, spec.dt, spec.damping)
        worst = float(np.max(np.abs(ratio[grid.check] - 1.0)))
        history.append((worst, float(ratio[grid.check].mean())))
        if progress is not None:
            progress(len(history), worst, float(ratio[grid.check].mean()))
        if worst < best[0]:
            best = (worst, len(history), acc, ratio[grid.check])
        if worst <= 0.25 * spec.tolerance:
            break
    return best


def _wavelets(periods, peak_index, dt, damping, n):
    """Tapered reverse impulse responses, one column per oscillator, shape (n, m)."""
    w = 2 * np.pi / periods
    wd = w * np.sqrt(1 - damping**2)
    out = np.zeros((n, periods.size))
    for j, (k, tj) in enumerate(zip(peak_index, periods)):
        start = max(0, k - int(round(WAVELET_CYCLES * tj / dt)))
        lag = (k - np.arange(start, k + 1)) * dt
        x = np.linspace(0.0, 1.0, lag.size) if lag.size > 1 else np.ones(1)
        taper = np.sin(0.5 * np.pi * x) ** 2
        out[start:k + 1, j] = -np.exp(-damping * w[j] * lag) * np.sin(wd[j] * lag) / wd[j] * taper
    return out


def _responses_at(wavelets, periods, peak_index, dt, damping):
    """C[i, j]: displacement of oscillator i at its peak sample due to wavelet j.

    By the Duhamel integral u_i(t_i) = -sum_m h_i(t_i - t_m) a_m dt (rectangle rule:
    only the step direction needs it, each step is measured exactly afterwards).
    """
    w = 2 * np.pi / periods
    wd = w * np.sqrt(1 - damping**2)
    lag = (peak_index[None, :] - np.arange(wavelets.shape[0])[:, None]) * dt
    causal = lag >= 0
    lag = np.where(causal, lag, 0.0)
    kernel = np.where(causal, -np.exp(-damping * w * lag) * np.sin(wd * lag) / wd * dt, 0.0)
    return kernel.T @ wavelets


def _finish(acc: np.ndarray, dt: float, pga: float) -> np.ndarray:
    """After each change: remove the drift, taper the ends to zero, hold the PGA.

    The corrections are zero-phase filters and spread energy to the start of the
    record; a table must start from rest, so the first and last :data:`END_TAPER`
    seconds are faded in and out (half cosine).
    """
    acc = _detrend(acc, dt)
    k = min(int(round(END_TAPER / dt)), acc.size // 4)
    if k > 1:
        ramp = 0.5 - 0.5 * np.cos(np.pi * np.arange(k) / k)
        acc = acc.copy()
        acc[:k] *= ramp
        acc[-k:] *= ramp[::-1]
        acc[-1] = 0.0
    return _hold_pga(acc, pga)


def _detrend(acc: np.ndarray, dt: float) -> np.ndarray:
    """Remove the displacement drift and end at rest.

    The displacement is fitted with p(t) = c2 t^2 + ... + c5 t^5 (zero displacement and
    velocity at the start) by least squares, constrained to the record's displacement
    and velocity at the end; subtracting p'' leaves a record that starts and ends at
    rest with no polynomial drift.
    """
    vel, disp = integrate(acc, dt)
    x = np.linspace(0.0, 1.0, acc.size)
    duration = (acc.size - 1) * dt
    powers = np.arange(2, 6)
    basis = x[:, None] ** powers
    # End conditions in scaled time: p(1) = d_end, p'(1) = v_end * duration.
    ends = np.stack([np.ones(powers.size), powers.astype(float)])
    rhs = np.array([disp[-1], vel[-1] * duration])
    kkt = np.block([[basis.T @ basis, ends.T], [ends, np.zeros((2, 2))]])
    coef = np.linalg.solve(kkt, np.concatenate([basis.T @ disp, rhs]))[: powers.size]
    second = (x[:, None] ** (powers - 2)) @ (coef * powers * (powers - 1))
    return acc - second / duration**2


#: Powers of the final displacement correction: from t^3 (no acceleration at the start) to t^7.
SETTLE_POWERS = np.arange(3, 8)


def settle(acc: np.ndarray, dt: float) -> np.ndarray:
    """The record brought to rest at its end, its drift removed, with zero acceleration kept at both ends.

    The displacement d(t) of ``acc`` (from rest) is fitted by least squares with
    p(x) = c3 x^3 + ... + c7 x^7 (x = t / duration), constrained to p(1) = d(end),
    p'(1) = v(end) duration and p''(1) = 0; subtracting p'' / duration^2 from the
    acceleration leaves a record whose velocity and displacement end at zero (to
    round-off of the exact piecewise-linear integration) and whose first and last
    acceleration samples are unchanged (p''(0) = p''(1) = 0).
    """
    vel, disp = integrate(acc, dt)
    x = np.linspace(0.0, 1.0, acc.size)
    duration = (acc.size - 1) * dt
    k = SETTLE_POWERS.astype(float)
    basis = x[:, None] ** k
    ends = np.stack([np.ones(k.size), k, k * (k - 1.0)])
    rhs = np.array([disp[-1], vel[-1] * duration, 0.0])
    kkt = np.block([[basis.T @ basis, ends.T], [ends, np.zeros((3, 3))]])
    coef = np.linalg.solve(kkt, np.concatenate([basis.T @ disp, rhs]))[: k.size]
    second = (x[:, None] ** (k - 2.0)) @ (coef * k * (k - 1.0))
    settled = acc - second / duration**2
    # The correction's piecewise-linear sampling leaves O(dt^2) of it: one exact step removes the rest.
    vel, disp = integrate(settled, dt)
    return _cancel_ends(settled, dt, vel[-1], disp[-1])


def _cancel_ends(acc: np.ndarray, dt: float, v_end: float, d_end: float) -> np.ndarray:
    """Subtract a0 * phi0 + a1 * phi1 (two smooth bumps) so that the final velocity and displacement are zero."""
    n = acc.size
    x = np.linspace(0.0, 1.0, n)
    bumps = np.stack([np.sin(np.pi * x) ** 2, np.sin(2.0 * np.pi * x) * np.sin(np.pi * x) ** 2])
    effect = np.array([[integrate(b, dt)[0][-1], integrate(b, dt)[1][-1]] for b in bumps]).T
    a = np.linalg.solve(effect, np.array([v_end, d_end]))
    return acc - a @ bumps


def _hold_pga(acc: np.ndarray, pga: float) -> np.ndarray:
    """Make max |a| = pga: scale up a weaker record, clip the peaks of a stronger one."""
    peak = float(np.max(np.abs(acc)))
    if peak < pga:
        acc = acc * (pga / peak)
    return np.clip(acc, -pga, pga)


def _fft_length(n: int) -> int:
    """Smallest 2^a 3^b 5^c >= n (fast FFT sizes)."""
    best = 1 << (n - 1).bit_length()
    p5 = 1
    while p5 < best:
        p35 = p5
        while p35 < best:
            p = p35
            while p < n:
                p *= 2
            best = min(best, p)
            p35 *= 3
        p5 *= 5
    return best
