"""A whole test on a soil another FE program exported: the files, a test description naming them, a run.

A lab that models its site elsewhere writes its soil's stiffness and mass matrices and a DOF
map (here the layered shear column of ``soil_from_matrices.py`` stands in for those files),
then names them in the test description::

    [soil]
    source = "files"
    [soil.files]
    stiffness = "column_K.mtx"    # relative to this TOML's folder
    mass = "column_M.mtx"
    dof_map = "column.toml"       # dof_h, dof_phi and the x translations

This program writes the files and that TOML, runs the test split into its processes in
lockstep and in real time at 1 kHz (``rtdsst-up``: the table is the emulator), the loop in
one process (``rtdsst loop``: the split lockstep run equals it bit for bit), the
integration (``rtdsst simulate``, ESS-eq) and reports the run (``rtdsst report``). It
prints the run's numbers as JSON::

    python examples/soil_files_run.py [--out DIR] [--duration 2]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from soil_from_matrices import export

TEST_TOML = """\
# The paper's equipment-structure on a soil exported by another FE program.
[meta]
name = "column-soil"
description = "ESS on a 30 m shear column read from Matrix Market files"

[soil]
source = "files"
damping_ratio = 0.05                 # Rayleigh (the files hold no damping matrix)
rayleigh_frequencies = [1.0, 10.0]   # Hz

[soil.files]
stiffness = "column_K.mtx"
mass = "column_M.mtx"
dof_map = "column.toml"

[reduction]
n_vectors = {vectors}

[motion]
duration = {duration}
"""


def write_test(folder: Path, duration: float, vectors: int) -> Path:
    """The exported files and the test description that names them."""
    export(folder)
    path = folder / "column_test.toml"
    path.write_text(TEST_TOML.format(duration=duration, vectors=vectors))
    return path


def _run(argv: list[str]) -> subprocess.CompletedProcess:
    print("$ " + " ".join(argv), file=sys.stderr, flush=True)
    done = subprocess.run(argv, capture_output=True, text=True)
    sys.stderr.write(done.stderr[-2000:])
    if done.returncode != 0:
        raise SystemExit(f"{argv[2]} failed (exit {done.returncode})")
    return done


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, help="where to write the files and the run (default: a temporary folder)")
    parser.add_argument("--duration", type=float, default=2.0, help="seconds of record (default 2)")
    parser.add_argument("--vectors", type=int, default=16, help="Ritz vectors (default 16)")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as scratch:
        folder = args.out or Path(scratch)
        folder.mkdir(parents=True, exist_ok=True)
        toml = write_test(folder, args.duration, args.vectors)
        py = sys.executable
        model = json.loads(_run([py, "-m", "rtdsst.cli.main", "model", "build", str(toml), "--json"]).stdout)
        run_dir = folder / "run"
        _run([py, "-m", "rtdsst.cli.up", str(toml), "--mode", "lockstep", "--out", str(run_dir), "--quiet"])
        realtime_dir = folder / "realtime"
        _run([py, "-m", "rtdsst.cli.up", str(toml), "--mode", "realtime", "--rate", "1000", "--out", str(realtime_dir),
              "--quiet"])
        in_process = folder / "loop.npz"
        _run([py, "-m", "rtdsst.cli.main", "loop", str(toml), "--out", str(in_process)])
        simulated = folder / "simulated.npz"
        _run([py, "-m", "rtdsst.cli.main", "simulate", str(toml), "--system", "ess-eq", "--out", str(simulated)])
        _run([py, "-m", "rtdsst.cli.main", "report", str(run_dir)])
        summary = json.loads((run_dir / "summary.json").read_text())
        realtime = json.loads((realtime_dir / "summary.json").read_text())
        split, alone = np.load(run_dir / "trace.npz"), np.load(in_process)
        print(json.dumps({"toml": str(toml), "soil_frequencies_hz": model["soil_frequencies_hz"][:3],
                          "soil_dofs": model["soil_dofs"], "ritz_vectors": model["ritz_vectors"],
                          "steps": summary["steps"], "n_steps": summary["n_steps"],
                          "realtime_steps": realtime["steps"],
                          "bit_for_bit": all(np.array_equal(split[c], alone[c])
                                             for c in ("reference", "command", "measurement")),
                          "report": (run_dir / "report.md").is_file(), "simulated": simulated.is_file()}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
