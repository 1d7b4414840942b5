"""Emulator node: the 'true' table and specimen; applies command k, publishes measurement k.

Clocks (``emulator.clock``):

``sample``
    advances one sample per command: waits for command k (deterministic, like
    lockstep). In realtime mode a command arriving more than 10 % of a period after
    the end of its sample, t0 + (k + 1 + slip) dt, is counted *late* (but still applied: the
    result stays exact); a full period or more is an overrun. The deadline is on the
    soil's grid, which moves on when the soil skips periods: the header's ``slip``
    says by how much (:meth:`rtdsst.rt.Pacer.account`: it counts, never waits).
``wall``
    advances with real time like hardware: sample k is computed at
    t0 + (k + 1/2) dt whether or not command k has arrived. If it has not, the
    newest command already received is *held* (zero-order hold of the drive, as a
    DAC would), counted ``held`` and ``late``; commands that arrive after their
    sample are discarded, never applied out of order. The hold is limited to
    :data:`HOLD_LIMIT` consecutive samples: past that the emulator stops the test
    (FAILED), as a table controller trips on a dead command link.

Safety (the last line of defence, as the table's driver): every sample is checked
(:class:`EmulatorGuard`): the table governor's saturation and the payload force
(``limits.force`` on the base shear) are counted and abort with
``limits.on_limit = "abort"``; a non-finite or out-of-bound response is a
divergence. Whatever ends the loop early (a fault here, an abort from another
process, a lost peer, SIGTERM/SIGINT, STOP) the table is brought to rest by
:func:`ramp_down` (:mod:`rtdsst.safety.ramp`) before the process exits; the ramp
samples go out on ``table/ramp`` and into ``emulator.npz`` (``ramp``), its cause and
timing into ``emulator.json`` (``ramp``). With the wall clock the ramp runs in real
time; with the sample clock as fast as it computes.
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

from rtdsst.bridge import wire
from rtdsst.loop.blocks import I_BASE_SHEAR, N_MEASUREMENT
from rtdsst.loop.realtime import sleep_until
from rtdsst.rt.clock import Pacer, epoch_to_monotonic_ns
from rtdsst.nodes.base import leave, NodeFailure, NodeOptions, NodeRuntime, NodeStopped, end_with, fail
from rtdsst.nodes.common import blocks_module, dt_ns, write_node_files
from rtdsst.safety.divergence import check_values, row_bounds
from rtdsst.safety.faults import Fault
from rtdsst.safety.kinematics import CommandedState, table_governor
from rtdsst.safety.ramp import plan_ramp

#: Longest run of consecutive held samples before the wall-clock emulator stops.
HOLD_LIMIT = 100
#: Phase of the wall-clock emulator's sample instant within the period.
WALL_PHASE = 0.5


class HoldLimitExceeded(Fault, NodeFailure):
    """The wall-clock emulator held an old command for more than :data:`HOLD_LIMIT` samples."""


class EmulatorGuard:
    """Per-sample checks of the emulator: limits counted (abort per config), divergence, commanded state."""

    def __init__(self, block, config, dt: float):
        self.limits = config.limits
        self.state = CommandedState(dt)
        self.governor, self.table = table_governor(block)
        self.bounds = row_bounds(wire.MEASUREMENT, config.safety)
        self.names = wire.MEASUREMENT.field_names
        self.limited = self.force_limited = 0
        self._seen_limited = 0

    def after_step(self, k: int, drive: float, row) -> None:
        applied = self.table.applied_command if self.table is not None else drive
        self.state.advance(applied if math.isfinite(applied) else 0.0)
        abort = self.limits.on_limit == "abort"
        if self.governor is not None and self.governor.n_limited != self._seen_limited:
            self._seen_limited = self.governor.n_limited
            self.limited += 1
            if abort:
                raise Fault(wire.AbortCause.LIMIT, f"emulator: command {drive:.4g} m/s^2 at step {k} saturated by "
                            "the table's stroke/velocity/acceleration limits", k)
        if abs(row[I_BASE_SHEAR]) > self.limits.force:
            self.force_limited += 1
            if abort:
                raise Fault(wire.AbortCause.LIMIT, f"emulator: payload force {row[I_BASE_SHEAR]:.4g} N at step {k} "
                            f"beyond the table's force limit {self.limits.force:g} N", k)
        check_values(row, self.names, self.bounds, "emulator measurement", k)

    def start_state(self):
        """Commanded (x, v, a) and the limits to plan a ramp in (the governor's when there is one)."""
        g = self.governor
        if g is not None:
            return (g.displacement_command, g.velocity_command, self.table.applied_command), \
                (g.stroke, g.velocity, g.acceleration)
        lim = self.limits
        return self.state.state(), (lim.stroke, lim.velocity, lim.acceleration)

    def counts(self) -> dict:
        return dict(limited=self.limited, force_limited=self.force_limited)


def run_node(options: NodeOptions) -> int:
    config = options.config
    block = blocks_module(options.blocks).build_emulator_block(config)
    step_ns = dt_ns(config)
    runtime = None
    rows = np.zeros((0, N_MEASUREMENT))
    ramp_rows = np.zeros((0, N_MEASUREMENT))
    ramp_info = {}
    guard = None
    code = 0
    try:
        runtime = NodeRuntime(options, extra_outputs=("ramp",))
        t0, n = runtime.handshake()
        rows = np.zeros((n, N_MEASUREMENT))
        runtime.allocate_timing(n)
        block.reset()
        guard = EmulatorGuard(block, config, step_ns * 1e-9)
        wall = config.emulator.clock == "wall"
        try:
            if wall:
                _run_wall(runtime, block, rows, t0, step_ns, config.realtime.wait, guard=guard)
            else:
                _run_sample(runtime, block, rows, t0, step_ns, config.loop.mode == "realtime", guard=guard)
            runtime.state = wire.NodeState.DONE
        except Exception as exc:  # any early end: the table goes to rest first
            code, fault = end_with(runtime, "emulator", exc)
            ramp_rows, ramp_info = ramp_down(runtime, block, guard, config, fault, step_ns, pace=wall)
    except NodeStopped as exc:  # before START: the table never moved
        runtime.state = wire.NodeState.STOPPED
        runtime.reason = str(exc)
        code = 3
    except Exception as exc:
        code = fail(runtime, "emulator", exc)
    finally:
        if runtime is not None:
            runtime.close()
            stats = runtime.stats()
            if guard is not None:
                stats.update(guard.counts())
            if ramp_info:
                stats["ramp"] = ramp_info
            write_node_files(options.out_dir, "emulator", stats, measurement=rows[: runtime.counts["steps"]],
                             ramp=ramp_rows,
                             **runtime.timing_arrays(runtime.counts["steps"]))
    return leave(code)


def ramp_down(runtime, block, guard, config, fault: Fault, step_ns: int, pace: bool, sleep=sleep_until):
    """Bring the table from its commanded state to rest within ``limits.ramp_down``; returns (rows, info).

    Every ramp sample is published on ``table/ramp`` (measurement layout, steps
    continuing from the fault) with the heartbeat kept; signals are ignored until the
    table is at rest.
    """
    dt = step_ns * 1e-9
    (x0, v0, a0), (stroke, velocity, acceleration) = guard.start_state()
    plan = plan_ramp(x0, v0, a0, dt, config.limits.ramp_down, stroke, velocity, acceleration)
    if hasattr(block, "limits"):  # during the ramp a limit is saturated, never a reason to stop
        block.limits = dataclasses.replace(block.limits, on_limit="saturate")
    k0 = runtime.counts["steps"]
    rows = np.zeros((len(plan), N_MEASUREMENT))
    start_ns = time.time_ns()
    _safe_event(runtime, f"emulator: ramp-down over {plan.duration:g} s from x = {x0:.4g} m, v = {v0:.4g} m/s, "
                f"a = {a0:.4g} m/s^2 ({fault.describe()})", "warning", k0)
    done = 0
    try:
        for j, u in enumerate(plan.commands):
            if pace:
                sleep(start_ns + (j + 1) * step_ns, "sleep")
            k = k0 + j
            block.step(k, float(u), rows[j], k)
            done = j + 1
            runtime.publish("ramp", k, k * step_ns, rows[j])
            runtime.publish_status()
    except Exception as exc:  # a ramp that cannot be computed (diverged model): say so, stop driving
        _safe_event(runtime, f"emulator: ramp-down interrupted at sample {done}: {exc}", "error", k0 + done)
    end_ns = time.time_ns()
    last = rows[done - 1] if done else np.zeros(N_MEASUREMENT)
    from rtdsst.loop.blocks import I_V_TABLE, I_X_TABLE

    info = dict(cause=fault.cause.name.lower(), reason=fault.describe(), node=fault.node or "emulator",
                start_step=k0, samples=done, duration_s=done * dt, start_ns=start_ns, end_ns=end_ns,
                start_state=[x0, v0, a0], within_limits=plan.within_limits,
                end_displacement=float(last[I_X_TABLE]), end_velocity=float(last[I_V_TABLE]),
                end_acceleration=float(last[0]))
    _safe_event(runtime, f"emulator: table at rest after {done * dt:g} s (x = {info['end_displacement']:.4g} m, "
                f"v = {info['end_velocity']:.3g} m/s)", "warning", k0 + done)
    return rows[:done], info


def _safe_event(runtime, text: str, level: str, step: int) -> None:
    try:
        runtime.event(text, level, step)
    except Exception:
        pass


def _input_stamps(runtime):
    """The per-step input-received stamps of the timing trace, or None (a runtime without one)."""
    return getattr(runtime, "timing", {}).get("input_ns")


def _run_sample(runtime, block, rows, t0, step_ns, realtime, guard=None) -> None:
    # Deadline of command k: the end of the period that reference k opened,
    # t0 + (k + 1 + slip) dt on the soil's grid (``slip``: the periods the soil has
    # skipped, carried in the header). Judged on the soil's grid, not one of its own:
    # two grids that each move only on their own overruns part after a skip.
    pacer = Pacer(step_ns, epoch_to_monotonic_ns(t0), wait="block") if realtime else None
    first_deadline = pacer.next_deadline_ns if pacer is not None else 0
    slip = 0
    counts = runtime.counts
    stamps = _input_stamps(runtime)
    for k in range(rows.shape[0]):
        cmd = runtime.receive("command", k)
        if stamps is not None:
            stamps[k] = time.time_ns()
        slip = wire.unwrap_slip(slip, cmd.slip)
        if pacer is not None:
            pacer.account(first_deadline + (k + slip) * step_ns)
            counts["late"] = pacer.late
            counts["overruns"] = pacer.overruns
        row = rows[k]
        drive = cmd.values[0]
        block.step(k, drive, row, k)
        values = row.tolist()  # floats: checked and packed at half the cost of numpy scalars
        if guard is not None:
            guard.after_step(k, drive, values)
        runtime.publish("measurement", k, k * step_ns, values, slip)
        runtime.tick(k + 1)


def _run_wall(runtime, block, rows, t0, step_ns, wait, sleep=sleep_until, guard=None) -> None:
    drive, drive_step, run = 0.0, -1, 0
    counts = runtime.counts
    stamps = _input_stamps(runtime)
    offset = int(WALL_PHASE * step_ns)
    wait = "spin" if wait == "spin" else "sleep"
    for k in range(rows.shape[0]):
        sleep(t0 + k * step_ns + offset, wait)
        msg = runtime.latest("command", k)
        if stamps is not None:
            stamps[k] = time.time_ns()
        if msg is not None and msg.step > drive_step:
            drive, drive_step = msg.values[0], msg.step
        if drive_step != k:
            counts["held"] += 1
            counts["late"] += 1
            run += 1
            if run > HOLD_LIMIT:
                raise HoldLimitExceeded(
                    wire.AbortCause.HOLD,
                    f"command k missing at its sample for {run} consecutive samples (hold limit {HOLD_LIMIT}) "
                    f"at step {k}; newest command received: step {drive_step}", k,
                )
        else:
            run = 0
        row = rows[k]
        block.step(k, drive, row, drive_step)
        values = row.tolist()
        if guard is not None:
            guard.after_step(k, drive, values)
        runtime.publish("measurement", k, k * step_ns, values)
        runtime.tick(k + 1)
