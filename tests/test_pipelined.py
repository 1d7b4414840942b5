"""The pipelined schedule of the in-process loop: one sample per forward hop, the lead and the feedback aligned."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from rtdsst.bridge.wire import measurement_row
from rtdsst.config import TestConfig
from rtdsst.errors import ConfigError
from rtdsst.loop import CompensatorBlock, EmulatorBlock, LoopBlocks, SoilBlock, run_blocks
from rtdsst.loop.blocks import I_REF_A_TABLE, N_COMMAND, N_REFERENCE
from rtdsst.loop.schedule import hop_delays

#: Where each quantity sits in a measurement row of the paper's specimen.
ROW = measurement_row()

PAPER = TestConfig().structure


def _config(schedule: str, **compensator) -> TestConfig:
    config = TestConfig()
    return dataclasses.replace(config, loop=dataclasses.replace(config.loop, schedule=schedule),
                               compensator=dataclasses.replace(config.compensator, **compensator))


class EqualsGround:
    """Soil stand-in: uh = ug, so u_eq = 2 ug; records its inputs (ug, V, M)."""

    def __init__(self):
        self.inputs = []

    def reset(self):
        self.inputs.clear()

    def step_into(self, u, y):
        self.inputs.append(np.array(u))
        y[0], y[1] = u[0], 0.0


class EchoTable:
    def reset(self):
        pass

    def step(self, command):
        return command, command, 0.0, 0.0  # the platen realises the command at once


class DoublingSpecimen:
    def reset(self):
        pass

    def step(self, table_acc):
        return np.full(5, 2.0 * table_acc), np.zeros(5)  # every floor at twice the table: relative = table


class Logging:
    """Compensator stand-in: drive = reference; records what it was given."""

    def __init__(self):
        self.seen = []

    def reset(self):
        self.seen.clear()

    def step(self, reference, measured):
        self.seen.append((reference, measured))
        return reference


def _echo_loop(schedule: str, n: int = 12, step_at: int = 3):
    kernel, comp = EqualsGround(), Logging()
    ug = np.zeros(n)
    ug[step_at:] = 1.0
    compensator = CompensatorBlock(comp, feedback_delay=hop_delays(schedule).feedback)
    blocks = LoopBlocks(SoilBlock(kernel, ug, PAPER.masses, PAPER.heights), compensator,
                        EmulatorBlock(EchoTable(), DoublingSpecimen(), PAPER.masses), 1e-3, schedule)
    return run_blocks(blocks), kernel, comp


def _first(values) -> int:
    return int(np.flatnonzero(np.abs(np.asarray(values)) > 0.0)[0])


def test_pipelined_step_reaches_table_and_soil_one_sample_per_hop_later():
    s = 3
    trace, kernel, comp = _echo_loop("pipelined", step_at=s)
    assert _first(trace.column("reference", "u_eq")) == s
    assert _first(trace.column("command", "drive")) == s + 1  # compensator k uses reference k-1
    assert _first(trace.column("measurement", "command_applied")) == s + 2  # table k applies command k-1
    assert _first(trace.column("measurement", "a_table")) == s + 2
    assert _first([u[1] for u in kernel.inputs]) == s + 3  # soil k uses measurement k-1: V
    assert _first([m for _, m in comp.seen]) == s + 4  # a_table of measurement k-2, forwarded with reference k-1
    steps = trace.column("measurement", "command_step")
    assert steps[0] == -1.0 and list(steps[1:]) == list(range(len(steps) - 1))
    # the values pass unchanged: u_eq = 2 ug, V = sum(m) (a_i - a_table) = sum(m) a_table
    assert trace.column("measurement", "command_applied")[-1] == 2.0
    assert kernel.inputs[-1][1] == pytest.approx(2.0 * float(np.sum(PAPER.masses)))


def test_ring_step_reaches_table_in_its_own_sample():
    s = 3
    trace, kernel, comp = _echo_loop("ring", step_at=s)
    for column in (("reference", "u_eq"), ("command", "drive"), ("measurement", "command_applied")):
        assert _first(trace.column(*column)) == s
    assert _first([u[1] for u in kernel.inputs]) == s + 1
    assert _first([m for _, m in comp.seen]) == s + 1
    assert list(trace.column("measurement", "command_step")) == list(range(len(kernel.inputs)))


def _ring_by_hand(blocks: LoopBlocks, n: int):
    """The ring loop written out: soil, compensator and emulator of step k on step k's messages."""
    ref, cmd, meas = np.zeros((n, N_REFERENCE)), np.zeros((n, N_COMMAND)), np.zeros((n, ROW.size))
    blocks.reset()
    for k in range(n):
        blocks.soil.step_measured(k, meas[k - 1] if k else None, ref[k])
        blocks.compensator.step(k, ref[k, 0], ref[k, I_REF_A_TABLE], cmd[k])
        blocks.emulator.step(k, cmd[k, 0], meas[k])
    return ref, cmd, meas


def test_ring_schedule_is_the_loop_written_out_bit_for_bit():
    import test_loop_standin as standin

    config = TestConfig()
    assert config.loop.schedule == "ring"  # the default
    blocks = dataclasses.replace(standin.build_blocks(config), schedule="ring")
    trace = run_blocks(blocks, 600)
    ref, cmd, meas = _ring_by_hand(blocks, 600)
    assert np.max(np.abs(meas[:, 5])) > 0.1  # the equipment moves
    assert np.array_equal(trace.reference, ref)
    assert np.array_equal(trace.command, cmd)
    assert np.array_equal(trace.measurement, meas)


def test_pipelined_lead_is_the_ring_lead_plus_the_forward_hops():
    from rtdsst.loop.build import soil_lead

    for method in ("idcs", "none"):
        ring, pipelined = soil_lead(_config("ring", method=method)), soil_lead(_config("pipelined", method=method))
        assert pipelined == ring + 2


def _nominal_compensator(feedback_gain: float, dt: float):
    from rtdsst.compensation.base import make_compensator

    config = TestConfig()
    return make_compensator(dataclasses.replace(config.compensator, feedback_gain=feedback_gain), config.table, dt)


def _nominal_table_loop(compensator_block: CompensatorBlock, dt: float, n: int) -> np.ndarray:
    """Pipelined compensator + nominal table: drive k from reference k-1 and the table of step k-3."""
    from rtdsst.config.schema import EmulatorSpec
    from rtdsst.table.emulated import EmulatedTable

    config = TestConfig()
    table = EmulatedTable(config.table, EmulatorSpec(), None, dt, substeps=1)
    t = np.arange(n) * dt
    reference = np.sin(2 * np.pi * 3.0 * t) * np.sin(np.pi * t / t[-1]) ** 2
    drive, measured = np.zeros(n), np.zeros(n)
    row = np.zeros(N_COMMAND)
    compensator_block.reset()
    for k in range(n):
        a_table = measured[k - 2] if k >= 2 else 0.0  # measurement k-2, forwarded with reference k-1
        compensator_block.step(k, reference[k - 1] if k else 0.0, a_table, row)
        drive[k] = row[0]
        measured[k] = table.step(drive[k - 1] if k else 0.0)
    return drive


def test_aligned_feedback_sees_no_error_on_the_nominal_table():
    """With the model exact, the aligned physical loop corrects nothing: the drive is the open-loop one."""
    dt, n = 1e-3, 800
    open_loop = _nominal_table_loop(CompensatorBlock(_nominal_compensator(0.0, dt), feedback_delay=3), dt, n)
    aligned = _nominal_table_loop(CompensatorBlock(_nominal_compensator(0.5, dt), feedback_delay=3), dt, n)
    unaligned = _nominal_table_loop(CompensatorBlock(_nominal_compensator(0.5, dt), feedback_delay=1), dt, n)
    scale = np.max(np.abs(open_loop))
    assert scale > 0.5
    assert np.max(np.abs(aligned - open_loop)) < 1e-9 * scale
    assert np.max(np.abs(unaligned - open_loop)) > 1e-3 * scale  # the misaligned error is not zero


def test_pipelined_feedback_delay_reaches_the_compensator_block():
    from rtdsst.loop.build import build_compensator_block

    assert build_compensator_block(_config("ring")).feedback_delay == 1
    block = build_compensator_block(_config("pipelined"))
    assert block.feedback_delay == 3 and block.aligned


def test_pipelined_refuses_a_compensator_that_pairs_measurement_and_previous_command():
    from rtdsst.loop.build import build_compensator_block

    build_compensator_block(_config("ring", method="adaptive"))
    with pytest.raises(ConfigError, match="loop.schedule"):
        build_compensator_block(_config("pipelined", method="adaptive"))
    assert build_compensator_block(_config("pipelined", method="none")).feedback_delay == 3


def test_schedule_key_is_checked_by_the_loader(tmp_path):
    from rtdsst.config import load_config

    path = tmp_path / "t.toml"
    path.write_text('[loop]\nschedule = "pipelined"\n')
    assert load_config(path).loop.schedule == "pipelined"
    path.write_text('[loop]\nschedule = "pipeline"\n')
    with pytest.raises(ConfigError, match=r"loop\.schedule.*pipeline"):
        load_config(path)


def test_pipelined_standin_loop_follows_the_ring_loop():
    """The toy soil with the real compensator and table: pipelined tracks the ring within 0.2 %."""
    import test_loop_standin as standin

    ring = run_blocks(dataclasses.replace(standin.build_blocks(_config("ring")), schedule="ring"))
    config = _config("pipelined")
    pipelined = run_blocks(dataclasses.replace(standin.build_blocks(config), schedule="pipelined"))
    a_ring, a_pipe = ring.column("measurement", "a5"), pipelined.column("measurement", "a5")
    nrms = np.sqrt(np.mean((a_pipe - a_ring) ** 2)) / np.max(np.abs(a_ring))
    assert 0.0 < nrms < 0.002  # two samples of lag uncorrected (2 ms at 2.3 Hz) would be about 1.4 %


def test_blocks_built_for_one_schedule_are_not_run_on_another():
    import test_loop_standin as standin

    blocks = standin.build_blocks(_config("pipelined"))  # LoopBlocks without its schedule: the ring
    with pytest.raises(ConfigError, match="loop.schedule"):
        run_blocks(blocks, 10)
