"""Smoke run of ``bench/latency.py --quick``: it ends by itself and its JSON has every case and field.

No timing thresholds: the numbers depend on the machine and its load (docs/timing.md).
The lateness statistics are checked against a count made here by hand.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from _bench import load_bench

BENCH = Path(__file__).resolve().parents[1] / "bench" / "latency.py"
PERCENTILES = ("count", "p50", "p90", "p99", "p99.9", "max")


def _bench_module():
    return load_bench("latency")


def test_lateness_stats_counts_late_and_overrun_steps_by_the_period_rule():
    bench = _bench_module()
    period = 1_000_000  # 1 kHz [ns]
    # 0.05 and 0.1 periods are not late (rule: more than 10 %); 0.3, 0.99 late; 1.0, 1.5, 250 overruns
    lateness = np.array([0, 50_000, 100_000, 300_000, 990_000, 1_000_000, 1_500_000, 250_000_000, -5_000])
    stats = bench.lateness_stats(lateness, period)
    assert stats["steps"] == 9
    assert stats["late"] == 5 and stats["overruns"] == 3
    assert stats["late_fraction"] == pytest.approx(5 / 9) and stats["overrun_fraction"] == pytest.approx(3 / 9)
    hist = stats["overrun_histogram"]
    assert hist["[0.1, 0.5) periods"] == 2  # 0.1 itself (not late) and 0.3
    assert hist["[0.5, 1) periods"] == 1 and hist["[1, 2) periods"] == 2 and hist[">= 100 periods"] == 1
    assert stats["lateness_us"]["max"] == pytest.approx(250_000.0)


def test_late_cycles_name_the_part_that_grew(tmp_path):
    """Cycle 4's command transit stalls 400 us and makes step 5 late: the breakdown of the late cycle says so."""
    bench = _bench_module()
    period, n, us = 500_000, 10, 1_000
    k = np.arange(n, dtype=np.int64)
    t = k * period  # every part 10 us, one after the other
    soil_in, soil_done = t - 20 * us, t - 10 * us  # reference k computed before its deadline
    soil_send = t
    comp_in = soil_send + 10 * us
    comp_send = comp_in + 10 * us
    emu_in = comp_send + 10 * us + np.where(k == 4, 390 * us, 0)  # the stall
    emu_send = emu_in + 10 * us
    soil_back = emu_send + 10 * us
    soil_done[5], lateness = soil_done[5] + 40 * us, np.zeros(n, dtype=np.int64)
    lateness[5] = 180 * us
    np.savez(tmp_path / "soil.npz", input_ns=soil_in, computed_ns=soil_done, send_ns=soil_send,
             done_ns=soil_send + us, received_ns=soil_back, lateness_ns=lateness)
    np.savez(tmp_path / "compensator.npz", input_ns=comp_in, send_ns=comp_send, done_ns=comp_send + us)
    np.savez(tmp_path / "emulator.npz", input_ns=emu_in, send_ns=emu_send, done_ns=emu_send + us)
    parts = bench.late_cycle_parts(bench.loop_parts(tmp_path), lateness, period)
    assert parts["late_cycles"] == 1 and parts["cycles"] == n - 1
    assert parts["command transit"]["p50_late"] == pytest.approx(400.0)
    assert parts["command transit"]["p50_all"] == pytest.approx(10.0)
    assert parts["reference transit"]["p50_late"] == pytest.approx(10.0)
    assert parts["soil compute"]["p50_late"] == pytest.approx(50.0)  # reference 5's, after cycle 4
    lateness[5] = 0  # nothing late: only the counts
    parts = bench.late_cycle_parts(bench.loop_parts(tmp_path), lateness, period)
    assert parts == {"late_cycles": 0, "cycles": n - 1}


def test_the_long_ring_shares_the_loops_extra_length_between_its_two_forwarding_hops():
    bench = _bench_module()
    assert bench.long_ring_work_us(229.0, 99.0, 1000.0) == 65.0
    assert bench.long_ring_work_us(90.0, 99.0, 1000.0) == 0.0  # a loop shorter than the ring: no work
    assert bench.long_ring_work_us(2000.0, 100.0, 4096.0) == pytest.approx(0.4 * 1e6 / 4096, abs=0.05)  # fits
    # a first run with 65 us per hop made the cycle 260 us, not 229: 130 us of work added 161 us
    assert bench.long_ring_work_us(229.0, 99.0, 1000.0, tried=(65.0, 260.0)) == pytest.approx(65.0 * 130 / 161,
                                                                                              abs=0.05)
    assert bench.long_ring_work_us(229.0, 99.0, 1000.0, tried=(65.0, 95.0)) == 65.0  # no lengthening seen: as first


@pytest.mark.slow
@pytest.mark.realtime
def test_quick_run_writes_every_case_and_field(tmp_path):
    bench = _bench_module()
    out = tmp_path / "latency.json"
    proc = subprocess.run([sys.executable, str(BENCH), "--quick", "--out", str(out)],
                          capture_output=True, text=True, timeout=600)  # ~90 s model build on an empty cache
    assert out.exists(), proc.stdout + proc.stderr
    doc = json.loads(out.read_text())
    assert doc["meta"]["quick"] is True and doc["meta"]["bound_s"] > 0
    # the built-in test keeps its critical core warm, so do its baselines (same placement)
    assert doc["meta"]["baselines_warm_core"] is True
    (entry,) = doc["rates"]
    assert entry["rate_hz"] == 1000.0
    project = entry["project"]
    assert project["status"] == "ok", project.get("reason")
    for hop in ("soil->compensator", "compensator->emulator", "emulator->soil", "cycle", "soil turnaround"):
        assert set(PERCENTILES) <= set(project["hops_us"][hop]), hop
        assert project["hops_us"][hop]["count"] > 0
    assert project["hops_us"]["cycle"]["count"] == project["steps"] == project["n_steps"]
    late = project["lateness"]
    assert set(PERCENTILES) <= set(late["lateness_us"])
    assert 0.0 <= late["overrun_fraction"] <= late["late_fraction"] <= 1.0
    assert sum(late["overrun_histogram"].values()) >= late["late"]  # late steps are all binned
    for part in ("soil kernel", "soil bookkeeping", "compensator", "emulator", "total"):
        assert set(PERCENTILES) <= set(project["compute"]["per_step_us"][part]), part
    cases = {(b["kind"], b["variant"]) for b in entry["baselines"]}
    assert {kind for kind, _ in cases} == {"zenoh", "udp", "unix", "shm", "idle", "stall", "zenoh-long"}
    assert {("idle", "sleep"), ("idle", "hybrid")} <= cases
    for rec in entry["baselines"]:
        kind = rec["kind"]
        assert rec["status"] == "ok", (kind, rec.get("reason"))
        if kind == "stall":  # the host's gaps, on the same core, as rates
            assert rec["seconds"] > 0 and rec["per_s"][">20us"] >= rec["per_s"][">100us"] >= 0
            assert rec["warm_core"] is True
            continue
        field = "lateness_us" if kind == "idle" else "cycle_us"
        assert set(PERCENTILES) <= set(rec[field]), kind
        assert rec["warm_core"] is True, kind
        if kind != "idle":  # the rings carry the project's payloads
            assert rec["payloads"] == [88, 64, 160], kind  # reference 32 + 7 x 8, command 32 + 4 x 8, ...
    assert "cycle p99 / zenoh ring p99" in entry["ratios"]
    # the ring as long as the loop: the work asked of its two hops, and a cycle at least that much longer
    bare, long = (next(b for b in entry["baselines"] if b["kind"] == k) for k in ("zenoh", "zenoh-long"))
    loop_p50, bare_p50, tuning = project["hops_us"]["cycle"]["p50"], bare["cycle_us"]["p50"], long["tuning_run"]
    assert tuning["work_us_per_hop"] == bench.long_ring_work_us(loop_p50, bare_p50, 1000.0)
    tried = (tuning["work_us_per_hop"], tuning["cycle_p50_us"]) if tuning["cycle_p50_us"] is not None else None
    work = bench.long_ring_work_us(loop_p50, bare_p50, 1000.0, tried)
    assert long["work_us_per_hop"] == work and long["loop_cycle_p50_us"] == loop_p50
    # both forwarding hops do the work (calibrated on its fastest timing, so it never takes less)
    # (how much longer than the bare ring is a measurement the table reports, not a test)
    assert long["cycle_us"]["p50"] >= 2 * work
    assert "cycle p99 / zenoh-long ring p99" in entry["ratios"]
    assert "late fraction - idle hybrid late fraction" in entry["ratios"]
    assert "cycles hit by a host gap > 100 us (loop)" in entry["ratios"]
    # the nodes' own traces: compute, put and transit of every node and hop
    for part in ("soil compute", "compensator compute", "emulator compute", "soil put",
                 "reference transit", "command transit", "measurement transit"):
        assert project["in_loop_us"][part]["count"] == project["steps"], part
    assert project["in_late_cycles_us"]["cycles"] == project["steps"] - 1
    assert "=== 1000 Hz" in proc.stdout


def test_the_stall_probe_sees_a_gap_it_did_not_make():
    # A timer signal whose handler sleeps 3 ms takes the probe's loop away for that long,
    # as the host takes the vCPU: every such gap inside the probe's spin is counted, and
    # measured at least as long as made. (The host adds gaps of its own, up to tens of ms
    # here, so the counts are bounded from below by the gaps made, not from above.)
    import signal

    base = _bench_module().base
    made = []
    handler = signal.signal(signal.SIGALRM, lambda *_: (made.append(time.monotonic()), time.sleep(0.003)))
    t0 = time.monotonic()
    signal.setitimer(signal.ITIMER_REAL, 0.05, 0.1)
    try:
        rec = base.stall_probe(0.45)  # one burst (shorter than STALL_BURST_S), then a rest
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, handler)
    inside = sum(1 for t in made if t - t0 < rec["seconds"] - 0.003)  # wholly within the spin
    assert inside >= 3
    assert round(rec["per_s"][">1000us"] * rec["seconds"]) >= inside
    assert rec["gap_us"]["max"] >= 3000
    assert rec["lost_pct"] >= 100 * inside * 0.003 / rec["seconds"]


def test_put_cost_bench_measures_every_variant():
    """``bench/put_cost.py`` (the put cost quoted in docs/timing.md) runs and reports each variant."""
    script = BENCH.parent / "put_cost.py"
    proc = subprocess.run([sys.executable, str(script), "--puts", "50"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    lines = [line for line in proc.stdout.splitlines() if " put p50 " in line]
    assert [line.split(" put ")[0].strip() for line in lines] == [
        "express, BLOCK", "express, DROP", "batched, BLOCK", "express, bytearray"]
    for line in lines:
        p50, p90, p99 = (float(line.split(tag)[1].split()[0]) for tag in ("p50", "p90", "p99"))
        assert 0.0 < p50 <= p90 <= p99


def test_gap_periodicity_finds_a_periodic_source_among_random_gaps():
    # 300 gaps on a 2 ms grid at 1450 us (jitter +-20 us) and 100 at random phases: the
    # busiest 100 us window of the 2 ms grid holds the periodic ones and a few random
    # ones (100 x 5 %), the 4 ms grid splits them over two phases.
    base = _bench_module().base
    rng = np.random.default_rng(7)
    periodic = [k * 2_000_000 + 1_450_000 + int(j) for k, j in enumerate(rng.uniform(-20_000, 20_000, 300))]
    random = [int(t) for t in rng.uniform(0, 600 * 2_000_000, 100)]
    out = base.gap_periodicity(periodic + random)
    assert 0.75 <= out["2000us"]["share"] <= 0.80
    assert 1370 <= out["2000us"]["phase_us"] <= 1430  # the window [phase, phase + 100 us] holds 1430-1470
    assert out["4000us"]["share"] < 0.5
    assert out["1000us"]["share"] >= 0.75  # 2 ms divides into 1 ms: as concentrated there


def test_gap_periodicity_of_random_gaps_is_about_the_window_share():
    base = _bench_module().base
    rng = np.random.default_rng(3)
    out = base.gap_periodicity([int(t) for t in rng.uniform(0, 10e9, 2000)])
    for rec in out.values():
        assert 0.05 <= rec["share"] <= 0.08  # the window is 5 % wide: a little over 5 % at the busiest


def test_gap_periodicity_window_wraps_round_the_period():
    base = _bench_module().base
    starts = [k * 2_000_000 + (1_990_000 if k % 2 else 2_005_000) for k in range(100)]  # either side of 0
    out = base.gap_periodicity(starts)
    assert out["2000us"]["share"] == 1.0
    assert out["2000us"]["phase_us"] == 1990.0
    assert base.gap_periodicity([])["2000us"] == {"share": 0.0, "phase_us": 0.0}
    with pytest.raises(ValueError, match="window_share"):
        base.gap_periodicity(starts, window_share=1.5)


def test_the_summary_names_the_grid_of_periodic_gaps_and_says_when_there_is_none():
    bench = _bench_module()
    periodic = {"1000us": {"share": 0.9, "phase_us": 450.0}, "2000us": {"share": 0.88, "phase_us": 1450.0},
                "4000us": {"share": 0.45, "phase_us": 1450.0}}
    text = bench._periodic_text(periodic)  # a 2 ms source: as concentrated on 1 ms, split on 4 ms
    assert "on a 2 ms grid: 88 % start within its busiest 5 % (at 1450 us)" in text
    random = {k: {"share": 0.07, "phase_us": 10.0} for k in ("1000us", "2000us", "4000us")}
    assert "no periodic grid" in bench._periodic_text(random)
    assert bench._periodic_text(None) == ""
