"""The sample-clock emulator judges each command on the soil's grid (the header's slip).

A scripted command stream and a scripted clock: no Zenoh, no real time.
"""

from __future__ import annotations

import numpy as np

from rtdsst.bridge import wire
from rtdsst.nodes import emulator
from rtdsst.rt import clock as rt_clock

DT = 1_000_000  # 1 kHz
T0 = 10 * DT  # START's t0 on the (scripted) monotonic clock


class ScriptedClockRuntime:
    """``receive("command", k)`` returns command k and moves the clock to its arrival time."""

    def __init__(self, arrivals, slips):
        self.arrivals, self.slips = arrivals, slips
        self.now = 0
        self.counts = dict(steps=0, late=0, lost=0, held=0, overruns=0)
        self.published = []  # (step, slip) of each measurement

    def clock(self):
        return self.now

    def receive(self, channel, k):
        self.now = self.arrivals[k]
        return wire.Message(wire.MessageType.COMMAND, k, k * DT, 0, (0.0, 0.0, 0.0, 0.0), self.slips[k] % 65536)

    def publish(self, channel, step, t_ns, row, slip=0):
        self.published.append((step, slip))

    def tick(self, steps):
        self.counts["steps"] = steps


class NullBlock:
    def step(self, k, drive, row, command_step):
        row[:] = 0.0


def _run(monkeypatch, arrivals, slips):
    rt = ScriptedClockRuntime(arrivals, slips)
    monkeypatch.setattr(emulator, "Pacer", lambda period, t0, wait: rt_clock.Pacer(period, t0, wait, clock=rt.clock))
    monkeypatch.setattr(emulator, "epoch_to_monotonic_ns", lambda t: t)
    emulator._run_sample(rt, NullBlock(), np.zeros((len(arrivals), 16)), T0, DT, realtime=True)
    return rt


def _soil_grid(n, skip_at, skipped, hop=0.3):
    """Arrival of command k: reference k leaves at t0 + (k + slip) dt (the soil's grid), then one hop."""
    slips = [skipped if k >= skip_at else 0 for k in range(n)]
    arrivals = [T0 + (k + slips[k]) * DT + int(hop * DT) for k in range(n)]
    return arrivals, slips


def test_after_the_soil_skips_on_time_commands_are_not_late(monkeypatch):
    arrivals, slips = _soil_grid(40, skip_at=10, skipped=2)
    rt = _run(monkeypatch, arrivals, slips)
    assert rt.counts["late"] == 0 and rt.counts["overruns"] == 0
    assert [s for _, s in rt.published] == slips  # carried on with the measurement


def test_without_the_slip_every_command_after_a_skip_would_look_late(monkeypatch):
    """The session-4 artefact, reproduced by hiding the slip: the check above can fail."""
    arrivals, _slips = _soil_grid(40, skip_at=10, skipped=1)
    rt = _run(monkeypatch, arrivals, [0] * 40)
    assert rt.counts["late"] == 30 and rt.counts["overruns"] == 0


def test_late_and_overrun_commands_are_counted_on_the_soil_grid(monkeypatch):
    arrivals, slips = _soil_grid(40, skip_at=10, skipped=3)
    arrivals[5] += int(0.75 * DT)  # 0.05 dt past its deadline: not late (threshold 10 %)
    arrivals[20] += int(0.85 * DT)  # 0.15 dt past: late
    arrivals[30] += int(1.9 * DT)  # 1.2 dt past: late and an overrun
    rt = _run(monkeypatch, arrivals, slips)
    assert rt.counts["late"] == 2 and rt.counts["overruns"] == 1


def test_a_wrapped_slip_is_unwrapped(monkeypatch):
    """The u16 wraps after 65536 skipped periods; the deadline must not jump back."""
    n = 6
    slips = [65534, 65535, 65536, 65537, 65538, 65539]
    arrivals = [T0 + (k + slips[k]) * DT + int(0.3 * DT) for k in range(n)]
    rt = _run(monkeypatch, arrivals, slips)
    assert rt.counts["late"] == 0
