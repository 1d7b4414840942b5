"""The split loop in real time on both schedules: late steps against the idle loop, CPU per step, accuracy.

For each case (the ring at 1 kHz, the pipelined schedule at 1024, 2048 and 4096 Hz by
default) this bench first runs the host's idle periodic loop at the case's rate for a
few seconds (``bench/latency_baselines.py``'s, on the critical core under SCHED_FIFO,
waiting as the soil does), then the default test with ``rtdsst-up --mode realtime``.
It reports, per case:

* each loop node's late steps (its ``late`` count over its steps; on the pipelined
  schedule a follower's step is late only when its input came after its deadline) and
  overruns, against the idle loop's late fraction in the same run;
* each loop process's CPU per step, all its threads (``bench/node_cpu.py``'s reading; the
  compensator and the emulator share one process on the pipelined schedule unless the
  case says ``separate``, ``realtime.followers``), and each node's step's own work (from
  its input taken to its output put, the node's timing trace);
* each hop's latency, from its writer's put of step k to its reader taking it (on the
  pipelined schedule at the reader's next deadline: about a period by design);
* the equipment and structure top against the integrated ``ess-eq`` solution.

    .venv/bin/python bench/pipelined_realtime.py [--duration 60] [--cases ring:1000 pipelined:2048:separate ...]
                                                 [--motion SPEC] [--out bench/results/pipelined_realtime.json]

The default motion is an artificial wave of a minute (the default test's El Centro
record is 31 s long) on the default system.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from pathlib import Path

try:
    import rtdsst  # noqa: F401
except ImportError:  # running from a checkout without an install
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "python"))

sys.path.insert(0, str(Path(__file__).resolve().parent))  # bench/ itself

from link_realtime import host_idle_loop  # noqa: E402
from node_cpu import one_rate  # noqa: E402

CASES = ("ring:1000", "pipelined:1024", "pipelined:2048", "pipelined:4096", "pipelined:2048:separate",
         "pipelined:4096:separate")
FOLLOWERS = ("one-process", "separate")  # realtime.followers
LOOP_NODES = ("soil", "compensator", "emulator")
IDLE_S = 5.0
#: The default case's system under an artificial wave of a minute (the El Centro record is 31 s).
MOTION = "synth:site=II,group=2,intensity=8,level=frequent,seed=1,duration=62"


def parse_case(text: str) -> tuple[str, float, str]:
    """``schedule:rate[:followers]`` -> (schedule, rate [Hz], ``realtime.followers``, default one-process)."""
    schedule, _, rest = text.partition(":")
    rate, _, followers = rest.partition(":")
    followers = followers or FOLLOWERS[0]
    if schedule not in ("ring", "pipelined") or not rate or followers not in FOLLOWERS:
        raise argparse.ArgumentTypeError(f"{text!r}: expected ring:RATE or pipelined:RATE[:one-process|separate]")
    return schedule, float(rate), followers


def step_work(run_dir: Path, schedule: str) -> dict:
    """Each loop node's own work per step [us]: from its input taken to its output's put (p50, p99; middle 70 %).

    The soil in the ring puts its reference at its deadline: its work ends before that wait (``computed_ns``).
    """
    import numpy as np

    out = {}
    for name in LOOP_NODES:
        last = "computed_ns" if name == "soil" and schedule == "ring" else "send_ns"
        try:
            with np.load(run_dir / f"{name}.npz") as z:
                start, end = z["input_ns"].astype(np.int64), z[last].astype(np.int64)
        except (OSError, KeyError):
            continue
        n = len(start)
        ok = (start > 0) & (end >= start)
        ok[: int(0.2 * n)] = ok[int(0.9 * n):] = False
        if ok.any():
            work = (end[ok] - start[ok]) * 1e-3
            out[name] = dict(p50=round(float(np.percentile(work, 50)), 1), p99=round(float(np.percentile(work, 99)), 1))
    return out


#: The loop's hops: (channel, writer, reader).
HOPS = (("reference", "soil", "compensator"), ("command", "compensator", "emulator"),
        ("measurement", "emulator", "soil"))


def hop_latency(run_dir: Path, schedule: str) -> dict:
    """Each hop's latency [us]: the writer's put of step k to the reader taking it (p50, p99; middle 70 %).

    The reader takes step k at its own step k + d, d the hop's delay on ``schedule``
    (:func:`rtdsst.loop.schedule.hop_delays`): pipelined, every hop waits for the
    reader's next deadline, so its latency is about a period less the writer's offset in it.
    """
    import numpy as np

    from rtdsst.loop.schedule import hop_delays

    delays = hop_delays(schedule)
    out = {}
    for channel, writer, reader in HOPS:
        d = getattr(delays, channel)
        try:
            with np.load(run_dir / f"{writer}.npz") as w, np.load(run_dir / f"{reader}.npz") as r:
                sent, taken = w["send_ns"].astype(np.int64), r["input_ns"].astype(np.int64)
        except (OSError, KeyError):
            continue
        n = min(sent.size, taken.size)
        sent, taken = sent[: n - d], taken[d:n]
        ok = (sent > 0) & (taken >= sent)
        ok[: int(0.2 * ok.size)] = ok[int(0.9 * ok.size):] = False
        if ok.any():
            lat = (taken[ok] - sent[ok]) * 1e-3
            out[channel] = {q: round(float(np.percentile(lat, int(q[1:]))), 1) for q in ("p50", "p99")}
    return out


def one_case(schedule: str, rate: float, duration: float, workdir: Path, motion: str = "",
             followers: str = FOLLOWERS[0]) -> dict:
    """The idle loop at ``rate``, then the default test on ``schedule`` at ``rate`` in real time (under ``motion``).

    ``followers``: ``realtime.followers`` (the compensator and the emulator in one process or two, pipelined).
    """
    idle = host_idle_loop(rate, IDLE_S)
    name = f"{schedule}-{rate:g}-{followers}"
    config = workdir / f"{name}.toml"
    config.write_text(f'[loop]\nschedule = "{schedule}"\n[realtime]\nfollowers = "{followers}"\n')
    run = one_rate(rate, duration, workdir, config=config, name=name, extra=("--motion", motion) if motion else ())
    summary = run.pop("summary", {}) or {}
    run.pop("rate_hz", None)
    work = step_work(workdir / name, schedule)
    hops = hop_latency(workdir / name, schedule)
    nodes = {}
    for name in LOOP_NODES:
        node = (summary.get("nodes") or {}).get(name) or {}
        steps = node.get("steps") or 0
        nodes[name] = dict(steps=steps, late=node.get("late"), overruns=node.get("overruns"),
                           skipped=node.get("skipped"), held=node.get("held"),
                           late_fraction=(node.get("late") or 0) / steps if steps else None,
                           cpus=(node.get("realtime") or {}).get("cpus"), step_work_us=work.get(name),
                           wake_lateness_us=(node.get("pacer") or {}).get("lateness_us"))
    eq = ((summary.get("comparison") or {}).get("ess-eq") or {})
    accuracy = {part: {k: (eq.get(part) or {}).get(k) for k in ("peak_error_pct", "nrms_pct")}
                for part in ("equipment_top", "structure_top")}
    late = [n["late_fraction"] for n in nodes.values() if n["late_fraction"] is not None]
    idle_late = idle.get("late_fraction")
    return dict(schedule=schedule, rate_hz=rate, followers=followers if schedule == "pipelined" else None,
                period_us=1e6 / rate, idle_loop=idle, nodes=nodes, hop_latency_us=hops,
                recorder_lost=summary.get("recorder_lost"), lost_total=summary.get("lost_total"),
                accuracy=accuracy, worst_late_fraction=max(late) if late else None,
                worst_over_idle_pp=(100 * (max(late) - idle_late)) if late and idle_late is not None else None,
                **run)


def _print(case: dict) -> None:
    idle = case["idle_loop"]
    followers = f", followers: {case['followers']}" if case.get("followers") else ""
    head = (f"{case['schedule']} at {case['rate_hz']:g} Hz ({case['period_us']:.0f} us{followers}): "
            f"exit {case.get('exit_code')}, "
            f"{case.get('steps')}/{case.get('n_steps')} steps; the idle loop late on "
            f"{100 * idle.get('late_fraction', float('nan')):.2f} %")
    print(head, flush=True)
    cpu = case.get("node_total_us_per_step") or {}
    for name, node in case["nodes"].items():
        frac = node["late_fraction"]
        work = node.get("step_work_us") or {}
        print(f"  {name:12s} late {node['late']} ({'-' if frac is None else f'{100 * frac:.2f} %'}), overruns "
              f"{node['overruns']}, cores {node['cpus']}, its step's work p50 {work.get('p50', float('nan')):.1f} us",
              flush=True)
    hops = case.get("hop_latency_us") or {}
    if hops:
        print("  hops, put to taken, p50 / p99: " + ", ".join(f"{ch} {h['p50']:.0f} / {h['p99']:.0f} us"
                                                          for ch, h in hops.items()), flush=True)
    if cpu:
        print("  CPU per step, each process (all threads): "
              + ", ".join(f"{process} {us:.1f} us" for process, us in cpu.items()), flush=True)
    eq = case["accuracy"]["equipment_top"]
    if eq.get("nrms_pct") is not None:
        print(f"  equipment top vs ess-eq: peak {eq['peak_error_pct']:+.2f} %, NRMS {eq['nrms_pct']:.2f} %; "
              f"worst node {case['worst_over_idle_pp']:+.2f} pp over the idle loop; lost {case['lost_total']} "
              f"(recorder {case['recorder_lost']})", flush=True)
    if "error" in case:
        print(f"  {case['error']} ({case.get('log_tail')})", flush=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", type=parse_case, nargs="+", default=[parse_case(c) for c in CASES],
                    help="schedule:rate[:one-process|separate] of each run (default: " + " ".join(CASES) + ")")
    ap.add_argument("--duration", type=float, default=60.0, help="test length of each run [s] (default 60)")
    ap.add_argument("--motion", default=MOTION, help="rtdsst-up --motion of every run ('': the default test's "
                    "El Centro, 31 s; default: %(default)s)")
    ap.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "pipelined_realtime.json")
    args = ap.parse_args(argv)
    meta = dict(command="python bench/pipelined_realtime.py " + " ".join(sys.argv[1:] if argv is None else argv),
                cpus=os.cpu_count(), loadavg_start=list(os.getloadavg()), duration_s=args.duration, idle_s=IDLE_S,
                motion=args.motion)
    cases = []
    with tempfile.TemporaryDirectory(prefix="rtdsst-pipelined-rt-") as tmp:
        for schedule, rate, followers in args.cases:
            cases.append(one_case(schedule, rate, args.duration, Path(tmp), args.motion, followers))
            _print(cases[-1])
    meta["loadavg_end"] = list(os.getloadavg())
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(dict(meta=meta, cases=cases), indent=1) + "\n")
    print(f"pipelined_realtime: wrote {args.out}")
    return 0 if all(c.get("exit_code") == 0 for c in cases) else 1


if __name__ == "__main__":
    raise SystemExit(main())
