"""Soil node: owns the clock; publishes reference k from ug(k) and measurement k-1.

Modes (``loop.mode``): ``lockstep`` runs as fast as the inputs arrive (deterministic);
``realtime`` additionally publishes reference k at its absolute deadline
t0 + k dt (:class:`rtdsst.rt.Pacer`, ``realtime.pacer``).

Step k: wait for measurement k-1 (never stale data: at most the node timeout),
compute reference k (it carries measurement k-1's table acceleration on to the
compensator, which then needs no measurement subscription of its own), do the
node's bookkeeping (heartbeat, STOP, aborts, the recorder's batch) while there is time
for it (:data:`TICK_SLACK_NS`; else after the put), *then* wait for the deadline and
publish, so that the reference leaves on the grid, the compute time is not part of
its lateness, and the compensator (below the soil in the chain of priorities) does not
wait for the soil's bookkeeping after the put.
Rule for a late step (the measurement came after the deadline): it is published
at once and counted *late* when more than 10 % of a period behind; a step a full
period or more behind is an *overrun*: the grid points already passed are counted
*skipped* and the following deadlines move to the next grid points (skip, never
burst: no run of back-to-back steps to catch up, which a table would see as a
jerk). The physics never skips a step: the soil always integrates every dt; after
an overrun the test runs that many periods behind the START clock.

Safety: a non-finite or out-of-bound reference (``safety.max_acceleration``) is a
divergence: it is never sent; the node announces the fault (``abort``) and stops.
Any early end (a fault, another process's abort, a lost peer, a signal) stops it
without sending more references (its safe state: the table is ramped down by the
emulator).
"""

from __future__ import annotations

import time

import numpy as np

from rtdsst.bridge import wire
from rtdsst.loop.blocks import N_REFERENCE
from rtdsst.rt.clock import Pacer, epoch_to_monotonic_ns, pacer_wait_for
from rtdsst.nodes.base import leave, NodeOptions, NodeRuntime, NodeStopped, end_with, fail
from rtdsst.nodes.common import blocks_module, dt_ns, write_node_files
from rtdsst.safety.divergence import check_values, row_bounds


#: Least time before the deadline for the bookkeeping to run before it [ns]: a tick
#: that puts the recorder's batch and a heartbeat takes 60-90 us in the loop.
TICK_SLACK_NS = 150_000


def run_node(options: NodeOptions) -> int:
    config = options.config
    block = blocks_module(options.blocks).build_soil_block(config)
    step_ns = dt_ns(config)
    realtime = config.loop.mode == "realtime"
    runtime = None
    pacer = None
    rows = np.zeros((0, N_REFERENCE))
    sent = recv = np.zeros(0, dtype=np.int64)
    code = 0
    elapsed = None
    try:
        runtime = NodeRuntime(options)
        t0, n = runtime.handshake()
        n = min(n, block.n_steps)
        rows = np.zeros((n, N_REFERENCE))
        runtime.allocate_timing(n)
        t_in = runtime.timing["input_ns"]
        t_computed = runtime.timing["computed_ns"] = np.zeros(n, dtype=np.int64)
        lateness = runtime.timing["lateness_ns"] = np.zeros(n, dtype=np.int64)
        sent = np.zeros(n, dtype=np.int64)
        recv = np.zeros(n, dtype=np.int64)
        block.reset()
        previous = None  # measurement k-1's values (none before step 0)
        counts = runtime.counts
        bounds = row_bounds(wire.REFERENCE, config.safety)
        names = wire.REFERENCE.field_names
        if realtime:
            pacer = _pacer(config, runtime, t0, step_ns)
        for k in range(n):
            if k > 0:
                msg = runtime.receive("measurement", k - 1)
                recv[k - 1] = now = time.time_ns()
                previous = msg.values
                _cycle(runtime, now - sent[k - 1])
            row = rows[k]
            t_in[k] = time.time_ns()
            block.step_measured(k, previous, row)  # a_table (the compensator's feedback) travels with the reference
            values = row.tolist()  # floats: checked and packed at half the cost of numpy scalars
            check_values(values, names, bounds, "soil reference", k)
            t_computed[k] = time.time_ns()
            # Bookkeeping (heartbeat, STOP, aborts, the recorder's batch) before the
            # deadline, not after the put, where the compensator (below the soil in the
            # chain) would wait for it; after the put when it could make the step late.
            early = pacer is None or pacer.slack_ns() > TICK_SLACK_NS
            if early:
                runtime.tick(k)
            if pacer is not None:
                lateness[k] = pacer.wait_next()
                if k:  # step 0 waits for START's t0; it cannot be late
                    counts["late"] = pacer.late
                    counts["overruns"] = pacer.overruns
            sent[k] = runtime.publish("reference", k, k * step_ns, values, pacer.skipped if pacer is not None else 0)
            if early:
                counts["steps"] = k + 1
            else:
                runtime.tick(k + 1)
        if n:
            runtime.receive("measurement", n - 1)
            recv[n - 1] = now = time.time_ns()
            _cycle(runtime, now - sent[n - 1])
        runtime.state = wire.NodeState.DONE
        elapsed = (time.time_ns() - t0) * 1e-9
    except NodeStopped as exc:
        if runtime.state == wire.NodeState.RUNNING:
            code, _fault = end_with(runtime, "soil", exc)
        else:
            runtime.state = wire.NodeState.STOPPED
            runtime.reason = str(exc)
            code = 3
    except Exception as exc:  # reported and announced, then the process exits non-zero
        code = end_with(runtime, "soil", exc)[0] if runtime is not None and runtime.state == wire.NodeState.RUNNING \
            else fail(runtime, "soil", exc)
    finally:
        if runtime is not None:
            runtime.close()
            done = runtime.counts["steps"]
            stats = runtime.stats()
            if elapsed is not None:  # wall time from t0 to the last measurement vs simulated time
                stats.update(elapsed_s=elapsed, simulated_s=done * step_ns * 1e-9)
            if pacer is not None:
                stats["pacer"] = pacer.stats()
                stats["skipped"] = pacer.skipped
            write_node_files(options.out_dir, "soil", stats, reference=rows[:done],
                             sent_ns=sent[:done], received_ns=recv[:done],
                             **runtime.timing_arrays(done))
    return leave(code)


def _pacer(config, runtime: NodeRuntime, t0_epoch_ns: int, step_ns: int) -> Pacer:
    """Deadlines t0 + k dt on the monotonic clock (t0: START's epoch time = deadline of step 0)."""
    wait = config.realtime.pacer
    if wait == "auto":
        applied = getattr(runtime, "applied", None)
        wait = pacer_wait_for(applied.policy if applied is not None else "other")
    # Pacer's first deadline is its t0 + one period: start the grid one period early.
    return Pacer(step_ns, epoch_to_monotonic_ns(t0_epoch_ns) - step_ns, wait=wait)


def _cycle(runtime: NodeRuntime, latency_ns: int) -> None:
    runtime.cycle_last = latency_ns * 1e-9
    if runtime.cycle_last > runtime.cycle_max:
        runtime.cycle_max = runtime.cycle_last
