"""A test of a specimen of its own: a TOML describing it, run split, in one process, simulated and reported.

A lab describes its specimen in ``[structure]`` (any number of storeys, equipment items on
any storey) and, if not every DOF carries an accelerometer, ``[sensors]``. Nothing else
changes: the wire's measurement, the recording and the report carry the specimen's DOFs.
This program runs one such test description (``examples/specimens/*.toml``):

* split into its processes in lockstep and in real time at 1 kHz (``rtdsst-up``),
* in one process (``rtdsst loop``: the reference the split run must equal bit for bit),
* integrated (``rtdsst simulate --system ess-eq``, and ``--system es``: on a rigid base),
* and reports the lockstep run (``rtdsst report``).

It prints the numbers as JSON::

    python examples/specimen_run.py examples/specimens/three_storey.toml [--out DIR] [--duration 2]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path


def _run(argv: list[str]) -> subprocess.CompletedProcess:
    print("$ " + " ".join(argv), file=sys.stderr, flush=True)
    done = subprocess.run(argv, capture_output=True, text=True)
    sys.stderr.write(done.stderr[-2000:])
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(argv[2:4])} failed (exit {done.returncode})")
    return done


def main(argv=None) -> int:
    import numpy as np

    from rtdsst.config import load_config

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("toml", type=Path, help="the test description (a [structure] of its own)")
    parser.add_argument("--out", type=Path, help="where to write the runs (default: a temporary folder)")
    parser.add_argument("--duration", type=float, default=2.0, help="seconds of record (default 2)")
    args = parser.parse_args(argv)
    py = sys.executable
    duration = ["--duration", repr(args.duration)]
    with tempfile.TemporaryDirectory() as scratch:
        folder = args.out or Path(scratch)
        folder.mkdir(parents=True, exist_ok=True)
        runs = {}
        for mode in ("lockstep", "realtime"):
            runs[mode] = folder / mode
            _run([py, "-m", "rtdsst.cli.up", str(args.toml), "--mode", mode, "--rate", "1000", *duration,
                  "--out", str(runs[mode]), "--quiet"])
        in_process = folder / "loop.npz"
        _run([py, "-m", "rtdsst.cli.main", "loop", str(args.toml), "--rate", "1000", *duration,
              "--out", str(in_process)])
        simulated = folder / "simulated.npz"
        _run([py, "-m", "rtdsst.cli.main", "simulate", str(args.toml), "--system", "ess-eq", *duration,
              "--out", str(simulated)])
        rigid = folder / "rigid_base.npz"  # the specimen alone on a rigid base, on a fine step
        _run([py, "-m", "rtdsst.cli.main", "simulate", str(args.toml), "--system", "es", "--dt", "0.0002",
              *duration, "--out", str(rigid)])
        _run([py, "-m", "rtdsst.cli.main", "report", str(runs["lockstep"])])
        split = np.load(runs["lockstep"] / "trace.npz")
        alone = np.load(in_process)
        summaries = {mode: json.loads((path / "summary.json").read_text()) for mode, path in runs.items()}
        report = (runs["lockstep"] / "report.md").read_text()
        labels = load_config(args.toml).structure.labels
        print(json.dumps({
            "measurement_fields": [str(f) for f in split["measurement_fields"]],
            "bit_for_bit": all(np.array_equal(split[c], alone[c]) for c in ("reference", "command", "measurement")),
            "steps": {mode: s["steps"] for mode, s in summaries.items()},
            "n_steps": summaries["lockstep"]["n_steps"],
            "late": {mode: s.get("late_total") for mode, s in summaries.items()},
            "equipment_nrms_pct": {mode: s["comparison"]["ess-eq"]["equipment_top"]["nrms_pct"]
                                   for mode, s in summaries.items()},
            "report": (runs["lockstep"] / "report.md").is_file(),
            "report_names_every_dof": all(f"| {label} |" in report for label in labels),
            "simulated": str(simulated), "rigid_base": str(rigid),
            "lockstep": str(runs["lockstep"]), "realtime": str(runs["realtime"]),
        }))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
