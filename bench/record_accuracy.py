"""Accuracy of the real-time loop on many ground motions, none of which anything was tuned on.

For every motion and level, the in-process loop (``rtdsst.loop.reference.run_blocks``,
bit for bit the split run) of the default test is compared with the integrated
``ess-eq`` solution of the same (band-limited) motion: equipment-top (a5) and
structure-top (a4) signed peak error and NRMS [%]; the drive's figures
(``rtdsst.analysis.drive_quality``); the samples any limit changed (the compensator's
acceleration clip and the emulated table's governor); the predicted table demand and
whether ``check_demand`` would refuse the test.

Motions: the package's El Centro, GB 50011 artificial waves of several seeds, sites
and groups (``synth:``), and every record file in ``--records DIR`` (e.g. the project's
test records; never a dependency of the package).

    .venv/bin/python bench/record_accuracy.py [--records DIR] [--levels 8-frequent,8-design]
        [--method idcs] [--noise RMS] [--out bench/results/record_accuracy.json]

``--noise``: the accelerometers' noise (``emulator.noise_rms``, m/s^2 rms) on every run;
default 0.01, a good accelerometer's (about 1 mg over the loop's band): a real table is
never noise-free. ``--noise 0`` for the noise-free loop.

Prints a markdown table (docs/fidelity.md) and writes the JSON. Each synthetic wave is
generated for its level (intensity and level of the wave = those of the test). About
20 s per run on a quiet 2-core machine, plus the wave synthesis.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

#: (site, group, seed) of the artificial waves: every site class, every group, a seed each.
SYNTH_WAVES = (("III", 1, 1), ("III", 1, 2), ("III", 1, 3), ("II", 1, 4), ("II", 2, 5), ("III", 2, 6),
               ("IV", 1, 7), ("I", 1, 8), ("III", 3, 9), ("II", 3, 10))
RECORD_SUFFIXES = (".at2", ".csv", ".txt", ".dat", ".acc")
#: Targets of the loop's error against ess-eq (equipment-top peak 3 %, NRMS 5 %), and of the drive:
#: at most this fraction of its energy above the drive's band.
PEAK_TARGET, NRMS_TARGET = 3.0, 5.0
DRIVE_ENERGY_TARGET = 0.01
#: Sensor noise of every run unless ``--noise`` says otherwise [m/s^2 rms].
DEFAULT_NOISE_RMS = 0.01


def motions(records: Path | None) -> list[tuple[str, str]]:
    """(label, motion.source template) of every motion; ``{intensity}`` and ``{level}`` filled per level."""
    out = [("El Centro (package)", "elcentro")]
    for site, group, seed in SYNTH_WAVES:
        out.append((f"synth {site}/{group} seed {seed}",
                    f"synth:site={site},group={group},intensity={{intensity}},level={{level}},seed={seed}"))
    if records is not None:
        for path in sorted(records.iterdir()):
            if path.suffix.lower() in RECORD_SUFFIXES:
                out.append((path.name, str(path)))
    return out


def run_one(config, model, label: str, source: str, level: str, method: str) -> dict:
    """One motion at one level: the loop against ess-eq, the drive's figures, the limits, the demand."""
    from rtdsst.analysis.drive_quality import trace_drive_quality
    from rtdsst.analysis.table_demand import check_demand, demand_of
    from rtdsst.compensation.band import bandwidth_hz
    from rtdsst.config import replace_in
    from rtdsst.loop import build
    from rtdsst.loop.blocks import LoopBlocks
    from rtdsst.loop.reference import run_blocks
    from rtdsst.loop.summary import compare
    from rtdsst.motion import parse_level
    from rtdsst.safety.kinematics import table_governor
    from rtdsst.sim.integrated import simulate
    from rtdsst.table.model import TableModel

    intensity, name = parse_level(level)
    cfg = replace_in(config, "motion.source", source.format(intensity=intensity, level=name), source="bench")
    cfg = replace_in(cfg, "motion.level", level, source="bench")
    cfg = replace(cfg, compensator=replace(cfg.compensator, method=method))
    t0 = time.perf_counter()
    ug = build.loop_ground_motion(cfg)
    dt = build.loop_dt(cfg)
    sol = simulate("ess-eq", model.es, ug, dt, soil=model.soil_block, dt=dt)
    demand = demand_of(sol, model.state_space.h_bar, model.es.masses, float(np.max(np.abs(ug))),
                       TableModel.from_spec(cfg.table), bandwidth_hz(cfg.compensator, dt))
    refused = check_demand(demand, cfg.limits)
    emulator = build.build_emulator_block(cfg)
    blocks = LoopBlocks(build.build_soil_block(cfg, state_space=model.state_space, ground=ug),
                        build.build_compensator_block(cfg), emulator, dt)
    trace = run_blocks(blocks)
    governor, _table = table_governor(emulator)
    n = trace.n_steps
    cmp = compare(trace, {"ess-eq": sol}, model.es)["ess-eq"]
    errors = {key: {"peak_pct": cmp[label]["peak_error_pct"], "nrms_pct": cmp[label]["nrms_pct"]}
              for key, label in (("equipment", "equipment_top"), ("structure", "structure_top"))}
    drive = trace_drive_quality(trace, cfg.compensator.bandwidth_hz)
    clipped = int(np.sum(trace.column("command", "limited") > 0.5))
    governed = int(governor.n_limited) if governor is not None else 0
    ok = (abs(errors["equipment"]["peak_pct"]) <= PEAK_TARGET and errors["equipment"]["nrms_pct"] <= NRMS_TARGET
          and abs(errors["structure"]["peak_pct"]) <= PEAK_TARGET and errors["structure"]["nrms_pct"] <= NRMS_TARGET
          and clipped == 0 and governed == 0 and drive.energy_above_band <= DRIVE_ENERGY_TARGET)
    return {
        "motion": label, "source": cfg.motion.source, "level": level, "method": method, "steps": n,
        "noise_rms": cfg.emulator.noise_rms,
        "pga": demand.pga, "errors": errors, "drive": drive.as_dict(),
        "limited": {"drive_clipped": clipped, "table_governed": governed},
        "table_peaks": {"x": float(np.max(np.abs(trace.column("measurement", "x_table")))),
                        "v": float(np.max(np.abs(trace.column("measurement", "v_table"))))},
        "demand": demand.as_dict(), "refused": refused, "within_targets": ok,
        "seconds": time.perf_counter() - t0,
    }


def markdown(rows: list[dict]) -> str:
    head = ("| motion | level | PGA [m/s^2] | equipment peak / NRMS [%] | structure peak / NRMS [%] | "
            "drive / ref peak | drive energy > 40 Hz [%] | largest step [m/s^2] | stroke needed [m] | "
            "limited | targets |")
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for r in rows:
        e, s, d = r["errors"]["equipment"], r["errors"]["structure"], r["drive"]
        limited = r["limited"]["drive_clipped"] + r["limited"]["table_governed"]
        verdict = "ok" if r["within_targets"] else "**no**"
        if r["refused"]:
            verdict += " (refused: demand)"
        lines.append(
            f"| {r['motion']} | {r['level']} | {r['pga']:.2f} | {e['peak_pct']:+.2f} / {e['nrms_pct']:.2f} | "
            f"{s['peak_pct']:+.2f} / {s['nrms_pct']:.2f} | {d['peak_ratio']:.2f} | "
            f"{100 * d['energy_above_band']:.3f} | {d['max_step']:.3g} | {r['demand']['stroke']:.3f} | "
            f"{limited} | {verdict} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--records", type=Path, help="directory of record files to add (AT2, CSV, ...)")
    parser.add_argument("--levels", default="8-frequent,8-design", help="comma-separated GB 50011 levels")
    parser.add_argument("--method", default="idcs", help="compensator (default idcs)")
    parser.add_argument("--only", help="comma-separated motion labels to run (default all)")
    parser.add_argument("--stroke", type=float, help="limits.stroke [m] of the table (default: the config's)")
    parser.add_argument("--noise", type=float, default=DEFAULT_NOISE_RMS,
                        help=f"emulator.noise_rms [m/s^2] on every accelerometer (default {DEFAULT_NOISE_RMS})")
    parser.add_argument("--out", type=Path, default=Path("bench/results/record_accuracy.json"))
    args = parser.parse_args(argv)

    from rtdsst.config import load_config, replace_in
    from rtdsst.loop import build

    config = load_config(None)
    if args.stroke is not None:
        config = replace_in(config, "limits.stroke", args.stroke, source="--stroke")
    config = replace_in(config, "emulator.noise_rms", args.noise, source="--noise")
    model = build.build_reduced_model_cached(config)
    chosen = motions(args.records)
    if args.only:
        wanted = {w.strip() for w in args.only.split(",")}
        chosen = [m for m in chosen if m[0] in wanted]
    levels = [lv.strip() for lv in args.levels.split(",") if lv.strip()]
    rows = []
    for level in levels:
        for label, source in chosen:
            row = run_one(config, model, label, source, level, args.method)
            rows.append(row)
            e, s = row["errors"]["equipment"], row["errors"]["structure"]
            print(f"{label:<32} {level:<11} equipment {e['peak_pct']:+6.2f} / {e['nrms_pct']:5.2f} %  structure "
                  f"{s['peak_pct']:+6.2f} / {s['nrms_pct']:5.2f} %  drive x{row['drive']['peak_ratio']:.2f}  limited "
                  f"{row['limited']}  {'ok' if row['within_targets'] else 'NOT within targets'}  "
                  f"({row['seconds']:.0f} s)", file=sys.stderr, flush=True)
    table = markdown(rows)
    print(table)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    summary = {"runs": len(rows), "within_targets": sum(r["within_targets"] for r in rows),
               "targets": {"peak_pct": PEAK_TARGET, "nrms_pct": NRMS_TARGET, "limited": 0,
                           "drive_energy_above_band": DRIVE_ENERGY_TARGET},
               "method": args.method, "levels": levels, "stroke_m": config.limits.stroke,
               "noise_rms": config.emulator.noise_rms}
    args.out.write_text(json.dumps({"summary": summary, "rows": rows, "markdown": table}, indent=2) + "\n")
    print(f"written {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
