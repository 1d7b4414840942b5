"""The discrete control loop: three blocks (soil, compensator, emulator) and how they are run.

See :mod:`rtdsst.loop.blocks` for which sample each block uses.
"""

from rtdsst.loop.blocks import CompensatorBlock, EmulatorBlock, LimitExceeded, LoopBlocks, SoilBlock
from rtdsst.loop.reference import run_blocks, run_reference_loop
from rtdsst.loop.trace import LoopTrace

__all__ = [
    "CompensatorBlock",
    "EmulatorBlock",
    "LimitExceeded",
    "LoopBlocks",
    "LoopTrace",
    "SoilBlock",
    "run_blocks",
    "run_reference_loop",
]
