"""Soil node: owns the loop's clock; publishes reference k from ug(k) and measurement k-1.

Step k: wait for measurement k-1 (never stale data: at most the node timeout),
compute reference k (it carries measurement k-1's table acceleration on to the
compensator, which then needs no measurement subscription of its own), then publish
it at its deadline t0 + k dt (:meth:`NodeRuntime.publish_paced`: in real time the
reference leaves on the grid and the compute time is not part of its lateness; the
bookkeeping goes before the deadline when there is time for it).

Rule for a late step (the measurement came after the deadline): it is published at
once and counted *late* when more than 10 % of a period behind; a step a full period
or more behind is an *overrun*: the grid points already passed are counted *skipped*
and the following deadlines move to the next grid points (skip, never burst: a run of
back-to-back steps to catch up would hit the table as a jerk). The physics never
skips a step: the soil always integrates every dt; after an overrun the test runs
that many periods behind the START clock.

On the pipelined schedule in real time (:mod:`rtdsst.loop.schedule`) it waits for its
deadline first (the same grid, late and skip rules), then takes measurement k-1, which
the emulator had the whole period before to publish, computes reference k and
publishes it at once. A measurement not there yet is waited for, and the step counted
late (:meth:`rtdsst.nodes.runtime.NodeRuntime.take_input`): it never computes with
an older one. In lockstep it waits for measurement k-1, as in the ring.

Safety: a non-finite or out-of-bound reference (``safety.max_acceleration``) is a
divergence: it is never sent. Its safe state is to send nothing more (the table node
ramps the table down).
"""

from __future__ import annotations

import time

from rtdsst.bridge import wire
from rtdsst.loop.blocks import N_REFERENCE
from rtdsst.loop.schedule import clock_schedule
from rtdsst.nodes.runner import LoopNode
from rtdsst.nodes.runtime import NodeFailure
from rtdsst.safety.divergence import check_values, row_bounds


class SoilNode(LoopNode):
    name = "soil"
    clock = "paced"
    traces = {"reference": N_REFERENCE, "sent_ns": 0, "received_ns": 0}

    def build(self, config) -> None:
        # a table controller that paces the loop is the clock: the soil then keeps no deadlines
        self.realtime = config.loop.mode == "realtime" and not config.table.link.paces_loop
        self.block = self.factory.build_soil_block(config)
        self.block.reset()
        self.bounds = row_bounds(wire.REFERENCE, config.safety)
        self.names = wire.REFERENCE.field_names
        self.previous = None  # measurement k-1's values (none before step 0)
        # pipelined in real time: its input taken at its deadline (waited for only when late)
        self.grid = self.realtime and clock_schedule(config) == "pipelined"
        self.elapsed_s = None

    def start(self, n_steps: int) -> None:
        if n_steps > self.block.n_steps:
            raise NodeFailure(f"START asks for {n_steps} steps; the soil's ground motion has {self.block.n_steps}")
        super().start(n_steps)

    def step(self, k: int) -> None:
        io = self.io
        sent, received = self.trace["sent_ns"], self.trace["received_ns"]
        slip = io.wait_deadline(k) if self.grid else 0
        if self.grid and k > 0:
            self.previous = io.take_input("measurement", k - 1, io.deadline_ns).values
            received[k - 1] = now = time.time_ns()
            io.note_cycle(now - sent[k - 1])
        elif k > 0:
            self.previous = io.receive("measurement", k - 1).values
            received[k - 1] = now = time.time_ns()
            io.note_cycle(now - sent[k - 1])
        row = self.trace["reference"][k]
        io.mark_input(k)
        self.block.step_measured(k, self.previous, row)  # a_table (the compensator's feedback) travels with it
        values = row.tolist()  # floats: checked and packed at half the cost of numpy scalars
        check_values(values, self.names, self.bounds, "soil reference", k)
        if self.grid:
            sent[k] = io.publish("reference", k, k * self.step_ns, values, slip)
        else:
            sent[k] = io.publish_paced("reference", k, values)
        if k == io.n_steps - 1:  # the last measurement closes the last cycle
            io.receive("measurement", k)
            received[k] = now = time.time_ns()
            io.note_cycle(now - sent[k])
            self.elapsed_s = (now - io.t0_ns) * 1e-9

    def stats(self) -> dict:
        if self.elapsed_s is None:
            return {}
        # wall time from t0 to the last measurement against the simulated time
        return dict(elapsed_s=self.elapsed_s, simulated_s=self.io.counts["steps"] * self.step_ns * 1e-9)


NODE = SoilNode
