"""The default case in real time through the UDP link beside the emulator: does a lab's table give the same test?

One command runs, one after the other and under the same placement (the test
description's ``[realtime]``, the defaults: the loop on the last core at SCHED_FIFO),
``rtdsst-up --mode realtime`` on the built-in test three times:

* ``emulator``: rtdsst's own table (the reference);
* ``udp/rtdsst``: the table behind the link node, the reference controller program
  answering each command (``[table.link] clock = "rtdsst"``);
* ``udp/controller``: the same, the controller's own ticks pacing the loop.

The controller plays the emulator's nominal table and specimen, placed as a target of its
own (:func:`rtdsst.link.controller.target_placement`), with its own watchdog (``--watchdog``,
default 50 periods, a lab's). For each arm: how it ended, the equipment-top and
structure-top peak and NRMS errors against the integrated ``ess-eq`` solution
(``summary.json``), and for the link arms their difference from the emulator's [pp] against
the tolerance of 0.5 pp. What the host did to the loop is kept beside them: the load
average before and after each arm, the soil's late steps, overruns and its longest
lateness, the longest gap between two commands the link sent (what the controller's
watchdog sees), the link's holds and late samples, the controller's counters; and once,
before the arms, the host's gaps on the critical core (a sleeping SCHED_FIFO probe for
:data:`PROBE_S` seconds: the gaps over 5 ms it saw, when the host took the core from a
real-time process) and the late fraction of an empty periodic loop at the rate (:data:`IDLE_S`
seconds, SCHED_FIFO on that core: well under 1 % on a quiet host; what no arm can beat).

Usage::

    python bench/link_realtime.py [--duration S] [--rate HZ] [--watchdog N] [--arms emulator udp/rtdsst ...]
                                  [--out bench/results/link_realtime.json]

``--duration`` shortens the record (default: the default case's whole record). Each run is
bounded (:data:`RUN_BOUND_S` + 3 x the duration, then SIGINT, then SIGKILL).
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

sys.path.insert(0, str(Path(__file__).resolve().parent))  # bench/ itself

from up_runs import LINK_NOISE, link_config  # noqa: E402

ARMS = ("emulator", "udp/rtdsst", "udp/controller")
#: The equipment top and the structure top, against the integrated ess-eq solution.
COMPARED = (("ess-eq", "equipment_top"), ("ess-eq", "structure_top"))
TOLERANCE_PP = 0.5
RUN_BOUND_S = 240.0  # start-up (the model from the cache, the sensor check), summary, shutdown
PROBE_S = 5.0
#: Seconds of the idle periodic loop before the arms (the late fraction a loop with no work has here).
IDLE_S = 3.0
GAP_MS = 5.0

#: A SCHED_FIFO process sleeping to a 1 ms grid on one core: every wake-up later than GAP_MS.
_PROBE = """
import json, os, sys, time
cpu, prio, seconds, gap_ns = int(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3]), float(sys.argv[4]) * 1e6
os.sched_setaffinity(0, {cpu})
try:
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio))
    policy = "fifo"
except OSError:
    policy = "other"
t0 = nxt = time.monotonic_ns(); gaps = []
while nxt - t0 < seconds * 1e9:
    nxt += 1_000_000
    time.sleep(max(0.0, (nxt - time.monotonic_ns()) * 1e-9))
    now = time.monotonic_ns()
    if now - nxt > gap_ns:
        gaps.append([round((now - t0) * 1e-9, 3), round((now - nxt) * 1e-6, 2)])
    nxt = max(nxt, now - 1_000_000)
print(json.dumps(dict(cpu=cpu, policy=policy, priority=prio, seconds=seconds, gaps_at_s_ms=gaps)))
"""


def host_gaps(realtime, seconds: float = PROBE_S) -> dict:
    """The host's gaps over :data:`GAP_MS` on the loop's critical core, seen by a sleeping FIFO probe."""
    from rtdsst.rt.settings import critical_core, role_priority

    cpu = critical_core(realtime)
    cpu = max(os.sched_getaffinity(0)) if cpu is None else cpu
    out = subprocess.run([sys.executable, "-c", _PROBE, str(cpu), str(role_priority(realtime, "soil")),
                          str(seconds), str(GAP_MS)], capture_output=True, text=True, timeout=seconds + 30)
    probe = json.loads(out.stdout)
    gaps = [ms for _t, ms in probe["gaps_at_s_ms"]]
    probe.update(n_gaps=len(gaps), longest_ms=max(gaps, default=0.0), per_s=round(len(gaps) / seconds, 2))
    return probe


def host_idle_loop(rate: float, seconds: float = IDLE_S) -> dict:
    """The empty periodic loop of bench/latency_baselines.py on the critical core: the host's own lateness.

    It waits as the soil's pacer does under SCHED_FIFO (:func:`rtdsst.rt.clock.pacer_wait_for`):
    with a plain sleep it read 9-37 % late on a morning the soil itself was late on 0-4 % of its steps.
    """
    from latency_baselines import idle_case
    from rtdsst.rt.clock import pacer_wait_for

    record = idle_case(rate, seconds, pacer_wait_for("fifo"), "core-fifo")
    return {k: v for k, v in record.items() if k not in ("lateness_us", "applied")}


def run_up(config: Path, run_dir: Path, rate: float, duration: float | None) -> dict:
    """One ``rtdsst-up --mode realtime`` run (recorder on); exit code, wall time, the last lines of its output."""
    cmd = [sys.executable, "-m", "rtdsst.cli.up", str(config), "--mode", "realtime", "--rate", f"{rate:g}",
           "--out", str(run_dir), "--quiet"]
    if duration:
        cmd += ["--duration", f"{duration:g}"]
    bound = RUN_BOUND_S + 3.0 * (duration or 35.0)
    log_path = run_dir.parent / f"{run_dir.name}.log"
    t = time.monotonic()
    with open(log_path, "wb") as log:
        proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT)
    try:
        code = proc.wait(timeout=bound)
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGINT)  # rtdsst-up's safe stop
        try:
            code = proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()  # our own child, by its handle
            code = proc.wait(timeout=10)
    lines = log_path.read_text(errors="replace").strip().splitlines()
    # what ended a run that failed: its fault, a process that died, an error (the tail is the summary)
    ending = [ln for ln in lines if any(w in ln for w in ("fault:", "failed:", "error:", "exited", "interrupted"))]
    return dict(exit_code=code, wall_s=round(time.monotonic() - t, 1), log_tail=lines[-4:], ending=ending[-3:])


def _json(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return {}


def analyse(run_dir: Path, table: str) -> dict:
    """What one run did: its end, the comparison, what the host and the link did to the loop."""
    summary, soil = _json(run_dir / "summary.json"), _json(run_dir / "soil.json")
    out = dict(steps=summary.get("steps"), n_steps=summary.get("n_steps"),
               fault=(summary.get("fault") or {}).get("message"),
               limited=summary.get("limited") or {},
               soil=dict(late=soil.get("late"), overruns=soil.get("overruns"), skipped=soil.get("skipped")))
    comparison = summary.get("comparison") or {}
    out["comparison"] = {f"{system}/{dof}": {k: comparison[system][dof][k] for k in ("peak_error_pct", "nrms_pct")}
                         for system, dof in COMPARED if dof in comparison.get(system, {})}
    try:
        with np.load(run_dir / "soil.npz") as s:
            out["soil"]["lateness_max_ms"] = round(float(s["lateness_ns"].max()) * 1e-6, 2)
    except (OSError, KeyError, ValueError):
        pass
    node = "link" if table.startswith("udp") else "emulator"
    try:
        with np.load(run_dir / f"{node}.npz") as t:
            inputs, sends = t["input_ns"].astype(np.int64), t["send_ns"].astype(np.int64)
        gaps = np.diff(inputs) * 1e-6
        if inputs.size > 1:  # measurement k-1 out -> command k in: the rest of the loop, beside the period
            rest = (inputs[1:] - sends[:-1]) * 1e-3
            out["rest_of_loop_us"] = dict(p50=round(float(np.percentile(rest, 50)), 1),
                                          p99=round(float(np.percentile(rest, 99)), 1))
        out["table_node_longest_gap_ms"] = round(float(gaps.max()), 2) if gaps.size else None
        out["table_node_gaps_over_5ms"] = int((gaps > GAP_MS).sum())
        ramp = _json(run_dir / f"{node}.json").get("ramp") or {}
        if ramp.get("start_ns") and inputs.size:  # the gap that ended the run is after the last step kept
            out["table_node_gap_before_its_safe_stop_ms"] = round((ramp["start_ns"] - int(inputs[-1])) * 1e-6, 2)
    except (OSError, KeyError, ValueError):
        pass
    if node == "link":
        link = _json(run_dir / "link.json")
        counts = link.get("link") or {}
        out["link"] = {k: counts.get(k) for k in ("ok", "held", "held_run_max", "late", "lost", "duplicate",
                                                   "malformed", "controller_held", "command_lag_max")}
        out["link"]["sensor_check_restarts"] = (link.get("sensor_check") or {}).get("restarts")
    return out


def run_arm(arm: str, rate: float, duration: float | None, watchdog: int, workdir: Path) -> dict:
    """One arm: the run (with the reference controller for a link arm) and its analysis."""
    from rtdsst.config import load_config
    from rtdsst.link.controller import ReferenceController, controller_arguments

    run_dir = workdir / arm.replace("/", "-")
    record = dict(arm=arm, rate_hz=rate, loadavg_before=list(os.getloadavg()))
    if arm == "emulator":
        config = workdir / "emulator.toml"
        config.write_text("")
        record["run"] = run_up(config, run_dir, rate, duration)
    else:
        clock = arm.split("/", 1)[1]
        probe = load_config(str(link_config(None, 25000, clock, workdir)))
        args = controller_arguments(probe, clock=clock) + list(LINK_NOISE) + ["--watchdog", str(watchdog)]
        record["controller_args"] = args[:4]  # its placement
        with ReferenceController(args, max_seconds=RUN_BOUND_S + 3.0 * (duration or 35.0) + 60.0) as ctl:
            record["run"] = run_up(link_config(None, ctl.port, clock, workdir), run_dir, rate, duration)
        record["controller"] = {k: ctl.summary.get(k) for k in ("commands", "late_commands", "watchdog_ramps",
                                                                 "limited", "trips")}
        record["controller_stderr"] = ctl.stderr.strip().splitlines()[-2:]
    record["loadavg_after"] = list(os.getloadavg())
    record.update(analyse(run_dir, arm))
    record["completed"] = record["run"]["exit_code"] == 0 and record["steps"] == record["n_steps"]
    return record


def differences(arms: list[dict]) -> dict:
    """Each link arm's |peak| and |NRMS| difference from the emulator's [pp], and whether within the tolerance."""
    ref = next((a for a in arms if a["arm"] == "emulator" and a["completed"]), None)
    out = {}
    for a in arms:
        if a["arm"] == "emulator" or ref is None or not a["completed"]:
            continue
        d = {}
        for key, values in a["comparison"].items():
            for metric, value in values.items():
                d[f"{key} {metric}"] = round(abs(value - ref["comparison"][key][metric]), 3)
        out[a["arm"]] = dict(d, within_tolerance=all(v <= TOLERANCE_PP for v in d.values()))
    return out


def print_arm(a: dict) -> None:
    eq = a["comparison"].get("ess-eq/equipment_top", {})
    end = "completed" if a["completed"] else f"FAILED ({a.get('fault') or a['run']['ending'][-1:]})"
    print(f"{a['arm']:<15} {end}; steps {a['steps']}/{a['n_steps']}; load {a['loadavg_before'][0]:.2f} -> "
          f"{a['loadavg_after'][0]:.2f}")
    if eq:
        print(f"{'':15} equipment top vs ess-eq: peak {eq['peak_error_pct']:+.2f} %, NRMS {eq['nrms_pct']:.2f} %")
    s = a["soil"]
    print(f"{'':15} soil: late {s.get('late')}, overruns {s.get('overruns')}, skipped {s.get('skipped')}, "
          f"longest lateness {s.get('lateness_max_ms')} ms; table node's longest gap between commands "
          f"{a.get('table_node_longest_gap_ms')} ms ({a.get('table_node_gaps_over_5ms')} over {GAP_MS:g} ms)"
          + (f", {a['table_node_gap_before_its_safe_stop_ms']} ms from the last to its safe stop"
             if "table_node_gap_before_its_safe_stop_ms" in a else ""))
    if "rest_of_loop_us" in a:
        r = a["rest_of_loop_us"]
        print(f"{'':15} the loop beyond the table node (measurement k-1 out -> command k in): p50 {r['p50']} us, "
              f"p99 {r['p99']} us, period {1e6 / a['rate_hz']:g} us")
    if "link" in a:
        print(f"{'':15} link: {a['link']}; controller: {a['controller']}")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--duration", type=float, default=None, help="record length [s] (default: the whole record)")
    parser.add_argument("--rate", type=float, default=1000.0, help="loop rate [Hz] (default 1000)")
    parser.add_argument("--watchdog", type=int, default=50,
                        help="the reference controller's watchdog [periods] (default 50, a lab's)")
    parser.add_argument("--arms", nargs="+", choices=ARMS, default=list(ARMS))
    parser.add_argument("--out", type=Path, default=Path(__file__).resolve().parent / "results" / "link_realtime.json")
    args = parser.parse_args(argv)
    from rtdsst.config import load_config
    from rtdsst.models.pipeline import build_reduced_model

    realtime = load_config().realtime
    build_reduced_model(load_config())  # cached before the timed runs (RTDSST_CACHE_DIR)
    started = time.time()
    meta = dict(command=" ".join(["python bench/link_realtime.py", *(argv if argv is not None else sys.argv[1:])]),
                rate_hz=args.rate, duration_s=args.duration, controller_watchdog_periods=args.watchdog,
                cpus=os.cpu_count(), loadavg_start=list(os.getloadavg()),
                started=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(started)))
    print(f"link_realtime: arms {', '.join(args.arms)} at {args.rate:g} Hz, load {meta['loadavg_start'][0]:.2f}",
          flush=True)
    meta["host_gaps_critical_core"] = gaps = host_gaps(realtime)
    print(f"host: {gaps['n_gaps']} gaps over {GAP_MS:g} ms in {gaps['seconds']:g} s on core {gaps['cpu']} "
          f"({gaps['policy']}), longest {gaps['longest_ms']} ms", flush=True)
    meta["idle_loop"] = idle = host_idle_loop(args.rate)
    print(f"host: the idle loop at {args.rate:g} Hz (SCHED_FIFO, its own core, the soil's wait) late on "
          f"{100 * idle.get('late_fraction', float('nan')):.2f} % of {idle.get('steps', 0)} periods, overrun on "
          f"{100 * idle.get('overrun_fraction', float('nan')):.2f} % (a quiet host: well under 1 %)", flush=True)
    arms = []
    with tempfile.TemporaryDirectory(prefix="rtdsst-link-rt-") as tmp:
        for arm in args.arms:
            arms.append(run_arm(arm, args.rate, args.duration, args.watchdog, Path(tmp)))
            print_arm(arms[-1])
    diff = differences(arms)
    for arm, d in diff.items():
        print(f"{arm} - emulator [pp]: " + ", ".join(f"{k} {v}" for k, v in d.items()))
    meta.update(loadavg_end=list(os.getloadavg()), wall_s=round(time.time() - started, 1))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(dict(meta=meta, arms=arms, difference_from_emulator=diff), indent=2) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
