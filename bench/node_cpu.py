"""What each loop process costs the machine per step, all of it: every thread's CPU time, not only the step's work.

The step timings of the nodes (``compute``, ``put``) say how long a step's own code ran;
a process also spends CPU on receiving (Zenoh's threads), its heartbeats and taps, its
pacer's wait (the soil's hybrid wait spins the last part of each period) and Python's
own bookkeeping. This bench runs the default test in real time with ``rtdsst-up`` at
each rate, reads ``/proc/PID/task/TID/stat`` of every loop process (utime + stime) a
few times a second, and reports the CPU per step of each thread over the middle of the
loop (from 20 % to 90 % of its steps, by the soil's send times), so a rate's budget on
the critical core can be read off: the loop processes share that one core.

    .venv/bin/python bench/node_cpu.py [--rates 1000 2000] [--duration 20]
                                       [--out bench/results/node_cpu.json]
"""

from __future__ import annotations

import argparse
import json
import os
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

from up_runs import node_pids, realtime_up  # noqa: E402

SAMPLE_S = 0.25
START_WITHIN_S = 300.0  # the first run may build the model
WINDOW = (0.2, 0.9)  # of the loop's steps, by the soil's send times
CLOCK_TICKS = os.sysconf("SC_CLK_TCK")


def thread_cpu(pid: int) -> dict[str, float]:
    """CPU seconds (user + system) of each thread name of process ``pid`` (threads of one name summed).

    Parameters
    ----------
    pid : int
        The process.

    Returns
    -------
    dict
        Thread name (``/proc/PID/task/TID/comm``) -> CPU seconds; {} once the process is gone.
    """
    out: dict[str, float] = {}
    try:
        tids = os.listdir(f"/proc/{pid}/task")
    except OSError:
        return out
    for tid in tids:
        try:
            name = Path(f"/proc/{pid}/task/{tid}/comm").read_text().strip()
            fields = Path(f"/proc/{pid}/task/{tid}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:  # the thread ended meanwhile
            continue
        out[name] = out.get(name, 0.0) + (int(fields[11]) + int(fields[12])) / CLOCK_TICKS
    return out


def one_rate(rate: float, duration: float, workdir: Path, config: Path | None = None, name: str = "",
             extra: tuple[str, ...] = ()) -> dict:
    """One real-time run at ``rate``: the CPU per step of each loop process's threads over the loop's middle.

    ``config``: a test description (default: the built-in one); ``name``: the run's folder name;
    ``extra``: more rtdsst-up options. The record also has the run's summary (``summary``).
    """
    out_dir = workdir / (name or f"run-{rate:g}")
    cmd, env = realtime_up(out_dir, duration, START_WITHIN_S, standin=False)
    cmd += ["--rate", f"{rate:g}", "--quiet", *extra] + ([str(config)] if config else [])
    samples = []  # (time.time_ns(), {node: {thread: cpu_s}})
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    pids: dict[str, int] = {}  # by process: its nodes joined by "+" (the followers may share one)
    while proc.poll() is None:
        by_pid: dict[int, list] = {}
        for node, pid in node_pids(out_dir).items():  # rtdsst-up starts them one by one: a scan may miss some
            by_pid.setdefault(pid, []).append(node)
        pids.update(("+".join(nodes), pid) for pid, nodes in by_pid.items())
        if pids:
            samples.append((time.time_ns(), {node: thread_cpu(pid) for node, pid in pids.items()}))
        time.sleep(SAMPLE_S)
    err = proc.stderr.read().decode(errors="replace").strip().splitlines()
    record = dict(rate_hz=rate, exit_code=proc.returncode, log_tail=err[-2:])
    try:
        with np.load(out_dir / "soil.npz") as soil:
            sent = soil["sent_ns"][soil["sent_ns"] > 0]
        summary = json.loads((out_dir / "summary.json").read_text())
    except (OSError, KeyError, ValueError) as exc:
        return record | dict(error=f"no run files: {exc}")
    lo, hi = (int(sent[int(f * (sent.size - 1))]) for f in WINDOW)
    inside = [(t, s) for t, s in samples if lo <= t <= hi and all(s.get(n) for n in pids)]
    if len(inside) < 2:
        return record | dict(error="fewer than two samples inside the loop's window")
    (ta, a), (tb, b) = inside[0], inside[-1]
    steps = (tb - ta) * 1e-9 * rate
    per_step = {node: {name: round(1e6 * (cpu - a[node].get(name, 0.0)) / steps, 1)
                       for name, cpu in sorted(b[node].items()) if cpu - a[node].get(name, 0.0) > 0}
                for node in sorted(b)}
    totals = {node: round(sum(threads.values()), 1) for node, threads in per_step.items()}
    loop_nodes = [n for n in totals if n != "recorder"]
    return record | dict(
        summary=summary,
        window_s=round((tb - ta) * 1e-9, 2), steps=summary.get("steps"), n_steps=summary.get("n_steps"),
        soil_late=(summary.get("nodes", {}).get("soil") or {}).get("late"),
        cpu_us_per_step=per_step, node_total_us_per_step=totals,
        loop_total_us_per_step=round(sum(totals[n] for n in loop_nodes), 1),
        loop_total_over_period=round(sum(totals[n] for n in loop_nodes) * rate * 1e-6, 3))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rates", type=float, nargs="+", default=[1000.0, 2000.0])
    ap.add_argument("--duration", type=float, default=20.0, help="test length of each run [s] (default 20)")
    ap.add_argument("--out", type=Path)
    args = ap.parse_args(argv)
    meta = dict(command="python bench/node_cpu.py " + " ".join(sys.argv[1:]), cpus=os.cpu_count(),
                loadavg_start=list(os.getloadavg()), duration_s=args.duration, window_of_steps=list(WINDOW))
    results = []
    with tempfile.TemporaryDirectory(prefix="rtdsst-node-cpu-") as tmp:
        for rate in args.rates:
            r = one_rate(rate, args.duration, Path(tmp))
            r.pop("summary", None)
            results.append(r)
            if "error" in r:
                print(f"node_cpu: {rate:g} Hz: {r['error']} (exit {r['exit_code']}; {r['log_tail']})", flush=True)
                continue
            print(f"node_cpu: {rate:g} Hz ({1e6 / rate:.0f} us period), {r['steps']}/{r['n_steps']} steps, "
                  f"soil late {r['soil_late']}; CPU per step over {r['window_s']} s [us]:", flush=True)
            for node, threads in r["cpu_us_per_step"].items():
                parts = ", ".join(f"{name} {v:g}" for name, v in threads.items())
                print(f"  {node:12s} {r['node_total_us_per_step'][node]:7.1f}  ({parts})", flush=True)
            print(f"  loop processes {r['loop_total_us_per_step']:.1f} us per step = "
                  f"{100 * r['loop_total_over_period']:.0f} % of a core", flush=True)
    meta["loadavg_end"] = list(os.getloadavg())
    if args.out:
        args.out.write_text(json.dumps(dict(meta=meta, rates=results), indent=1) + "\n")
        print(f"node_cpu: wrote {args.out}")
    return 0 if all("error" not in r for r in results) else 1


if __name__ == "__main__":
    raise SystemExit(main())
