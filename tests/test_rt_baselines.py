"""Smoke test of bench/latency_baselines.py --quick: it runs, stops by itself, writes every case.

No timing thresholds: the numbers depend on the machine and its load.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
BENCH = REPO / "bench" / "latency_baselines.py"


@pytest.mark.slow
def test_quick_baselines_write_valid_json_with_every_case(tmp_path):
    sys.path.insert(0, str(BENCH.parent))
    try:
        import latency_baselines as lb
    finally:
        sys.path.remove(str(BENCH.parent))
    out = tmp_path / "baselines.json"
    env = dict(os.environ, PYTHONPATH=str(REPO / "python") + os.pathsep + os.environ.get("PYTHONPATH", ""))
    run = subprocess.run([sys.executable, str(BENCH), "--quick", "--seconds", "0.2", "--out", str(out)],
                         capture_output=True, text=True, timeout=240, env=env)
    assert run.returncode == 0, run.stdout + run.stderr
    doc = json.loads(out.read_text())
    got = {(c["kind"], c["variant"]) for c in doc["cases"]}
    expected = {("zenoh", v) for v in lb.ZENOH_VARIANTS} | {(k, "") for k in ("udp", "unix", "shm")}
    expected |= {("idle", v) for v in lb.IDLE_VARIANTS}
    assert got == expected
    for case in doc["cases"]:
        assert case["status"] == "ok", case
        pct = case["cycle_us"] if case["kind"] != "idle" else case["lateness_us"]
        assert pct["count"] > 0
        assert 0 <= pct["p50"] <= pct["p90"] <= pct["p99"] <= pct["p99.9"] <= pct["max"]
        if case["kind"] == "idle":
            assert 0.0 <= case["overrun_fraction"] <= case["late_fraction"] <= 1.0
        else:
            assert case["modified_by_every_hop"]  # each of 3 hops adds 1.0 per cycle
            assert case["sent"] >= pct["count"]
    assert doc["meta"]["seconds_per_case"] == 0.2
    assert "late" in doc["meta"]["definitions"]
