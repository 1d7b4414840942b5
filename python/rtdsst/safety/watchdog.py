"""Heartbeat watchdog: the time each peer was last heard, and which one has been silent too long."""

from __future__ import annotations

import time


class PeerWatchdog:
    """Last-heard times of the peers of a node (fed from the status subscriber's thread).

    Parameters
    ----------
    peers : iterable of str
        Processes to watch (their status key ``node/<name>/status`` is the heartbeat).
    limit_s : float
        Longest silence [s] (``safety.watchdog_periods * safety.heartbeat_period``).
    clock : callable
        Monotonic clock [s] (tests pass a fake one).
    """

    def __init__(self, peers, limit_s: float, clock=time.monotonic):
        self.limit_s = float(limit_s)
        self.clock = clock
        self.peers = tuple(peers)
        self.armed = False
        self.last = {p: None for p in self.peers}

    def heard(self, name: str) -> None:
        """Note a heartbeat of ``name`` (thread-safe enough: one dict store)."""
        if name in self.last:
            self.last[name] = self.clock()

    def arm(self) -> None:
        """Start watching (at START) the peers heard so far; one never heard is not part of this run."""
        now = self.clock()
        self.last = {p: now for p, t in self.last.items() if t is not None}
        self.armed = True

    def silent(self) -> tuple[str, float] | None:
        """(name, silence [s]) of the first peer silent beyond the limit, else None."""
        if not self.armed:
            return None
        now = self.clock()
        for p, t in self.last.items():
            if t is not None and now - t > self.limit_s:
                return p, now - t
        return None
