"""Soil node: owns the clock; publishes reference k from ug(k) and measurement k-1.

Modes (``loop.mode``): ``lockstep`` runs as fast as the inputs arrive (deterministic);
``realtime`` additionally waits for the absolute deadline t0 + k dt before step k.
It never uses stale data: it always waits for measurement k-1 (at most the node
timeout). If that measurement arrives after the deadline of step k, the step is
*late* (counted) and runs at once; a step a full period or more behind its deadline
is also an *overrun*.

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
from rtdsst.loop.realtime import sleep_until
from rtdsst.nodes.base import leave, NodeOptions, NodeRuntime, NodeStopped, end_with, fail
from rtdsst.nodes.common import blocks_module, dt_ns, write_node_files
from rtdsst.safety.divergence import check_values, row_bounds


def run_node(options: NodeOptions) -> int:
    config = options.config
    block = blocks_module(options.blocks).build_soil_block(config)
    step_ns = dt_ns(config)
    realtime = config.loop.mode == "realtime"
    wait = "spin" if config.realtime.wait == "spin" else "sleep"
    runtime = None
    rows = np.zeros((0, N_REFERENCE))
    sent = recv = np.zeros(0, dtype=np.int64)
    code = 0
    elapsed = None
    try:
        runtime = NodeRuntime(options)
        t0, n = runtime.handshake()
        n = min(n, block.n_steps)
        rows = np.zeros((n, N_REFERENCE))
        sent = np.zeros(n, dtype=np.int64)
        recv = np.zeros(n, dtype=np.int64)
        block.reset()
        V = M = 0.0
        counts = runtime.counts
        bounds = row_bounds(wire.REFERENCE, config.safety)
        names = wire.REFERENCE.field_names
        for k in range(n):
            if k > 0:
                msg = runtime.receive("measurement", k - 1)
                recv[k - 1] = now = time.time_ns()
                V, M = block.interface_load(msg.values)
                _cycle(runtime, now - sent[k - 1])
            if realtime:
                deadline = t0 + k * step_ns
                lateness = time.time_ns() - deadline
                if lateness > 0:
                    counts["late"] += k > 0
                    counts["overruns"] += lateness >= step_ns
                else:
                    sleep_until(deadline, wait)
            row = rows[k]
            block.step(k, V, M, row)
            check_values(row, names, bounds, "soil reference", k)
            sent[k] = runtime.publish("reference", k, k * step_ns, row)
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
            write_node_files(options.out_dir, "soil", stats, reference=rows[:done],
                             sent_ns=sent[:done], received_ns=recv[:done])
    return leave(code)


def _cycle(runtime: NodeRuntime, latency_ns: int) -> None:
    runtime.cycle_last = latency_ns * 1e-9
    if runtime.cycle_last > runtime.cycle_max:
        runtime.cycle_max = runtime.cycle_last
