"""``rtdsst loop`` applies the compensator's limiter like the split loop: counts by kind, and an abort is a
clear stop (exit 1, the steps before it saved), never a traceback."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np

from rtdsst.loop.trace import LoopTrace


def _loop(tmp_path, on_limit, *extra):
    # lockstep: the limiter's counts do not depend on the wall clock, and 3 s of record take a fraction of 3 s
    toml = tmp_path / f"{on_limit}.toml"
    toml.write_text(f'[limits]\nstroke = 0.01\non_limit = "{on_limit}"\n')
    return subprocess.run([sys.executable, "-m", "rtdsst.cli.main", "loop", str(toml), "--duration", "3",
                           "--mode", "lockstep", *extra],
                          capture_output=True, text=True, timeout=600)


def test_saturated_limits_are_counted_by_kind_and_the_platen_keeps_the_stroke(tmp_path):
    proc = _loop(tmp_path, "saturate", "--out", str(tmp_path / "trace.npz"))
    assert proc.returncode == 0, proc.stderr[-2000:]
    result = json.loads(proc.stdout)
    trace = LoopTrace.load(tmp_path / "trace.npz")
    flags = int(np.count_nonzero(trace.column("command", "limited")))
    assert result["limited"]["limited"] == flags > 0
    assert result["limited"]["limited_stroke"] > 0
    assert sum(v for k, v in result["limited"].items() if k.startswith("limited_")) == flags
    x = trace.column("measurement", "x_table")
    assert np.max(np.abs(x)) <= 0.01 * 1.05


def test_an_abort_stops_the_loop_with_a_message_and_the_steps_before_it(tmp_path):
    proc = _loop(tmp_path, "abort", "--out", str(tmp_path / "trace.npz"))
    assert proc.returncode == 1, proc.stderr[-2000:]
    assert "Traceback" not in proc.stderr
    line = proc.stderr.strip().splitlines()[-1]
    assert line.startswith("rtdsst loop: stopped at step ") and "beyond the table's limits" in line, line
    step = int(line.split("stopped at step ")[1].split(":")[0])
    trace = LoopTrace.load(tmp_path / "trace.npz")
    assert trace.n_steps == step > 0
    assert not np.any(trace.column("command", "limited"))  # none before it
