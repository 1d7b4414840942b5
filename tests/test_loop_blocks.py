"""The loop blocks and the in-process reference loop: formulas of docs/model.md, delays, limits."""

from __future__ import annotations

import numpy as np
import pytest

from rtdsst.bridge.wire import measurement_row
from rtdsst.config import TestConfig
from rtdsst.config.schema import LimitsSpec
from rtdsst.loop import CompensatorBlock, EmulatorBlock, LimitExceeded, LoopBlocks, SoilBlock, run_blocks
from rtdsst.loop.blocks import N_REFERENCE

#: Where each quantity sits in a measurement row of the paper's specimen.
ROW = measurement_row()

PAPER = TestConfig().structure


class StaticKernel:
    """y = D u (no state): lets the test compute the soil output by hand."""

    def __init__(self, D):
        self.D = np.asarray(D, dtype=float)
        self.inputs = []

    def reset(self):
        self.inputs.clear()

    def step_into(self, u, y):
        self.inputs.append(np.array(u))
        y[:] = self.D @ u


def test_hbar_is_the_checked_paper_value():
    block = SoilBlock(StaticKernel(np.zeros((2, 3))), [0.0], PAPER.masses, PAPER.heights)
    assert block.hbar == pytest.approx(1.622, abs=5e-4)  # docs/model.md §5, checked


def test_interface_load_is_the_mass_weighted_relative_acceleration():
    block = SoilBlock(StaticKernel(np.zeros((2, 3))), [0.0], PAPER.masses, PAPER.heights)
    row = np.zeros(ROW.size)
    row[0] = 0.5  # table
    row[1:6] = [1.0, 2.0, 3.0, 4.0, 5.0]
    V, M = block.interface_load(row)
    m, h = PAPER.masses, PAPER.heights
    assert V == pytest.approx(sum(mi * (ai - 0.5) for mi, ai in zip(m, [1, 2, 3, 4, 5])))
    assert M == pytest.approx(sum(mi * hi * (ai - 0.5) for mi, hi, ai in zip(m, h, [1, 2, 3, 4, 5])))
    # hand numbers: V = 1700*(0.5+1.5+2.5) + 1540*3.5 + 90*4.5
    assert V == pytest.approx(1700 * 4.5 + 1540 * 3.5 + 90 * 4.5)


def test_soil_step_forms_the_equivalent_acceleration():
    D = np.array([[0.1, 1e-5, 2e-6], [0.3, -3e-6, 4e-6]])
    block = SoilBlock(StaticKernel(D), [0.25, -0.5], PAPER.masses, PAPER.heights, hbar=1.5)
    out = np.zeros(N_REFERENCE)
    block.step(1, 1000.0, -2000.0, out)
    uh = 0.1 * -0.5 + 1e-5 * 1000.0 + 2e-6 * -2000.0
    uphi = 0.3 * -0.5 - 3e-6 * 1000.0 + 4e-6 * -2000.0
    assert out[1:6] == pytest.approx([-0.5, uh, uphi, 1000.0, -2000.0])
    assert out[6] == 0.0  # a_table: written by the soil node (and run_blocks), not the block
    assert out[0] == pytest.approx(-0.5 + uh + 1.5 * uphi)


def test_a_soil_block_needs_one_mass_and_one_height_per_dof():
    from rtdsst.errors import ConfigError

    with pytest.raises(ConfigError, match="one mass and one height per DOF, got 2 masses and 3 heights"):
        SoilBlock(StaticKernel(np.zeros((2, 3))), [0.0], [1.0, 2.0], [1.0, 2.0, 3.0])
    block = SoilBlock(StaticKernel(np.zeros((2, 3))), [0.0], [1.0, 2.0], [1.0, 2.0])
    assert block.row.n_dofs == 2 and block.row.size == 10  # its measurement: a_table, a1, a2, d1, d2, ...


class Gain:
    def __init__(self, g):
        self.g = g

    def reset(self):
        pass

    def step(self, reference, measured):
        return self.g * reference


def test_compensator_saturates_or_aborts_at_the_acceleration_limit():
    out = np.zeros(4)
    CompensatorBlock(Gain(10.0), LimitsSpec(acceleration=5.0)).step(0, 1.0, 0.0, out)
    assert list(out) == [5.0, 1.0, 0.0, 1.0]
    CompensatorBlock(Gain(10.0), LimitsSpec(acceleration=5.0)).step(0, -0.2, 0.3, out)
    assert list(out) == [-2.0, -0.2, 0.3, 0.0]
    with pytest.raises(LimitExceeded, match="step 7"):
        CompensatorBlock(Gain(10.0), LimitsSpec(acceleration=5.0, on_limit="abort")).step(7, 1.0, 0.0, out)


class Recorder:
    """Stand-ins that record what each block receives, to check the loop's delays."""

    def __init__(self):
        self.log = []


class EchoTable:
    def reset(self):
        pass

    def step(self, command):
        return command + 100.0, command, 0.0, 0.0  # measured = command + 100


class EchoSpecimen:
    def reset(self):
        pass

    def step(self, table_acc):
        return np.full(5, table_acc + 1.0), np.zeros(5)  # relative acceleration 1 on every DOF


class LoggingCompensator(Gain):
    def __init__(self):
        super().__init__(1.0)
        self.seen = []

    def step(self, reference, measured):
        self.seen.append(measured)
        return reference


def test_reference_loop_delays_are_one_sample_in_the_force_and_feedback_paths():
    D = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    kernel = StaticKernel(D)
    ug = np.array([1.0, 2.0, 3.0, 4.0])
    comp = LoggingCompensator()
    blocks = LoopBlocks(
        SoilBlock(kernel, ug, PAPER.masses, PAPER.heights),
        CompensatorBlock(comp, LimitsSpec()),
        EmulatorBlock(EchoTable(), EchoSpecimen(), PAPER.masses, LimitsSpec()),
        0.001,
    )
    trace = run_blocks(blocks)
    # floors at true table + 1, measured table = command + 100: relative acceleration -99 on every DOF
    V1 = -99.0 * float(np.sum(PAPER.masses))
    # soil at k uses ug(k) and (V, M) of measurement k-1, zero at k = 0
    assert [u[0] for u in kernel.inputs] == [1.0, 2.0, 3.0, 4.0]
    assert [u[1] for u in kernel.inputs] == pytest.approx([0.0, V1, V1, V1])
    # compensator at k sees the measured table acceleration of k-1 (0 at k = 0)
    assert comp.seen == [0.0, 101.0, 102.0, 103.0]
    # emulator applies command k within step k
    assert list(trace.column("measurement", "command_applied")) == [1.0, 2.0, 3.0, 4.0]
    assert list(trace.column("measurement", "command_step")) == [0.0, 1.0, 2.0, 3.0]
    assert trace.column("measurement", "base_shear")[2] == pytest.approx(float(PAPER.masses @ np.full(5, 4.0)))


def test_reference_loop_is_repeatable_from_rest(tmp_path):
    import test_loop_standin as standin

    config = TestConfig()
    blocks = standin.build_blocks(config)
    a = run_blocks(blocks, 300)
    b = run_blocks(blocks, 300)
    assert np.array_equal(a.measurement, b.measurement)
    path = a.save(tmp_path / "t.npz")
    from rtdsst.loop import LoopTrace

    c = LoopTrace.load(path)
    assert np.array_equal(c.reference, a.reference) and c.dt == a.dt
