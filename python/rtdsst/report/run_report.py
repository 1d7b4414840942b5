"""``report.md`` and ``report.html`` of one RTDSST run, with PNG figures and tables.

Sections (paper figure / table numbers in brackets):

1. RT test against the integrated numerical solution of the same test: equipment-top
   and structure-top acceleration, peak and NRMS errors [Fig. 10]; each history whole,
   zoomed on its strongest part, and the error below.
2. Reduced against full soil: foundation-centre acceleration [Fig. 6] - only with
   ``full_soil=True`` (the unreduced soil is a sparse solve per step: minutes).
3. Tracking of the table: J1-J3, the reference against the achieved acceleration
   (history, zoom, error), the tracking transfer function [Fig. 9 style] and the
   synchronisation plot.
4. Spectra: Fourier amplitude of the table and the floors; response spectrum of the
   achieved table motion against its target.
5. ES (rigid base) against ESS: base shear [Figs. 12-13], peak displacement of every
   storey [Figs. 14-15], peak accelerations with reductions in % [Tables 3-4], storey
   hysteresis (storey shear against drift).
6. Table limits and drive quality: displacement, velocity and drive against their limits.
7. Timing: cycle-latency histogram (log axes), late steps, per-node counters.

The figures of merit (section 1's errors, section 3's J1-J3) are those of
``summary.json``: :func:`rtdsst.loop.summary.compare` and :func:`~rtdsst.loop.summary.tracking`
on the recorded loop, against integrated solutions driven by the ground motion the
loop used (:func:`rtdsst.report.run_data.ground_motion`). A run that stopped early is
reported as far as it was recorded, with the cause of the stop at the top.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rtdsst.loop.schedule import hop_delays
from rtdsst.report import figures as fig
from rtdsst.report.document import Document
from rtdsst.report.markdown import fmt, make_dir, write_text
from rtdsst.report.run_data import RunData, describe_motion, ground_motion, load_run

Progress = Callable[[str, float], None]
REPORT_NAME = "report.md"
HTML_NAME = "report.html"
FIGURE_DIR = "report-figures"
#: Step of the unreduced-soil simulation [s] (as ``rtdsst simulate --system full``).
FULL_SOIL_DT = 0.005
#: Default length of the full-soil comparison [s]: each step is a sparse solve of the
#: whole soil (about 0.3 s a step for the paper's 23k-DOF mesh on a busy 2-core machine).
FULL_SOIL_DURATION = 10.0
#: Fewest recorded steps for the comparisons and figures (J1-J3 need 3 samples).
MIN_STEPS = 3
#: Fewest recorded steps for the spectra and the transfer function (0.25 s at 1 kHz).
MIN_SPECTRAL_STEPS = 256
#: Width of the zoom window on the strongest part of a history [s].
ZOOM_S = 2.0
#: Highest frequency of the spectra and the transfer function [Hz].
F_MAX_HZ = 40.0
#: Figure keys of a complete run's report (``id="fig-<key>"`` in report.html), in order.
RUN_FIGURES = (
    "rt-vs-integrated-equipment", "rt-vs-integrated-structure", "tracking-history", "tracking-transfer",
    "synchronisation", "fourier-spectra", "response-spectra", "base-shear", "peak-displacement",
    "storey-hysteresis", "table-limits", "latency-histogram",
)


@dataclass(frozen=True)
class ReportResult:
    """What :func:`write_run_report` wrote.

    Attributes
    ----------
    path, html : Path
        ``report.md`` and the self-contained ``report.html``.
    figures : tuple of Path
        The PNG figures (linked from report.md, embedded in report.html).
    tables : dict
        Section -> list of rows (as written), for callers and tests.
    merit : dict
        The figures of merit as numbers: ``comparison`` (as summary.json's) and
        ``tracking`` (J1-J3, as summary.json's); {} where the run recorded too little.
    """

    path: Path
    html: Path
    figures: tuple[Path, ...]
    tables: dict
    merit: dict


def write_run_report(run_dir, out_dir=None, *, full_soil: bool = False, full_soil_duration: float = FULL_SOIL_DURATION,
                     cache_dir=None, progress: Progress | None = None) -> ReportResult:
    """Write ``report.md``, ``report.html`` and ``report-figures/*.png`` for ``run_dir``.

    Parameters
    ----------
    run_dir : path
        A run directory (``run.mcap``, with ``summary.json`` and ``motion.csv`` if present).
    out_dir : path, optional
        Where to write (default: the run directory).
    full_soil : bool
        Also simulate the unreduced soil for the reduced-vs-full comparison.
    full_soil_duration : float
        Compare only the first seconds of the run [s] (0: all of it).
    cache_dir : path, optional
        Model cache (see :mod:`rtdsst.models.pipeline`).
    progress : callable(stage, fraction), optional
        Called with the stage's name and the fraction done (0-1) as the report is built.

    Returns
    -------
    ReportResult
        The files written, the tables and the figures of merit.
    """
    from rtdsst.loop.summary import soil_lead

    report = progress or (lambda stage, fraction: None)
    report("reading the run", 0.0)
    run = load_run(run_dir)
    out = make_dir(Path(out_dir) if out_dir else Path(run_dir))
    fig_dir = make_dir(out / FIGURE_DIR)
    builder = _Report(run, out, fig_dir, soil_lead(run.config))
    builder.header()
    if run.trace.n_steps >= MIN_STEPS:
        from rtdsst.models.pipeline import build_reduced_model

        report("building the reduced model", 0.1)
        builder.model = build_reduced_model(run.config, cache_dir=cache_dir, progress=progress)
        report("integrated simulations", 0.3)
        builder.integrate()
        report("RT test vs integrated", 0.5)
        builder.rt_vs_integrated()
        report("reduced vs full soil", 0.55)
        builder.reduced_vs_full(full_soil, full_soil_duration, cache_dir, progress)
        report("tracking", 0.75)
        builder.tracking()
        report("spectra", 0.8)
        builder.spectra()
        report("ES vs ESS", 0.85)
        builder.es_vs_ess()
        report("table limits", 0.9)
        builder.limits()
    else:
        builder.doc.paragraph(f"Only {run.trace.n_steps} step(s) were recorded on all of reference, command and "
                              f"measurement: too few (fewer than {MIN_STEPS}) to compare with the integrated "
                              "solution or to plot. The timing of the processes follows.")
    report("timing", 0.95)
    builder.timing()
    doc = builder.doc
    path = write_text(out / REPORT_NAME, doc.markdown(out))
    html = write_text(out / HTML_NAME, doc.html())
    report("report written", 1.0)
    return ReportResult(path, html, tuple(f.path for f in doc.figures), builder.tables, builder.merit)


class _Report:
    """Builds the document, figures, tables and figures of merit of one report."""

    def __init__(self, run: RunData, out: Path, fig_dir: Path, lead: int):
        self.run, self.out, self.fig_dir, self.lead = run, out, fig_dir, int(lead)
        self.doc = Document(f"RTDSST run report: {run.name}")
        self.tables: dict = {}
        self.merit: dict = {}
        self.model = None
        self.sims: dict = {}
        self.ground = None
        tr = run.trace
        self.n = tr.n_steps
        self.t_meas = (np.arange(self.n) + 1) * tr.dt  # row k: the end of sample k

    # --- helpers ------------------------------------------------------------------------
    def _title(self, what: str) -> str:
        return f"{what} - run {self.run.name}"

    def _figure(self, path: Path, alt: str, key: str, caption: str = "") -> None:
        self.doc.figure(path, alt, key, caption)

    def _table(self, key: str, headers, rows) -> None:
        self.tables[key] = rows
        self.doc.table(headers, rows, key)

    def _meas(self, name: str) -> np.ndarray:
        return self.run.trace.column("measurement", name)

    # --- sections -----------------------------------------------------------------------
    def header(self) -> None:
        run, cfg = self.run, self.run.config
        s = run.summary
        info = run.run_info
        if run.stop is not None:
            self.doc.notice("The run stopped before its end:",
                            f"{run.stop.sentence()}. This report shows the {self.n} step(s) "
                            f"({self.n * run.dt:.3f} s) recorded before the stop"
                            + (f", of {run.planned_steps} planned." if run.planned_steps else "."))
        elif run.planned_steps and self.n < run.planned_steps:
            self.doc.notice("The record is incomplete:",
                            f"{self.n} of {run.planned_steps} steps were recorded on all data channels; "
                            "the numbers below are over the recorded steps.")
        motion = describe_motion(run)
        rows = [
            ["run directory", f"`{run.run_dir}`"],
            ["started (UTC)", info.get("start_time_utc", "-")],
            ["host", info.get("host", "-")],
            ["loop", f"{cfg.loop.mode}, {cfg.loop.rate:g} Hz (dt {run.dt * 1e3:g} ms)"],
            ["motion", motion.text() + ("" if motion.how == "config" else f" (read from `{Path(motion.how).name}`)")],
            ["recorded steps", f"{self.n} ({self.n * run.dt:.3f} s)"
             + (f" of {run.planned_steps}" if run.planned_steps else "")],
            ["compensator", f"{cfg.compensator.method}, feedback gain {cfg.compensator.feedback_gain:g}, "
                            f"reference predicted {self.lead} samples ahead"],
            ["emulated table", f"delay {cfg.emulator.delay * 1e3:g} ms, gain error {cfg.emulator.gain_error:g}, "
                               f"noise {cfg.emulator.noise_rms:g} m/s^2, specimen {cfg.emulator.specimen}"],
            ["exit code", str(s.get("exit_code", "-"))],
        ]
        self._table("header", ["item", "value"], rows)
        if run.notes:
            self.doc.paragraph("Notes:")
            self.doc.bullets(run.notes)

    def integrate(self) -> None:
        """The integrated ES, ESS and ESS-eq solutions driven by the loop's ground motion."""
        from rtdsst.loop.build import COMPARED_SYSTEMS
        from rtdsst.sim.integrated import simulate

        self.ground = ground_motion(self.run, self.lead)
        ug = self.ground.acceleration[: self.n + 1]  # an early stop: no need to integrate past it
        dt = self.run.dt
        nonlinear = self.run.config.emulator.specimen == "nonlinear"
        for system in (*COMPARED_SYSTEMS, "es"):
            soil = None if system == "es" else self.model.soil_block
            self.sims[system] = simulate(system, self.model.es, ug, dt, soil=soil, dt=dt, nonlinear=nonlinear)
        self.doc.paragraph(
            f"The integrated solutions are driven by {self.ground.source} on the loop's grid, with the reduced soil "
            "model of this test (Newmark average acceleration), as `summary.json`'s are: the soil sends the ground "
            f"motion of the time it predicts for (field `ug` of reference k is ug(k + {self.lead})), so the recorded "
            "field is not used as it is. Measurement row k is the response at the end of sample k, compared with "
            "integrated sample k + 1.")
        self.doc.bullets(self.ground.notes)

    def rt_vs_integrated(self) -> None:
        from rtdsst.analysis.metrics import MetricError, align_with_integrated
        from rtdsst.loop.summary import compare, compared

        self.doc.heading("1. RT test against the integrated numerical solution (paper Fig. 10)")
        systems = {k: v for k, v in self.sims.items() if k != "es"}
        try:
            comparison = compare(self.run.trace, systems, self.model.es)
        except MetricError as exc:
            comparison = {}
            self.doc.paragraph(f"Errors not available: {exc}")
        self.merit["comparison"] = comparison
        rows = []
        columns = compared(self.model.es)
        for label, _field, _dof in columns:
            for system in systems:
                e = comparison.get(system, {}).get(label, {})
                rows.append([label.replace("_", " "), system, fmt(e.get("peak_loop")), fmt(e.get("peak_integrated")),
                             fmt(e.get("peak_error_pct"), 2, signed=True), fmt(e.get("nrms_pct"), 2)])
        self._table("rt_vs_integrated", ["response", "integrated system", "peak RT [m/s^2]",
                                         "peak integrated [m/s^2]", "peak error [%]", "NRMS [%]"], rows)
        self.doc.paragraph(
            "`ess-eq`: the ES driven by the equivalent translation [9] with a perfect table (isolates table, "
            "compensation and loop delay); `ess`: the coupled ESS [5] with true translation and rocking. Peak error: "
            "signed difference of the peaks in % of the integrated peak; NRMS = 100 sqrt(sum e^2 / sum ref^2). The "
            "paper's test peak was 6.0 % (El Centro), 4.5 % (TianJin) and 3.8 % (PerSon) lower than its numerical "
            "value (minor stage).")
        for label, field_name, dof in columns:
            measured = self._meas(field_name)
            meas, ess = align_with_integrated(measured, self.sims["ess"].absolute_acceleration[:, dof])
            _m, ess_eq = align_with_integrated(measured, self.sims["ess-eq"].absolute_acceleration[:, dof])
            t = self.t_meas[: meas.size]
            what = label.replace("_", " ")
            key = "rt-vs-integrated-" + label.split("_")[0]
            path = fig.history_with_zoom(
                self.fig_dir / f"fig10_{label}.png",
                self._title(f"{what.capitalize()}: RT test vs integrated (Fig. 10)"),
                f"{what} [m/s^2]",
                [fig.Curve(f"RT test (measured {field_name})", t, meas),
                 fig.Curve("integrated ESS-eq", t, ess_eq, {"linestyle": "--"}),
                 fig.Curve("integrated ESS", t, ess, {"linestyle": ":"})],
                fig.Curve("RT test - integrated ESS-eq", t, meas - ess_eq), _zoom(t, meas),
                error_label="error [m/s^2]")
            self._figure(path, f"{what}: RT vs integrated", key,
                         f"{what.capitalize()} absolute acceleration: the RT test against the integrated ESS-eq and "
                         "ESS; whole record, zoom on the strongest part, error against ESS-eq.")

    def reduced_vs_full(self, full_soil: bool, duration: float, cache_dir, progress) -> None:
        self.doc.heading("2. Reduced against full soil: foundation-centre acceleration (paper Fig. 6)")
        if not full_soil:
            self.doc.paragraph(
                "Not computed: the unreduced soil model is a sparse solve of the whole soil at every step (about "
                "0.3 s a step for the paper's mesh). Run `rtdsst report RUN_DIR --full-soil` to add it (first "
                f"{FULL_SOIL_DURATION:g} s by default, `--full-soil-duration S`; the soil model is cached after its "
                "first build).")
            self.tables["reduced_vs_full"] = []
            return
        from rtdsst.analysis.metrics import response_errors
        from rtdsst.models.coupling import SoilBlock
        from rtdsst.models.pipeline import load_soil_model
        from rtdsst.sim.integrated import simulate

        ug = self.ground.acceleration[: self.n + 1]
        if duration and duration > 0:
            ug = ug[: int(np.floor(duration / self.run.dt + 1e-9)) + 1]
        full_block = SoilBlock.full(load_soil_model(self.run.config, cache_dir=cache_dir, progress=progress))
        full = simulate("full", self.model.es, ug, self.run.dt, soil=full_block, dt=FULL_SOIL_DT)
        reduced = simulate("ess", self.model.es, ug, self.run.dt, soil=self.model.soil_block, dt=FULL_SOIL_DT)
        a_red, a_full = reduced.foundation_abs_acc, full.foundation_abs_acc
        e = _safe(response_errors, a_red, a_full)
        rows = [["foundation centre, absolute", fmt(e.get("peak_loop")), fmt(e.get("peak_integrated")),
                 fmt(e.get("peak_error_pct"), 2, True), fmt(e.get("nrms_pct"), 2)]]
        self._table("reduced_vs_full", ["response", f"peak reduced ({self.model.soil_block.n} Ritz) [m/s^2]",
                                        f"peak full ({self.model.soil_dofs} DOF) [m/s^2]", "reduced vs full [%]",
                                        "NRMS [%]"], rows)
        self.doc.paragraph(
            f"Both on a {FULL_SOIL_DT * 1e3:g} ms step, over the first {(ug.size - 1) * self.run.dt:.2f} s of the run. "
            "The paper found the reduced model higher by 2.4 % (minor), 3.7 % (medium) and 11.5 % (major) against "
            "its nonlinear full model; ours is linear in both, so only the reduction error is seen.")
        panels = [fig.Panel("foundation centre [m/s^2]", (
            fig.Curve(f"reduced soil ({self.model.soil_block.n} Ritz vectors)", reduced.time, a_red),
            fig.Curve(f"full soil ({self.model.soil_dofs} DOF)", full.time, a_full, {"linestyle": "--"}),
        ), "foundation-centre absolute acceleration")]
        self._figure(fig.time_histories(self.fig_dir / "fig6_reduced_vs_full.png",
                                        self._title("Reduced vs full soil (Fig. 6)"), panels),
                     "reduced vs full soil", "reduced-vs-full")

    def _aligned_tracking(self):
        """(time [s], desired, achieved) with the lead alignment of summary.json's J1-J3."""
        from rtdsst.analysis.metrics import align_with_reference

        tr = self.run.trace
        desired, achieved = align_with_reference(tr.column("reference", "u_eq"), tr.column("measurement", "a_table"),
                                                 self.lead)
        return (np.arange(desired.size) + self.lead) * tr.dt, desired, achieved

    def tracking(self) -> None:
        from rtdsst.analysis.metrics import MetricError
        from rtdsst.loop.summary import tracking
        from rtdsst.report import signals

        tr = self.run.trace
        self.doc.heading("3. Tracking of the table")
        try:
            j = tracking(tr, self.lead)
        except MetricError as exc:
            j = {}
            self.doc.paragraph(f"Tracking metrics not available: {exc}")
        self.merit["tracking"] = j
        t, desired, achieved = self._aligned_tracking()
        drive = tr.column("command", "drive")
        limited = int(np.sum(tr.column("command", "limited") > 0.5))
        rows = [["J1 delay", fmt(j.get("j1_ms"), 2), "ms"], ["J2 NRMS error", fmt(j.get("j2_pct"), 2), "%"],
                ["J3 peak error", fmt(j.get("j3_pct"), 2), "%"],
                ["steps where a table limit changed the drive", limited, "steps"],
                ["peak reference u_eq", fmt(float(np.max(np.abs(desired))) if desired.size else None), "m/s^2"],
                ["peak achieved a_table", fmt(float(np.max(np.abs(achieved))) if achieved.size else None), "m/s^2"],
                ["peak drive", fmt(float(np.max(np.abs(drive)))), "m/s^2"]]
        self._table("tracking", ["metric", "value", "unit"], rows)
        self.doc.paragraph(
            f"Desired: the reference u_eq the soil issued for a time (reference row j is predicted for "
            f"t_(j+{self.lead})); achieved: the measured table acceleration at that time (measurement row "
            f"j + {self.lead - 1}). J1: delay of the achieved behind the desired (cross-correlation); "
            "J2: 100 rms(error) / rms(desired); J3: 100 max|error| / max|desired| (the RTHS benchmark's criteria).")
        cmd_t = np.arange(self.n) * tr.dt
        path = fig.history_with_zoom(
            self.fig_dir / "tracking.png", self._title("Table tracking"), "table acceleration [m/s^2]",
            [fig.Curve("achieved a_table", t, achieved),
             fig.Curve("desired u_eq (soil)", t, desired, {"linestyle": "--"}),
             fig.Curve("drive command", cmd_t, drive, {"alpha": 0.5, "linewidth": 0.6})],
            fig.Curve("achieved - desired", t, achieved - desired), _zoom(t, desired), error_label="error [m/s^2]")
        self._figure(path, "tracking", "tracking-history",
                     "Desired (the soil's reference) and achieved table acceleration on a common time axis, and "
                     "the drive the compensator sent; zoom on the strongest part; tracking error below.")
        if desired.size < MIN_SPECTRAL_STEPS:
            self.doc.paragraph(f"The transfer function needs at least {MIN_SPECTRAL_STEPS} steps; "
                               f"{desired.size} were recorded.")
        else:
            f, h, coh = signals.tracking_transfer(desired, achieved, tr.dt)
            path = fig.transfer_function(self.fig_dir / "tracking_transfer.png",
                                         self._title("Tracking transfer function achieved / desired"), f, h, coh,
                                         min(F_MAX_HZ, 0.5 / tr.dt), j.get("j1_ms"))
            self._figure(path, "tracking transfer function", "tracking-transfer",
                         "Tracking transfer function (H1 estimate, Welch): amplitude ratio and phase of the achieved "
                         "over the desired table acceleration, and the coherence; 1 and 0 deg is perfect tracking.")
        path = fig.synchronisation(self.fig_dir / "synchronisation.png", self._title("Synchronisation"),
                                   desired, achieved, "m/s^2")
        self._figure(path, "synchronisation", "synchronisation",
                     "Synchronisation plot: achieved against desired table acceleration; the 45 deg line is "
                     "perfect tracking, an ellipse a delay, a slope other than 1 an amplitude error.")

    def spectra(self) -> None:
        from rtdsst.report import signals

        self.doc.heading("4. Spectra of the table and the floors")
        tr = self.run.trace
        if self.n < MIN_SPECTRAL_STEPS:
            self.doc.paragraph(f"Spectra need at least {MIN_SPECTRAL_STEPS} steps; {self.n} were recorded.")
            return
        series = {"table (a_table)": signals.fourier_amplitude(self._meas("a_table"), tr.dt)}
        for i, label in enumerate(self.model.es.labels, start=1):
            series[f"{label} (a{i})"] = signals.fourier_amplitude(self._meas(f"a{i}"), tr.dt)
        path = fig.spectra(self.fig_dir / "fourier_spectra.png", self._title("Fourier amplitude spectra"), series,
                           "frequency [Hz]", "Fourier amplitude [m/s]", logy=True,
                           xlim=(0.0, min(F_MAX_HZ, 0.5 / tr.dt)))
        self._figure(path, "Fourier amplitude spectra", "fourier-spectra",
                     "Fourier amplitude spectra of the measured table and floor accelerations (|X(f)| dt).")
        _t, desired, achieved = self._aligned_tracking()
        periods = signals.SPECTRUM_PERIODS
        psa_target = signals.response_spectrum_psa(desired, tr.dt)
        psa_achieved = signals.response_spectrum_psa(achieved, tr.dt)
        path = fig.spectra(self.fig_dir / "response_spectra.png",
                           self._title(f"Response spectra ({100 * signals.SPECTRUM_DAMPING:g} % damping)"),
                           {"target: desired table motion u_eq": (periods, psa_target),
                            "achieved table motion a_table": (periods, psa_achieved)},
                           "period [s]", "pseudo-spectral acceleration [m/s^2]", logx=True,
                           styles={"target: desired table motion u_eq": {"color": "k", "linewidth": 2.2, "alpha": 0.5},
                                   "achieved table motion a_table": {"color": "tab:red", "linestyle": "--"}})
        self._figure(path, "response spectra", "response-spectra",
                     "Response spectrum of the achieved table motion against its target (the soil's reference).")
        ratio = psa_achieved / np.where(psa_target > 0, psa_target, np.nan)
        band = (periods >= 0.05) & (periods <= 2.0)
        rows = [["achieved / target PSA, 0.05-2 s: min / mean / max",
                 " / ".join(fmt(float(v)) for v in (np.nanmin(ratio[band]), np.nanmean(ratio[band]),
                                                   np.nanmax(ratio[band]))), "-"]]
        self._table("spectra", ["item", "value", "unit"], rows)

    def es_vs_ess(self) -> None:
        from rtdsst.analysis.campaign import QUANTITIES, peaks_of, quantities_of, reduction_pct
        from rtdsst.report import paper_tables, signals

        es, ess = self.sims["es"], self.sims["ess"]
        n = min(es.time.size, ess.time.size)
        labels = list(self.model.es.labels)
        self.doc.heading("5. ES on a rigid base against ESS (paper Figs. 12-15, Tables 3-4)")
        self.doc.paragraph("ES: the structure on a rigid base driven by the same bedrock motion; ESS: the coupled "
                           "integrated solution; RT: the measured run.")
        panels = [fig.Panel("base shear [kN]", (
            fig.Curve("ES (rigid base)", es.time[:n], es.base_shear[:n] / 1e3),
            fig.Curve("ESS (integrated)", ess.time[:n], ess.base_shear[:n] / 1e3, {"linestyle": "--"}),
            fig.Curve("RT test (measured)", self.t_meas, self._meas("base_shear") / 1e3, {"alpha": 0.7}),
        ), "base shear sum m_i a_i")]
        self._figure(fig.time_histories(self.fig_dir / "fig12_base_shear.png",
                                        self._title("Base shear, ES vs ESS (Figs. 12-13)"), panels),
                     "base shear", "base-shear", "Base shear of the ES on a rigid base, the ESS and the RT test.")
        p_es, p_ess = peaks_of(es), peaks_of(ess)
        d_rt = [float(np.max(np.abs(self._meas(f"d{i}")))) for i in range(1, len(labels) + 1)]
        a_rt = [float(np.max(np.abs(self._meas(f"a{i}")))) for i in range(1, len(labels) + 1)]
        profiles = {"ES (rigid base)": 1e3 * np.array(p_es["relative_displacement"]),
                    "ESS (integrated)": 1e3 * np.array(p_ess["relative_displacement"]),
                    "RT test (measured)": 1e3 * np.array(d_rt)}
        self._figure(fig.storey_profiles(self.fig_dir / "fig14_peak_displacement.png",
                                         self._title("Peak displacement per storey (Figs. 14-15)"), labels,
                                         profiles, "peak displacement relative to the base [mm]"),
                     "peak displacements", "peak-displacement",
                     "Peak displacement of every storey, relative to the base.")
        rows = []
        for j, label in enumerate(labels):
            acc_es, acc_ess = p_es["absolute_acceleration"][j], p_ess["absolute_acceleration"][j]
            rows.append([label, fmt(acc_es), fmt(acc_ess), fmt(a_rt[j]), fmt(reduction_pct(acc_es, acc_ess), 1, True),
                         fmt(1e3 * p_es["relative_displacement"][j], 2),
                         fmt(1e3 * p_ess["relative_displacement"][j], 2), fmt(1e3 * d_rt[j], 2)])
        self.doc.paragraph("Peak values per storey:")
        self._table("es_vs_ess_storeys", ["DOF", "ES acc [m/s^2]", "ESS acc [m/s^2]", "RT acc [m/s^2]",
                                          "acc reduction ESS vs ES [%]", "ES disp [mm]", "ESS disp [mm]",
                                          "RT disp [mm]"], rows)
        q_es, q_ess = quantities_of(p_es, self.model.es), quantities_of(p_ess, self.model.es)
        red_rows = [[QUANTITIES[k][0], QUANTITIES[k][1], fmt(q_es[k], 4), fmt(q_ess[k], 4),
                     fmt(reduction_pct(q_es[k], q_ess[k]), 1, True)] for k in QUANTITIES]
        self.doc.paragraph("Reductions (Tables 3-4 and the text of sections 4.4-4.6); positive = the soil lowers the "
                           "response:")
        self._table("es_vs_ess_reductions", ["quantity", "unit", "ES", "ESS", "reduction [%]"], red_rows)
        self._paper_paragraph(paper_tables)
        # storey hysteresis of the RT test: the measured floors
        acc = np.column_stack([self._meas(f"a{i}") for i in range(1, len(labels) + 1)])
        disp = np.column_stack([self._meas(f"d{i}") for i in range(1, len(labels) + 1)])
        shear, drift = signals.storey_shear_and_drift(self.model.es.masses, acc, disp, self.model.es.parents)
        loops = [(f"{label}: spring {i + 1}", drift[:, i], shear[:, i]) for i, label in enumerate(labels)]
        self._figure(fig.hysteresis(self.fig_dir / "storey_hysteresis.png",
                                    self._title("Storey hysteresis, RT test"), loops),
                     "storey hysteresis", "storey-hysteresis",
                     "Storey shear (the inertia forces above the spring, -sum m_j a_j, from the measured floor "
                     "accelerations) against the drift (d_i - d_(i-1)) of every spring of the specimen.")

    def _paper_paragraph(self, paper_tables) -> None:
        motion = describe_motion(self.run)
        stage = {v: k for k, v in paper_tables.STAGE_LEVELS.items()}.get(motion.level)
        if not stage or "centro" not in f"{motion.name} {motion.source}".lower():
            return
        t3 = paper_tables.TABLE3_EQUIPMENT_TOP[(stage, "El Centro")]
        t4 = paper_tables.TABLE4_STRUCTURE_TOP[(stage, "El Centro")]
        self.doc.paragraph(
            f"The paper's physical test, El Centro, {stage} stage: equipment top ES {t3['ES']} / ESS {t3['ESS']} m/s^2 "
            f"({paper_tables.reduction_pct(t3['ES'], t3['ESS']):.1f} % lower), structure top ES {t4['ES']} / ESS "
            f"{t4['ESS']} m/s^2 ({paper_tables.reduction_pct(t4['ES'], t4['ESS']):.1f} % lower). Compare trends: see "
            "`rtdsst campaign` for the whole matrix and why the numbers differ.")

    def limits(self) -> None:
        """Table signals against the limits of the config (the drive-quality figures join this table)."""
        lim = self.run.config.limits
        tr = self.run.trace
        self.doc.heading("6. Table limits and drive quality")
        x, v, drive = self._meas("x_table"), self._meas("v_table"), tr.column("command", "drive")
        cmd_t = np.arange(self.n) * tr.dt
        panels = [fig.LimitPanel("table displacement [m]", self.t_meas, x, lim.stroke, "x_table"),
                  fig.LimitPanel("table velocity [m/s]", self.t_meas, v, lim.velocity, "v_table"),
                  fig.LimitPanel("drive [m/s^2]", cmd_t, drive, lim.acceleration, "drive command")]
        self._figure(fig.against_limits(self.fig_dir / "table_limits.png", self._title("Table against its limits"),
                                        panels),
                     "table limits", "table-limits",
                     "Table displacement and velocity against the stroke and velocity limits, and the drive against "
                     "the acceleration limit (dashed: +-limit, config [limits]).")
        rows = []
        for what, values, limit, unit in (("table displacement", x, lim.stroke, "m"),
                                          ("table velocity", v, lim.velocity, "m/s"),
                                          ("drive", drive, lim.acceleration, "m/s^2")):
            peak = float(np.max(np.abs(values)))
            rows.append([what, fmt(peak, 4), fmt(limit, 4), fmt(100.0 * peak / limit, 1), unit])
        rows.append(["steps where a table limit changed the drive",
                     int(np.sum(tr.column("command", "limited") > 0.5)), "-", "-", "steps"])
        self._table("limits", ["quantity", "peak", "limit", "peak / limit [%]", "unit"], rows)

    def timing(self) -> None:
        run = self.run
        lat = run.latency_us
        deadline = run.dt * 1e6
        self.doc.heading("7. Timing of the run")
        finite = lat[np.isfinite(lat)]
        rows = []
        if finite.size:
            q = np.percentile(finite, [50, 90, 99, 99.9])
            rows += [["cycle latency p50 / p90 / p99 / p99.9", " / ".join(f"{v:.0f}" for v in q), "us"],
                     ["cycle latency max", f"{float(np.max(finite)):.0f}", "us"],
                     ["steps with cycle latency > sample time", int(np.sum(finite > deadline)), "steps"]]
        if self.n:
            # sample k applies command k - (the schedule's command hop): older than that is held
            meas_steps = run.trace.column("measurement", "command_step")
            due = np.arange(self.n) - hop_delays(run.config.loop.schedule).command
            held = int(np.sum(meas_steps < due - 0.5))
            rows += [["steps the emulator applied an older (held) command", held, "steps"]]
        s = run.summary
        if s:
            rows += [["late messages (all nodes, summary.json)", s.get("late_total", "-"), "messages"],
                     ["lost messages (all nodes, summary.json)", s.get("lost_total", "-"), "messages"]]
            lat_s = s.get("cycle_latency_us") or {}
            if all(k in lat_s for k in ("p50", "p99", "max")):
                rows.append(["soil's cycle latency (reference sent -> measurement received, summary.json) "
                             "p50 / p99 / max", f"{lat_s['p50']:.0f} / {lat_s['p99']:.0f} / {lat_s['max']:.0f}", "us"])
            if "wall_time_s" in s:
                rows.append(["wall time", fmt(float(s["wall_time_s"]), 2), "s"])
        self._table("timing", ["item", "value", "unit"], rows)
        if run.nodes:
            node_rows = [[n.name, n.state, n.steps, n.late, n.lost, n.held, n.overruns,
                          fmt(n.cycle_max_s * 1e6, 0) if np.isfinite(n.cycle_max_s) else "-"] for n in run.nodes]
            self.doc.paragraph("Each node: its final state (from `summary.json`, else its last heartbeat) and its "
                               "counters from its last heartbeat:")
            self._table("nodes", ["node", "state", "steps", "late", "lost", "held", "overruns", "cycle max [us]"],
                        node_rows)
        if run.config.loop.mode == "lockstep":
            self.doc.paragraph("This run was in lockstep mode: steps wait for their inputs, so the latency is the "
                               "transport round trip, not a real-time deadline miss.")
        self._figure(fig.latency_histogram(self.fig_dir / "timing_latency.png", self._title("Cycle latency"),
                                           lat, deadline),
                     "cycle latency", "latency-histogram",
                     "Cycle latency of every step, log axes; the sample time in red.")


def _zoom(t: np.ndarray, x: np.ndarray) -> tuple[float, float]:
    from rtdsst.report.signals import strongest_window

    return strongest_window(t, x, ZOOM_S)


def _safe(metric, a, b) -> dict:
    try:
        return metric(a, b)
    except ValueError:
        return {}
