"""The compensator study, in the real loop: every registered method, nominal and perturbed tables.

It runs the in-process real-time loop (:func:`rtdsst.loop.reference.run_blocks`:
predictive FOH soil, compensator, emulated table + ES) for every compensator of the
registry (:func:`rtdsst.compensation.available_methods`) on every emulated table, and
scores each run with the criteria of the RTHS benchmark (Silva, Dyke et al. 2020):

* J1 delay [ms], J2 NRMS [%], J3 peak [%] tracking error of the measured table
  acceleration against the reference the soil issued for that time (reference row j
  targets t_(j+lead), i.e. measurement row j + lead - 1);
* global errors against the integrated ``ess-eq`` solution (Newmark, perfect table):
  equipment-top (a5) and structure-top (a4) acceleration, signed peak difference and
  NRMS [%];
* the drive's figures (:mod:`rtdsst.analysis.drive_quality`): peak drive / peak
  reference, the drive's energy above ``compensator.bandwidth_hz``, its largest step.

A run whose drive hit the table's acceleration limit, or whose command the emulated
table's governor changed, is marked ``saturated``; one whose signals became non-finite
or whose peak reference exceeds ``DIVERGED_FACTOR`` times the integrated peak is
``diverged``; their numbers are still reported, never silently NaN.

**Best-method rule** (:meth:`CompensatorStudy.best_method`): over the *ranking cases*
(by default every case, sensor noise included: the shipped loop keeps the noise out of
the drive, docs/fidelity.md §4), a method that saturated or diverged
in any ranking case is ranked after every method that did not; among the rest, the
smallest worst-case equipment-top NRMS error vs ess-eq wins (the global response is what
the test is for); ties go to the smaller worst-case J2.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, replace

import numpy as np

from rtdsst.config.schema import EmulatorSpec, TableSpec

#: A run whose peak reference exceeds this multiple of the peak ES base acceleration of
#: ess-eq is called diverged.
DIVERGED_FACTOR = 5.0


def default_cases(delay: float = 0.005, noise_rms: float = 0.01, error: float = 0.2) -> dict[str, EmulatorSpec]:
    """The emulated tables of the study: nominal and perturbed.

    ``error`` (+-20 %) on G's four non-leading denominator coefficients (all up, all
    down, alternating both ways) and on its gain, a pure delay of ``delay`` [s] (+5 ms,
    unknown to the compensators) and white sensor noise of ``noise_rms`` [m/s^2] on every
    accelerometer.
    """
    e = float(error)
    pct = f"{100 * e:g}%"
    up, down, alt = (e, e, e, e), (-e, -e, -e, -e), (e, -e, e, -e)
    return {
        "nominal": EmulatorSpec(),
        f"den +{pct}": EmulatorSpec(denominator_errors=up),
        f"den -{pct}": EmulatorSpec(denominator_errors=down),
        f"den +-{pct}": EmulatorSpec(denominator_errors=alt),
        f"den -+{pct}": EmulatorSpec(denominator_errors=tuple(-x for x in alt)),
        f"gain +{pct}": EmulatorSpec(gain_error=e),
        f"gain -{pct}": EmulatorSpec(gain_error=-e),
        f"delay +{1e3 * delay:g}ms": EmulatorSpec(delay=delay),
        f"noise {noise_rms:g}": EmulatorSpec(noise_rms=noise_rms, seed=1),
    }


@dataclass(frozen=True)
class LoopRun:
    """Scores of one (method, case) loop run. Errors in %, J1 in ms, accelerations in m/s^2."""

    method: str
    case: str
    status: str  # "ok", "saturated" or "diverged"
    j1_ms: float
    j2_percent: float
    j3_percent: float
    equipment_peak_pct: float
    equipment_nrms_pct: float
    structure_peak_pct: float
    structure_nrms_pct: float
    max_reference: float
    limited_samples: int
    steps: int
    drive_peak_ratio: float = float("nan")
    drive_energy_above_pct: float = float("nan")
    drive_max_step: float = float("nan")
    table_limited_samples: int = 0

    @property
    def failed(self) -> bool:
        return self.status != "ok"


class StudyContext:
    """What every run of one study shares: config, reduced soil, ground motion, ess-eq solution.

    Parameters
    ----------
    config
        TestConfig of the study.
    duration
        Window of the motion [s] (None: the config's ``motion.duration``).
    """

    def __init__(self, config, duration: float | None):
        from rtdsst.config import replace_in
        from rtdsst.loop import build
        from rtdsst.sim.integrated import simulate

        if duration is not None:
            config = replace_in(config, "motion.duration", float(duration), source="--duration")
        self.config = config
        self.model = build.build_reduced_model_cached(config)
        self.ground = build.loop_ground_motion(config)
        self.dt = build.loop_dt(config)
        nonlinear = config.emulator.specimen == "nonlinear"
        self.solution = simulate("ess-eq", self.model.es, self.ground, self.dt, soil=self.model.soil_block,
                                 dt=self.dt, nonlinear=nonlinear)
        # peak of the ES base acceleration of ess-eq: ug + uh + hbar uphi (equivalent translation [9])
        sol = self.solution
        u_eq = sol.ground_acceleration + sol.foundation_acc_h + self.model.state_space.h_bar * sol.foundation_acc_phi
        self.reference_peak = float(np.max(np.abs(u_eq)))


def run_case(context: StudyContext, method: str, case: str, emulator: EmulatorSpec,
             compensator_table: TableSpec | None = None, params: dict | None = None) -> LoopRun:
    """One loop run of ``method`` against the emulated table ``emulator``.

    Parameters
    ----------
    context
        The study's shared data (see :func:`run_compensator_study`).
    method, case
        Compensator name and case label.
    emulator
        The 'true' table: perturbations of the config's nominal ``table``.
    compensator_table
        The table model the compensator is built from (default the config's nominal one):
        e.g. an identified model (:func:`identify_then_test`). The emulated table always
        perturbs the config's nominal ``table``.
    params
        ``compensator.params`` of the method (default: the method's defaults).
    """
    from rtdsst.analysis.drive_quality import trace_drive_quality
    from rtdsst.analysis.metrics import MetricError
    from rtdsst.loop import build
    from rtdsst.loop.blocks import LimitExceeded, LoopBlocks
    from rtdsst.loop.reference import run_blocks
    from rtdsst.loop.summary import compare, tracking
    from rtdsst.safety.kinematics import table_governor

    cfg = context.config
    compensator = replace(cfg.compensator, method=method, params=dict(params or {}))
    cfg = replace(cfg, emulator=emulator, compensator=compensator)
    comp_cfg = cfg if compensator_table is None else replace(cfg, table=compensator_table)
    emulator_block = build.build_emulator_block(cfg)
    blocks = LoopBlocks(
        build.build_soil_block(cfg, state_space=context.model.state_space, ground=context.ground),
        build.build_compensator_block(comp_cfg),
        emulator_block,
        context.dt,
        cfg.loop.schedule,
    )
    lead = build.soil_lead(cfg)
    nan = float("nan")
    try:
        with np.errstate(all="ignore"):
            trace = run_blocks(blocks)
    except LimitExceeded:
        return LoopRun(method, case, "diverged", *(nan,) * 7, max_reference=nan, limited_samples=-1, steps=0)
    ref = trace.column("reference", "u_eq")
    limited = int(np.sum(trace.column("command", "limited") > 0.5))
    governor, _table = table_governor(emulator_block)
    table_limited = int(governor.n_limited) if governor is not None else 0
    finite = bool(np.all(np.isfinite(trace.measurement)) and np.all(np.isfinite(trace.reference)))
    max_ref = float(np.max(np.abs(ref))) if finite else float("inf")
    status = "ok"
    if limited or table_limited:
        status = "saturated"
    if not finite or max_ref > DIVERGED_FACTOR * context.reference_peak:
        status = "diverged"
    n = trace.n_steps
    try:
        t = tracking(trace, lead)
        j = (t["j1_ms"], t["j2_pct"], t["j3_pct"])
    except MetricError:
        j = (nan,) * 3
    try:
        err = compare(trace, {"ess-eq": context.solution}, context.model.es)["ess-eq"]
        g = (err["equipment_top"]["peak_error_pct"], err["equipment_top"]["nrms_pct"],
             err["structure_top"]["peak_error_pct"], err["structure_top"]["nrms_pct"])
    except MetricError:
        g = (nan,) * 4
    try:
        q = trace_drive_quality(trace, cfg.compensator.bandwidth_hz)
        drive = (q.peak_ratio, 100.0 * q.energy_above_band, q.max_step)
    except MetricError:
        drive = (nan,) * 3
    return LoopRun(method, case, status, *(float(x) for x in j), *(float(x) for x in g), max_reference=max_ref,
                   limited_samples=limited, steps=n, drive_peak_ratio=drive[0], drive_energy_above_pct=drive[1],
                   drive_max_step=drive[2], table_limited_samples=table_limited)


#: Columns of the summary: (LoopRun field, label, aggregation of the worst case).
SCORES = (
    ("j1_ms", "J1 [ms]"),
    ("j2_percent", "J2 [%]"),
    ("j3_percent", "J3 [%]"),
    ("equipment_peak_pct", "equip. peak [%]"),
    ("equipment_nrms_pct", "equip. NRMS [%]"),
    ("structure_peak_pct", "struct. peak [%]"),
    ("structure_nrms_pct", "struct. NRMS [%]"),
    ("drive_peak_ratio", "drive / ref. peak"),
    ("drive_energy_above_pct", "drive above band [%]"),
    ("drive_max_step", "largest drive step [m/s^2]"),
)


@dataclass(frozen=True)
class CompensatorStudy:
    """All runs of a study and their summary.

    Attributes
    ----------
    runs
        One :class:`LoopRun` per (method, case).
    cases, methods
        Labels in run order.
    ranking_cases
        Cases the best method is chosen on (see the module docstring).
    duration, rate
        Window of the motion [s] and loop rate [Hz].
    """

    runs: tuple[LoopRun, ...]
    cases: tuple[str, ...]
    methods: tuple[str, ...]
    ranking_cases: tuple[str, ...]
    duration: float
    rate: float
    motion: str = ""

    def runs_of(self, method: str, cases=None) -> list[LoopRun]:
        return [r for r in self.runs if r.method == method and (cases is None or r.case in cases)]

    def summary(self, cases=None) -> dict[str, dict]:
        """Per method: mean and worst case of every score over ``cases`` (default all).

        Mean of J1 and of the NRMS errors as they are; for the signed peak errors the mean
        of the absolute values. Worst = largest |value|, reported with its sign. Failed
        (saturated/diverged) runs are counted in ``failed`` and included in the figures.
        """
        out = {}
        for method in self.methods:
            rows = self.runs_of(method, cases)
            s = {"runs": len(rows), "failed": sum(r.failed for r in rows),
                 "failed_cases": [f"{r.case} ({r.status})" for r in rows if r.failed]}
            for key, _label in SCORES:
                v = np.array([getattr(r, key) for r in rows], dtype=float)
                finite = v[np.isfinite(v)]
                if finite.size == 0:
                    s[f"{key}_mean"] = s[f"{key}_worst"] = float("nan")
                    continue
                signed_peak = key.endswith("peak_pct") or key == "j1_ms"
                s[f"{key}_mean"] = float(np.mean(np.abs(finite) if key.endswith("peak_pct") else finite))
                worst = finite[np.argmax(np.abs(finite))] if signed_peak else np.max(finite)
                s[f"{key}_worst"] = float(worst) if finite.size == v.size else float("inf")
            out[method] = s
        return out

    def ranking(self) -> list[str]:
        """Methods best first by the stated rule (module docstring)."""
        summ = self.summary(self.ranking_cases)

        def key(method):
            s = summ[method]
            return (s["failed"] > 0, _nan_last(s["equipment_nrms_pct_worst"]), _nan_last(s["j2_percent_worst"]))

        return sorted(self.methods, key=key)

    def best_method(self) -> str:
        return self.ranking()[0]

    def as_dict(self) -> dict:
        return dict(
            duration=self.duration, rate=self.rate, motion=self.motion, cases=list(self.cases),
            methods=list(self.methods), ranking_cases=list(self.ranking_cases),
            runs=[asdict(r) for r in self.runs], summary_all=self.summary(),
            summary_ranking=self.summary(self.ranking_cases), ranking=self.ranking(), best=self.best_method(),
            rule=BEST_RULE, references={"global": "ess-eq (Newmark, perfect table)", "tracking": "soil reference u_eq"},
        )

    def to_markdown(self) -> str:
        """Per-run table, then mean / worst per method over all cases (and over the ranking cases, if fewer)."""
        lines = ["# Compensator study in the real loop", "",
                 f"Motion {self.motion}, first {self.duration:g} s, {self.rate:g} Hz; global errors vs ess-eq; "
                 "J1-J3 of the measured table acceleration vs the soil's reference.", ""]
        head = ["method", "case", "status"] + [label for _k, label in SCORES] + ["max ref [m/s^2]", "limited",
                                                                               "table limited"]
        lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for r in self.runs:
            cells = [r.method, r.case, r.status] + [_fmt(getattr(r, k)) for k, _l in SCORES]
            cells += [_fmt(r.max_reference), str(r.limited_samples), str(r.table_limited_samples)]
            lines.append("| " + " | ".join(cells) + " |")
        views = [("all cases", None)]
        if set(self.ranking_cases) != set(self.cases):
            views.append(("ranking cases: " + ", ".join(self.ranking_cases), self.ranking_cases))
        for title, cases in views:
            lines += ["", f"## Mean / worst case per method ({title})", ""]
            head = ["method", "failed"] + [label + " mean / worst" for _k, label in SCORES]
            lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
            for method, s in self.summary(cases).items():
                cells = [method, f"{s['failed']}/{s['runs']}"]
                cells += [f"{_fmt(s[k + '_mean'])} / {_fmt(s[k + '_worst'])}" for k, _l in SCORES]
                lines.append("| " + " | ".join(cells) + " |")
        lines += ["", f"**Best method: {self.best_method()}** (ranking: {', '.join(self.ranking())}). "
                      f"Rule: {BEST_RULE}", ""]
        failed = [f"{r.method}/{r.case} ({r.status})" for r in self.runs if r.failed]
        if failed:
            lines += ["Failed runs (their numbers are kept above): " + ", ".join(failed) + ".", ""]
        return "\n".join(lines)


BEST_RULE = ("over the ranking cases, methods without a saturated or diverged run first; then the smallest "
             "worst-case equipment-top NRMS error vs ess-eq; ties by the smaller worst-case J2.")


def _nan_last(x: float) -> float:
    return math.inf if not math.isfinite(x) else x


def _fmt(x: float) -> str:
    if not math.isfinite(x):
        return "inf" if x == math.inf else ("-inf" if x == -math.inf else "n/a")
    return f"{x:.3g}" if abs(x) >= 100 else f"{x:.2f}"


def run_compensator_study(
    config=None,
    duration: float | None = 12.0,
    methods: tuple[str, ...] | None = None,
    cases: dict[str, EmulatorSpec] | None = None,
    ranking_cases: tuple[str, ...] | None = None,
    progress=None,
) -> CompensatorStudy:
    """Run every method on every case in the real loop and score it.

    Parameters
    ----------
    config
        A :class:`rtdsst.config.schema.TestConfig` (default: the built-in paper test).
        Its ``emulator`` is replaced by each case, its ``compensator.method`` by each method.
    duration
        Window of the motion [s] (None: the config's ``motion.duration``).
    methods, cases
        Compensators and emulated tables (default: every registered method,
        :func:`default_cases`).
    ranking_cases
        Cases the best method is chosen on (default: every case).
    progress
        ``progress(message)`` after each run (e.g. to stderr); default silent.
    """
    from rtdsst.compensation import available_methods
    from rtdsst.config import load_config

    config = load_config(None) if config is None else config
    methods = available_methods() if methods is None else tuple(methods)
    cases = default_cases() if cases is None else dict(cases)
    if ranking_cases is None:
        ranking_cases = tuple(cases)
    context = StudyContext(config, duration)
    runs = []
    t0 = time.perf_counter()
    total = len(methods) * len(cases)
    for case, emulator in cases.items():
        for method in methods:
            run = run_case(context, method, case, emulator)
            runs.append(run)
            if progress is not None:
                progress(f"[{time.perf_counter() - t0:6.1f} s] {len(runs)}/{total} {method:<11} {case:<14} "
                         f"{run.status:<9} J2 {_fmt(run.j2_percent)} %  "
                         f"equipment NRMS {_fmt(run.equipment_nrms_pct)} %")
    n = context.ground.size
    motion = context.config.motion
    return CompensatorStudy(tuple(runs), tuple(cases), tuple(methods), tuple(ranking_cases),
                            float((n - 1) * context.dt), float(context.config.loop.rate),
                            f"{motion.source} ({motion.pga or motion.level})")


# ---------------------------------------------------------------------------------------
# identify, then test
# ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class IdentifyThenTest:
    """A compensator built on the identified G against one built on the nominal G, same true table.

    Attributes
    ----------
    case
        Label of the true (perturbed) table.
    identified
        The fitted table model (:class:`rtdsst.config.schema.TableSpec`).
    pole_errors_percent
        Identified poles against the true table's, % (nearest-matched).
    nominal_pole_errors_percent
        The nominal model's poles against the true table's, %.
    nominal, identified_run
        :class:`LoopRun` of each compensator in the loop.
    """

    case: str
    method: str
    identified: TableSpec
    pole_errors_percent: tuple[float, ...]
    nominal_pole_errors_percent: tuple[float, ...]
    nominal: LoopRun
    identified_run: LoopRun

    def to_markdown(self) -> str:
        rows = [("nominal G", self.nominal), ("identified G", self.identified_run)]
        lines = [f"## Identify, then test ({self.method}, true table: {self.case})", "",
                 "pole errors vs the true table [%]: nominal "
                 + ", ".join(f"{e:.1f}" for e in self.nominal_pole_errors_percent)
                 + "; identified " + ", ".join(f"{e:.2f}" for e in self.pole_errors_percent), "",
                 "| compensator model | status | " + " | ".join(l for _k, l in SCORES) + " |",
                 "|" + "---|" * (2 + len(SCORES))]
        for label, r in rows:
            lines.append(f"| {label} | {r.status} | " + " | ".join(_fmt(getattr(r, k)) for k, _l in SCORES) + " |")
        return "\n".join(lines) + "\n"


def identify_then_test(
    config=None,
    emulator: EmulatorSpec | None = None,
    case: str = "den -20%",
    method: str = "idcs",
    duration: float | None = 12.0,
    sweep_duration: float = 60.0,
    context: StudyContext | None = None,
) -> IdentifyThenTest:
    """Sine-sweep the (perturbed) emulated table, fit G, build ``method`` on it, run the loop.

    The sweep (0-40 Hz, 1 m/s^2, the paper's procedure) drives the emulated table open
    loop (command = sweep); :func:`rtdsst.identify.identify_table` fits a 4th-order G
    (measurement at the end of the sample: known delay -dt/2); the fitted numerator and
    denominator become the compensator's ``TableSpec``. The loop is then run twice on
    the same true table: compensator on the nominal G, and on the identified G.
    """
    from rtdsst.config import load_config
    from rtdsst.identify import compare_models, drive_table, identify_table, sine_sweep
    from rtdsst.table import EmulatedTable, TableModel

    config = load_config(None) if config is None else config
    if emulator is None:
        emulator = EmulatorSpec(denominator_errors=(-0.2, -0.2, -0.2, -0.2))
    if context is None:
        context = StudyContext(config, duration)
    dt = context.dt
    sweep = sine_sweep(sweep_duration, dt)
    plant = EmulatedTable(context.config.table, emulator, None, dt, substeps=1)
    measured = drive_table(plant, sweep.acceleration)
    fit, _frf = identify_table(sweep.acceleration, measured, dt)
    identified = TableSpec(numerator=tuple(float(x) for x in fit.numerator),
                           denominator=tuple(float(x) for x in fit.denominator))
    true_model = plant.model
    nominal_model = TableModel.from_spec(context.config.table)
    errs = compare_models(fit, true_model).pole_errors_percent
    nominal_errs = compare_models(nominal_model, true_model).pole_errors_percent
    nominal_run = run_case(context, method, case, emulator)
    identified_run = run_case(context, method, case, emulator, compensator_table=identified)
    return IdentifyThenTest(case, method, identified, tuple(float(e) for e in errs),
                            tuple(float(e) for e in nominal_errs), nominal_run, identified_run)
