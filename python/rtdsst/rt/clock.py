"""Absolute-deadline pacing of the read -> update -> write loop (ros2_control style).

Deadlines lie on a fixed grid ``t0 + k * period`` of ``time.monotonic_ns``
(CLOCK_MONOTONIC). The loop calls :meth:`Pacer.wait_next` once per step; it waits
for the next deadline and returns the step's *lateness* (wake-up time minus
deadline, >= 0). Waiting for an absolute deadline, not for "period minus the time
the work took", keeps the loop from drifting.

Overrun rule (skip, never burst): when a wake-up comes a full period or more after
its deadline, the grid points that already passed are *skipped*: they are counted
(``overruns`` once per event, ``skipped`` per lost grid point) and the next
deadline is the first grid point after the wake-up. The loop never runs steps
back-to-back to catch up (a burst of commands after a host stall would hit the
table as a jerk), and it stays in phase with the grid, i.e. with the wall clock
of the hardware it talks to. Re-anchoring the grid on the late wake-up was
rejected: it hides the stall from the phase and lets the test drift from real
time by the sum of all stalls.

A step is *late* when its lateness exceeds ``late_fraction`` of the period
(default 10 %); an *overrun* is lateness of one period or more (the next deadline
had passed too). Both are counted; every lateness goes into a preallocated
:class:`~rtdsst.rt.histogram.LatencyHistogram`.

Wait strategies
---------------
``sleep``
    ``clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)`` through ctypes (the GIL is
    released); falls back to :func:`time.sleep` of the remaining time.
``pysleep``
    :func:`time.sleep` of the remaining time (relative), kept for comparison.
``hybrid``
    absolute sleep until ``spin_ns`` before the deadline, then spin.
``spin``
    busy-wait on the clock: the lowest lateness on an idle core, but it burns the
    core (never combine with SCHED_FIFO).
``block``
    no waiting: the caller blocks elsewhere (on the next message); the pacer only
    measures lateness and counts overruns against the grid.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import time
from collections.abc import Callable

from rtdsst.rt.histogram import LatencyHistogram

__all__ = ["WAIT_STRATEGIES", "Pacer", "abs_sleeper", "epoch_to_monotonic_ns", "pacer_wait_for"]

WAIT_STRATEGIES = ("sleep", "pysleep", "hybrid", "spin", "block")

_CLOCK_MONOTONIC = 1
_TIMER_ABSTIME = 1
_EINTR = 4


def pacer_wait_for(policy: str) -> str:
    """The pacer wait strategy measured best for a scheduling policy (``docs/timing.md``).

    ``hybrid`` under an RT policy (``fifo``/``rr``: the spin tail cannot be
    preempted and the sleep part keeps the core free); ``sleep`` otherwise
    (a spinning SCHED_OTHER task is preempted and overruns more).

    Parameters
    ----------
    policy : str
        The scheduling policy actually applied: :attr:`rtdsst.rt.AppliedSettings.policy`.

    Returns
    -------
    str
        ``hybrid`` or ``sleep``.
    """
    return "hybrid" if policy in ("fifo", "rr") else "sleep"


def epoch_to_monotonic_ns(t_epoch_ns: int) -> int:
    """Convert a ``time.time_ns()`` instant (e.g. a START message's t0) to ``time.monotonic_ns()``.

    The offset between the two clocks is read once, now (a few hundred ns of
    uncertainty); pace on the monotonic clock afterwards so that a wall-clock
    step (NTP) does not move the deadlines.

    Parameters
    ----------
    t_epoch_ns : int
        The instant on the wall clock [ns since the Unix epoch].

    Returns
    -------
    int
        The same instant on ``time.monotonic_ns()`` [ns].
    """
    offset = time.time_ns() - time.monotonic_ns()
    return int(t_epoch_ns) - offset


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


def sleep_until_epoch(deadline_ns: int, wait: str = "sleep", spin_margin_ns: int = 200_000) -> None:
    """Wait until the absolute wall-clock time ``deadline_ns`` (``time.time_ns()`` epoch).

    For a node's own sampling instants (the emulator's wall clock, a ramp in real time).
    The deadline is absolute (t0 + k dt), so errors do not accumulate from step to step,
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


def _relative_sleep_until(deadline_ns: int, clock: Callable[[], int] = time.monotonic_ns) -> None:
    remaining = deadline_ns - clock()
    if remaining > 0:
        time.sleep(remaining * 1e-9)


def abs_sleeper() -> Callable[[int], None]:
    """A function ``sleep_until(deadline_ns)`` on CLOCK_MONOTONIC with an absolute deadline.

    Uses ``clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, ...)`` from libc via
    ctypes (retried on EINTR); falls back to a relative :func:`time.sleep` when
    libc or the call is unavailable.

    Returns
    -------
    callable
        ``sleep_until(deadline_ns)``, the deadline on ``time.monotonic_ns()`` [ns].
    """
    name = ctypes.util.find_library("c") or "libc.so.6"
    try:
        libc = ctypes.CDLL(name, use_errno=True)
        nanosleep = libc.clock_nanosleep
    except (OSError, AttributeError):
        return _relative_sleep_until
    nanosleep.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.POINTER(_Timespec), ctypes.c_void_p]
    nanosleep.restype = ctypes.c_int
    ts = _Timespec()  # allocated once, reused every call
    ts_ref = ctypes.byref(ts)

    def sleep_until(deadline_ns: int) -> None:
        ts.tv_sec, ts.tv_nsec = divmod(deadline_ns, 1_000_000_000)
        while nanosleep(_CLOCK_MONOTONIC, _TIMER_ABSTIME, ts_ref, None) == _EINTR:
            pass

    return sleep_until


class Pacer:
    """Wait for absolute deadlines ``t0 + k * period`` and account for lateness.

    Parameters
    ----------
    period_ns : int
        Loop period [ns] (1_000_000 for 1 kHz).
    t0_ns : int, optional
        Grid origin on ``clock`` [ns]; the first deadline is ``t0 + period``.
        Default: the clock at construction.
    wait : str
        One of :data:`WAIT_STRATEGIES` (see the module docstring).
    spin_ns : int, optional
        For ``hybrid``: how long before the deadline to stop sleeping and spin [ns].
        Default: a quarter period, at most 200 us.
    late_fraction : float
        A step is counted late when its lateness exceeds this fraction of the period.
    clock : callable, optional
        ``() -> int`` nanoseconds; default :func:`time.monotonic_ns`. Inject a fake
        clock in tests.
    sleep_until : callable, optional
        ``(deadline_ns) -> None``; default :func:`abs_sleeper` (only with the real clock).
    """

    def __init__(
        self,
        period_ns: int,
        t0_ns: int | None = None,
        wait: str = "sleep",
        *,
        spin_ns: int | None = None,
        late_fraction: float = 0.1,
        clock: Callable[[], int] | None = None,
        sleep_until: Callable[[int], None] | None = None,
    ) -> None:
        if int(period_ns) <= 0:
            raise ValueError(f"Pacer period_ns: found {period_ns}; expected a positive number of nanoseconds")
        if wait not in WAIT_STRATEGIES:
            raise ValueError(f"Pacer wait: found {wait!r}; expected one of {', '.join(WAIT_STRATEGIES)}")
        if not 0.0 < late_fraction <= 1.0:
            raise ValueError(f"Pacer late_fraction: found {late_fraction}; expected 0 < value <= 1")
        self.period_ns = int(period_ns)
        self.wait = wait
        self._clock = clock or time.monotonic_ns
        if sleep_until is None:
            sleep_until = abs_sleeper() if clock is None else None
            if wait == "pysleep" and clock is None:
                sleep_until = _relative_sleep_until
        if sleep_until is None and wait in ("sleep", "pysleep", "hybrid"):
            raise ValueError("Pacer: a custom clock needs a matching sleep_until function")
        self._sleep_until = sleep_until
        self.spin_ns = int(spin_ns) if spin_ns is not None else min(self.period_ns // 4, 200_000)
        self.late_threshold_ns = int(late_fraction * self.period_ns)
        self.t0_ns = self._clock() if t0_ns is None else int(t0_ns)
        self.next_deadline_ns = self.t0_ns + self.period_ns
        self.histogram = LatencyHistogram()
        self.steps = 0
        self.late = 0
        self.overruns = 0
        self.skipped = 0

    def _wait_until(self, deadline: int) -> int:
        clock = self._clock
        if self.wait == "block":
            return clock()
        if self.wait in ("sleep", "pysleep"):
            now = clock()
            if now < deadline:
                self._sleep_until(deadline)
                now = clock()
            return now
        if self.wait == "hybrid":
            now = clock()
            if deadline - now > self.spin_ns:
                self._sleep_until(deadline - self.spin_ns)
        now = clock()
        while now < deadline:  # spin (and the tail of hybrid)
            now = clock()
        return now

    def wait_next(self) -> int:
        """Wait for the next deadline; return this step's lateness [ns] (>= 0 unless ``block``).

        In ``block`` mode the call does not wait and the lateness is negative when
        the step came before its deadline (recorded as 0 in the histogram).
        """
        deadline = self.next_deadline_ns
        now = self._wait_until(deadline)
        lateness = self._count(now - deadline)
        if lateness >= self.period_ns:
            missed = lateness // self.period_ns
            self.skipped += missed
            self.next_deadline_ns = deadline + (missed + 1) * self.period_ns
        else:
            self.next_deadline_ns = deadline + self.period_ns
        return lateness

    def slack_ns(self) -> int:
        """Time left before the next deadline [ns] (negative once it has passed)."""
        return self.next_deadline_ns - self._clock()

    def account(self, deadline_ns: int) -> int:
        """Count one step against a deadline given from outside; return its lateness [ns].

        For a follower of another process's grid (the emulator under the sample clock
        judges command k against the soil's deadline, which the message's ``slip``
        tells): no wait and no grid of its own, so nothing here can drift from the
        leader's. Late and overrun are counted as in :meth:`wait_next`.
        """
        return self._count(self._clock() - int(deadline_ns))

    def _count(self, lateness: int) -> int:
        self.steps += 1
        self.histogram.record(lateness)
        if lateness > self.late_threshold_ns:
            self.late += 1
        if lateness >= self.period_ns:
            self.overruns += 1
        return lateness

    def reanchor(self, t0_ns: int | None = None) -> None:
        """Start a new grid at ``t0_ns`` (default: now), e.g. after a deliberate pause."""
        self.t0_ns = self._clock() if t0_ns is None else int(t0_ns)
        self.next_deadline_ns = self.t0_ns + self.period_ns

    def stats(self) -> dict:
        """Counts and lateness percentiles [us] for the run summary."""
        out = {
            "period_us": self.period_ns / 1e3,
            "wait": self.wait,
            "steps": self.steps,
            "late": self.late,
            "late_fraction": self.late / self.steps if self.steps else 0.0,
            "late_threshold_us": self.late_threshold_ns / 1e3,
            "overruns": self.overruns,
            "skipped": self.skipped,
        }
        out["lateness_us"] = self.histogram.summary_us()
        return out
