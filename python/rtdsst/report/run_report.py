"""``report.md`` of one RTDSST run, with PNG figures and tables.

Sections (paper figure / table numbers in brackets):

1. RT test against the integrated numerical solution of the same test: equipment-top
   (and structure-top) acceleration, peak and NRMS errors [Fig. 10].
2. Reduced against full soil: foundation-centre acceleration [Fig. 6] - only with
   ``full_soil=True`` (the unreduced soil is a sparse solve per step: minutes).
3. Tracking: reference, command and achieved table acceleration, J1-J3.
4. ES (rigid base) against ESS: base shear [Figs. 12-13], peak displacement of every
   storey [Figs. 14-15], peak accelerations with reductions in % [Tables 3-4].
5. Timing: cycle-latency histogram, late steps, per-node counters.

The integrated solutions are driven by the bedrock acceleration ``ug`` the soil node
recorded at every step, so the comparison needs neither the motion file nor the
run's node files.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from rtdsst.report import figures as fig
from rtdsst.report.markdown import fmt, image, make_dir, table, write_text
from rtdsst.report.run_data import RunData, load_run

Progress = Callable[[str, float], None]
REPORT_NAME = "report.md"
FIGURE_DIR = "report-figures"
#: Step of the unreduced-soil simulation [s] (as ``rtdsst simulate --system full``).
FULL_SOIL_DT = 0.005
#: Default length of the full-soil comparison [s]: each step is a sparse solve of the
#: whole soil (about 0.3 s a step for the paper's 23k-DOF mesh on a busy 2-core machine).
FULL_SOIL_DURATION = 10.0


@dataclass(frozen=True)
class ReportResult:
    """What :func:`write_run_report` wrote."""

    path: Path
    figures: tuple[Path, ...]
    tables: dict  # section -> list of rows (as written), for callers and tests


def write_run_report(run_dir, out_dir=None, *, full_soil: bool = False, full_soil_duration: float = FULL_SOIL_DURATION,
                     cache_dir=None, progress: Progress | None = None) -> ReportResult:
    """Write ``report.md`` (and ``report-figures/*.png``) for ``run_dir``.

    Parameters
    ----------
    run_dir : path
        A run directory (``run.mcap`` + ``summary.json``).
    out_dir : path, optional
        Where to write (default: the run directory).
    full_soil : bool
        Also simulate the unreduced soil for the reduced-vs-full comparison.
    full_soil_duration : float
        Compare only the first seconds of the run [s] (0: all of it).
    cache_dir : path, optional
        Model cache (see :mod:`rtdsst.models.pipeline`).
    progress : callable(stage, fraction), optional
    """
    from rtdsst.models.pipeline import build_reduced_model

    report = progress or (lambda stage, fraction: None)
    report("reading the run", 0.0)
    run = load_run(run_dir)
    out = make_dir(Path(out_dir) if out_dir else Path(run_dir))
    fig_dir = make_dir(out / FIGURE_DIR)
    report("building the reduced model", 0.1)
    model = build_reduced_model(run.config, cache_dir=cache_dir, progress=progress)
    report("integrated simulations", 0.3)
    sims = _integrated(run, model)
    builder = _Report(run, out, fig_dir, sims, model)
    builder.header()
    report("RT test vs integrated", 0.5)
    builder.rt_vs_integrated()
    report("reduced vs full soil", 0.55)
    builder.reduced_vs_full(full_soil, full_soil_duration, cache_dir, progress)
    report("tracking", 0.8)
    builder.tracking()
    report("ES vs ESS", 0.85)
    builder.es_vs_ess()
    report("timing", 0.95)
    builder.timing()
    path = write_text(out / REPORT_NAME, "\n".join(builder.lines) + "\n")
    report("report written", 1.0)
    return ReportResult(path, tuple(builder.figures), builder.tables)


def _integrated(run: RunData, model) -> dict:
    from rtdsst.sim.integrated import simulate

    ug = run.trace.column("reference", "ug")
    dt = run.dt
    nonlinear = run.config.emulator.specimen == "nonlinear" and model.es.is_nonlinear
    out = {}
    for system in ("ess-eq", "ess", "es"):
        soil = None if system == "es" else model.soil_block
        out[system] = simulate(system, model.es, ug, dt, soil=soil, dt=dt, nonlinear=nonlinear)
    return out


class _Report:
    """Accumulates the Markdown lines, figures and tables of one report."""

    def __init__(self, run: RunData, out: Path, fig_dir: Path, sims: dict, model):
        self.run, self.out, self.fig_dir, self.sims, self.model = run, out, fig_dir, sims, model
        self.lines: list[str] = []
        self.figures: list[Path] = []
        self.tables: dict = {}
        tr = run.trace
        self.n = tr.n_steps
        self.t_meas = (np.arange(self.n) + 1) * tr.dt  # row k: the end of sample k
        self.labels = list(model.es.labels)
        # The integrated grid has n samples from the n recorded ug values; row k of the
        # measurement is its sample k + 1, so n - 1 rows can be compared.
        self.m = min(self.n, min(r.time.size for r in sims.values()) - 1)
        self.t_cmp = self.t_meas[:self.m]

    # --- helpers ------------------------------------------------------------------------
    def _title(self, what: str) -> str:
        return f"{what} - run {self.run.name}"

    def _figure(self, path: Path, alt: str) -> None:
        self.figures.append(path)
        self.lines += ["", image(alt, path, self.out), ""]

    def _sim(self, system: str, attr: str, col: int | None = None) -> np.ndarray:
        """Integrated samples 1..n (aligned with the measurement rows)."""
        a = getattr(self.sims[system], attr)
        a = a[:, col] if col is not None else a
        return a[1:self.m + 1]

    def _meas(self, name: str) -> np.ndarray:
        """Measured column, rows 0..m-1 (those with an integrated counterpart)."""
        return self.run.trace.column("measurement", name)[:self.m]

    # --- sections -----------------------------------------------------------------------
    def header(self) -> None:
        run, cfg = self.run, self.run.config
        s = run.summary
        info = run.run_info
        self.lines += [f"# RTDSST run report: {run.name}", ""]
        rows = [
            ["run directory", f"`{run.run_dir}`"],
            ["started (UTC)", info.get("start_time_utc", "-")],
            ["host", info.get("host", "-")],
            ["loop", f"{cfg.loop.mode}, {cfg.loop.rate:g} Hz (dt {run.dt * 1e3:g} ms)"],
            ["motion", f"{cfg.motion.source}, level {cfg.motion.level or '-'}, pga {cfg.motion.pga or '-'}, "
                       f"duration {cfg.motion.duration or 'whole record'}"],
            ["recorded steps", f"{self.n} ({self.n * run.dt:.3f} s)" + (f" of {s['n_steps']}" if "n_steps" in s else "")],
            ["compensator", f"{cfg.compensator.method}, feedback gain {cfg.compensator.feedback_gain:g}"],
            ["emulated table", f"delay {cfg.emulator.delay * 1e3:g} ms, gain error {cfg.emulator.gain_error:g}, "
                               f"noise {cfg.emulator.noise_rms:g} m/s^2, specimen {cfg.emulator.specimen}"],
            ["exit code", str(s.get("exit_code", "-"))],
        ]
        self.lines += [table(["item", "value"], rows), ""]
        if run.notes:
            self.lines += ["Notes:", ""] + [f"* {n}" for n in run.notes] + [""]
        self.lines += ["The integrated solutions below are driven by the bedrock acceleration the soil node "
                       "recorded at each step (field `ug` of the reference), on the loop's grid, with the "
                       "reduced soil model of this test (Newmark average acceleration). Measurement row k is "
                       "the response at the end of sample k, compared with integrated sample k + 1.", ""]

    def rt_vs_integrated(self) -> None:
        from rtdsst.analysis.metrics import nrms_error, peak_difference

        tr = self.run.trace
        self.lines += ["## 1. RT test against the integrated numerical solution (paper Fig. 10)", ""]
        rows = []
        for label, field_name, dof in (("equipment top", "a5", 4), ("structure top", "a4", 3)):
            meas = self._meas(field_name)
            for system in ("ess-eq", "ess"):
                ref = self._sim(system, "absolute_acceleration", dof)
                rows.append([label, system, fmt(float(np.max(np.abs(meas)))), fmt(float(np.max(np.abs(ref)))),
                             fmt(_safe(peak_difference, meas, ref), 2, signed=True), fmt(_safe(nrms_error, meas, ref), 2)])
        self.tables["rt_vs_integrated"] = rows
        self.lines += [table(["response", "integrated system", "peak RT [m/s^2]", "peak integrated [m/s^2]",
                              "peak error [%]", "NRMS [%]"], rows), "",
                       "`ess-eq`: the ES driven by the equivalent translation [9] with a perfect table (isolates "
                       "table, compensation and loop delay); `ess`: the coupled ESS [5] with true translation "
                       "and rocking. The paper's test peak was 6.0 % (El Centro), 4.5 % (TianJin) and 3.8 % "
                       "(PerSon) lower than its numerical value (minor stage).", ""]
        panels = [
            fig.Panel("equipment top [m/s^2]", (
                fig.Curve("RT test (measured a5)", self.t_cmp, self._meas("a5")),
                fig.Curve("integrated ESS", self.t_cmp, self._sim("ess", "absolute_acceleration", 4), {"linestyle": "--"}),
                fig.Curve("integrated ESS-eq", self.t_cmp, self._sim("ess-eq", "absolute_acceleration", 4), {"linestyle": ":"}),
            ), "equipment-top absolute acceleration"),
            fig.Panel("structure top [m/s^2]", (
                fig.Curve("RT test (measured a4)", self.t_cmp, self._meas("a4")),
                fig.Curve("integrated ESS", self.t_cmp, self._sim("ess", "absolute_acceleration", 3), {"linestyle": "--"}),
            ), "structure-top (storey 4) absolute acceleration"),
        ]
        self._figure(fig.time_histories(self.fig_dir / "fig10_rt_vs_integrated.png",
                                        self._title("RT test vs integrated numerical (Fig. 10)"), panels),
                     "RT test vs integrated")

    def reduced_vs_full(self, full_soil: bool, duration: float, cache_dir, progress) -> None:
        self.lines += ["## 2. Reduced against full soil: foundation-centre acceleration (paper Fig. 6)", ""]
        if not full_soil:
            self.lines += ["Not computed: the unreduced soil model is a sparse solve of the whole soil at every "
                           "step (about 0.3 s a step for the paper's mesh). Run `rtdsst report RUN_DIR --full-soil` to add it "
                           f"(first {FULL_SOIL_DURATION:g} s by default, `--full-soil-duration S`; the soil model is "
                           "cached after its first build).", ""]
            self.tables["reduced_vs_full"] = []
            return
        from rtdsst.analysis.metrics import nrms_error, peak_difference
        from rtdsst.models.coupling import SoilBlock
        from rtdsst.models.pipeline import load_soil_model
        from rtdsst.sim.integrated import simulate

        ug = self.run.trace.column("reference", "ug")
        if duration and duration > 0:
            ug = ug[: int(np.floor(duration / self.run.dt + 1e-9)) + 1]
        full_block = SoilBlock.full(load_soil_model(self.run.config, cache_dir=cache_dir, progress=progress))
        full = simulate("full", self.model.es, ug, self.run.dt, soil=full_block, dt=FULL_SOIL_DT)
        reduced = simulate("ess", self.model.es, ug, self.run.dt, soil=self.model.soil_block, dt=FULL_SOIL_DT)
        a_red, a_full = reduced.foundation_abs_acc, full.foundation_abs_acc
        rows = [["foundation centre, absolute", fmt(float(np.max(np.abs(a_red)))), fmt(float(np.max(np.abs(a_full)))),
                 fmt(_safe(peak_difference, a_red, a_full), 2, signed=True), fmt(_safe(nrms_error, a_red, a_full), 2)]]
        self.tables["reduced_vs_full"] = rows
        self.lines += [table(["response", f"peak reduced ({self.model.soil_block.n} Ritz) [m/s^2]",
                              f"peak full ({self.model.soil_dofs} DOF) [m/s^2]", "reduced vs full [%]", "NRMS [%]"], rows),
                       "", f"Both on a {FULL_SOIL_DT * 1e3:g} ms step, over the first {(ug.size - 1) * self.run.dt:.2f} s "
                       "of the run. The paper found the reduced model higher by "
                       "2.4 % (minor), 3.7 % (medium) and 11.5 % (major) against its nonlinear full model; "
                       "ours is linear in both, so only the reduction error is seen.", ""]
        panels = [fig.Panel("foundation centre [m/s^2]", (
            fig.Curve(f"reduced soil ({self.model.soil_block.n} Ritz vectors)", reduced.time, a_red),
            fig.Curve(f"full soil ({self.model.soil_dofs} DOF)", full.time, a_full, {"linestyle": "--"}),
        ), "foundation-centre absolute acceleration")]
        self._figure(fig.time_histories(self.fig_dir / "fig6_reduced_vs_full.png",
                                        self._title("Reduced vs full soil (Fig. 6)"), panels), "reduced vs full soil")

    def tracking(self) -> None:
        from rtdsst.analysis.metrics import tracking_metrics

        tr = self.run.trace
        t = tr.time
        ref, drive, achieved = (tr.column("reference", "u_eq"), tr.column("command", "drive"),
                                tr.column("measurement", "a_table"))
        self.lines += ["## 3. Tracking of the table", ""]
        try:
            m = tracking_metrics(ref, achieved, tr.dt)
            j = (m.j1_ms, m.j2_percent, m.j3_percent)
        except ValueError as exc:
            j = (float("nan"),) * 3
            self.lines += [f"Tracking metrics not available: {exc}", ""]
        limited = int(np.sum(tr.column("command", "limited") > 0.5))
        rows = [["J1 delay", fmt(j[0], 2), "ms"], ["J2 NRMS error", fmt(j[1], 2), "%"],
                ["J3 peak error", fmt(j[2], 2), "%"], ["steps where a table limit changed the drive", limited, "steps"],
                ["peak reference u_eq", fmt(float(np.max(np.abs(ref)))), "m/s^2"],
                ["peak achieved a_table", fmt(float(np.max(np.abs(achieved)))), "m/s^2"],
                ["peak drive", fmt(float(np.max(np.abs(drive)))), "m/s^2"]]
        self.tables["tracking"] = rows
        self.lines += [table(["metric", "value", "unit"], rows), "",
                       "J1: delay of the achieved table acceleration behind the reference (cross-correlation); "
                       "J2: 100 * rms(error) / rms(reference); J3: 100 * max|error| / max|reference|.", ""]
        panels = [
            fig.Panel("acceleration [m/s^2]", (
                fig.Curve("reference u_eq (soil)", t, ref),
                fig.Curve("command (drive)", t, drive, {"alpha": 0.7}),
                fig.Curve("achieved table a_table", t, achieved, {"linestyle": "--"}),
            ), "table acceleration"),
            fig.Panel("error [m/s^2]", (fig.Curve("achieved - reference", t, achieved - ref, {"color": "tab:red"}),),
                      "tracking error"),
        ]
        self._figure(fig.time_histories(self.fig_dir / "tracking.png", self._title("Table tracking"), panels),
                     "tracking")

    def es_vs_ess(self) -> None:
        from rtdsst.analysis.campaign import QUANTITIES, peaks_of, quantities_of, reduction_pct
        from rtdsst.report import paper_tables

        es, ess = self.sims["es"], self.sims["ess"]
        n = min(es.time.size, ess.time.size)
        self.lines += ["## 4. ES on a rigid base against ESS (paper Figs. 12-15, Tables 3-4)", "",
                       "ES: the structure on a rigid base driven by the same bedrock motion; ESS: the coupled "
                       "integrated solution; RT: the measured run.", ""]
        # Base shear (Figs. 12-13)
        panels = [fig.Panel("base shear [kN]", (
            fig.Curve("ES (rigid base)", es.time[:n], es.base_shear[:n] / 1e3),
            fig.Curve("ESS (integrated)", ess.time[:n], ess.base_shear[:n] / 1e3, {"linestyle": "--"}),
            fig.Curve("RT test (measured)", self.t_meas, self.run.trace.column("measurement", "base_shear") / 1e3,
                      {"alpha": 0.7}),
        ), "base shear sum m_i a_i")]
        self._figure(fig.time_histories(self.fig_dir / "fig12_base_shear.png",
                                        self._title("Base shear, ES vs ESS (Figs. 12-13)"), panels), "base shear")
        # Peak displacement of every storey (Figs. 14-15)
        p_es, p_ess = peaks_of(es), peaks_of(ess)
        tr = self.run.trace
        d_rt = [float(np.max(np.abs(tr.column("measurement", f"d{i}")))) for i in range(1, len(self.labels) + 1)]
        a_rt = [float(np.max(np.abs(tr.column("measurement", f"a{i}")))) for i in range(1, len(self.labels) + 1)]
        profiles = {"ES (rigid base)": 1e3 * np.array(p_es["relative_displacement"]),
                    "ESS (integrated)": 1e3 * np.array(p_ess["relative_displacement"]),
                    "RT test (measured)": 1e3 * np.array(d_rt)}
        self._figure(fig.storey_profiles(self.fig_dir / "fig14_peak_displacement.png",
                                         self._title("Peak displacement per storey (Figs. 14-15)"), self.labels,
                                         profiles, "peak displacement relative to the base [mm]"),
                     "peak displacements")
        rows = []
        for j, label in enumerate(self.labels):
            rows.append([label, fmt(p_es["absolute_acceleration"][j]), fmt(p_ess["absolute_acceleration"][j]),
                         fmt(a_rt[j]),
                         fmt(reduction_pct(p_es["absolute_acceleration"][j], p_ess["absolute_acceleration"][j]), 1, True),
                         fmt(1e3 * p_es["relative_displacement"][j], 2), fmt(1e3 * p_ess["relative_displacement"][j], 2),
                         fmt(1e3 * d_rt[j], 2)])
        self.tables["es_vs_ess_storeys"] = rows
        self.lines += ["Peak values per storey:", "",
                       table(["DOF", "ES acc [m/s^2]", "ESS acc [m/s^2]", "RT acc [m/s^2]", "acc reduction ESS vs ES [%]",
                              "ES disp [mm]", "ESS disp [mm]", "RT disp [mm]"], rows), ""]
        q_es, q_ess = quantities_of(p_es), quantities_of(p_ess)
        red_rows = [[QUANTITIES[k][0], QUANTITIES[k][1], fmt(q_es[k], 4), fmt(q_ess[k], 4),
                     fmt(reduction_pct(q_es[k], q_ess[k]), 1, True)] for k in QUANTITIES]
        self.tables["es_vs_ess_reductions"] = red_rows
        self.lines += ["Reductions (Tables 3-4 and the text of sections 4.4-4.6); positive = the soil lowers the "
                       "response:", "", table(["quantity", "unit", "ES", "ESS", "reduction [%]"], red_rows), ""]
        stage = {v: k for k, v in paper_tables.STAGE_LEVELS.items()}.get(self.run.config.motion.level)
        if stage and "centro" in self.run.config.motion.source.lower() and not self.run.config.motion.pga:
            t3 = paper_tables.TABLE3_EQUIPMENT_TOP[(stage, "El Centro")]
            t4 = paper_tables.TABLE4_STRUCTURE_TOP[(stage, "El Centro")]
            self.lines += [f"The paper's physical test, El Centro, {stage} stage: equipment top ES {t3['ES']} / ESS "
                           f"{t3['ESS']} m/s^2 ({paper_tables.reduction_pct(t3['ES'], t3['ESS']):.1f} % lower), "
                           f"structure top ES {t4['ES']} / ESS {t4['ESS']} m/s^2 "
                           f"({paper_tables.reduction_pct(t4['ES'], t4['ESS']):.1f} % lower). Compare trends: "
                           "see `rtdsst campaign` for the whole matrix and why the numbers differ.", ""]

    def timing(self) -> None:
        run = self.run
        lat = run.latency_us
        deadline = run.dt * 1e6
        self.lines += ["## 5. Timing of the run", ""]
        finite = lat[np.isfinite(lat)]
        meas_steps = run.trace.column("measurement", "command_step")
        held = int(np.sum(meas_steps < np.arange(run.trace.n_steps) - 0.5))
        rows = []
        if finite.size:
            q = np.percentile(finite, [50, 90, 99, 99.9])
            rows += [["cycle latency p50 / p90 / p99 / p99.9", " / ".join(f"{v:.0f}" for v in q), "us"],
                     ["cycle latency max", f"{float(np.max(finite)):.0f}", "us"],
                     ["steps with cycle latency > sample time", int(np.sum(finite > deadline)), "steps"]]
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
        self.tables["timing"] = rows
        self.lines += [table(["item", "value", "unit"], rows), ""]
        if run.nodes:
            node_rows = [[n.name, n.state, n.steps, n.late, n.lost, n.held, n.overruns,
                          fmt(n.cycle_max_s * 1e6, 0) if np.isfinite(n.cycle_max_s) else "-"] for n in run.nodes]
            self.tables["nodes"] = node_rows
            self.lines += ["Last status of each node:", "",
                           table(["node", "state", "steps", "late", "lost", "held", "overruns", "cycle max [us]"],
                                 node_rows), ""]
        if run.config.loop.mode == "lockstep":
            self.lines += ["This run was in lockstep mode: steps wait for their inputs, so the latency is the "
                           "transport round trip, not a real-time deadline miss.", ""]
        self._figure(fig.latency_histogram(self.fig_dir / "timing_latency.png",
                                           self._title("Cycle latency"), lat, deadline), "cycle latency")


def _safe(metric, a, b) -> float:
    try:
        return float(metric(a, b))
    except ValueError:
        return float("nan")
