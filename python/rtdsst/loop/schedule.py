"""The loop's schedule (``loop.schedule``) and the delay in samples of each hop it implies.

Defined once here; the in-process loop (:func:`rtdsst.loop.reference.run_blocks`), the
soil's lead (:func:`rtdsst.loop.build.soil_lead`) and the compensator's feedback
(:class:`rtdsst.loop.blocks.CompensatorBlock`) all read these numbers.

``ring``
    Step k of every node happens within sample k: the soil's reference k becomes
    command k and is applied by the table over sample k. Only the force path closes the
    loop a sample later (the soil's step k uses measurement k-1).
``pipelined``
    Each node's step k runs at its own deadline and uses the newest message of the
    previous period: the compensator's step k uses reference k-1, the table applies
    command k-1 over sample k, the soil's step k uses measurement k-1. Each hop then only
    has to fit in one period, and the two forward hops add one sample each.

A hop's delay d means: step k of the receiving node uses the message of step k - d.
"""

from __future__ import annotations

from dataclasses import dataclass

from rtdsst.config.schema import LOOP_SCHEDULES


@dataclass(frozen=True)
class HopDelays:
    """Samples of delay of each hop of the loop (step k uses the message of step k - delay).

    Attributes
    ----------
    reference : int
        soil -> compensator (the reference row, which also carries a_table).
    command : int
        compensator -> table.
    measurement : int
        table -> soil (at least 1: the loop closes through it).
    """

    reference: int
    command: int
    measurement: int

    @property
    def forward(self) -> int:
        """Samples from reference k to the table sample that realises it, beyond the ring's (reference + command)."""
        return self.reference + self.command

    @property
    def feedback(self) -> int:
        """Samples from command k to the compensator step that reads the table's response to it.

        The response to command j is measurement j + command; the soil forwards its
        a_table with reference j + command + measurement, which the compensator reads
        ``reference`` steps later. 1 in the ring: the compensator's own model assumes it.
        """
        return self.command + self.measurement + self.reference


def hop_delays(schedule: str) -> HopDelays:
    """The delays of ``schedule`` (``loop.schedule``: "ring" or "pipelined")."""
    if schedule == "ring":
        return HopDelays(reference=0, command=0, measurement=1)
    if schedule == "pipelined":
        return HopDelays(reference=1, command=1, measurement=1)
    raise ValueError(f"loop.schedule: found {schedule!r}, expected one of {', '.join(LOOP_SCHEDULES)}")


def clock_schedule(config) -> str:
    """The schedule the split processes' clocks follow: ``pipelined`` only on that schedule in real time.

    There each node keeps its own clock and takes its inputs from shared memory
    (docs/realtime.md); in lockstep every node waits for each message, as in the ring,
    and so the processes are placed and prioritised as the ring's.

    Parameters
    ----------
    config : TestConfig
        The test description (``loop.schedule``, ``loop.mode``).

    Returns
    -------
    str
        ``"pipelined"`` or ``"ring"``.
    """
    return "pipelined" if config.loop.schedule == "pipelined" and config.loop.mode == "realtime" else "ring"
