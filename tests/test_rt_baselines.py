"""Smoke test of bench/latency_baselines.py --quick: it runs, stops by itself, writes every case.

No timing thresholds: the numbers depend on the machine and its load.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
BENCH = REPO / "bench" / "latency_baselines.py"


def _bench_module():
    sys.path.insert(0, str(BENCH.parent))
    try:
        import latency_baselines
    finally:
        sys.path.remove(str(BENCH.parent))
    return latency_baselines


def test_full_plan_covers_every_kind_rate_and_placement_without_spinning_fifo():
    lb = _bench_module()
    cases = lb.plan_cases(False)
    for placement in ("unpinned", "core", "core-fifo"):
        for rate in lb.RATES:
            kinds = {(c[1], c[2]) for c in cases if c[3] == rate and c[4] == placement}
            assert {("zenoh", lb.ZENOH_RATE_SWEEP), ("udp", ""), ("unix", ""), ("shm", "")} <= kinds
            assert {("idle", v) for v in lb.IDLE_VARIANTS} <= kinds
    assert len(cases) == len(set(cases))
    with pytest.raises(ValueError, match="ring kind"):
        lb.ring("carrier-pigeon", 1000.0, 0.1)
    for work in (-1.0, 1000.0, float("nan")):  # a forwarding hop's work must fit the period
        with pytest.raises(ValueError, match="ring work per hop"):
            lb.ring("udp", 1000.0, 0.1, work_us=work)


def test_a_hops_work_is_done_not_waited_for():
    """The work is a count of iterations: the ones not done before a pause of the process are done after it,
    as real compute would (a spin on the clock to the work's length would end with the pause instead).

    Both arms in this run, on the same loop count: the work's own cost is the least CPU time of uninterrupted
    runs before and after, so neither the calibration's accuracy nor the host's load enters the comparison (a
    process waiting for a busy core loses wall time, not CPU time).
    """
    import signal

    lb = _bench_module()
    assert lb.work_loops(0) == 0
    loops = lb.work_loops(2_000_000)  # 2 ms of work, calibrated on an uninterrupted run

    def cpu_time() -> int:
        t = time.thread_time_ns()
        lb.busy_work(loops)
        return time.thread_time_ns() - t

    alone = min(cpu_time() for _ in range(5))
    pause_ns = max(5_000_000, 2 * alone)  # a "host gap" longer than the work: a spin on the clock ends with it
    pauses = []  # (the pause came inside busy_work, its start, its end)

    def pause(_signum, frame):
        start = time.perf_counter_ns()
        time.sleep(pause_ns * 1e-9)
        pauses.append((frame is not None and frame.f_code is lb.busy_work.__code__, start, time.perf_counter_ns()))

    handler = signal.signal(signal.SIGALRM, pause)
    try:
        signal.setitimer(signal.ITIMER_REAL, alone * 0.125e-9)  # an eighth of the way into the work
        lb.busy_work(loops)
        done = time.perf_counter_ns()
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, handler)
    alone = min([alone] + [cpu_time() for _ in range(5)])
    assert [inside for inside, _, _ in pauses] == [True], "the pause did not come inside the work"
    _, start, end = pauses[0]
    assert end - start >= pause_ns
    # the iterations left at the pause (about seven eighths) take after it at least their CPU time (a wait for
    # the core only lengthens it); a spin on the clock would end as soon as the pause did (~15 us)
    assert done - end >= alone / 4, (done - end, alone)


def test_ratios_divide_the_zenoh_percentiles_by_the_floors():
    lb = _bench_module()

    def rec(kind, variant, p50, p99):
        return {"kind": kind, "variant": variant, "placement": "core", "rate_hz": 1000.0, "status": "ok",
                "cycle_us": {"p50": p50, "p99": p99}}

    rows = lb.ratios([rec("zenoh", lb.ZENOH_RATE_SWEEP, 300.0, 900.0), rec("udp", "", 60.0, 300.0),
                      rec("unix", "", 100.0, 450.0), rec("zenoh", "default-tcp", 1.0, 1.0)])
    assert rows == [{"placement": "core", "rate_hz": 1000.0, "zenoh/udp p50": 5.0, "zenoh/udp p99": 3.0,
                     "zenoh/unix p50": 3.0, "zenoh/unix p99": 2.0}]


@pytest.mark.slow
@pytest.mark.realtime
def test_quick_baselines_write_valid_json_with_every_case(tmp_path):
    lb = _bench_module()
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
