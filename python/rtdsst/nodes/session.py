"""The parts every rtdsst process shares: exit codes, the Zenoh session, the heartbeat, stop signals.

The loop nodes (:mod:`rtdsst.nodes.runner`), the recorder and the launcher
(:mod:`rtdsst.nodes.launcher`) are built from these, so that a rule of a process's
life (how it opens and closes its session, how often it beats, what a signal does,
which exit code means what) is written once.
"""

from __future__ import annotations

import enum
import os
import signal
import sys
import threading
import time

from rtdsst.bridge import wire


class ExitCode(enum.IntEnum):
    """Exit codes of every rtdsst process."""

    #: The test ran to its end.
    OK = 0
    #: This process saw a fault (its own, or a process it supervises failed).
    FAULT = 1
    #: A user error before anything ran: a bad option, configuration or file.
    USAGE = 2
    #: It only followed another process's fault, a STOP or a signal to its safe state.
    SAFE_STOP = 3
    #: Stopped by SIGINT/SIGTERM (the launcher; 128 + SIGINT by convention).
    INTERRUPTED = 130


#: Name of the launcher (``rtdsst-up``) on the status keys: its heartbeat.
LAUNCHER_NAME = "up"


def open_session(profile: str, *, listen=None, connect=None, zenoh_threads: int = 0):
    """A Zenoh session on ``profile`` with ``listen``/``connect`` replacing the profile's endpoints.

    ``zenoh_threads`` (``realtime.zenoh_threads``) is set first: Zenoh's runtime reads
    it when the first session opens, and the threads it starts inherit this process's
    placement and policy.
    """
    import zenoh

    from rtdsst.bridge.zenoh_config import load_zenoh_config, set_zenoh_threads

    conf = load_zenoh_config(profile, listen=listen, connect=connect)
    set_zenoh_threads(zenoh_threads)
    return zenoh.open(conf)


def side_bus(options):
    """``(profile, listen, connect)`` of the side bus of a process's options; None when one bus carries every key.

    The ``mesh`` runs two buses (``side_listen`` set): the loop's data on its low-latency
    links, every other key (status, control, aborts, events, taps, ramp) on the queued
    side bus (:data:`rtdsst.bridge.zenoh_config.SIDE_PROFILE`), where a stalled subscriber
    drops messages instead of holding a put.
    """
    from rtdsst.bridge.zenoh_config import SIDE_PROFILE

    listen = getattr(options, "side_listen", None)
    if listen is None:
        return None
    return SIDE_PROFILE, tuple(listen), tuple(getattr(options, "side_connect", None) or ())


def loop_publisher_options() -> dict:
    """Options of a publisher on the loop's path: sent at once, never dropped."""
    import zenoh

    return dict(express=True, congestion_control=zenoh.CongestionControl.BLOCK)


def side_publisher_options() -> dict:
    """Options of a publisher whose subscriber may stall (the recorder's taps, events).

    A stalled subscriber must never stall the loop: with ``DROP`` a full queue drops
    the message instead of blocking the put. What the recorder misses is in the
    nodes' own files and is merged into the recording afterwards.
    """
    import zenoh

    return dict(express=True, congestion_control=zenoh.CongestionControl.DROP)


def close_session(session, declared=()) -> None:
    """Undeclare ``declared`` and close ``session``; never raises (closing must not hide a fault)."""
    for entity in declared:
        try:
            entity.undeclare()
        except Exception:
            pass
    if session is not None:
        try:
            session.close()
        except Exception:
            pass


class Heartbeat:
    """A process's status message on ``node/<name>/status``, at most once a ``period``.

    Parameters
    ----------
    publisher : zenoh.Publisher
        On the process's status key.
    period : float
        ``safety.heartbeat_period`` [s].
    """

    def __init__(self, publisher, period: float):
        self.publisher = publisher
        self.period_ns = int(round(period * 1e9))
        self.next_ns = 0
        self._buffer = bytearray(wire.STATUS.size)

    def due(self, now_ns: int) -> bool:
        return now_ns >= self.next_ns

    def beat(self, values, step: int = 0, *, force: bool = False, now_ns: int | None = None) -> bool:
        """Publish the status ``values`` (``wire.STATUS`` fields) if due or ``force``; True if sent."""
        now = time.time_ns() if now_ns is None else now_ns
        if not force and now < self.next_ns:
            return False
        self.next_ns = now + self.period_ns
        wire.STATUS.pack_into(self._buffer, int(step), 0, now, values)
        self.publisher.put(bytes(self._buffer))
        return True


def status_values(state, steps=0, late=0, lost=0, held=0, overruns=0, cycle_last=0.0, cycle_max=0.0) -> tuple:
    """The fields of a ``wire.STATUS`` message, in wire order."""
    return (float(state), steps, late, lost, held, overruns, cycle_last, cycle_max)


class StopSignals:
    """SIGINT and SIGTERM ask the process to stop (once, with the signal's name) instead of killing it.

    The handlers stay until :meth:`restore` is called, which a process never does
    before its files are closed: a second SIGTERM while the recording closes must not
    cut it. Outside the main thread (a runtime inside a test) nothing is installed.
    Several in one process (nodes sharing it) all stop: a handler also calls the one
    it replaced when that is another :class:`StopSignals`'s.

    Parameters
    ----------
    on_stop : callable
        ``on_stop(reason)`` with ``reason = "signal SIGTERM"``; called from the handler,
        so it only sets flags and wakes waits.
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self, on_stop):
        self.on_stop = on_stop
        self.received = ""
        self._previous = {}
        if threading.current_thread() is not threading.main_thread():
            return
        for sig in self.SIGNALS:
            self._previous[sig] = signal.signal(sig, self._handler)

    def _handler(self, signum, frame) -> None:
        name = signal.Signals(signum).name
        if not self.received:
            self.received = name
        self.on_stop(f"signal {name}")
        previous = self._previous.get(signum)
        if isinstance(getattr(previous, "__self__", None), StopSignals):  # nodes sharing a process: each one stops
            previous(signum, frame)

    def restore(self) -> None:
        """Put the previous handlers back (an embedded process, once everything is closed)."""
        for sig, old in self._previous.items():
            signal.signal(sig, old)
        self._previous = {}


def exit_now(code: int) -> None:
    """Exit the process with ``code`` without the interpreter's shutdown.

    Every file is written and the session closed by then; Zenoh's threads make the
    interpreter's own shutdown take up to ~0.9 s here, which would delay every
    process's safe state and the launcher's exit after a fault. Only the entry points
    of the processes call it, never a function called from Python.
    """
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(int(code))
