"""Specimen frequencies before and after a test that yields the storeys (paper Fig. 11).

The paper swept the ES on the table and read the first two frequencies off the FFT of
the equipment-top acceleration: 2.35 and 4.97 Hz before the tests, 2.28 and 4.69 Hz
after the medium stage. Here the emulated ES (:class:`rtdsst.models.es.ESStepper` with
the hysteretic storeys) is swept on the emulated table, then driven by the table motion
of a medium-level test, then swept again *without a reset* (the springs keep their
plastic state), and the peaks are picked with :func:`natural_frequencies` (FFT of the
top acceleration, and the H1 transmissibility top / platen).

The table motion of the test is the ES base acceleration of the linear ``ess-eq``
solution (u_eq = ug + uh + h_bar uphi, the RTDSST's table reference with a perfect
table): the soil is not re-coupled to the yielding ES (a small effect on the table
motion; the split loop with a nonlinear specimen steps in Python at ~1 ms per sample and
is too slow for a study).

Physics: a bilinear spring with kinematic hardening unloads with its initial stiffness,
so a sweep whose drifts stay inside the elastic band after the test finds the initial
frequencies: no drop unless damage is modelled. A Bouc-Wen spring (n = 2, beta = gamma =
0.5) loads with the reduced tangent k0 (alpha + (1 - alpha)(1 - |z|^n)) in the direction
of its residual hysteretic variable z, so a drop can remain.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from rtdsst.identify.specimen import natural_frequencies
from rtdsst.identify.sweep import sine_sweep

#: The paper's measured frequencies [Hz] (Fig. 11): before the tests, after the medium stage.
PAPER_BEFORE = (2.35, 4.97)
PAPER_AFTER_MEDIUM = (2.28, 4.69)


@dataclass(frozen=True)
class SweepResult:
    """First two frequencies [Hz] from one sweep: FFT of the top, and H1 top / platen."""

    amplitude: float
    fft: tuple[float, ...]
    h1: tuple[float, ...]
    max_drift_ratio: float  # largest |drift| / yield drift during the sweep


def sweep_specimen(stepper, dt: float, amplitude: float = 0.05, f_band: tuple[float, float] = (0.5, 12.0),
                   duration: float = 40.0, rest: float = 5.0, table=None, band: tuple[float, float] = (1.0, 10.0),
                   yield_drifts=None) -> SweepResult:
    """Sweep the ES from its current state (no reset) and pick its first two frequencies.

    Parameters
    ----------
    stepper
        :class:`rtdsst.models.es.ESStepper` (its state is continued, so a sweep after a
        test sees the yielded springs).
    dt
        Sample time of the stepper [s].
    amplitude
        Table acceleration amplitude of the sweep [m/s^2].
    f_band, duration
        Linear sweep from f_band[0] to f_band[1] [Hz] over ``duration`` [s].
    rest
        Zero drive after the sweep [s], so the response decays inside the record.
    table
        Optional table with ``step(command) -> measured`` and ``true_acceleration``
        (e.g. the nominal :class:`rtdsst.table.EmulatedTable`); default: the platen
        follows the sweep exactly.
    band
        Frequency band of the peak search [Hz].
    yield_drifts
        Yield drift per spring [m] for the reported drift ratio (default: none, ratio 0).
    """
    sweep = sine_sweep(duration, dt, f_start=f_band[0], f_end=f_band[1], amplitude=amplitude,
                       corner_frequency=min(1.0, f_band[0] + 0.5), taper=1.0)
    drive = np.concatenate([sweep.acceleration, np.zeros(int(round(rest / dt)))])
    n = drive.size
    base = np.empty(n)
    top = np.empty(n)
    previous = 0.0
    worst = 0.0
    d0 = stepper.displacement.copy()
    dy = None if yield_drifts is None else np.asarray(yield_drifts, float)
    read = stepper.model.top_equipment_dof  # the paper's response channel: the equipment (on top)
    for k in range(n):
        if table is None:
            a = float(drive[k])
        else:
            table.step(float(drive[k]))
            a = float(table.true_acceleration)
        stepper.step(previous, a)
        previous = a
        base[k] = a
        top[k] = stepper.absolute_acceleration[read]
        if dy is not None:
            worst = max(worst, float(np.max(np.abs(stepper.model.drifts(stepper.displacement - d0)) / dy)))
    fft = natural_frequencies(top, dt, n_modes=2, band=band).frequencies
    h1 = natural_frequencies(top, dt, base_acceleration=base, n_modes=2, band=band).frequencies
    return SweepResult(float(amplitude), tuple(float(f) for f in fft), tuple(float(f) for f in h1), worst)


@dataclass(frozen=True)
class SpecimenFrequencyDrop:
    """Frequencies before and after the yielding test, per sweep amplitude.

    Attributes
    ----------
    model
        Hysteresis law of the storeys.
    level, test_pga
        Level of the test and its table PGA [m/s^2].
    eigenfrequencies
        First two fixed-base frequencies of the linear ES model [Hz].
    peak_drift_ratios
        Largest |drift| / yield drift per spring during the test (> 1: yielded).
    residual_drifts
        Storey drifts at the end of the test and rest [m].
    before, after
        One :class:`SweepResult` per amplitude.
    """

    model: str
    level: str
    test_pga: float
    eigenfrequencies: tuple[float, ...]
    peak_drift_ratios: tuple[float, ...]
    residual_drifts: tuple[float, ...]
    before: tuple[SweepResult, ...]
    after: tuple[SweepResult, ...]
    dt: float

    def to_markdown(self) -> str:
        lines = [f"## Specimen frequencies before / after the {self.level} test ({self.model} storeys)", "",
                 f"Test table PGA {self.test_pga:.2f} m/s^2; peak drift / yield drift per spring: "
                 + ", ".join(f"{r:.2f}" for r in self.peak_drift_ratios)
                 + "; residual drifts [mm]: " + ", ".join(f"{1e3 * d:.3f}" for d in self.residual_drifts), "",
                 f"Linear model: {self.eigenfrequencies[0]:.3f} / {self.eigenfrequencies[1]:.3f} Hz; paper: "
                 f"{PAPER_BEFORE[0]} / {PAPER_BEFORE[1]} Hz before, {PAPER_AFTER_MEDIUM[0]} / "
                 f"{PAPER_AFTER_MEDIUM[1]} Hz after the medium stage.", "",
                 "| sweep amplitude [m/s^2] | before, FFT [Hz] | before, H1 [Hz] | after, FFT [Hz] | after, H1 [Hz] | "
                 "drop f1 / f2 (H1) [%] | max drift ratio in sweep after |", "|---|---|---|---|---|---|---|"]
        for b, a in zip(self.before, self.after):
            drop = [100.0 * (y / x - 1.0) for x, y in zip(b.h1, a.h1)]
            lines.append(f"| {b.amplitude:g} | {b.fft[0]:.3f} / {b.fft[1]:.3f} | {b.h1[0]:.3f} / {b.h1[1]:.3f} | "
                         f"{a.fft[0]:.3f} / {a.fft[1]:.3f} | {a.h1[0]:.3f} / {a.h1[1]:.3f} | "
                         f"{drop[0]:+.2f} / {drop[1]:+.2f} | {a.max_drift_ratio:.2f} |")
        return "\n".join(lines) + "\n"


def table_motion_of_test(config, level: str, dt: float, duration: float | None = None) -> np.ndarray:
    """u_eq of the linear ess-eq solution of the test at ``level`` on the grid ``dt`` [m/s^2]."""
    from rtdsst.config import replace_in
    from rtdsst.loop import build
    from rtdsst.sim.integrated import simulate

    cfg = replace_in(replace_in(config, "motion.level", level), "motion.pga", "")
    if duration:
        cfg = replace_in(cfg, "motion.duration", float(duration))
    model = build.build_reduced_model_cached(cfg)
    ug = build.loop_motion(cfg, dt).acceleration
    sol = simulate("ess-eq", model.es, ug, dt, soil=model.soil_block, dt=dt)
    return sol.ground_acceleration + sol.foundation_acc_h + model.state_space.h_bar * sol.foundation_acc_phi




def specimen_frequency_drop(
    config=None,
    level: str = "8-design",
    model: str | None = None,
    amplitudes: tuple[float, ...] = (0.05, 1.0),
    dt: float = 0.004,
    substeps: int = 2,
    duration: float | None = None,
    rest: float = 10.0,
    progress=None,
) -> SpecimenFrequencyDrop:
    """Sweep the nonlinear ES, run a yielding test on it, sweep again; first two frequencies.

    Parameters
    ----------
    config
        TestConfig (default: the built-in paper test).
    level
        GB 50011 level of the test (``8-design``: medium, PGA 2.0 m/s^2).
    model
        ``"bilinear"`` or ``"bouc-wen"`` (default: the config's, bilinear if it is linear).
    amplitudes
        Sweep amplitudes [m/s^2]; each gets its own fresh specimen (before sweep, test,
        after sweep), so the sweeps do not load one another.
    dt, substeps
        Sample time [s] and Newmark substeps of the ES stepper (the nonlinear ES steps in
        Python; 4 ms / 2 keeps the period error below 0.1 % at 5 Hz).
    duration
        Window of the test motion [s] (None: the config's, 0 there: the whole record).
    rest
        Free vibration after the test before the second sweep [s].
    """
    from rtdsst.config import load_config
    from rtdsst.config.schema import EmulatorSpec
    from rtdsst.models.es import ESModel, ESStepper
    from rtdsst.table import EmulatedTable

    config = load_config(None) if config is None else config
    spec = config.structure
    chosen = model or (spec.nonlinear.model if spec.nonlinear.model != "linear" else "bilinear")
    es = ESModel.from_spec(replace(spec, nonlinear=replace(spec.nonlinear, model=chosen)))
    dy = es.yield_displacements()
    motion = table_motion_of_test(config, level, dt, duration or config.motion.duration or None)
    before, after, ratios, residual = [], [], np.zeros(es.n_dofs), np.zeros(es.n_dofs)
    for amp in amplitudes:
        stepper = ESStepper(es, dt, substeps, nonlinear=True)
        table = EmulatedTable(config.table, EmulatorSpec(), None, dt, substeps=1)
        if progress:
            progress(f"sweep {amp:g} m/s^2 before the test ...")
        before.append(sweep_specimen(stepper, dt, amp, table=table, yield_drifts=dy))
        if progress:
            progress(f"{level} test ({motion.size} samples) ...")
        previous, peak = 0.0, np.zeros(es.n_dofs)
        d0 = stepper.displacement.copy()
        for a in np.concatenate([motion, np.zeros(int(round(rest / dt)))]):
            stepper.step(previous, float(a))
            previous = float(a)
            peak = np.maximum(peak, np.abs(es.drifts(stepper.displacement - d0)))
        ratios = np.maximum(ratios, peak / dy)
        residual = es.drifts(stepper.displacement)
        if progress:
            progress(f"sweep {amp:g} m/s^2 after the test ...")
        after.append(sweep_specimen(stepper, dt, amp, table=table, yield_drifts=dy))
    return SpecimenFrequencyDrop(
        chosen, level, float(np.max(np.abs(motion))), tuple(float(f) for f in es.frequencies_hz[:2]),
        tuple(float(r) for r in ratios), tuple(float(d) for d in residual), tuple(before), tuple(after), float(dt),
    )
