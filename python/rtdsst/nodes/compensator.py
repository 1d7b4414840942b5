"""Compensator node: command k from reference k and the table acceleration of measurement k-1.

Event driven: it waits for reference k, which carries the table acceleration of
measurement k-1 as the soil received it (``a_table``, wire layout version 2). The
soil cannot send reference k before it has measurement k-1, so this costs the
loop nothing, and each measurement wakes one process (the soil) instead of two on
the critical core (measured at 2 kHz: measurement transit p50 197 -> 147 us).

Safety: the command path enforces the table's limits
(:class:`rtdsst.safety.CommandLimiter`: stroke, velocity and acceleration of the
commanded motion; saturated and counted, abort with ``limits.on_limit = "abort"``);
a non-finite or out-of-bound reference, measurement or drive is a divergence and is
never sent. Any early end stops it without sending more commands (the emulator,
the table's driver, ramps the table down).
"""

from __future__ import annotations

import time

import numpy as np

from rtdsst.bridge import wire
from rtdsst.loop.blocks import I_REF_A_TABLE, N_COMMAND
from rtdsst.nodes.base import leave, NodeOptions, NodeRuntime, NodeStopped, end_with, fail
from rtdsst.nodes.common import blocks_module, dt_ns, write_node_files
from rtdsst.safety.divergence import check_values, row_bounds
from rtdsst.safety.kinematics import CommandLimiter


def run_node(options: NodeOptions) -> int:
    config = options.config
    block = blocks_module(options.blocks).build_compensator_block(config)
    runtime = None
    rows = np.zeros((0, N_COMMAND))
    code = 0
    limiter = CommandLimiter(config.limits, dt_ns(config) * 1e-9)
    bounds = row_bounds(wire.COMMAND, config.safety)
    names = wire.COMMAND.field_names
    amax = config.safety.max_acceleration
    try:
        runtime = NodeRuntime(options)
        _t0, n = runtime.handshake()
        rows = np.zeros((n, N_COMMAND))
        runtime.allocate_timing(n)
        t_in = runtime.timing["input_ns"]
        if hasattr(block, "compensator"):  # see the raw drive, before the block clips it
            block.compensator = CheckedCompensator(block.compensator, amax, runtime.counts)
        block.reset()
        for k in range(n):
            ref = runtime.receive("reference", k)
            a_table = ref.values[I_REF_A_TABLE]
            t_in[k] = time.time_ns()
            check_values((ref.values[0], a_table), ("reference", "measured a_table"), (amax, amax),
                         "compensator input", k)
            row = rows[k]
            block.step(k, ref.values[0], a_table, row)
            check_values(row.tolist(), names, bounds, "compensator command", k)
            limiter.apply(k, row)
            runtime.publish("command", k, ref.sample_time_ns, row.tolist(), ref.slip)
            runtime.tick(k + 1)
        runtime.state = wire.NodeState.DONE
    except NodeStopped as exc:
        if runtime.state == wire.NodeState.RUNNING:
            code, _fault = end_with(runtime, "compensator", exc)
        else:
            runtime.state = wire.NodeState.STOPPED
            runtime.reason = str(exc)
            code = 3
    except Exception as exc:
        code = end_with(runtime, "compensator", exc)[0] \
            if runtime is not None and runtime.state == wire.NodeState.RUNNING else fail(runtime, "compensator", exc)
    finally:
        if runtime is not None:
            runtime.close()
            stats = dict(runtime.stats(), **limiter.counts())
            write_node_files(options.out_dir, "compensator", stats, command=rows[: runtime.counts["steps"]],
                             **runtime.timing_arrays(runtime.counts["steps"]))
    return leave(code)


class CheckedCompensator:
    """A compensator whose raw drive is checked: non-finite or beyond ``bound`` [m/s^2] is a divergence."""

    def __init__(self, inner, bound: float, counts: dict):
        self.inner = inner
        self.bound = float(bound)
        self.counts = counts

    def reset(self) -> None:
        self.inner.reset()

    def step(self, reference: float, measured: float) -> float:
        drive = self.inner.step(reference, measured)
        check_values((float(drive),), ("drive",), (self.bound,), "compensator output", self.counts["steps"])
        return drive

    def __getattr__(self, name):
        return getattr(self.inner, name)
