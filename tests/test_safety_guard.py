"""The table guard: limits counted by kind (they add up), the force interlock, divergence, the commanded state."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from rtdsst.bridge import wire
from rtdsst.bridge.wire import measurement_row
from rtdsst.config import TestConfig
from rtdsst.safety.faults import Fault
from rtdsst.safety.guard import TableGuard
from rtdsst.safety.ramp import MotionLimits
from rtdsst.table.limits import LIMIT_KINDS, CommandGovernor

#: Where each quantity sits in a measurement row of the paper's specimen.
ROW = measurement_row()

DT = 1e-3
N = len(wire.MEASUREMENT.fields)


def _guard(on_limit="saturate", force=2.0e5, governor=None):
    config = TestConfig()
    limits = replace(config.limits, on_limit=on_limit, force=force)
    command_limits = MotionLimits.of_governor(governor) if governor is not None else None
    return TableGuard(limits, config.safety, DT, command_limits)


def test_every_changed_command_is_counted_once_by_the_limit_it_met():
    governor = CommandGovernor(0.05, 0.2, 40.0, DT)
    guard = _guard(governor=governor)
    row = [0.0] * N
    # a push (acceleration, then velocity, then braking before the stroke), a violent command, a NaN, a pull back
    commands = [30.0] * 300 + [1e3] * 5 + [math.nan] * 3 + [-5.0] * 400
    changed = 0
    for k, u in enumerate(commands):
        applied = governor.step(u)
        changed += not (applied == u)  # independent: the samples whose command did not pass unchanged
        guard.check(k, u, applied, row)
    counts = guard.counts()
    assert counts["limited"] == changed == sum(counts[f"limited_{kind}"] for kind in LIMIT_KINDS)
    assert counts["limited_invalid"] == 3 and governor.n_invalid == 3
    assert counts["limited_acceleration"] >= 5 and counts["limited_velocity"] > 0 and counts["limited_stroke"] > 0
    # the commanded state is the governor's, integrated from the applied commands alone
    x, v, _ = guard.commanded
    assert (x, v) == pytest.approx((governor.displacement_command, governor.velocity_command), abs=1e-12)


def test_a_command_at_its_limit_changed_by_rounding_only_is_not_counted():
    guard = _guard()
    guard.check(0, 40.0 * (1 + 1e-13), 40.0, [0.0] * N)
    assert guard.n_limited == 0


def test_with_on_limit_abort_the_first_changed_command_is_a_limit_fault_after_the_state_advanced():
    guard = _guard(on_limit="abort")
    with pytest.raises(Fault, match="acceleration limit") as info:
        guard.check(7, 100.0, 40.0, [0.0] * N)
    assert info.value.cause == wire.AbortCause.LIMIT and info.value.step == 7
    assert guard.commanded == pytest.approx((0.5 * 40.0 * DT * DT, 40.0 * DT, 40.0))  # the ramp starts from here


@pytest.mark.parametrize("on_limit", ["saturate", "abort"])
def test_the_force_limit_is_an_interlock_in_every_mode(on_limit):
    guard = _guard(on_limit=on_limit)
    row = [0.0] * N
    row[ROW.base_shear] = 2.0e5  # at the limit: fine
    guard.check(0, 0.0, 0.0, row)
    row[ROW.base_shear] = -2.5e5
    with pytest.raises(Fault, match="force interlock") as info:
        guard.check(1, 0.0, 0.0, row)
    assert info.value.cause == wire.AbortCause.LIMIT and guard.counts()["force_exceeded"] == 1


def test_a_diverged_row_is_a_divergence_not_a_force_or_limit():
    guard = _guard()
    row = [0.0] * N
    row[ROW.base_shear] = math.nan
    with pytest.raises(Fault, match="base_shear") as info:
        guard.check(3, 0.0, 0.0, row)
    assert info.value.cause == wire.AbortCause.DIVERGENCE
    row = [0.0] * N
    row[wire.MEASUREMENT.field_names.index("x_table")] = 50.0  # beyond safety.max_displacement (10 m)
    with pytest.raises(Fault) as info:
        guard.check(4, 0.0, 0.0, row)
    assert info.value.cause == wire.AbortCause.DIVERGENCE


def test_during_the_ramp_everything_is_counted_and_nothing_raised():
    guard = _guard(on_limit="abort")
    row = [0.0] * N
    row[ROW.base_shear] = 1e6
    guard.follow(100.0, 40.0, row)
    assert guard.counts()["limited_acceleration"] == 1 and guard.counts()["force_exceeded"] == 1


def test_for_table_takes_the_governors_limits_the_tables_settle_time_and_the_sensors_noise():
    from rtdsst.config import replace_in
    from rtdsst.table import EmulatedTable

    config = replace_in(TestConfig(), "emulator.noise_rms", 0.05)
    table = EmulatedTable(config.table, config.emulator, config.limits, DT)
    guard = TableGuard.for_table(config, DT, governor=table.governor, model=table.model, delay=table.delay)
    assert guard.command_limits == MotionLimits.of_governor(table.governor)
    assert guard.command_limits.stroke < config.limits.stroke
    assert 0.1 < guard.settle < config.limits.ramp_down and guard.tolerance.acceleration == pytest.approx(0.2)
    plain = TableGuard.for_table(config, DT)
    assert plain.settle is None and plain.command_limits.stroke == config.limits.stroke
    row = np.zeros(N)
    at_rest, text = guard.rest_report(row, 0.5)
    assert at_rest and text.startswith("emulator: table at rest after 0.5 s")
