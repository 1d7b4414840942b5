"""Emulator node: the 'true' table and specimen; applies command k, publishes measurement k.

Clocks (``emulator.clock``):

``sample``
    advances one sample per command: waits for command k (deterministic, like
    lockstep). In realtime mode a command arriving after the end of its sample,
    t0 + (k+1) dt, is counted *late* (but still applied: the result stays exact).
``wall``
    advances with real time like hardware: sample k is computed at
    t0 + (k + 1/2) dt whether or not command k has arrived. If it has not, the
    newest command already received is *held* (zero-order hold of the drive, as a
    DAC would), counted ``held`` and ``late``; commands that arrive after their
    sample are discarded, never applied out of order. The hold is limited to
    :data:`HOLD_LIMIT` consecutive samples: past that the emulator stops the test
    (FAILED), as a table controller trips on a dead command link.
"""

from __future__ import annotations

import time

import numpy as np

from rtdsst.bridge import wire
from rtdsst.loop.blocks import N_MEASUREMENT
from rtdsst.loop.realtime import sleep_until
from rtdsst.nodes.base import NodeFailure, NodeOptions, NodeRuntime, NodeStopped, fail
from rtdsst.nodes.common import blocks_module, dt_ns, write_node_files

#: Longest run of consecutive held samples before the wall-clock emulator stops.
HOLD_LIMIT = 100
#: Phase of the wall-clock emulator's sample instant within the period.
WALL_PHASE = 0.5


def run_node(options: NodeOptions) -> int:
    config = options.config
    block = blocks_module(options.blocks).build_emulator_block(config)
    step_ns = dt_ns(config)
    runtime = None
    rows = np.zeros((0, N_MEASUREMENT))
    code = 0
    try:
        runtime = NodeRuntime(options)
        t0, n = runtime.handshake()
        rows = np.zeros((n, N_MEASUREMENT))
        block.reset()
        if config.emulator.clock == "wall":
            _run_wall(runtime, block, rows, t0, step_ns, config.realtime.wait)
        else:
            _run_sample(runtime, block, rows, t0, step_ns, config.loop.mode == "realtime")
        runtime.state = wire.NodeState.DONE
    except NodeStopped as exc:
        runtime.state = wire.NodeState.STOPPED
        runtime.reason = str(exc)
        code = 3
    except Exception as exc:
        code = fail(runtime, "emulator", exc)
    finally:
        if runtime is not None:
            runtime.close()
            write_node_files(options.out_dir, "emulator", runtime.stats(), measurement=rows[: runtime.counts["steps"]])
    return code


def _run_sample(runtime, block, rows, t0, step_ns, realtime) -> None:
    for k in range(rows.shape[0]):
        cmd = runtime.receive("command", k)
        if realtime and time.time_ns() > t0 + (k + 1) * step_ns:
            runtime.counts["late"] += 1
        row = rows[k]
        block.step(k, cmd.values[0], row, k)
        runtime.publish("measurement", k, k * step_ns, row)
        runtime.tick(k + 1)


def _run_wall(runtime, block, rows, t0, step_ns, wait, sleep=sleep_until) -> None:
    drive, drive_step, run = 0.0, -1, 0
    counts = runtime.counts
    offset = int(WALL_PHASE * step_ns)
    wait = "spin" if wait == "spin" else "sleep"
    for k in range(rows.shape[0]):
        sleep(t0 + k * step_ns + offset, wait)
        msg = runtime.latest("command", k)
        if msg is not None and msg.step > drive_step:
            drive, drive_step = msg.values[0], msg.step
        if drive_step != k:
            counts["held"] += 1
            counts["late"] += 1
            run += 1
            if run > HOLD_LIMIT:
                raise NodeFailure(
                    f"command k missing at its sample for {run} consecutive samples (hold limit {HOLD_LIMIT}) "
                    f"at step {k}; newest command received: step {drive_step}"
                )
        else:
            run = 0
        row = rows[k]
        block.step(k, drive, row, drive_step)
        runtime.publish("measurement", k, k * step_ns, row)
        runtime.tick(k + 1)
