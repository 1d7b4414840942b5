"""Latency of the project's real loop (soil, compensator, emulator, recorder) beside the machine's baselines.

For each rate (default 500, 1000, 2000 and 4096 Hz) one run of the real
processes, ``rtdsst-up --mode realtime --rate R --duration SECONDS --quiet`` with
the recorder on (its MCAP holds every message's send time), then, in the same
run of this bench and under the same placement, the baselines of
``bench/latency_baselines.py``: the bare three-process Zenoh ring (``tuned-unix``,
the project's transport settings), the UDP and unix-datagram socket rings, the
shared-memory ring (the floor), the idle periodic loop (``sleep`` wait: the
machine's own lateness) and the stall probe (a busy loop on the critical core that
counts the gaps the host takes from it, at most :data:`STALL_SECONDS` per rate; the
share of cycles such a gap falls into is its rate times the cycle's length, in the
ratios as ``cycles hit by a host gap > 100 us``). Last, ``zenoh-long``: the same Zenoh
ring with busy work in its two forwarding hops, enough to make its cycle p50 as long
as the loop's just measured (:func:`long_ring_work_us`; the work is tuned on a short
first run of :data:`LONG_RING_TUNE_S`, since it runs slower in the ring than alone). It has the loop's exposure to
the host's gaps without the loop's software: a loop whose p99 equals that ring's adds
no tail of its own, and only a shorter cycle would lower it.

What is measured on the project's loop (all processes on one host, so the
``time.time_ns()`` stamps of different processes are comparable):

* hops, from the send-time headers (``send_time_ns``) in ``run.mcap`` and the
  soil's own receive times (``soil.npz``): ``soil->compensator`` = command k sent -
  reference k sent (transport + compensator step); ``compensator->emulator`` =
  measurement k sent - command k sent (transport + emulator step);
  ``emulator->soil`` = measurement k received by the soil - sent (transport);
  ``cycle`` = the sum: reference k sent -> measurement k back at the soil;
  ``soil turnaround`` = reference k+1 sent - the later of measurement k received
  and deadline k+1 (soil kernel + bookkeeping + the wake-up when it slept).
  Percentiles p50/p90/p99/p99.9 and max [us] from :class:`rtdsst.rt.LatencyHistogram`
  (a percentile is its bin's upper edge, at most 6.25 % high; max exact).
* lateness of step k: reference k sent - its deadline ``t0 + k dt`` (t0 from the
  START message in the MCAP). *Late*: more than 10 % of the period (the idle
  loop's rule); *overrun*: one period or more. The histogram of overruns counts
  late steps by lateness in periods. The nodes' own counters (``summary.json``;
  the soil counts any lateness > 0 as late) are copied too. The soil never skips
  steps, so once behind it stays behind: ``elapsed_s`` vs ``simulated_s``.
* compute per step, in this process (the nodes do not record it): the blocks of
  the run's own ``config.json`` built with :mod:`rtdsst.loop.build` and each call
  timed with ``perf_counter_ns`` over the run's steps: soil kernel
  (``step_measured``: the interface load, the stepper and the row in one kernel call), soil
  bookkeeping (divergence check + wire pack), compensator
  (``step`` + command limiter + check + pack), emulator (``step`` + pack).

The baseline rings carry the project's payloads (80, 64 and 160 bytes on the three
hops: reference, command, measurement). Under ``core-fifo`` the shared-memory ring
(a spinner, refused under FIFO) runs on the same core with SCHED_OTHER (``core``).
The idle loop runs twice, with the ``sleep`` and the ``hybrid`` wait: the soil's
deadline wait is ``hybrid`` under FIFO (``realtime.pacer = "auto"``), and its late
fraction is compared with the idle loop that waits the same way.

Placement: ``--placement config`` (default) uses the test description's
``[realtime]`` settings for the loop (built-in: unpinned, SCHED_OTHER) and the
matching baseline placement; ``unpinned``, ``core`` or ``core-fifo`` replace them
for both (``core-fifo``: the last core, SCHED_FIFO 10, mlockall, slack 1 us).

``--udp``: per rate, the same loop again with the table behind the UDP link node and the
reference controller program on this host (one run per link clock), placed as a target of
its own (``rtdsst.link.controller.target_placement``) with a watchdog of
:data:`LINK_WATCHDOG_S`: its cycle beside the emulator's (the link's hop is the controller's
reply over loopback UDP), the link's holds and what ended a run that failed.

Bound: every subprocess has a timeout. Per rate: the project run at most
``90 + 4 * seconds`` s (then SIGINT, 20 s for its safe stop, then SIGKILL), the
in-process compute timing at most ``MAX_COMPUTE_STEPS`` steps, each of the eight
baseline cases at most ``seconds + 25`` s (then killed), and the long ring's tuning
run at most 27 s. Total at most about ``n_rates * (355 + 12 * seconds)`` s
(:func:`total_bound_s`, printed at the start; the in-process model build, ~2-3 s per
rate, has no timeout of its own); typically ``n_rates * (25 + 8 * seconds)`` s
(``--seconds 20``: 12 min). ``--quick`` (CI smoke): 1000 Hz only, 1 s of loop and
0.3 s per baseline, 20-30 s here, bounded by 358 s.

Usage::

    python bench/latency.py [--seconds 10] [--rates 500 1000 2000 4096] [--quick] [--udp [rtdsst|controller ...]]
                            [--config TEST.toml | --placement unpinned|core|core-fifo|core-fifo-flat]
                            [--out bench/results/latency.json]
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

try:
    import rtdsst  # noqa: F401
except ImportError:  # running from a checkout without an install
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "python"))

sys.path.insert(0, str(Path(__file__).resolve().parent))  # bench/ itself: the baselines module

import latency_baselines as base  # noqa: E402
from rtdsst.bridge import wire  # noqa: E402
from rtdsst.config.schema import RealtimeSpec  # noqa: E402
from rtdsst.json_io import json_default  # noqa: E402
from rtdsst.rt import LatencyHistogram, apply_off_critical  # noqa: E402

RATES = (500.0, 1000.0, 2000.0, 4096.0)
HOPS = ("soil->compensator", "compensator->emulator", "emulator->soil", "cycle", "soil turnaround")
COMPUTE_PARTS = ("soil kernel", "soil bookkeeping", "compensator", "emulator")
BASELINE_CASES = (("zenoh", base.ZENOH_RATE_SWEEP), ("udp", ""), ("unix", ""), ("shm", ""), ("idle", "sleep"),
                  ("idle", "hybrid"), ("stall", ""))
#: The ring as long as the loop: its kind in the records, and the most work per hop (share of the period).
LONG_RING = "zenoh-long"
LONG_RING_MAX_WORK = 0.4
LONG_RING_TUNE_S = 2.0
#: Longest spin of the stall probe per rate [s]: the host's gap rate, not the rate's.
STALL_SECONDS = 5.0
#: Payload of each hop of the baseline rings: the project's reference, command and measurement [bytes].
PROJECT_PAYLOADS = tuple(wire.CHANNELS[ch].layout.size for ch in ("reference", "command", "measurement"))
LATE_FRACTION = 0.1  # of the period: the idle loop's (Pacer's) rule
#: Edges of the overrun histogram, lateness in periods: [0.1, 0.5), [0.5, 1), ..., [100, inf).
OVERRUN_EDGES = (0.1, 0.5, 1.0, 2.0, 5.0, 10.0, 100.0)
UP_START_BOUND_S = 60.0  # model build + handshake of the four processes
UP_SLACK_S = 30.0  # summary (integrated solutions), recorder close, shutdown
UP_STOP_GRACE_S = 20.0  # after SIGINT: the safe stop of rtdsst-up
MAX_COMPUTE_STEPS = 20000


# ---------------------------------------------------------------------------
# The project's loop: one rtdsst-up run
# ---------------------------------------------------------------------------


def up_timeout_s(seconds: float) -> float:
    """Longest wall time granted to one ``rtdsst-up`` run of ``seconds`` of loop [s].

    The loop may run slower than real time when it falls behind (it never skips),
    hence 4 x the duration.
    """
    return UP_START_BOUND_S + UP_SLACK_S + 4.0 * seconds


def run_up(rate_hz: float, seconds: float, run_dir: Path, config: str | None = None) -> dict:
    """Run ``rtdsst-up`` once (realtime, recorder on) into ``run_dir``; returns exit code and wall time."""
    cmd = [sys.executable, "-m", "rtdsst.cli.up", "--mode", "realtime", "--rate", f"{rate_hz:g}",
           "--duration", f"{seconds:g}", "--out", str(run_dir), "--quiet",
           "--start-timeout", f"{UP_START_BOUND_S:g}", "--timeout", "10"]
    if config:
        cmd.insert(3, config)
    t = time.monotonic()
    log = open(run_dir.parent / f"{run_dir.name}.log", "wb")
    # rtdsst-up and its nodes start from a fresh placement (all CPUs), not the orchestrator's:
    # the nodes then apply the test description's [realtime] settings themselves.
    own = os.sched_getaffinity(0)
    os.sched_setaffinity(0, set(base._ALL_CPUS))
    try:
        proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT)
    finally:
        os.sched_setaffinity(0, own)
        log.close()
    timed_out = False
    try:
        code = proc.wait(timeout=up_timeout_s(seconds))
    except subprocess.TimeoutExpired:
        timed_out = True
        proc.send_signal(signal.SIGINT)  # rtdsst-up's safe stop; its nodes follow it
        try:
            code = proc.wait(timeout=UP_STOP_GRACE_S)
        except subprocess.TimeoutExpired:
            proc.kill()  # our own child, by its handle
            code = proc.wait(timeout=10)
    tail = (run_dir.parent / f"{run_dir.name}.log").read_text(errors="replace").strip().splitlines()[-6:]
    return {"exit_code": code, "timed_out": timed_out, "wall_s": round(time.monotonic() - t, 2), "log_tail": tail}


def _by_step(topic, n: int) -> np.ndarray:
    """Send time [ns] of each step 0..n-1 on a recorded topic; -1 where the recorder has none."""
    out = np.full(n, -1, dtype=np.int64)
    steps = topic.steps.astype(np.int64)
    keep = (steps >= 0) & (steps < n)
    out[steps[keep]] = topic.send_time_ns[keep]
    return out


def _percentiles(values_ns: np.ndarray) -> dict:
    hist = LatencyHistogram()
    hist.record_many(values_ns)
    return hist.summary_us()


def lateness_stats(lateness_ns: np.ndarray, period_ns: int) -> dict:
    """Late and overrun fractions and the overrun histogram of the per-step lateness [ns]."""
    n = int(lateness_ns.size)
    in_periods = lateness_ns / period_ns
    edges = OVERRUN_EDGES + (np.inf,)
    bins = {}
    for lo, hi in zip(edges[:-1], edges[1:]):
        label = f"[{lo:g}, {hi:g}) periods" if np.isfinite(hi) else f">= {lo:g} periods"
        bins[label] = int(np.count_nonzero((in_periods >= lo) & (in_periods < hi)))
    late = int(np.count_nonzero(lateness_ns > LATE_FRACTION * period_ns))
    overruns = int(np.count_nonzero(lateness_ns >= period_ns))
    return {
        "steps": n, "late": late, "overruns": overruns,
        "late_fraction": late / n if n else 0.0, "overrun_fraction": overruns / n if n else 0.0,
        "late_threshold_us": LATE_FRACTION * period_ns / 1e3,
        "lateness_us": _percentiles(np.maximum(lateness_ns, 0)),
        "overrun_histogram": bins,
    }


def analyse_run(run_dir: Path, rate_hz: float) -> dict:
    """Hops, cycle, lateness and node counters of one finished ``rtdsst-up`` run directory."""
    from rtdsst.recording.reader import read_run

    period_ns = int(round(1e9 / rate_hz))
    summary = json.loads((run_dir / "summary.json").read_text())
    soil = np.load(run_dir / "soil.npz")
    ref_sent, meas_back = soil["sent_ns"].astype(np.int64), soil["received_ns"].astype(np.int64)
    n = int(ref_sent.size)
    rec = read_run(run_dir / "run.mcap")
    cmd_sent = _by_step(rec.by_layout("command"), n)
    meas_sent = _by_step(rec.by_layout("measurement"), n)
    control = rec.by_layout("control")
    starts = control.sample_time_ns[control.fields["code"] == 1.0]  # wire.ControlCode.START: sample time = t0
    t0 = int(starts[0]) if starts.size else int(np.min(ref_sent - np.arange(n) * period_ns))
    ok = (cmd_sent > 0) & (meas_sent > 0) & (meas_back > 0)
    deadline_next = t0 + (np.arange(1, n) * period_ns)
    hops = {
        "soil->compensator": (cmd_sent - ref_sent)[ok],
        "compensator->emulator": (meas_sent - cmd_sent)[ok],
        "emulator->soil": (meas_back - meas_sent)[ok],
        "cycle": (meas_back - ref_sent)[meas_back > 0],
        "soil turnaround": ref_sent[1:] - np.maximum(meas_back[:-1], deadline_next),
    }
    if "lateness_ns" in soil.files:  # the soil's own deadlines (they move on after an overrun)
        lateness = soil["lateness_ns"].astype(np.int64)[1:]  # step 0 waits for START's t0
    else:  # older runs: against the START grid
        lateness = ref_sent - (t0 + np.arange(n) * period_ns)
    nodes = summary.get("nodes", {})
    parts = loop_parts(run_dir)
    return {
        "steps": n, "n_steps": summary.get("n_steps"), "recorded_complete": int(np.count_nonzero(ok)),
        "hops_us": {name: _percentiles(v) for name, v in hops.items()},
        "in_loop_us": {name: _percentiles(v) for name, v in parts.items()},
        "in_late_cycles_us": late_cycle_parts(parts, soil["lateness_ns"] if "lateness_ns" in soil.files else None,
                                              period_ns),
        "lateness": lateness_stats(lateness, period_ns),
        "node_counters": {name: {k: v.get(k) for k in ("steps", "late", "lost", "held", "overruns", "state")}
                          for name, v in nodes.items()},
        "lost_total": summary.get("lost_total"),
        "pacer": {k: v for k, v in (nodes.get("soil", {}).get("pacer") or {}).items() if k != "lateness_us"},
        "soil_elapsed_s": nodes.get("soil", {}).get("elapsed_s"),
        "achieved_rate_hz": _achieved_rate(nodes.get("soil", {})),
        "simulated_s": nodes.get("soil", {}).get("simulated_s"),
        "summary_cycle_latency_us": summary.get("cycle_latency_us"),
        "message_bytes": _message_bytes(),
    }


def late_cycle_parts(parts: dict, lateness_ns, period_ns: int) -> dict:
    """What grows in the cycles that make the soil's next step late: each part's p50 there and overall [us].

    ``parts`` from :func:`loop_parts`, ``lateness_ns`` the soil's per-step lateness.
    Cycle k's parts (reference k out -> measurement k in -> reference k + 1 computed)
    decide whether step k + 1 is late (lateness > 10 % of the period). One part far
    above its usual value points at that node or hop; all of them a little higher
    points at the machine (the host's stalls slow every process alike).
    """
    if not parts or lateness_ns is None:
        return {}
    lateness = np.asarray(lateness_ns, dtype=np.int64)
    n = min(min(v.size for v in parts.values()), lateness.size) - 1
    late = lateness[1:n + 1] > LATE_FRACTION * period_ns  # step k + 1 late: cycle k's doing
    out = {"late_cycles": int(np.count_nonzero(late)), "cycles": int(n)}
    if not late.any():
        return out
    for name, v in parts.items():
        # the soil's compute that follows cycle k is reference k + 1's
        v = (v[1:n + 1] if name == "soil compute" else v[:n]) / 1e3
        out[name] = {"p50_all": float(np.median(v)), "p50_late": float(np.median(v[late])),
                     "p90_late": float(np.percentile(v[late], 90))}
    return out


def loop_parts(run_dir: Path) -> dict:
    """Per-node compute and put time and the transit of each hop of every step, from the nodes' own traces [ns].

    compute: inputs received -> output stamped (the soil: -> reference k computed from
    measurement k - 1, before its deadline wait); put: the Zenoh put call; transit: the
    sender's send stamp -> the receiver's inputs-received stamp (transport, wake-up and
    the receive path).
    """
    try:
        s, c, e = (np.load(run_dir / f"{name}.npz") for name in ("soil", "compensator", "emulator"))
    except (OSError, ValueError):
        return {}
    if not all("input_ns" in z.files for z in (s, c, e)):
        return {}
    n = min(len(s["send_ns"]), len(c["send_ns"]), len(e["send_ns"]))
    if n == 0:
        return {}
    sl = slice(0, n)
    soil_done = s["computed_ns"][sl] if "computed_ns" in s.files else s["send_ns"][sl]
    parts = {
        "soil compute": soil_done - s["input_ns"][sl],
        "soil put": s["done_ns"][sl] - s["send_ns"][sl],
        "reference transit": c["input_ns"][sl] - s["send_ns"][sl],
        "compensator compute": c["send_ns"][sl] - c["input_ns"][sl],
        "compensator put": c["done_ns"][sl] - c["send_ns"][sl],
        "command transit": e["input_ns"][sl] - c["send_ns"][sl],
        "emulator compute": e["send_ns"][sl] - e["input_ns"][sl],
        "emulator put": e["done_ns"][sl] - e["send_ns"][sl],
        "measurement transit": s["received_ns"][sl] - e["send_ns"][sl],
    }
    return {name: v.astype(np.int64) for name, v in parts.items()}


def _achieved_rate(soil: dict):
    """Steps per second of wall time from t0 to the last measurement (the soil never skips a step)."""
    elapsed, steps = soil.get("elapsed_s"), soil.get("steps")
    return round(steps / elapsed, 1) if elapsed and steps else None


def _message_bytes() -> dict:
    from rtdsst.bridge import wire

    return {"reference": wire.REFERENCE.size, "command": wire.COMMAND.size, "measurement": wire.MEASUREMENT.size,
            "baseline_ring": list(PROJECT_PAYLOADS)}


# ---------------------------------------------------------------------------
# Compute per step, in process
# ---------------------------------------------------------------------------


def compute_cost(config_json: Path, max_steps: int = MAX_COMPUTE_STEPS) -> dict:
    """Time each block's step of the run's test description in this process [us per step].

    The blocks are built as the nodes build them (:mod:`rtdsst.loop.build`) and run
    in the order of :func:`rtdsst.loop.reference.run_blocks`.
    """
    from rtdsst.bridge import wire
    from rtdsst.config import load_config as read_config
    from rtdsst.loop.blocks import I_REF_A_TABLE, N_COMMAND, N_REFERENCE
    from rtdsst.loop.build import build_blocks
    from rtdsst.safety.divergence import check_values, row_bounds
    from rtdsst.safety.kinematics import CommandLimiter

    config = read_config(config_json)
    t_build = time.perf_counter()
    blocks = build_blocks(config)
    build_s = time.perf_counter() - t_build
    n = min(blocks.n_steps, max_steps)
    step_ns = int(round(1e9 / config.loop.rate))
    limiter = CommandLimiter(config.limits, step_ns * 1e-9)
    ref_bounds, cmd_bounds = row_bounds(wire.REFERENCE, config.safety), row_bounds(wire.COMMAND, config.safety)
    ref_names, cmd_names = wire.REFERENCE.field_names, wire.COMMAND.field_names
    measurement = wire.measurement_layout(config.structure.n_dofs)
    bufs = {ch: bytearray(layout.size) for ch, layout in
            (("reference", wire.REFERENCE), ("command", wire.COMMAND), ("measurement", measurement))}
    ref, cmd, meas = np.zeros(N_REFERENCE), np.zeros(N_COMMAND), np.zeros(len(measurement.fields))
    cost = {part: np.zeros(n, dtype=np.int64) for part in COMPUTE_PARTS}
    clock = time.perf_counter_ns
    blocks.reset()
    for k in range(n):
        t = clock()
        blocks.soil.step_measured(k, meas if k else None, ref)
        t1 = clock()
        check_values(ref, ref_names, ref_bounds, "soil reference", k)
        wire.REFERENCE.pack_into(bufs["reference"], k, k * step_ns, time.time_ns(), ref)
        t2 = clock()
        blocks.compensator.step(k, ref[0], ref[I_REF_A_TABLE], cmd)
        check_values(cmd, cmd_names, cmd_bounds, "compensator command", k)
        limiter.apply(k, cmd)
        wire.COMMAND.pack_into(bufs["command"], k, k * step_ns, time.time_ns(), cmd)
        t3 = clock()
        blocks.emulator.step(k, cmd[0], meas)
        measurement.pack_into(bufs["measurement"], k, k * step_ns, time.time_ns(), meas)
        t4 = clock()
        cost["soil kernel"][k], cost["soil bookkeeping"][k] = t1 - t, t2 - t1
        cost["compensator"][k], cost["emulator"][k] = t3 - t2, t4 - t3
    out = {part: _percentiles(v) for part, v in cost.items()}
    out["total"] = _percentiles(sum(cost.values()))
    return {"steps": n, "build_s": round(build_s, 2), "per_step_us": out}


# ---------------------------------------------------------------------------
# One rate: the project and the baselines
# ---------------------------------------------------------------------------


def placement_of(spec: RealtimeSpec) -> str:
    """The baselines' placement matching the project's ``[realtime]`` settings."""
    if not spec.pin:
        return "unpinned"
    if spec.policy in ("fifo", "rr"):
        return "core-fifo" if spec.chain else "core-fifo-flat"
    return "core"


PLACEMENTS = ("config", "unpinned", "core", "core-fifo", "core-fifo-flat")


def placement_config(placement: str, directory: Path) -> Path:
    """A test description (TOML) of the built-in test with the ``[realtime]`` settings of ``placement``.

    ``core-fifo`` is :func:`rtdsst.rt.lab_spec`'s choice: the last core, SCHED_FIFO 10
    (the chain: soil 12, emulator 11, compensator 10), mlockall, timer slack 1 us (what
    ``latency_baselines`` calls ``core-fifo``); ``core-fifo-flat`` has all three at 10.
    """
    spec = base.placement_spec(placement)
    lines = ["[realtime]", f"pin = {str(spec.pin).lower()}", f"cpu = {spec.cpu}", f'policy = "{spec.policy}"',
             f"priority = {spec.priority}", f"chain = {str(spec.chain).lower()}",
             f"lock_memory = {str(spec.lock_memory).lower()}",
             f"timer_slack_ns = {spec.timer_slack_ns}", f'pacer = "{spec.pacer}"']
    path = directory / f"placement-{placement}.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


def prebuild_model(config: str | None) -> None:
    """Build (or load) the test's reduced soil model once, before any timed run.

    On an empty cache the build takes ~90 s here (the shifted Ritz reduction); done
    inside the soil node it would count against rtdsst-up's start-up bound. Cached
    afterwards (``RTDSST_CACHE_DIR``), so the nodes load it in a second or two.
    """
    from rtdsst.config import load_config as read_config
    from rtdsst.models.pipeline import build_reduced_model

    t = time.monotonic()
    model = build_reduced_model(read_config(config))
    took = time.monotonic() - t
    if took > 5.0:
        print(f"latency: built the soil model ({model.summary().get('state_dim')} states) in {took:.0f} s "
              "(cached for the runs)", flush=True)


#: The reference controller's watchdog in the UDP arms [s]: this bench measures the link's cycle, so a
#: pause of the loaded host must not end the run (bench/link_realtime.py judges the lab's 50 periods).
LINK_WATCHDOG_S = 1.0


def project_case(rate_hz: float, seconds: float, workdir: Path, config: str | None, link: str = "") -> dict:
    """The project's loop at one rate: the run, its analysis and the compute cost per step.

    ``link``: ``""`` (the emulator) or a UDP link clock (``rtdsst``, ``controller``): the table
    is then the reference controller program behind the link node, on this host.
    """
    run_dir = workdir / (f"up-{rate_hz:g}" + (f"-udp-{link}" if link else ""))
    record = {"kind": "project", "rate_hz": rate_hz, "seconds": seconds, "table": f"udp/{link}" if link else "emulator"}
    if link:
        from rtdsst.config import load_config as read_config
        from rtdsst.link.controller import ReferenceController, controller_arguments
        from up_runs import LINK_NOISE, link_config

        probe = read_config(str(link_config(config, 25000, link, workdir)))
        patient = ["--watchdog", str(int(LINK_WATCHDOG_S * rate_hz))]
        controller = ReferenceController(controller_arguments(probe, clock=link) + list(LINK_NOISE) + patient,
                                         max_seconds=up_timeout_s(seconds) + 30.0)
        with controller:
            record["run"] = run_up(rate_hz, seconds, run_dir, str(link_config(config, controller.port, link, workdir)))
        record["controller"] = controller.summary
    else:
        record["run"] = run_up(rate_hz, seconds, run_dir, config)
    try:
        record.update(analyse_run(run_dir, rate_hz))
        record["status"] = "ok" if record["run"]["exit_code"] == 0 else "failed"
        if record["status"] != "ok":
            fault = (json.loads((run_dir / "summary.json").read_text()).get("fault") or {}).get("message", "")
            record["reason"] = f"rtdsst-up exit code {record['run']['exit_code']}" + (f": {fault}" if fault else "")
        if link:  # what the link rode through: holds, late samples, commands the controller held
            counts = json.loads((run_dir / "link.json").read_text()).get("link", {})
            record["link"] = {k: counts.get(k) for k in ("held", "held_run_max", "late", "lost", "controller_held")}
    except Exception as exc:  # no summary / trace / MCAP: the run failed before writing them
        record.update(status="failed", reason=f"{type(exc).__name__}: {exc}; rtdsst-up: {record['run']['log_tail']}")
    try:
        record["compute"] = compute_cost(run_dir / "config.json", max_steps=min(MAX_COMPUTE_STEPS, max(
            1000, int(seconds * rate_hz) + 1)))
    except Exception as exc:
        record["compute"] = {"status": "failed", "reason": f"{type(exc).__name__}: {exc}"}
    return record


def long_ring_work_us(loop_p50_us: float, ring_p50_us: float, rate_hz: float,
                      tried: tuple[float, float] | None = None) -> float:
    """Busy work per forwarding hop [us] that makes the Zenoh ring's cycle p50 the loop's.

    The ring has two forwarding hops; the difference of the two cycles is shared
    between them. ``tried`` = (work per hop, the ring's cycle p50 with it) from a
    first run: the work is then scaled by how much it actually lengthened the cycle.
    Capped at :data:`LONG_RING_MAX_WORK` of the period (a ring cycle must fit its
    period), never negative.
    """
    want = loop_p50_us - ring_p50_us
    work = want / 2.0
    if tried is not None and tried[0] > 0 and tried[1] > ring_p50_us:
        work = tried[0] * want / (tried[1] - ring_p50_us)
    return round(min(max(0.0, work), LONG_RING_MAX_WORK * 1e6 / rate_hz), 1)


def baseline_cases(rate_hz: float, seconds: float, placement: str, warm: bool = False,
                   loop_p50_us: float | None = None) -> list[dict]:
    """The four rings, the idle loops and the stall probe at one rate, one after the other.

    ``warm``: with the warm-core loop on the critical core during each case, as
    rtdsst-up runs it beside the project's loop (``realtime.keep_warm``): the same placement.
    ``loop_p50_us``: the project's cycle p50 in this run; given, and with the bare
    Zenoh ring measured, the ring as long as the loop (:data:`LONG_RING`) runs last.
    """
    out = []
    cases = list(BASELINE_CASES) + ([(LONG_RING, base.ZENOH_RATE_SWEEP)] if loop_p50_us else [])
    for kind, variant in cases:
        t = time.monotonic()
        with base.warm_core(base.critical_cpu() if warm else None):
            if kind == LONG_RING:
                zenoh = next((b for b in out if b["kind"] == "zenoh" and b.get("status") == "ok"), None)
                if zenoh is None:
                    continue
                bare = zenoh["cycle_us"]["p50"]
                first = long_ring_work_us(loop_p50_us, bare, rate_hz)
                tune = base.ring("zenoh", rate_hz, min(seconds, LONG_RING_TUNE_S), placement, variant,
                                 payloads=PROJECT_PAYLOADS, work_us=first) if first else {}
                tried = (first, tune["cycle_us"]["p50"]) if tune.get("status") == "ok" else None
                work = long_ring_work_us(loop_p50_us, bare, rate_hz, tried)
                rec = base.ring("zenoh", rate_hz, seconds, placement, variant, payloads=PROJECT_PAYLOADS,
                                work_us=work)
                rec.update(kind=LONG_RING, work_us_per_hop=work, loop_cycle_p50_us=loop_p50_us,
                           tuning_run={"work_us_per_hop": first, "cycle_p50_us": tried[1] if tried else None})
            elif kind == "idle":
                rec = base.idle_case(rate_hz, seconds, variant, placement)
            elif kind == "stall":
                rec = base.stall_case(min(seconds, STALL_SECONDS), placement)
            elif kind == "shm" and placement.startswith("core-fifo"):
                # a spinning ring is refused under FIFO (RT throttle): the floor on the same core, SCHED_OTHER
                rec = base.ring(kind, rate_hz, seconds, "core", variant, payloads=PROJECT_PAYLOADS)
            else:
                rec = base.ring(kind, rate_hz, seconds, placement, variant, payloads=PROJECT_PAYLOADS)
        rec["wall_s"] = round(time.monotonic() - t, 2)
        rec["warm_core"] = warm
        out.append(rec)
    return out


def ratios(project: dict, baselines: list[dict]) -> dict:
    """Project vs baselines of the same rate: cycle percentile ratios and lateness differences."""
    ok = {b["kind"]: b for b in baselines if b.get("status") == "ok"}
    out = {}
    if project.get("status") == "ok" or "hops_us" in project:
        cyc = project["hops_us"]["cycle"]
        for kind in ("zenoh", "udp", "unix", "shm", LONG_RING):
            ring = ok.get(kind)
            for q in ("p50", "p99"):
                if ring and ring["cycle_us"][q] > 0:
                    out[f"cycle {q} / {kind} ring {q}"] = round(cyc[q] / ring["cycle_us"][q], 2)
        stall = ok.get("stall")
        if stall:  # the share of cycles a > 100 us gap of the host falls into: rate x cycle length
            hits = stall["per_s"][">100us"] * 1e-6
            out["cycles hit by a host gap > 100 us (loop)"] = round(hits * cyc["p50"], 4)
            if ok.get("zenoh"):
                out["cycles hit by a host gap > 100 us (zenoh ring)"] = round(hits * ok["zenoh"]["cycle_us"]["p50"], 4)
        late = project["lateness"]
        for idle in (b for b in baselines if b["kind"] == "idle" and b.get("status") == "ok"):
            tag = f"idle {idle['variant']}"
            out[f"late fraction - {tag} late fraction"] = round(late["late_fraction"] - idle["late_fraction"], 4)
            out[f"overrun fraction - {tag} overrun fraction"] = round(
                late["overrun_fraction"] - idle["overrun_fraction"], 4)
    return out


# ---------------------------------------------------------------------------
# Table
# ---------------------------------------------------------------------------


def _cells(pct: dict) -> str:
    return " ".join(f"{pct[k]:>8.1f}" for k in ("p50", "p90", "p99", "p99.9", "max"))


def rate_table(entry: dict) -> str:
    """One rate's table: the project's hops and compute, the baselines, the ratios."""
    rate = entry["rate_hz"]
    p = entry["project"]
    lines = [f"=== {rate:g} Hz (period {1e6 / rate:.0f} us) ===",
             f"{'case':<34} {'p50':>8} {'p90':>8} {'p99':>8} {'p99.9':>8} {'max':>8}  [us]"]
    if "hops_us" in p:
        for hop in HOPS:
            lines.append(f"{'project ' + hop:<34} {_cells(p['hops_us'][hop])}  n={p['hops_us'][hop]['count']}")
        for part, pct in p.get("in_loop_us", {}).items():
            lines.append(f"{'  in loop ' + part:<34} {_cells(pct)}")
        late_parts = p.get("in_late_cycles_us", {})
        if late_parts.get("late_cycles"):
            lines.append(f"  the {late_parts['late_cycles']} cycles before a late step, p50 there / overall [us]: "
                         + ", ".join(f"{k} {v['p50_late']:.0f} / {v['p50_all']:.0f}"
                                     for k, v in late_parts.items() if isinstance(v, dict)))
        lat = p["lateness"]
        lines.append(f"{'project lateness (reference sent)':<34} {_cells(lat['lateness_us'])}  "
                     f"late {100 * lat['late_fraction']:.2f} %  overrun {100 * lat['overrun_fraction']:.2f} %")
        if p.get("soil_elapsed_s"):
            lines.append(f"  loop wall time {p['soil_elapsed_s']:.2f} s for {p['simulated_s']:.2f} s simulated "
                         f"({p['achieved_rate_hz']:g} steps/s); "
                         f"node counters late: " + ", ".join(
                             f"{n} {c.get('late')}" for n, c in p["node_counters"].items()))
        hist = {k: v for k, v in lat["overrun_histogram"].items() if v}
        lines.append("  late steps by lateness: " + (", ".join(f"{k}: {v}" for k, v in hist.items()) or "none"))
    if p.get("status") != "ok":
        lines.append(f"  project run {p.get('status')}: {p.get('reason', '')}")
    comp = p.get("compute", {}).get("per_step_us")
    if comp:
        for part in COMPUTE_PARTS + ("total",):
            lines.append(f"{'compute ' + part:<34} {_cells(comp[part])}")
    for clock, u in entry.get("udp_link", {}).items():
        name = f"UDP link ({clock} clock)"
        if "hops_us" in u:
            lat = u["lateness"]
            lines.append(f"{name + ' cycle':<34} {_cells(u['hops_us']['cycle'])}  "
                         f"late {100 * lat['late_fraction']:.2f} %"
                         f"  ({u.get('status')})")
            link, ctl = u.get("link", {}), u.get("controller", {})
            lines.append(f"{'':<34} link held {link.get('held')} (longest run {link.get('held_run_max')}), late "
                         f"{link.get('late')}, lost {link.get('lost')}; the controller held the command "
                         f"{link.get('controller_held')} times, its watchdog acted {ctl.get('watchdog_ramps', 0):g}")
            if u.get("status") != "ok":
                lines.append(f"{'':<34} {u.get('reason', '')}")
        else:
            lines.append(f"{name:<34} {u.get('status')}: {u.get('reason', '')}")
    for b in entry["baselines"]:
        name = f"{b['kind']} {'loop ' + b['variant'] if b['kind'] == 'idle' else 'ring ' + (b['variant'] or '')}"
        if b.get("placement") != entry["placement"]:
            name = f"{name} ({b.get('placement')})"
        if b.get("status") != "ok":
            lines.append(f"{name:<34} {b.get('status')}: {b.get('reason', '')}")
        elif b["kind"] == "idle":
            lines.append(f"{name + ' lateness':<34} {_cells(b['lateness_us'])}  late {100 * b['late_fraction']:.2f} %"
                         f"  overrun {100 * b['overrun_fraction']:.2f} %")
        elif b["kind"] == "stall":
            lines.append(f"{'stall probe (host gaps)':<34} " + _stall_text(b))
        else:
            lines.append(f"{name + ' cycle':<34} {_cells(b['cycle_us'])}  lost {b['lost']}" + _work_text(b))
    if entry["ratios"]:
        lines.append("ratios: " + "; ".join(f"{k} {v:g}" for k, v in entry["ratios"].items()))
    return "\n".join(lines)


def _work_text(b: dict) -> str:
    if b["kind"] != LONG_RING:
        return ""
    return (f"; {b['work_us_per_hop']:g} us of work in each forwarding hop, for the loop's cycle p50 "
            f"{b['loop_cycle_p50_us']:.0f} us")


def _stall_text(b: dict) -> str:
    per = b["per_s"]
    return (f"gaps per s > 20 / 100 / 200 / 500 us: {per['>20us']:g} / {per['>100us']:g} / {per['>200us']:g} / "
            f"{per['>500us']:g}; {b['lost_pct']:g} % of the time lost; gap p50 / p99 / max "
            f"{b['gap_us']['p50']:g} / {b['gap_us']['p99']:g} / {b['gap_us']['max']:g} us ({b['seconds']:g} s spun)"
            + _periodic_text(b.get("periodic_over_100us")))


def _periodic_text(periodic) -> str:
    """The grid of the gaps over 100 us: what share start within its busiest 5 % window.

    A source with period T is as concentrated on every grid T divides (T/2, ...) and
    split over the longer ones: the longest grid within 80 % of the best share is T.
    """
    if not periodic:
        return ""
    top = max(v["share"] for v in periodic.values())
    if not top:
        return ""
    if top < 2 * base.STALL_WINDOW_SHARE:  # random phases put about the window's share in it
        return f"; gaps > 100 us on no periodic grid ({100 * top:.0f} % at most in a 5 % window)"
    period, best = max(((k, v) for k, v in periodic.items() if v["share"] >= 0.8 * top),
                       key=lambda kv: int(kv[0][:-2]))
    return (f"; gaps > 100 us on a {int(period[:-2]) / 1000:g} ms grid: {100 * best['share']:.0f} % start within "
            f"its busiest 5 % (at {best['phase_us']:g} us)")


def _md_row(name: str, pct: dict, extra: str = "") -> str:
    cells = " | ".join(f"{pct[k]:.0f}" for k in ("p50", "p90", "p99", "p99.9", "max"))
    return f"| {name} | {cells} | {extra} |"


def markdown(doc: dict) -> str:
    """The results of a run as Markdown tables (for docs/timing.md): a summary, then one table per rate."""
    out = ["| rate [Hz] | cycle p50 / p99 [us] | late % / overrun % | steps/s | zenoh ring p99 [us] "
           "| cycle p99 / zenoh p99 | idle late % / overrun % | late - idle late "
           "| host gaps > 100 us per s: cycles hit, loop / ring "
           "| zenoh ring as long as the loop: p50 / p99 [us], cycle p99 / its p99 |",
           "|---:|---:|---:|---:|---:|---:|---:|---:|---|---|"]
    for e in doc["rates"]:
        p, r = e["project"], e["ratios"]
        b = {x["kind"]: x for x in e["baselines"] if x.get("status") == "ok"}
        if "hops_us" not in p:
            out.append(f"| {e['rate_hz']:g} | {p.get('status')} | | | | | | | | |")
            continue
        c, lat = p["hops_us"]["cycle"], p["lateness"]
        z = b.get("zenoh", {}).get("cycle_us", {}).get("p99")
        wait = p.get("pacer", {}).get("wait", "sleep")  # the idle loop that waits as the soil does
        idle = next((x for x in e["baselines"] if x["kind"] == "idle" and x.get("variant") == wait
                     and x.get("status") == "ok"), None)
        out.append(
            f"| {e['rate_hz']:g} | {c['p50']:.0f} / {c['p99']:.0f} | {100 * lat['late_fraction']:.1f} / "
            f"{100 * lat['overrun_fraction']:.1f} | {p.get('achieved_rate_hz')} | {z if z is None else round(z)} | "
            f"{r.get('cycle p99 / zenoh ring p99', '-')} | "
            + (f"{100 * idle['late_fraction']:.1f} / {100 * idle['overrun_fraction']:.1f}" if idle else "-")
            + f" ({wait}) | {r.get(f'late fraction - idle {wait} late fraction', '-')} | "
            + (f"{b['stall']['per_s']['>100us']:g}: "
               f"{100 * r.get('cycles hit by a host gap > 100 us (loop)', 0):.1f} / "
               f"{100 * r.get('cycles hit by a host gap > 100 us (zenoh ring)', 0):.1f} % |" if "stall" in b else "- |")
            + (f" {b[LONG_RING]['cycle_us']['p50']:.0f} / {b[LONG_RING]['cycle_us']['p99']:.0f}, "
               f"{r.get(f'cycle p99 / {LONG_RING} ring p99', '-')} |" if LONG_RING in b else " - |"))
    for e in doc["rates"]:
        p = e["project"]
        out += ["", f"**{e['rate_hz']:g} Hz** (period {1e6 / e['rate_hz']:.0f} us, "
                    f"placement {e['placement']}) [us]", "",
                "| case | p50 | p90 | p99 | p99.9 | max | note |", "|---|---:|---:|---:|---:|---:|---|"]
        for hop in HOPS if "hops_us" in p else ():
            out.append(_md_row(f"loop {hop}", p["hops_us"][hop]))
        late_parts = p.get("in_late_cycles_us", {})
        for part, pct in p.get("in_loop_us", {}).items():
            extra = "node traces"
            if isinstance(late_parts.get(part), dict):
                extra += f"; p50 in the {late_parts['late_cycles']} cycles before a late step: " \
                         f"{late_parts[part]['p50_late']:.0f}"
            out.append(_md_row(f"loop {part}", pct, extra))
        if "lateness" in p:
            lat = p["lateness"]
            hist = ", ".join(f"{k}: {v}" for k, v in lat["overrun_histogram"].items() if v) or "none"
            out.append(_md_row("loop lateness (reference sent)", lat["lateness_us"],
                               f"late {100 * lat['late_fraction']:.1f} %, overrun {100 * lat['overrun_fraction']:.1f} %"
                               f"; late steps by lateness: {hist}"))
        for part in COMPUTE_PARTS + ("total",):
            comp = p.get("compute", {}).get("per_step_us", {})
            if part in comp:
                out.append(_md_row(f"compute {part}", comp[part], "in process"))
        for b in e["baselines"]:
            if b["kind"] == "idle":
                name = f"idle loop ({b['variant']})"
            else:
                name = f"{b['kind']} {b['variant']}".strip() + " ring"
            if b.get("placement") != e["placement"]:
                name += f" ({b.get('placement')})"
            if b["kind"] == "stall":
                name = "stall probe: the host's gaps" + (f" ({b.get('placement')})" if b.get("placement") !=
                                                         e["placement"] else "")
            if b.get("status") != "ok":
                out.append(f"| {name} | {b.get('status')} | | | | | {b.get('reason', '')} |")
            elif b["kind"] == "stall":
                g = b["gap_us"]
                out.append(f"| {name} | {g['p50']:.0f} | | {g['p99']:.0f} | | {g['max']:.0f} | {_stall_text(b)} |")
            elif b["kind"] == "idle":
                out.append(_md_row(name + " lateness", b["lateness_us"],
                                   f"late {100 * b['late_fraction']:.1f} %, "
                                   f"overrun {100 * b['overrun_fraction']:.1f} %"))
            else:
                out.append(_md_row(name + " cycle", b["cycle_us"], f"lost {b['lost']}" + _work_text(b)))
    return "\n".join(out)


# ---------------------------------------------------------------------------
# The run
# ---------------------------------------------------------------------------


def _code_version() -> str:
    """The checkout's commit (``+dirty`` with uncommitted changes), or "unknown" outside git."""
    import subprocess

    here = Path(__file__).resolve().parent
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=here, capture_output=True, text=True,
                              timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=here,
                               capture_output=True, text=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return head + ("+dirty" if dirty else "")


def total_bound_s(n_rates: int, seconds: float, baseline_seconds: float) -> float:
    """Upper bound of the whole run's wall time [s] (every subprocess's timeout, plus model builds)."""
    per_rate = up_timeout_s(seconds) + UP_STOP_GRACE_S + 10.0  # the run, its forced stop
    per_rate += 5.0 + MAX_COMPUTE_STEPS * 20e-6 * 4  # model build + compute timing (~20 us per block-step)
    per_rate += (len(BASELINE_CASES) + 1) * (baseline_seconds + base.STARTUP_BOUND_S + 5.0)  # + spawn / kill
    per_rate += min(baseline_seconds, LONG_RING_TUNE_S) + base.STARTUP_BOUND_S + 5.0  # the long ring's tuning run
    return n_rates * per_rate


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=None,
                        help="loop duration per rate and measurement per baseline case [s] (default 10)")
    parser.add_argument("--rates", type=float, nargs="+", default=list(RATES), help="loop rates [Hz]")
    parser.add_argument("--quick", action="store_true", help="CI smoke run: 1000 Hz, 1 s loop, 0.3 s baselines")
    parser.add_argument("--udp", nargs="*", choices=("rtdsst", "controller"), default=[],
                        help="also run the loop with the table behind the UDP link (the reference controller on "
                        "this host), with each link clock given (default without values: both)")
    parser.add_argument("--config", help="test description (TOML) for rtdsst-up; default: the built-in test")
    parser.add_argument("--placement", choices=PLACEMENTS, default="config",
                        help="process placement of the loop and the baselines; config: the test description's "
                        "[realtime] settings (built-in: unpinned); others replace them (not with --config)")
    parser.add_argument("--keep-runs", type=Path, metavar="DIR",
                        help="keep the rtdsst-up run directories (run.mcap, traces, logs) in DIR")
    parser.add_argument("--out", type=Path, default=Path(__file__).resolve().parent / "results" / "latency.json")
    parser.add_argument("--markdown", type=Path, metavar="JSON",
                        help="instead: print the results of an earlier run (its JSON) as Markdown tables")
    args = parser.parse_args(argv)
    if args.markdown:
        print(markdown(json.loads(args.markdown.read_text())))
        return 0
    if args.quick:
        rates, seconds, baseline_seconds = [1000.0], args.seconds or 1.0, 0.3
    else:
        rates = args.rates
        seconds = args.seconds if args.seconds is not None else 10.0
        baseline_seconds = seconds
    if args.udp == [] and "--udp" in (argv if argv is not None else sys.argv[1:]):
        args.udp = ["rtdsst", "controller"]
    if seconds <= 0 or any(r <= 0 for r in rates):
        parser.error("--seconds and --rates: expected positive numbers")
    from rtdsst.config import load_config as read_config

    if args.placement != "config" and args.config:
        parser.error("--placement: give the [realtime] settings in the --config file instead")
    if args.placement == "core-fifo" and not base.fifo_permitted():
        parser.error("--placement core-fifo: SCHED_FIFO is not permitted for this user")
    try:
        spec = read_config(args.config).realtime
    except Exception as exc:
        parser.error(f"--config {args.config}: {exc}")
    placement = placement_of(spec) if args.placement == "config" else args.placement
    # The baselines get the warm-core loop whenever the project's loop has it (same placement).
    warm = placement != "unpinned" and (spec.keep_warm if args.placement == "config" else RealtimeSpec().keep_warm)
    # The Zenoh ring gets the project's Zenoh threads too (ZENOH_RUNTIME, inherited by the hops; rtdsst-up
    # sets the same for its nodes): with one thread the bare ring is ~10 % faster, the honest baseline.
    from rtdsst.bridge.zenoh_config import set_zenoh_threads

    set_zenoh_threads(spec.zenoh_threads)
    baseline_zenoh_runtime = os.environ.get("ZENOH_RUNTIME", "")
    # The orchestrator is off the critical path: keep it off the critical core.
    apply_off_critical(RealtimeSpec(cpu=base.critical_cpu()), "bench", nice=0)
    info = base.machine_info()
    bound = total_bound_s(len(rates), seconds, baseline_seconds)
    print(f"latency: rates {', '.join(f'{r:g}' for r in rates)} Hz, loop {seconds:g} s, baselines "
          f"{baseline_seconds:g} s each, placement {placement}, load {info['loadavg'][0]:.2f}; "
          f"bounded by {bound:.0f} s", flush=True)
    t0 = time.monotonic()
    entries = []
    if args.keep_runs:
        args.keep_runs.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="rtdsst-latency-") as scratch:
        tmp = str(args.keep_runs) if args.keep_runs else scratch
        config = args.config
        if args.placement != "config":
            config = str(placement_config(args.placement, Path(tmp)))
        prebuild_model(config)
        for rate in rates:
            project = project_case(rate, seconds, Path(tmp), config)
            links = {clock: project_case(rate, seconds, Path(tmp), config, link=clock) for clock in args.udp}
            loop_p50 = project.get("hops_us", {}).get("cycle", {}).get("p50")
            baselines = baseline_cases(rate, baseline_seconds, placement, warm=warm, loop_p50_us=loop_p50)
            entry = {"rate_hz": rate, "placement": placement, "project": project, "baselines": baselines}
            if links:
                entry["udp_link"] = links
            entry["ratios"] = ratios(project, baselines)
            entries.append(entry)
            print(rate_table(entry), flush=True)
    info["loadavg_after"] = list(os.getloadavg())
    info["wall_s"] = round(time.monotonic() - t0, 1)
    doc = {
        "meta": info | {
            "seconds": seconds, "baseline_seconds": baseline_seconds, "quick": args.quick, "rates": rates,
            "placement": placement, "baselines_warm_core": warm, "config": args.config or "built-in default",
            "baselines_zenoh_runtime": baseline_zenoh_runtime or "zenoh default",
            "bound_s": round(bound), "code": _code_version(),
            "definitions": {
                "hops": "differences of time.time_ns() send stamps (MCAP headers) and the soil's receive times [us]",
                "cycle": "reference k sent by the soil -> measurement k received by the soil [us]",
                "soil turnaround": "reference k+1 sent - max(measurement k received, deadline k+1) [us]",
                "lateness": "reference k sent - (t0 + k dt) [us]; late > 10 % of the period, overrun >= 1 period",
                "compute": "in-process perf_counter_ns per block call over the run's steps [us]",
                "baselines": "bench/latency_baselines.py: ring cycle (the project's payloads and Zenoh threads), "
                             "idle-loop lateness and the stall probe's gaps",
            }},
        "rates": entries,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(doc, indent=1, default=json_default))
    print(f"wrote {args.out} ({info['wall_s']} s)")
    ok = all(e["project"].get("status") == "ok" and all(b.get("status") in ("ok", "skipped") for b in e["baselines"])
             for e in entries)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
