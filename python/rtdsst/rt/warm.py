"""Keep the critical core from going idle: a SCHED_IDLE busy loop pinned to it.

On a virtual machine an idle virtual CPU halts and the host deschedules it; waking
it again for the next message costs hundreds of microseconds per hop (measured
here at 1 kHz: loop cycle p50 1083-1147 us without, 591-640 us with this loop on
the critical core; late steps 74-79 % -> 8-11 %, docs/timing.md). A SCHED_IDLE
task only runs when nothing else can, so every SCHED_FIFO (and normal) task on the
core preempts it at once; it costs the core's idle time (power), never the loop's.

``python -m rtdsst.rt.warm CPU [--seconds S]``: started by rtdsst-up when
``realtime.keep_warm`` is on (and the critical processes are pinned); it ends with
rtdsst-up (parent-death signal) or after ``S`` seconds.
"""

from __future__ import annotations

import argparse
import os
import time


def keep_warm(cpu: int, seconds: float | None = None) -> None:
    """Busy-loop on ``cpu`` under SCHED_IDLE until killed (or ``seconds`` passed)."""
    os.sched_setaffinity(0, {cpu})
    idle = getattr(os, "SCHED_IDLE", None)
    if idle is not None:
        os.sched_setscheduler(0, idle, os.sched_param(0))
    else:  # not Linux: the kindest normal priority
        os.nice(19)
    end = None if seconds is None else time.monotonic() + seconds
    clock = time.monotonic
    while end is None or clock() < end:
        for _ in range(10000):  # check the clock now and then only
            pass


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m rtdsst.rt.warm", description=__doc__.split("\n\n")[0])
    parser.add_argument("cpu", type=int, help="the critical core")
    parser.add_argument("--seconds", type=float, default=None, help="stop after this long (default: until killed)")
    args = parser.parse_args(argv)
    try:
        keep_warm(args.cpu, args.seconds)
    except KeyboardInterrupt:
        pass
    except OSError as exc:  # a core that does not exist, a policy not permitted: the test runs without it
        print(f"rtdsst warm-core: not started ({exc})", flush=True)
        return 0
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
