"""``summary.json`` of a split run: counters per process, latency, peaks, errors, J1-J3.

The figures of merit of a loop run are computed here, by :func:`compare` (equipment
and structure top against each integrated solution) and :func:`tracking` (J1-J3 of
the table), from the functions and alignments of :mod:`rtdsst.analysis.metrics`;
``summary.json``, the console, the run report and the compensator study all call
these two, so they print the same numbers for the same run.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from rtdsst.loop.trace import LoopTrace
from rtdsst.models.es import ESModel


def compared(es) -> tuple[tuple[str, str, int], ...]:
    """Response columns compared with the integrated solution: (label, measurement field, ES DOF index).

    ``es``: the specimen (:class:`rtdsst.models.es.ESModel`); its equipment top is its highest
    equipment DOF and its structure top its highest storey (the paper's: a5 and a4).
    """
    equipment, structure = int(es.top_equipment_dof), int(es.top_storey_dof)
    return (("equipment_top", f"a{equipment + 1}", equipment), ("structure_top", f"a{structure + 1}", structure))


def _read_json(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return {}


def _column(path: Path, key: str) -> np.ndarray:
    with np.load(path) as data:  # closed: an NpzFile left to the collector keeps its file open
        return data[key]


def load_trace(run_dir: Path, dt: float, table: str = "emulator") -> LoopTrace | None:
    """The run's histories from the nodes' .npz files (rows every node completed; ``table``: the table node)."""
    try:
        ref, cmd, meas = (_column(run_dir / name, key) for name, key in
                          (("soil.npz", "reference"), ("compensator.npz", "command"), (f"{table}.npz", "measurement")))
    except (OSError, KeyError):
        return None
    n = min(len(ref), len(cmd), len(meas))
    return LoopTrace(dt, ref[:n], cmd[:n], meas[:n])


def cycle_latency_us(run_dir: Path) -> dict:
    """Soil's cycle latency: reference k sent -> measurement k received [us] percentiles."""
    try:
        data = np.load(run_dir / "soil.npz")
        lat = (data["received_ns"] - data["sent_ns"]).astype(float) / 1e3
    except (OSError, KeyError):
        return {}
    lat = lat[lat > 0]
    if lat.size == 0:
        return {}
    q = np.percentile(lat, [50, 90, 99, 99.9])
    return dict(p50=q[0], p90=q[1], p99=q[2], p99_9=q[3], max=float(lat.max()), mean=float(lat.mean()), n=int(lat.size))


def peaks(trace: LoopTrace) -> dict:
    """Peak |value| of every reference and measurement field (SI units)."""
    out = {}
    for channel in ("reference", "measurement"):
        layout = trace.layout(channel)
        rows = getattr(trace, channel)
        for i, f in enumerate(layout.fields):
            if f.name in ("command_step",):
                continue
            peak = float(np.max(np.abs(rows[:, i]))) if rows.size else 0.0
            out[f"{channel}.{f.name}"] = dict(value=peak, unit=f.unit)
    return out


def compare(trace: LoopTrace, solutions: dict, es) -> dict:
    """Peak and NRMS errors of the equipment and structure tops of specimen ``es`` against each integrated solution.

    Measurement row k is compared with integrated sample k + 1
    (:func:`rtdsst.analysis.metrics.align_with_integrated`).
    """
    from rtdsst.analysis.metrics import align_with_integrated, response_errors

    out = {}
    for system, sim in solutions.items():
        errs = {"integrated": system}
        for label, field, dof in compared(es):
            loop, ref = align_with_integrated(trace.column("measurement", field), sim.absolute_acceleration[:, dof])
            errs["samples"] = int(loop.size)
            errs[label] = dict(response_errors(loop, ref), unit="m/s^2")
        out[system] = errs
    return out


def tracking(trace: LoopTrace, lead: int) -> dict:
    """J1 [ms], J2 [%], J3 [%] of the measured table acceleration against the soil's reference.

    Reference row j is the soil's prediction for t_(j + lead); it is compared with
    measurement row j + lead - 1 (:func:`rtdsst.analysis.metrics.loop_tracking`).
    """
    from rtdsst.analysis.metrics import loop_tracking

    m = loop_tracking(trace.column("reference", "u_eq"), trace.column("measurement", "a_table"), trace.dt, lead)
    return dict(j1_ms=m.j1_ms, j2_pct=m.j2_percent, j3_pct=m.j3_percent, lead_samples=int(lead),
                desired="reference.u_eq", achieved="measurement.a_table")


def soil_lead(config, module=None) -> int:
    """Samples ahead of the soil's reference: the blocks module's rule, else the shipped one."""
    from rtdsst.loop import build

    rule = getattr(module, "soil_lead", None) or build.soil_lead
    return int(rule(config))


def limit_counts(nodes: dict) -> dict:
    """Samples a limit changed, per process and kind (its ``limited`` and ``limited_<kind>`` counters).

    Only the processes that changed any; ``{}`` when no limit was hit.
    """
    out = {}
    for name, stats in nodes.items():
        counts = {key: int(value) for key, value in stats.items()
                  if key.startswith("limited") and isinstance(value, (int, float)) and not isinstance(value, bool)}
        if counts.get("limited"):
            out[name] = counts
    return out


def limits_text(limited: dict) -> str:
    """One console clause: ``no sample limited``, or each process's count with its kinds."""
    if not limited:
        return "no sample limited"
    parts = []
    for name, counts in limited.items():
        kinds = ", ".join(f"{key.removeprefix('limited_')} {n}" for key, n in counts.items() if key != "limited" and n)
        parts.append(f"{name} changed {counts['limited']} samples" + (f" ({kinds})" if kinds else ""))
    return "; ".join(parts)


def drive_figures(trace, config) -> dict:
    """The drive's figures against the reference (:func:`rtdsst.analysis.drive_quality.drive_quality`)."""
    from rtdsst.analysis.drive_quality import trace_drive_quality
    from rtdsst.analysis.metrics import MetricError
    from rtdsst.compensation.band import bandwidth_hz

    try:
        return trace_drive_quality(trace, bandwidth_hz(config.compensator, trace.dt), config.table).as_dict()
    except MetricError as exc:  # e.g. a reference identically zero
        return {"unavailable": str(exc)}


def build_summary(run_dir, config, module, names, n_steps: int, ground=None) -> dict:
    """Everything ``rtdsst-up`` reports about a run, as plain data (``ground``: the run's ug, resolved once)."""
    run_dir = Path(run_dir)
    nodes = {}
    for name in names:
        if name == "recorder":
            rec = _read_json(run_dir / "recorder.json")
            nodes[name] = dict(state=rec.get("state", "unknown"), reason=rec.get("reason", ""),
                               messages=sum(rec.get("messages", {}).values()) if rec else 0,
                               late=0, lost=int(sum(rec.get("lost", {}).values())) if rec else 0,
                               file=rec.get("path", ""))
        else:
            nodes[name] = _read_json(run_dir / f"{name}.json") or {"state": "unknown", "late": 0, "lost": 0}
    dt = 1.0 / config.loop.rate
    trace = load_trace(run_dir, dt, config.table.link.node)
    summary = dict(
        n_steps=n_steps,
        steps=trace.n_steps if trace is not None else 0,
        dt=dt,
        mode=config.loop.mode,
        emulator_clock=config.emulator.clock,
        nodes=nodes,
        late_total=int(sum(int(v.get("late", 0)) for v in nodes.values())),
        lost_total=int(sum(int(v.get("lost", 0)) for v in nodes.values())),
        # the loop's own losses: the recorder's dropped taps are completed from the nodes' files
        loop_lost_total=int(sum(int(v.get("lost", 0)) for n, v in nodes.items() if n != "recorder")),
        cycle_latency_us=cycle_latency_us(run_dir),
    )
    summary["limited"] = limit_counts(nodes)
    if trace is not None and trace.n_steps:
        trace.save(run_dir / "trace.npz")
        summary["peaks"] = peaks(trace)
        summary["drive"] = drive_figures(trace, config)
        try:
            summary["tracking"] = tracking(trace, soil_lead(config, module))
        except ValueError as exc:  # e.g. a reference identically zero
            summary["tracking"] = {"unavailable": str(exc)}
        try:
            solutions = module.integrated_solutions(config, ground=ground)
            summary["comparison"] = compare(trace, solutions, ESModel.from_spec(config.structure))
        except Exception as exc:  # the run itself is still reported
            summary["comparison"] = {"unavailable": f"{type(exc).__name__}: {exc}"}
    return summary
