"""The emulator's one-call linear plant equals the table and ES stepped one by one."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rtdsst.bridge.wire import measurement_row
from rtdsst.config import TestConfig
from rtdsst.config.loader import replace_in
from rtdsst.loop.build import build_emulator_block
from rtdsst.loop.plant import LinearPlant, linear_plant
from rtdsst.models.es import ESModel, ESStepper
from rtdsst.table import EmulatedTable

#: Where each quantity sits in a measurement row of the paper's specimen.
ROW = measurement_row()


def _commands(n=3000, seed=3):
    """Normal drive, then long saturating pushes both ways and non-finite commands (the governor works)."""
    rng = np.random.default_rng(seed)
    return np.concatenate([rng.normal(0.0, 3.0, n), np.full(200, 50.0), [math.nan, math.inf],
                           np.full(300, -50.0), rng.normal(0.0, 1.0, 500)])


def _run(block, commands):
    block.reset()
    rows = np.zeros((len(commands), ROW.size))
    for k, u in enumerate(commands):
        block.step(k, float(u), rows[k], k)
    return rows


@pytest.mark.parametrize("delay, noise, lsb", [
    (0.0, 0.0, 0.0), (0.0013, 0.0, 0.0), (0.004, 0.0, 0.0),  # no delay; 2.6 and 8 samples at 2 kHz
    (0.0013, 0.02, 0.0), (0.0, 0.0, 0.005), (0.0013, 0.02, 0.005),  # sensor noise and quantisation
])
def test_the_plant_block_equals_the_table_and_specimen_stepped_apart(delay, noise, lsb):
    config = replace_in(TestConfig(), "loop.rate", 2000)
    for key, value in (("emulator.delay", delay), ("emulator.noise_rms", noise), ("emulator.quantization", lsb)):
        config = replace_in(config, key, value)
    fast, plain = build_emulator_block(config), build_emulator_block(config)
    assert fast.plant is not None and (fast.sensor is not None) == bool(noise or lsb)
    plain.plant = None
    commands = _commands()
    got, want = _run(fast, commands), _run(plain, commands)
    sensed = list(range(1 + 5)) if lsb else []  # a_table, a1..a5: quantised readings
    exact = np.delete(np.arange(ROW.size), [ROW.command_applied, *sensed])
    scale = np.abs(want[:, exact]).max(axis=0)
    assert np.all(np.abs(got[:, exact] - want[:, exact]) <= 1e-11 * scale), "beyond round-off"
    if sensed:  # round-off may cross a quantisation edge, rarely: then one LSB apart
        diff = np.abs(got[:, sensed] - want[:, sensed])
        assert np.all(diff <= lsb * (1 + 1e-9)) and np.mean(diff == 0.0) > 0.999
    if noise:  # and the noise is there: the reading minus a noise-free run's has the noise's rms
        clean = _run(build_emulator_block(replace_in(config, "emulator.noise_rms", 0.0)), commands)
        assert np.std(got[:, 0] - clean[:, 0]) == pytest.approx(noise, rel=0.1)
    i_applied = ROW.command_applied
    np.testing.assert_array_equal(got[:, i_applied], want[:, i_applied])  # as received, NaN included
    g_fast, g_plain = fast.plant.governor, plain.table.table.governor
    assert g_fast.n_limited == g_plain.n_limited > 100 and g_fast.n_invalid == g_plain.n_invalid == 2
    assert fast.plant.applied_command == plain.table.table.applied_command


def test_the_plant_quantises_the_table_reading_as_the_table_does():
    config = replace_in(TestConfig(), "emulator.quantization", 0.05)
    dt = 1.0 / config.loop.rate
    table = EmulatedTable(config.table, config.emulator, config.limits, dt)
    stepper = ESStepper(ESModel.from_spec(config.structure), dt, config.emulator.substeps, nonlinear=False)
    plant, reference = LinearPlant(table, stepper), EmulatedTable(config.table, config.emulator, config.limits, dt)
    row = np.zeros(ROW.size)
    for u in _commands(1000):
        plant.step(float(u), row)
        reading = reference.step(float(u))
        assert row[0] == pytest.approx(reading, abs=1e-12) and row[0] / 0.05 == pytest.approx(round(row[0] / 0.05))
        assert plant.true_acceleration == pytest.approx(reference.true_acceleration, rel=1e-11, abs=1e-12)


def test_a_nonlinear_specimen_keeps_the_step_by_step_path():
    nonlinear = build_emulator_block(replace_in(TestConfig(), "emulator.specimen", "nonlinear"))
    assert nonlinear.plant is None
    config = TestConfig()
    dt = 1.0 / config.loop.rate
    table = EmulatedTable(config.table, config.emulator, config.limits, dt)
    nonlinear_es = ESStepper(ESModel.from_spec(config.structure), dt, nonlinear=True)
    assert linear_plant(table, nonlinear_es) is None
    with pytest.raises(ValueError, match="linear"):
        LinearPlant(table, nonlinear_es)
