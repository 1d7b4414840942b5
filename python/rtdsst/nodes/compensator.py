"""Compensator node: command k from reference k and the table acceleration of measurement k-1.

Event driven: it waits for reference k, then for measurement k-1 (never reuses an
older one). In realtime mode a measurement k-1 that was not yet there when
reference k arrived is counted *late* (the compensator had to wait for it).
"""

from __future__ import annotations

import numpy as np

from rtdsst.bridge import wire
from rtdsst.loop.blocks import N_COMMAND
from rtdsst.nodes.base import NodeOptions, NodeRuntime, NodeStopped, fail
from rtdsst.nodes.common import blocks_module, write_node_files


def run_node(options: NodeOptions) -> int:
    config = options.config
    block = blocks_module(options.blocks).build_compensator_block(config)
    runtime = None
    rows = np.zeros((0, N_COMMAND))
    code = 0
    try:
        runtime = NodeRuntime(options)
        _t0, n = runtime.handshake()
        rows = np.zeros((n, N_COMMAND))
        block.reset()
        realtime = config.loop.mode == "realtime"
        a_table = 0.0
        meas = runtime.inboxes["measurement"]
        for k in range(n):
            ref = runtime.receive("reference", k)
            if k > 0:
                if realtime and meas._q.empty():
                    runtime.counts["late"] += 1
                a_table = runtime.receive("measurement", k - 1).values[0]
            row = rows[k]
            block.step(k, ref.values[0], a_table, row)
            runtime.publish("command", k, ref.sample_time_ns, row)
            runtime.tick(k + 1)
        runtime.state = wire.NodeState.DONE
    except NodeStopped as exc:
        runtime.state = wire.NodeState.STOPPED
        runtime.reason = str(exc)
        code = 3
    except Exception as exc:
        code = fail(runtime, "compensator", exc)
    finally:
        if runtime is not None:
            runtime.close()
            write_node_files(options.out_dir, "compensator", runtime.stats(), command=rows[: runtime.counts["steps"]])
    return code
