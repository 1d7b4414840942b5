"""Tracking study: every compensator against the nominal and perturbed emulated tables.

An in-process loop (the same one-sample structure as the real-time system): at sample k
the compensator turns the reference r[k] and the measurement of sample k - 1 into the
command; the emulated table advances one sample and returns its measurement at the end of
it. J1-J3 compare the table's true (noise-free) acceleration at the end of sample k with
r[k], so an ideal loop still shows the one-sample transport of the loop itself.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace

import numpy as np
import scipy.signal

from rtdsst.analysis.metrics import tracking_metrics
from rtdsst.compensation.base import available_methods, make_compensator
from rtdsst.config.schema import CompensatorSpec, EmulatorSpec, LimitsSpec, TableSpec
from rtdsst.table.emulated import EmulatedTable


def earthquake_like_reference(
    duration: float,
    dt: float,
    seed: int = 0,
    peak: float = 2.0,
    ground_frequency: float = 2.5,
    ground_damping: float = 0.6,
    band: tuple[float, float] = (0.3, 15.0),
) -> np.ndarray:
    """An earthquake-like random table acceleration [m/s^2] (the study's default reference).

    White noise through a Kanai-Tajimi ground filter (``ground_frequency`` [Hz],
    ``ground_damping``), band-limited by 4th-order Butterworth high- and low-pass filters
    at ``band`` [Hz] (the high-pass keeps the table displacement bounded), shaped by a
    build-up / strong-motion / decay envelope, baseline-corrected (zero velocity and
    displacement at both ends) and scaled to ``peak`` [m/s^2].
    """
    n = int(round(duration / dt))
    fs = 1.0 / dt
    rng = np.random.default_rng(seed)
    wg = 2.0 * np.pi * ground_frequency
    kt = scipy.signal.cont2discrete(
        ([2.0 * ground_damping * wg, wg**2], [1.0, 2.0 * ground_damping * wg, wg**2]), dt, method="bilinear"
    )
    signal = scipy.signal.lfilter(np.ravel(kt[0]), kt[1], rng.standard_normal(n))
    sos = scipy.signal.butter(4, band, btype="bandpass", fs=fs, output="sos")
    signal = scipy.signal.sosfilt(sos, signal)
    t = np.arange(n) * dt
    rise, hold = 0.15 * duration, 0.45 * duration
    envelope = np.where(t < rise, (t / rise) ** 2, np.where(t < hold, 1.0, np.exp(-3.0 * (t - hold) / (duration - hold))))
    signal *= envelope
    # baseline correction, as for a processed record: the table starts and ends at rest.
    # Integrate to displacement, remove a cubic trend, taper to zero, difference back.
    displacement = np.cumsum(np.cumsum(signal)) * dt * dt
    displacement -= np.polyval(np.polyfit(t, displacement, 3), t)
    displacement *= _smooth_taper(t, min(1.0, 0.25 * duration))
    signal = np.zeros(n)
    signal[1:-1] = (displacement[2:] - 2.0 * displacement[1:-1] + displacement[:-2]) / (dt * dt)
    return signal * (peak / np.max(np.abs(signal)))


def _smooth_taper(t: np.ndarray, length: float) -> np.ndarray:
    """1 inside, 0 at both ends, C2-smooth ramps (x^3 (10 - 15 x + 6 x^2)) of ``length`` [s].

    The second derivative is continuous, so the tapered displacement's acceleration has no
    step (a step would make an inverse-dynamics compensator spike).
    """
    duration = t[-1]
    x = np.clip(np.minimum(t, duration - t) / length, 0.0, 1.0)
    return x**3 * (10.0 - 15.0 * x + 6.0 * x * x)


def default_cases(delay: float = 0.005, noise_rms: float = 0.02) -> dict[str, EmulatorSpec]:
    """The nominal table and the perturbed ones of the study.

    +-20 % on G's denominator coefficients (all up, all down, alternating), a +5 ms pure
    delay, sensor noise, and all of these at once.
    """
    up, down = (0.2, 0.2, 0.2, 0.2), (-0.2, -0.2, -0.2, -0.2)
    alternating = (0.2, -0.2, 0.2, -0.2)
    return {
        "nominal": EmulatorSpec(),
        "den +20%": EmulatorSpec(denominator_errors=up),
        "den -20%": EmulatorSpec(denominator_errors=down),
        "den +-20%": EmulatorSpec(denominator_errors=alternating),
        "den -+20%": EmulatorSpec(denominator_errors=tuple(-e for e in alternating)),
        "delay +5ms": EmulatorSpec(delay=delay),
        "noise": EmulatorSpec(noise_rms=noise_rms, seed=1),
        "combined": EmulatorSpec(denominator_errors=alternating, delay=delay, noise_rms=noise_rms, seed=2),
    }


def run_loop(compensator, table: EmulatedTable, reference: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Run the one-sample loop; return (commands, true table accelerations)."""
    compensator.reset()
    table.reset()
    commands = np.empty(reference.size)
    achieved = np.empty(reference.size)
    measured = 0.0
    for k in range(reference.size):
        command = compensator.step(float(reference[k]), measured)
        measured = table.step(command)
        commands[k] = command
        achieved[k] = table.true_acceleration
    return commands, achieved


@dataclass(frozen=True)
class StudyRow:
    method: str
    case: str
    j1_ms: float
    j2_percent: float
    j3_percent: float
    peak_command: float
    limited_samples: int


@dataclass(frozen=True)
class StudyResult:
    """Rows per (method, case) and their summary per method."""

    rate: float
    rows: tuple[StudyRow, ...]
    cases: tuple[str, ...] = field(default=())

    def summary(self) -> dict[str, dict[str, float]]:
        """Per method: mean and worst (largest |J1|, largest J2, J3) over the cases."""
        out: dict[str, dict[str, float]] = {}
        for method in dict.fromkeys(r.method for r in self.rows):
            rows = [r for r in self.rows if r.method == method]
            j1 = np.array([r.j1_ms for r in rows])
            j2 = np.array([r.j2_percent for r in rows])
            j3 = np.array([r.j3_percent for r in rows])
            out[method] = {
                "j1_mean": float(np.mean(j1)),
                "j1_worst": float(j1[np.argmax(np.abs(j1))]),
                "j2_mean": float(np.mean(j2)),
                "j2_worst": float(np.max(j2)),
                "j3_mean": float(np.mean(j3)),
                "j3_worst": float(np.max(j3)),
            }
        return out

    def as_records(self) -> list[dict]:
        """The rows as plain dicts (for JSON output)."""
        return [asdict(r) for r in self.rows]

    def format_table(self) -> str:
        """The rows and the summary as plain text."""
        lines = [f"Tracking study at {self.rate:g} Hz (J1 delay [ms], J2 NRMS [%], J3 peak [%])", ""]
        lines.append(f"{'method':<11} {'case':<11} {'J1':>8} {'J2':>8} {'J3':>8} {'max|u|':>8} {'limited':>8}")
        for r in self.rows:
            lines.append(
                f"{r.method:<11} {r.case:<11} {r.j1_ms:8.2f} {r.j2_percent:8.2f} {r.j3_percent:8.2f} "
                f"{r.peak_command:8.2f} {r.limited_samples:8d}"
            )
        lines += ["", f"{'method':<11} {'J1 mean':>8} {'J1 worst':>9} {'J2 mean':>8} {'J2 worst':>9} "
                  f"{'J3 mean':>8} {'J3 worst':>9}"]
        for method, s in self.summary().items():
            lines.append(
                f"{method:<11} {s['j1_mean']:8.2f} {s['j1_worst']:9.2f} {s['j2_mean']:8.2f} {s['j2_worst']:9.2f} "
                f"{s['j3_mean']:8.2f} {s['j3_worst']:9.2f}"
            )
        return "\n".join(lines)


def run_study(
    rate: float = 1000.0,
    duration: float = 20.0,
    seed: int = 0,
    methods: tuple[str, ...] | None = None,
    cases: dict[str, EmulatorSpec] | None = None,
    table: TableSpec | None = None,
    limits: LimitsSpec | None = None,
    reference: np.ndarray | None = None,
    compensator: CompensatorSpec | None = None,
) -> StudyResult:
    """Run every method on every case and return J1-J3 per pair.

    Parameters
    ----------
    rate
        Loop rate [Hz].
    duration, seed
        Length [s] and seed of the default earthquake-like reference (unused if ``reference``).
    methods
        Method names (default: all registered).
    cases
        Emulated tables by name (default :func:`default_cases`).
    table, limits
        Nominal table (what the compensators know) and the table's limits.
    reference
        Reference table acceleration [m/s^2] sampled at ``rate``.
    compensator
        Base spec (feedback gain, params) applied to every method; its ``params`` are used
        only for the method it names.
    """
    dt = 1.0 / rate
    table = table or TableSpec()
    limits = limits or LimitsSpec()
    cases = cases if cases is not None else default_cases()
    methods = methods or available_methods()
    base = compensator or CompensatorSpec()
    if reference is None:
        reference = earthquake_like_reference(duration, dt, seed)
    reference = np.asarray(reference, dtype=float)
    rows = []
    for case, emulator in cases.items():
        plant = EmulatedTable(table, emulator, limits, dt, substeps=1)
        for method in methods:
            spec = replace(base, method=method, params=base.params if method == base.method else {})
            comp = make_compensator(spec, table, dt)
            commands, achieved = run_loop(comp, plant, reference)
            m = tracking_metrics(reference, achieved, dt)
            rows.append(
                StudyRow(
                    method, case, m.j1_ms, m.j2_percent, m.j3_percent,
                    float(np.max(np.abs(commands))), int(plant.governor.n_limited),
                )
            )
    return StudyResult(float(rate), tuple(rows), tuple(cases))


def main(argv: list[str] | None = None) -> int:
    """``python -m rtdsst.compensation.study [--rate HZ] [--duration S] [--seed N]``: print the table."""
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rate", type=float, default=1000.0, help="loop rate [Hz] (default 1000)")
    parser.add_argument("--duration", type=float, default=20.0, help="reference length [s] (default 20)")
    parser.add_argument("--seed", type=int, default=0, help="reference seed (default 0)")
    args = parser.parse_args(argv)
    print(run_study(rate=args.rate, duration=args.duration, seed=args.seed).format_table())
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
