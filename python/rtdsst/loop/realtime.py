"""Real-time process settings (RealtimeSpec) and absolute-deadline pacing.

Each setting is applied where the OS permits it; when it is not permitted (no
CAP_SYS_NICE, no RLIMIT_MEMLOCK, not Linux) the process warns once on stderr and
runs on without it. Issue 6 tunes the values; here they are configuration.
"""

from __future__ import annotations

import ctypes
import os
import sys
import time

from rtdsst.config.schema import RealtimeSpec

_PR_SET_TIMERSLACK = 29
_MCL_CURRENT, _MCL_FUTURE = 1, 2


def apply_realtime(spec: RealtimeSpec, who: str = "rtdsst") -> list[str]:
    """Apply CPU affinity, scheduling policy, memory locking and timer slack.

    Returns
    -------
    list of str
        One warning per setting that could not be applied (also printed once).
    """
    warnings: list[str] = []
    if spec.cpu >= 0:
        try:
            os.sched_setaffinity(0, {spec.cpu})
        except (OSError, AttributeError, ValueError) as exc:
            warnings.append(f"cannot pin to CPU {spec.cpu} ({exc})")
    if spec.policy != "other":
        policy = os.SCHED_FIFO if spec.policy == "fifo" else os.SCHED_RR
        try:
            os.sched_setscheduler(0, policy, os.sched_param(max(1, spec.priority)))
        except (OSError, AttributeError) as exc:
            warnings.append(f"cannot set scheduling policy {spec.policy} priority {spec.priority} ({exc})")
    libc = _libc()
    if spec.lock_memory:
        if libc is None or libc.mlockall(_MCL_CURRENT | _MCL_FUTURE) != 0:
            err = ctypes.get_errno() if libc is not None else 0
            warnings.append(f"cannot lock memory (mlockall: {os.strerror(err) if err else 'unavailable'})")
    if spec.timer_slack_ns > 0:
        if libc is None or libc.prctl(_PR_SET_TIMERSLACK, ctypes.c_ulong(spec.timer_slack_ns), 0, 0, 0) != 0:
            warnings.append(f"cannot set timer slack to {spec.timer_slack_ns} ns")
    for text in warnings:
        print(f"{who}: warning: {text}; running without it", file=sys.stderr)
    return warnings


def _libc():
    if not sys.platform.startswith("linux"):
        return None
    try:
        return ctypes.CDLL("libc.so.6", use_errno=True)
    except OSError:
        return None


def sleep_until(deadline_ns: int, wait: str = "sleep", spin_margin_ns: int = 200_000) -> None:
    """Wait until the absolute wall-clock time ``deadline_ns`` (``time.time_ns()`` epoch).

    The deadline is absolute (t0 + k*dt), so errors do not accumulate from step to step,
    as with ``clock_nanosleep(TIMER_ABSTIME)``. ``wait="spin"`` sleeps to within
    ``spin_margin_ns`` of the deadline and spins the rest (less jitter, one busy core).
    """
    while True:
        remaining = deadline_ns - time.time_ns()
        if remaining <= 0:
            return
        if wait == "spin":
            if remaining > spin_margin_ns:
                time.sleep((remaining - spin_margin_ns) * 1e-9)
            continue
        time.sleep(remaining * 1e-9)
