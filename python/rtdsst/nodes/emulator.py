"""Emulator node: the 'true' table and specimen; applies command k - d, publishes measurement k.

d is the schedule's command hop (:func:`rtdsst.loop.schedule.hop_delays`): 0 in the
ring, 1 pipelined, where sample 0 has no command yet and the table stays at rest
(``command_step`` -1). Below, "command k" is the one sample k applies, k - d.

Clocks (``emulator.clock``):

``sample``
    advances one sample per command: waits for command k (deterministic, like
    lockstep). In realtime mode a command arriving more than 10 % of a period after
    the end of its sample, t0 + (k + 1 + slip) dt, is counted *late* (but still applied: the
    result stays exact); a full period or more is an overrun. The deadline is on the
    soil's grid, which moves on when the soil skips periods: the header's ``slip``
    says by how much (:meth:`rtdsst.rt.Pacer.account`: it counts, never waits).
    On the pipelined schedule in real time it keeps its own deadlines instead,
    t0 + (k + slip) dt (slip from the command's header), and computes sample k there
    once command k-1 is in its mailbox (:mod:`rtdsst.bridge.mailbox`): it still never
    holds, so the result equals lockstep's; a command after the deadline is *late*.
``wall``
    advances with real time like hardware: sample k is computed at
    t0 + (k + 1/2) dt whether or not command k has arrived. If it has not, the
    newest command already received is *held* (zero-order hold of the drive, as a
    DAC would), counted ``held`` and ``late``; commands that arrive after their
    sample are discarded, never applied out of order. The hold is limited to
    :data:`HOLD_LIMIT` consecutive samples: past that the emulator stops the test
    (FAILED), as a table controller trips on a dead command link.

Safety (the last line of defence, as the table's driver): every sample is checked
(:class:`rtdsst.safety.guard.TableGuard`): a command the table governor changed is
counted by the limit it met and aborts with ``limits.on_limit = "abort"``; the payload
force beyond ``limits.force`` (base shear) is an interlock that stops the test in any
mode; a non-finite or out-of-bound response is a divergence. Whatever ends the loop
early (a fault here, an abort from another process, a lost peer, SIGTERM/SIGINT, STOP)
the table is brought to rest by :func:`ramp_down` (the plan of
:mod:`rtdsst.safety.ramp`, run in closed loop) before the process exits; the ramp
samples go out on ``table/ramp`` and into ``emulator.npz`` (``ramp``), its cause and
timing into ``emulator.json`` (``ramp``). With the wall clock the ramp runs in real
time; with the sample clock as fast as it computes.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from rtdsst.bridge import wire
from rtdsst.loop.schedule import clock_schedule, hop_delays
from rtdsst.nodes.runner import LoopNode
from rtdsst.nodes.runtime import NodeFailure
from rtdsst.rt.clock import sleep_until_epoch
from rtdsst.safety.faults import Fault
from rtdsst.safety.guard import TableGuard
from rtdsst.safety.kinematics import table_governor

#: Longest run of consecutive held samples before the wall-clock emulator stops.
HOLD_LIMIT = 100
#: Phase of the wall-clock emulator's sample instant within the period.
WALL_PHASE = 0.5


class HoldLimitExceeded(Fault, NodeFailure):
    """The wall-clock emulator held an old command for more than :data:`HOLD_LIMIT` samples."""


def emulator_guard(block, config, dt: float) -> TableGuard:
    """The emulator's :class:`TableGuard`: its table's governor, and for the settle time the true G and delay."""
    governor, _ = table_governor(block)
    emulated = getattr(getattr(block, "table", None), "table", None)  # TableAdapter -> EmulatedTable
    return TableGuard.for_table(config, dt, governor=governor, model=getattr(emulated, "model", None),
                                delay=getattr(emulated, "delay", 0.0))


class EmulatorNode(LoopNode):
    name = "emulator"
    extra_outputs = ("ramp",)

    def build(self, config) -> None:
        self.config = config
        self.block = self.factory.build_emulator_block(config)
        self.block.reset()
        self.traces = {"measurement": self.block.row.size}  # the run's measurement: its specimen's DOFs
        self.guard = emulator_guard(self.block, config, self.step_ns * 1e-9)
        self.governor, self.table = table_governor(self.block)
        self.wall = config.emulator.clock == "wall"
        self.clock = "wall" if self.wall else "follows"
        grid = clock_schedule(config) == "pipelined" and not self.wall
        if grid:  # pipelined in real time: its own deadlines
            self.clock = "grid"
        self.step = self._step_wall if self.wall else self._step_grid if grid else self._step_sample
        self.wall_wait = "spin" if config.realtime.wait == "spin" else "sleep"
        self.lag = hop_delays(config.loop.schedule).command  # sample k applies command k - lag
        self.hold = HoldRule(HOLD_LIMIT)
        self.ramp_rows = np.zeros((0, self.block.row.size))
        self.ramp_info = {}

    def _step_sample(self, k: int) -> None:
        """Sample clock: one sample per command, judged late against the soil's grid."""
        io = self.io
        drive_step = k - self.lag
        if drive_step >= 0:
            cmd = io.receive("command", drive_step)
            drive, slip = cmd.values[0], cmd.slip
        else:  # pipelined sample 0: no command yet, the table at rest
            drive, slip = 0.0, 0
        io.mark_input(k)
        slip = io.account(k, slip)
        row = self.trace["measurement"][k]
        self.block.step(k, drive, row, drive_step)
        values = row.tolist()  # floats: checked and packed at half the cost of numpy scalars
        self.guard.check(k, drive, self._applied(drive), values)
        io.publish("measurement", k, k * self.step_ns, values, slip)

    def _step_wall(self, k: int) -> None:
        """Wall clock: sample k at t0 + (k + 1/2) dt with the newest command received (held if k - lag's is late)."""
        io = self.io
        sleep_until_epoch(io.t0_ns + k * self.step_ns + int(WALL_PHASE * self.step_ns), self.wall_wait)
        drive, drive_step = self.hold.take(io.latest("command", k - self.lag), k - self.lag, io.counts)
        io.mark_input(k)
        row = self.trace["measurement"][k]
        self.block.step(k, drive, row, drive_step)
        values = row.tolist()
        self.guard.check(k, drive, self._applied(drive), values)
        io.publish("measurement", k, k * self.step_ns, values)

    def _step_grid(self, k: int) -> None:
        """Pipelined in real time: sample k at t0 + (k + slip) dt, once command k-1 is there (late if after)."""
        io = self.io
        deadline = io.wait_grid(k)
        drive_step = k - self.lag
        if drive_step >= 0:
            cmd = io.take_input("command", drive_step, deadline)
            drive, slip = cmd.values[0], io.follow_slip(cmd)
        else:  # sample 0: no command yet, the table at rest
            drive, slip = 0.0, io.follow_slip(None)
        io.mark_input(k)
        row = self.trace["measurement"][k]
        self.block.step(k, drive, row, drive_step)
        values = row.tolist()
        self.guard.check(k, drive, self._applied(drive), values)
        io.publish("measurement", k, k * self.step_ns, values, slip)

    def _applied(self, drive: float) -> float:
        """The command the table's governor applied (the drive itself without a governor)."""
        return self.table.applied_command if self.table is not None else drive

    def safe_stop(self, fault: Fault) -> None:
        self.ramp_rows, self.ramp_info = ramp_down(self.io, self.block, self.guard, self.config, fault, self.step_ns,
                                                   pace=self.wall)

    def stats(self) -> dict:
        return dict(self.guard.counts(), **({"ramp": self.ramp_info} if self.ramp_info else {}))

    def arrays(self) -> dict:
        return {"ramp": self.ramp_rows}


class HoldRule:
    """The wall clock's zero-order hold of the drive, as a DAC's: limited to ``limit`` samples in a row."""

    def __init__(self, limit: int):
        self.limit = int(limit)
        self.drive, self.drive_step, self.run = 0.0, -1, 0

    def take(self, msg, k: int, counts: dict) -> tuple[float, int]:
        """(drive, its step) for the sample that applies command ``k``, from the newest ``msg`` received (or None)."""
        if msg is not None and msg.step > self.drive_step:  # commands after their sample are never applied
            self.drive, self.drive_step = msg.values[0], msg.step
        if self.drive_step != k:
            counts["held"] += 1
            counts["late"] += 1
            self.run += 1
            if self.run > self.limit:
                raise HoldLimitExceeded(
                    wire.AbortCause.HOLD,
                    f"command {k} missing at its sample for {self.run} consecutive samples (hold limit {self.limit}); "
                    f"newest command received: step {self.drive_step}", k,
                )
        else:
            self.run = 0
        return self.drive, self.drive_step


def ramp_down(runtime, block, guard: TableGuard, config, fault: Fault, step_ns: int, pace: bool,
              sleep=sleep_until_epoch):
    """Bring the table from its commanded state to rest within ``limits.ramp_down``; returns (rows, info).

    The plan (:meth:`TableGuard.plan_ramp`) runs in closed loop: each command aims the
    commanded velocity reached at the plan's next sample. Every ramp sample is published
    on ``table/ramp`` (measurement layout, steps continuing from the fault) with the
    heartbeat kept; signals are ignored until the table is at rest. The end event says,
    from the measured end state, whether the table is at rest (:meth:`TableGuard.rest_report`).
    """
    dt = step_ns * 1e-9
    governor, table = table_governor(block)
    if governor is not None:  # a fault inside a sample leaves the guard one sample behind the governor
        guard.sync(governor, table.applied_command)
    x0, v0, a0 = guard.commanded
    plan = guard.plan_ramp(config.limits.ramp_down)
    if hasattr(block, "limits"):  # during the ramp a limit is saturated, never a reason to stop
        block.limits = dataclasses.replace(block.limits, on_limit="saturate")
    k0 = runtime.counts["steps"]
    # the data messages held for the recorder (the last commands the table applied, which a killed
    # compensator never sent it) leave first: behind the ramp's burst of puts on the same link they were
    # dropped, in 2 of 8 runs of a killed compensator
    runtime.flush_tap()
    row = block.row  # the run's measurement row
    rows = np.zeros((len(plan), row.size))
    start_ns = time.time_ns()
    _safe_event(runtime, f"emulator: ramp-down over {plan.duration:g} s from x = {x0:.4g} m, v = {v0:.4g} m/s, "
                f"a = {a0:.4g} m/s^2 ({fault.describe()}): {plan.reason}", "warning", k0)
    done = 0
    try:
        for j in range(len(plan)):
            if pace:
                sleep(start_ns + (j + 1) * step_ns, "sleep")
            k = k0 + j
            u = plan.command(j, guard.commanded[1])
            block.step(k, u, rows[j], k)
            guard.follow(u, table.applied_command if table is not None else u, rows[j])
            done = j + 1
            runtime.publish("ramp", k, k * step_ns, rows[j])
            runtime.publish_status()
    except Exception as exc:  # a ramp that cannot be computed (diverged model): say so, stop driving
        _safe_event(runtime, f"emulator: ramp-down interrupted at sample {done}: {exc}", "error", k0 + done)
    end_ns = time.time_ns()
    last = rows[done - 1] if done else np.zeros(row.size)
    at_rest, text = guard.rest_report(last, done * dt)
    info = dict(cause=fault.cause.name.lower(), reason=fault.describe(), node=fault.node or "emulator",
                start_step=k0, samples=done, duration_s=done * dt, start_ns=start_ns, end_ns=end_ns,
                start_state=[x0, v0, a0], within_limits=plan.within_limits, plan=plan.reason, at_rest=at_rest,
                end_displacement=float(last[row.x_table]), end_velocity=float(last[row.v_table]),
                end_acceleration=float(last[0]))
    _safe_event(runtime, text, "warning" if at_rest else "error", k0 + done)
    return rows[:done], info


def _safe_event(runtime, text: str, level: str, step: int) -> None:
    try:
        runtime.event(text, level, step)
    except Exception:
        pass


NODE = EmulatorNode
