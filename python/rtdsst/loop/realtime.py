"""Absolute wall-clock deadlines for the nodes' own waits (the emulator's wall clock, ramps).

The process settings (placement, policy, memory locking, timer slack) are applied
by :func:`rtdsst.rt.settings.apply_realtime` (from :class:`rtdsst.nodes.base.NodeRuntime`);
the soil's deadlines by :class:`rtdsst.rt.Pacer`.
"""

from __future__ import annotations

import time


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
