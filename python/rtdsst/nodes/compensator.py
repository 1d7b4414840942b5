"""Compensator node: command k from reference k - d and the table acceleration it carries.

Event driven: it waits for reference k - d, which carries the table acceleration of
the measurement before it as the soil received it (``a_table``, wire layout version
2). d is the schedule's reference hop (:func:`rtdsst.loop.schedule.hop_delays`): 0 in
the ring, 1 pipelined, where step 0 starts from rest without waiting. The soil
cannot send a reference before it has the measurement it carries, so this costs the
loop nothing, and each measurement wakes one process (the soil) instead of two on
the critical core (measured at 2 kHz: measurement transit p50 197 -> 147 us).

On the pipelined schedule in real time it keeps its own deadlines t0 + (k + slip) dt
(:meth:`rtdsst.nodes.runtime.NodeRuntime.wait_grid`; slip: the soil's skipped periods,
from the reference's header) and takes reference k-1 there; one not there yet is
waited for, and the step counted late
(:meth:`rtdsst.nodes.runtime.NodeRuntime.take_input`).

Safety: the command path enforces the table's limits
(:class:`rtdsst.safety.CommandLimiter`: stroke, velocity and acceleration of the
commanded motion; saturated and counted, abort with ``limits.on_limit = "abort"``);
a non-finite or out-of-bound reference, measurement or drive is a divergence and is
never sent. Any early end stops it without sending more commands (the emulator,
the table's driver, ramps the table down).
"""

from __future__ import annotations

from rtdsst.bridge import wire
from rtdsst.loop.blocks import I_REF_A_TABLE, N_COMMAND
from rtdsst.loop.schedule import clock_schedule, hop_delays
from rtdsst.nodes.runner import LoopNode
from rtdsst.safety.divergence import check_values, row_bounds
from rtdsst.safety.kinematics import CommandLimiter


class CompensatorNode(LoopNode):
    name = "compensator"
    traces = {"command": N_COMMAND}

    def build(self, config) -> None:
        self.block = self.factory.build_compensator_block(config)
        self.limiter = CommandLimiter(config.limits, self.step_ns * 1e-9)
        self.bounds = row_bounds(wire.COMMAND, config.safety)
        self.names = wire.COMMAND.field_names
        self.amax = config.safety.max_acceleration
        if hasattr(self.block, "compensator"):  # see the raw drive, before the block clips it
            self.block.compensator = CheckedCompensator(self.block.compensator, self.amax, self)
        self.block.reset()
        self.lag = hop_delays(config.loop.schedule).reference
        self.grid = clock_schedule(config) == "pipelined"
        self.clock = "grid" if self.grid else "follows"
        self.k = 0

    def step(self, k: int) -> None:
        io = self.io
        self.k = k
        if self.grid:
            deadline = io.wait_grid(k)
            ref = io.take_input("reference", k - self.lag, deadline) if k >= self.lag else None
            slip = io.follow_slip(ref)
            reference, a_table = (0.0, 0.0) if ref is None else (ref.values[0], ref.values[I_REF_A_TABLE])
        elif k >= self.lag:
            ref = io.receive("reference", k - self.lag)
            reference, a_table, slip = ref.values[0], ref.values[I_REF_A_TABLE], ref.slip
        else:  # pipelined step 0: no reference yet, the loop at rest
            reference = a_table = 0.0
            slip = 0
        io.mark_input(k)
        check_values((reference, a_table), ("reference", "measured a_table"), (self.amax, self.amax),
                     "compensator input", k)
        row = self.trace["command"][k]
        self.block.step(k, reference, a_table, row)
        check_values(row.tolist(), self.names, self.bounds, "compensator command", k)
        self.limiter.apply(k, row)
        io.publish("command", k, k * self.step_ns, row.tolist(), slip)

    def stats(self) -> dict:
        return self.limiter.counts()


class CheckedCompensator:
    """A compensator whose raw drive is checked: non-finite or beyond ``bound`` [m/s^2] is a divergence."""

    def __init__(self, inner, bound: float, node):
        self.inner = inner
        self.bound = float(bound)
        self.node = node  # for the step of a divergence

    def reset(self) -> None:
        self.inner.reset()

    def step(self, reference: float, measured: float) -> float:
        drive = self.inner.step(reference, measured)
        check_values((float(drive),), ("drive",), (self.bound,), "compensator output", self.node.k)
        return drive

    def __getattr__(self, name):
        return getattr(self.inner, name)


NODE = CompensatorNode
