"""The ramp-down: a smooth stop from any commanded state, checked against independent integration."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.polynomial import Polynomial

from rtdsst.safety.ramp import COMMAND_FRACTION, plan_ramp, quartic_stop

DT = 1e-3


def _integrate(x0, v0, commands, dt=DT):
    """Held accelerations -> (x, v) at the sample instants, by an explicit loop (exact for a held input)."""
    x, v = [x0], [v0]
    for u in commands:
        x.append(x[-1] + v[-1] * dt + 0.5 * u * dt * dt)
        v.append(v[-1] + u * dt)
    return np.array(x), np.array(v)


@pytest.mark.parametrize("state", [(0.0, 0.3, 2.0), (0.05, -0.4, 5.0), (-0.02, 0.0, -8.0), (0.1, 0.0, 0.0)])
def test_the_quartic_meets_its_boundary_conditions(state):
    x0, v0, a0 = state
    T = 0.4
    c3, c4 = quartic_stop(x0, v0, a0, T)
    x = Polynomial([x0, v0, a0 / 2, c3, c4])
    v, a = x.deriv(), x.deriv(2)
    assert v(0.0) == pytest.approx(v0) and a(0.0) == pytest.approx(a0)
    assert abs(v(T)) < 1e-12 and abs(a(T)) < 1e-9
    # minimum jerk with a free end position: the fifth derivative is zero (a quartic), the jerk linear
    assert x.degree() <= 4


@pytest.mark.parametrize("state", [(0.0, 0.3, 2.0), (0.05, -0.4, 5.0), (-0.02, 0.0, -8.0)])
def test_the_ramp_starts_at_the_last_command_and_stops_without_steps(state):
    x0, v0, a0 = state
    ramp_down = 0.5
    plan = plan_ramp(x0, v0, a0, DT, ramp_down, stroke=0.25, velocity=1.0, acceleration=40.0)
    u = np.asarray(plan.commands)
    assert plan.duration == pytest.approx(ramp_down)
    assert plan.within_limits
    # no step in acceleration: the first command is the last one plus at most one sample of jerk,
    # and every increment is a bounded fraction of the initial state's scale
    jerk_scale = (abs(a0) + abs(v0) / plan.n_command / DT) / (plan.n_command * DT)
    assert abs(u[0] - a0) <= 10 * jerk_scale * DT + 1e-12
    assert np.max(np.abs(np.diff(u))) <= 10 * jerk_scale * DT
    x, v = _integrate(x0, v0, u)
    assert abs(v[-1]) < 1e-12  # at rest
    assert abs(u[plan.n_command - 1]) < 10 * jerk_scale * DT  # acceleration fades to 0
    assert np.all(u[plan.n_command:] == 0.0)
    assert np.max(np.abs(np.diff(v))) <= max(abs(a0), np.max(np.abs(u))) * DT + 1e-15  # no step in velocity
    assert plan.n_command * DT <= COMMAND_FRACTION * ramp_down + DT


def test_a_ramp_that_would_leave_the_stroke_is_shortened():
    # 0.8 m/s at 0.2 m: stopping over 0.4 s would travel ~0.16 m, beyond the 0.25 m stroke
    plan = plan_ramp(0.2, 0.8, 0.0, DT, 0.5, stroke=0.25, velocity=1.0, acceleration=40.0)
    x, v = _integrate(0.2, 0.8, plan.commands)
    assert plan.within_limits and np.max(np.abs(x)) <= 0.25
    assert plan.n_command * DT < COMMAND_FRACTION * 0.5
    assert abs(v[-1]) < 1e-12 and np.max(np.abs(plan.commands)) <= 40.0


def test_non_finite_start_values_do_not_drive_the_ramp():
    plan = plan_ramp(math.nan, math.inf, 1.0, DT, 0.2)
    assert np.all(np.isfinite(plan.commands))
    assert plan.start == (0.0, 0.0, 1.0)


@settings(max_examples=60, deadline=None)
@given(x0=st.floats(-0.1, 0.1), v0=st.floats(-0.5, 0.5), a0=st.floats(-20.0, 20.0))
def test_any_state_inside_the_limits_comes_to_rest_inside_them(x0, v0, a0):
    plan = plan_ramp(x0, v0, a0, DT, 0.5, stroke=0.25, velocity=1.0, acceleration=40.0)
    x, v = _integrate(x0, v0, plan.commands)
    assert abs(v[-1]) < 1e-9
    if plan.within_limits:
        assert np.max(np.abs(x)) <= 0.25 and np.max(np.abs(v)) <= 1.0 and np.max(np.abs(plan.commands)) <= 40.0


def test_the_emulated_platen_comes_to_rest_smoothly_within_ramp_down():
    """Drive the true table (4th-order G, delay) with a sine, then ramp: platen continuous and at rest."""
    from rtdsst.config import TestConfig
    from rtdsst.safety.kinematics import CommandedState
    from rtdsst.table import EmulatedTable

    config = TestConfig()
    table = EmulatedTable(config.table, config.emulator, config.limits, DT)
    state = CommandedState(DT)
    n = 700
    drive = 3.0 * np.sin(2 * np.pi * 2.0 * np.arange(n) * DT)
    for u in drive:
        table.step(float(u))
        state.advance(table.applied_command)
    g = table.governor
    limited_before = g.n_limited
    assert (g.displacement_command, g.velocity_command) == pytest.approx(state.state()[:2], abs=1e-12)
    ramp_down = config.limits.ramp_down
    plan = plan_ramp(g.displacement_command, g.velocity_command, table.applied_command, DT, ramp_down,
                     g.stroke, g.velocity, g.acceleration)
    acc, vel, disp = [table.true_acceleration], [table.velocity], [table.displacement]
    for u in plan.commands:
        table.step(float(u))
        acc.append(table.true_acceleration)
        vel.append(table.velocity)
        disp.append(table.displacement)
    acc, vel, disp = map(np.asarray, (acc, vel, disp))
    assert g.n_limited == limited_before  # the ramp stays inside the governor's limits: it never clips
    a_scale = np.max(np.abs(acc))
    # continuity: increments per sample bounded (a step would be of the order of the value itself)
    assert np.max(np.abs(np.diff(acc))) < 0.05 * a_scale
    assert np.max(np.abs(np.diff(vel))) <= a_scale * DT * 1.01
    assert np.max(np.abs(np.diff(disp))) <= np.max(np.abs(vel)) * DT * 1.01
    # at rest at the end of ramp_down: velocity and acceleration small against their peaks
    assert abs(vel[-1]) < min(1e-3, 1e-2 * np.max(np.abs(vel)))  # below 1 mm/s
    assert abs(acc[-1]) < 1e-2 * a_scale
    assert np.max(np.abs(disp)) <= config.limits.stroke
