"""The in-process reference loop: the three blocks called in order, no transport.

Each step calls soil, compensator and emulator; which step's message each one uses is
the schedule's (:mod:`rtdsst.loop.schedule`): in the ring all of step k's, pipelined
the previous step's.

This is the definition the split processes must reproduce (to 1e-9 in lockstep,
bit for bit in practice, since they call the same step functions on the same floats).
"""

from __future__ import annotations

import numpy as np

from rtdsst.errors import ConfigError
from rtdsst.loop.blocks import I_REF_A_TABLE, N_COMMAND, N_REFERENCE, LoopBlocks
from rtdsst.loop.schedule import hop_delays
from rtdsst.loop.trace import LoopTrace


class LoopStopped(RuntimeError):
    """A limit stopped the in-process loop (``limits.on_limit = "abort"``): the fault and the trace up to it."""

    def __init__(self, fault, trace: LoopTrace):
        super().__init__(str(fault))
        self.fault = fault
        self.trace = trace


def run_blocks(blocks: LoopBlocks, n_steps: int | None = None, limiter=None) -> LoopTrace:
    """Run the loop from rest.

    Parameters
    ----------
    blocks : LoopBlocks
        The blocks of the test.
    n_steps : int or None
        Steps to run, at most the motion's; None: the whole motion.
    limiter : CommandLimiter or None
        A :class:`rtdsst.safety.kinematics.CommandLimiter` the command goes through, as the
        compensator process applies it (it counts by kind); with ``limits.on_limit = "abort"``
        its first limited step raises :class:`LoopStopped`.

    Returns
    -------
    LoopTrace
        Reference, command and measurement of every step run.
    """
    from rtdsst.safety import Fault

    n = blocks.n_steps if n_steps is None else min(int(n_steps), blocks.n_steps)
    ref = np.zeros((n, N_REFERENCE))
    cmd = np.zeros((n, N_COMMAND))
    meas = np.zeros((n, blocks.emulator.row.size))
    blocks.reset()
    if limiter is not None:
        limiter.reset()
    hops = hop_delays(blocks.schedule)
    built_for = getattr(blocks.compensator, "feedback_delay", hops.feedback)
    if built_for != hops.feedback:  # e.g. blocks built from a pipelined config, run as a ring
        raise ConfigError(f"loop.schedule: the blocks run on {blocks.schedule!r} (a feedback of {hops.feedback} "
                          f"samples) but the compensator block was built for a feedback of {built_for}; build "
                          f"them and run them from the same config (LoopBlocks(..., schedule=config.loop.schedule))")
    d_ref, d_cmd, d_meas = hops.reference, hops.command, hops.measurement
    k = 0
    try:
        for k in range(n):
            # step k of each block uses the message of step k - (its hop's delay), rest before step 0;
            # a_table is forwarded with the reference (wire.REFERENCE)
            blocks.soil.step_measured(k, meas[k - d_meas] if k >= d_meas else None, ref[k])
            if k >= d_ref:
                blocks.compensator.step(k, ref[k - d_ref, 0], ref[k - d_ref, I_REF_A_TABLE], cmd[k])
            else:
                blocks.compensator.step(k, 0.0, 0.0, cmd[k])
            if limiter is not None:
                limiter.apply(k, cmd[k])
            if k >= d_cmd:
                blocks.emulator.step(k, cmd[k - d_cmd, 0], meas[k], command_step=k - d_cmd)
            else:  # the table at rest: no command yet (command_step -1)
                blocks.emulator.step(k, 0.0, meas[k], command_step=-1)
    except Fault as fault:  # the command of step k was limited and sent; the table did not move on it
        raise LoopStopped(fault, LoopTrace(blocks.dt, ref[:k], cmd[:k], meas[:k])) from None
    return LoopTrace(blocks.dt, ref, cmd, meas)


def run_reference_loop(config, n_steps: int | None = None, blocks: LoopBlocks | None = None) -> LoopTrace:
    """Build the blocks of ``config`` and run the loop in process.

    Parameters
    ----------
    config : TestConfig
        The test description.
    n_steps : int or None
        Steps to run, at most the motion's; None: the whole motion.
    blocks : LoopBlocks or None
        Blocks already built from ``config``; None: built here.

    Returns
    -------
    LoopTrace
        Reference, command and measurement of every step run.
    """
    if blocks is None:
        from rtdsst.loop.build import build_blocks

        blocks = build_blocks(config)
    return run_blocks(blocks, n_steps)
