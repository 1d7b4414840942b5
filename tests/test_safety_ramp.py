"""The ramp-down: from any state the table can be in, to rest within its limits (or it says it cannot).

The plans are checked by an independent integration of their commands; the property
test drives the real emulated table (governor, delay, dynamics, specimen: the emulator's
block, stepped as the emulator steps it) into random states, at and inside its limits,
and then ramps it down in closed loop.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from numpy.polynomial import Polynomial

from rtdsst.bridge.wire import measurement_row
from rtdsst.safety.faults import Fault
from rtdsst.safety.ramp import (
    REST_ACCELERATION,
    REST_VELOCITY,
    MotionLimits,
    RestTolerance,
    impulse_tail,
    plan_ramp,
    quartic_stop,
    rest_report,
    settle_time,
)

#: Where each quantity sits in a measurement row of the paper's specimen.
ROW = measurement_row()

DT = 1e-3
LIMITS = dict(stroke=0.25, velocity=1.0, acceleration=40.0)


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
def test_a_stop_with_room_is_the_smooth_quartic_over_the_whole_window(state):
    x0, v0, a0 = state
    ramp_down, settle = 0.5, 0.2
    plan = plan_ramp(x0, v0, a0, DT, ramp_down, **LIMITS, settle=settle)
    u = plan.commands
    assert plan.duration == pytest.approx(ramp_down) and plan.within_limits
    assert plan.reason.startswith("quartic stop over 0.3 s")
    assert plan.n_command * DT == pytest.approx(ramp_down - settle)  # ends where the platen's settling begins
    # no step in acceleration: the first command is the last one plus at most one sample of jerk
    jerk_scale = (abs(a0) + abs(v0) / (plan.n_command * DT)) / (plan.n_command * DT)
    assert abs(u[0] - a0) <= 10 * jerk_scale * DT
    assert np.max(np.abs(np.diff(u))) <= 10 * jerk_scale * DT
    x, v = _integrate(x0, v0, u)
    assert abs(v[plan.n_command]) < 1e-12 and np.all(u[plan.n_command:] == 0.0)  # at rest, then held
    assert np.allclose(v, plan.velocity, atol=1e-12)  # the planned velocity is the commanded one


def test_a_stop_that_would_leave_the_stroke_is_made_quicker():
    # 0.8 m/s at 0.2 m: stopping over 0.3 s would travel ~0.12 m, beyond the 0.25 m stroke
    plan = plan_ramp(0.2, 0.8, 0.0, DT, 0.5, **LIMITS, settle=0.2)
    x, v = _integrate(0.2, 0.8, plan.commands)
    assert plan.within_limits and np.max(np.abs(x)) <= 0.25
    assert plan.n_command * DT < 0.3
    assert abs(v[-1]) < 1e-12 and np.max(np.abs(plan.commands)) <= 40.0


def test_at_the_braking_boundary_the_stop_brakes_at_once_and_stays_inside_the_stroke():
    """The audit's state: 0.75 m/s, 7 mm short of where braking at 40 m/s^2 must start; a0 still pushing out."""
    x0, v0, a0 = 0.24234854005207077, 0.7515034108280126, 1.4006168649234496
    limits = dict(stroke=0.24992131071119308, velocity=0.9997652240626973, acceleration=39.99060896250789)
    plan = plan_ramp(x0, v0, a0, DT, 0.5, **limits, settle=0.287)
    assert plan.within_limits, plan.reason
    x, v = _integrate(x0, v0, plan.commands)
    assert np.max(x) <= limits["stroke"] + 0.5 * limits["acceleration"] * DT**2  # the governor's own margin
    assert np.max(np.abs(plan.commands)) <= limits["acceleration"] * (1 + 1e-12)
    assert abs(v[-1]) < 1e-12 and plan.n_command * DT <= 0.5 - 0.287


def test_a_state_no_stop_can_save_is_reported_with_the_state_and_why():
    # 0.9 m/s toward -0.25 m from -0.24 m: 10 mm left, braking at 40 m/s^2 needs 10.1 mm (the governor never allows it)
    plan = plan_ramp(-0.24, -0.9, -39.0, DT, 0.5, **LIMITS)
    assert not plan.within_limits
    assert "x = -0.24 m, v = -0.9 m/s" in plan.reason and "braking reach" in plan.reason
    _, v = _integrate(-0.24, -0.9, plan.commands)
    assert abs(v[-1]) < 1e-12  # it still brakes as hard as it may


def test_a_window_too_short_for_the_platen_to_settle_is_reported():
    plan = plan_ramp(0.0, 0.5, 0.0, DT, 0.3, **LIMITS, settle=0.29)
    assert not plan.within_limits and "settle" in plan.reason


def test_without_a_settle_time_a_share_of_the_ramp_is_kept_for_it():
    from rtdsst.safety.ramp import SETTLE_SHARE

    plan = plan_ramp(0.0, 0.5, 0.0, DT, 0.5, **LIMITS)
    assert plan.within_limits and plan.n_command * DT == pytest.approx((1 - SETTLE_SHARE) * 0.5)


def test_non_finite_start_values_do_not_drive_the_ramp():
    plan = plan_ramp(math.nan, math.inf, 1.0, DT, 0.2)
    assert np.all(np.isfinite(plan.commands))
    assert plan.start == (0.0, 0.0, 1.0)


@settings(max_examples=80, deadline=None)
@given(x0=st.floats(-0.25, 0.25), v0=st.floats(-1.0, 1.0), a0=st.floats(-40.0, 40.0))
def test_a_stop_is_within_the_limits_whenever_braking_at_the_limit_is(x0, v0, a0):
    """Independent viability: braking at 40 m/s^2 at once stops inside the stroke -> the plan keeps every limit."""
    plan = plan_ramp(x0, v0, a0, DT, 0.5, **LIMITS, settle=0.25)
    x, v = _integrate(x0, v0, plan.commands)
    assert abs(v[-1]) < 1e-9
    viable = abs(x0 + math.copysign(v0 * v0 / 80.0, v0)) <= 0.25 - abs(v0) * DT  # stop at -A, one sample late
    if viable:
        assert plan.within_limits, plan.reason
    if plan.within_limits:
        assert np.max(np.abs(x)) <= 0.25 + 20.0 * DT**2 and np.max(np.abs(v)) <= 1.0
        assert np.max(np.abs(plan.commands)) <= 40.0 and plan.n_command * DT <= 0.25 + 1e-12


def test_the_closed_loop_command_makes_up_a_changed_command_and_then_holds_rest():
    plan = plan_ramp(0.0, 0.6, 0.0, DT, 0.5, **LIMITS, settle=0.2)
    v = 0.6
    for j in range(len(plan)):
        u = plan.command(j, v)
        if j == 10:
            u *= 0.5  # a governor changed this one
        v += u * DT
        if j == 12:
            assert v == pytest.approx(plan.velocity[13], abs=1e-12)  # made up at the next sample
    assert abs(v) < 1e-12
    assert plan.command(len(plan) - 1, v) == 0.0  # at rest: exactly 0, not the rounding of v
    assert plan.command(len(plan) + 5, 0.01) == pytest.approx(-0.01 / DT)  # past the plan: back to rest
    assert plan.command(0, math.nan) == pytest.approx(plan.commands[0])


# ---------------------------------------------------------------------------
# Settle time and the end-state text
# ---------------------------------------------------------------------------


def test_the_settle_time_of_a_first_order_table_is_its_closed_form():
    """G = p / (s + p): g = p e^{-p t}, tail(s) = e^{-p s}; with a delay d the tail is shifted by d."""
    from rtdsst.table import TableModel

    p = 30.0
    model = TableModel(np.array([p]), np.array([1.0, p]))
    s, tail = impulse_tail(model)
    mid = s.size // 10
    assert tail[mid] == pytest.approx(math.exp(-p * s[mid]), rel=1e-4)
    limits = MotionLimits(0.25, 1.0, 40.0)
    fraction = min(REST_VELOCITY / 1.0, REST_ACCELERATION / 40.0)
    assert settle_time(model, limits) == pytest.approx(math.log(1.0 / fraction) / p, rel=2e-3)
    assert settle_time(model, limits, delay=0.02) == pytest.approx(math.log(1.0 / fraction) / p + 0.02, rel=2e-3)
    noisy = RestTolerance.for_sensor(noise_rms=0.05)  # the acceleration's tolerance above 4 sigma of the noise
    slow = MotionLimits(0.25, 0.1, 40.0)  # the acceleration's tolerance decides
    assert noisy.acceleration == pytest.approx(0.2)
    assert settle_time(model, slow, tolerance=noisy) == pytest.approx(math.log(40.0 / 0.2) / p, rel=2e-3)


def test_the_end_state_text_is_never_at_rest_when_the_table_moves():
    at_rest, text = rest_report(0.1374, -0.2624, -0.0002, 0.5, 0.25)
    assert not at_rest and "NOT at rest" in text and "v = -0.262 m/s" in text and "velocity" in text
    at_rest, text = rest_report(0.26, 0.0, 0.0, 0.5, 0.25)
    assert not at_rest and "beyond the stroke" in text
    at_rest, text = rest_report(0.2497, 4.9e-6, -1.2e-4, 0.5, 0.25)
    assert at_rest and text.startswith("table at rest after 0.5 s (x = 0.2497 m, v = 4.9e-06 m/s")
    assert f"|v| <= {REST_VELOCITY:g} m/s" in text


# ---------------------------------------------------------------------------
# The property: any state the emulated table can reach comes to rest within the limits
# ---------------------------------------------------------------------------

#: Emulated tables: the default, one delayed and perturbed with noisy sensors, one with tight limits.
VARIANTS = {
    "default": {},
    "delayed, perturbed, noisy": {"emulator.delay": 0.012, "emulator.gain_error": 0.05,
                                  "emulator.denominator_errors": [0.05, -0.05, 0.03, -0.02],
                                  "emulator.noise_rms": 0.02},
    "tight limits": {"limits.stroke": 0.05, "limits.velocity": 0.3, "limits.acceleration": 10.0,
                     "limits.ramp_down": 0.6},
}


@pytest.fixture(scope="module")
def tables():
    from rtdsst.config import load_config, replace_in
    from rtdsst.loop.build import build_emulator_block

    out = {}
    for name, changes in VARIANTS.items():
        config = load_config()
        for key, value in changes.items():
            config = replace_in(config, key, value)
        out[name] = (config, build_emulator_block(config))
    return out


SEGMENT = st.tuples(st.sampled_from(["sine", "push", "noise", "hold"]),
                    st.floats(-3.0, 3.0),  # log10 of the amplitude [m/s^2]: 1e-3 to 1e3
                    st.floats(0.1, 10.0),  # frequency [Hz]
                    st.floats(0.02, 1.2))  # duration [s]


def _history(segments, seed):
    rng = np.random.default_rng(seed)
    parts = []
    for kind, log_amplitude, frequency, duration in segments:
        n = max(1, int(duration / DT))
        amplitude = math.copysign(10.0 ** abs(log_amplitude), log_amplitude)
        t = np.arange(n) * DT
        parts.append({"sine": amplitude * np.sin(2 * np.pi * frequency * t + rng.uniform(0, 2 * np.pi)),
                      "push": np.full(n, amplitude),
                      "noise": amplitude * rng.standard_normal(n),
                      "hold": np.zeros(n)}[kind])
    return np.concatenate(parts)


def drive_and_ramp(config, block, history, ramp_down=None, stop_after=None):
    """Drive ``block`` with ``history`` (until a fault, as the emulator), ramp it down in closed loop.

    Returns (guard, plan, platen trace [x, v, a_true, a_measured] over the whole run, end row,
    the ramp commands the governor changed, by kind).
    """
    from rtdsst.safety.guard import TableGuard
    from rtdsst.safety.kinematics import table_governor

    block.reset()
    governor, plant = table_governor(block)
    table = block.table.table
    guard = TableGuard.for_table(config, DT, governor=governor, model=table.model, delay=table.delay)
    row = np.zeros(ROW.size)
    trace = []
    k = 0
    try:
        for k, u in enumerate(history):
            block.step(k, float(u), row, k)
            trace.append((row[ROW.x_table], row[ROW.v_table], plant.true_acceleration, row[0]))
            guard.check(k, float(u), plant.applied_command, row.tolist())
    except Fault:  # the force interlock (or a limit with on_limit = "abort"): the emulator ramps from here
        pass
    plan = guard.plan_ramp(config.limits.ramp_down if ramp_down is None else ramp_down)
    limited_before = dict(guard.limited)
    for j in range(len(plan) if stop_after is None else stop_after):
        u = plan.command(j, guard.commanded[1])
        block.step(k + 1 + j, u, row, k + 1 + j)
        trace.append((row[ROW.x_table], row[ROW.v_table], plant.true_acceleration, row[0]))
        guard.follow(u, plant.applied_command, row)
    changed = {kind: n - limited_before[kind] for kind, n in guard.limited.items() if n > limited_before[kind]}
    return guard, plan, np.array(trace), row.tolist(), changed


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(variant=st.sampled_from(sorted(VARIANTS)), segments=st.lists(SEGMENT, min_size=1, max_size=4),
       seed=st.integers(0, 2**16), final=st.none() | st.tuples(st.sampled_from([-1, 1]), st.floats(0.002, 0.8)))
# a state on the governor's braking boundary: a stop that eased its braking there had three commands raised
@example(variant="default", segments=[("sine", 0.0, 7.25, 0.234375), ("noise", 0.0, 1.0, 0.25)], seed=2537,
         final=(-1, 0.26953125))
def test_from_any_state_the_table_can_reach_the_ramp_brings_it_to_rest_within_its_limits(tables, variant, segments,
                                                                                          seed, final):
    config, block = tables[variant]
    lim = config.limits
    if final is not None:  # end pressed against a limit: the stroke, the velocity, or braking toward the stroke
        segments = segments + [("push", math.copysign(3.0, final[0]), 1.0, final[1])]
    guard, plan, trace, end, changed = drive_and_ramp(config, block, _history(segments, seed))
    assert plan.within_limits, plan.reason
    # the stop keeps the governor's braking reach at every sample, so the governor changes at most one ramp
    # command, at the stroke: on its braking boundary the stop's last, partial sample travels up to A dt^2 / 8
    # beyond the reach, and the governor brakes that sample harder (inside its margin of A dt^2 / 2)
    assert set(changed) <= {"stroke"} and sum(changed.values()) <= 1, changed
    x, v, a = trace[:, 0], trace[:, 1], trace[:, 2]
    # the platen never left the table's limits, before or during the ramp
    assert np.max(np.abs(x)) <= lim.stroke and np.max(np.abs(v)) <= lim.velocity
    assert np.max(np.abs(a)) <= lim.acceleration
    # the commanded motion is at rest (held by an exact 0), and the platen too (measured), within the stated tolerance
    assert abs(guard.commanded[1]) < 1e-9 and guard.commanded[2] == 0.0
    assert plan.command(len(plan), guard.commanded[1]) == 0.0
    tol = guard.tolerance
    assert abs(v[-1]) <= tol.velocity and abs(trace[-1, 3]) <= tol.acceleration
    at_rest, text = guard.rest_report(end, plan.duration)
    assert at_rest, text
    assert f"x = {end[guard_index('x_table')]:.4g} m" in text and f"v = {end[guard_index('v_table')]:.3g} m/s" in text


def guard_index(name):
    from rtdsst.bridge import wire

    return wire.MEASUREMENT.field_names.index(name)


def test_a_ramp_cut_short_is_reported_as_not_at_rest(tables):
    config, block = tables["default"]
    n = 1500
    history = 30.0 * np.sin(2 * np.pi * 0.7 * np.arange(n) * DT)  # moving fast at the end
    guard, plan, trace, end, _ = drive_and_ramp(config, block, history, stop_after=20)
    at_rest, text = guard.rest_report(end, 20 * DT)
    assert not at_rest and "NOT at rest" in text
    assert f"v = {end[guard_index('v_table')]:.3g} m/s" in text


def test_the_audit_case_a_slow_sine_into_the_stroke_comes_to_rest(tables):
    """0.2 Hz sine of 1.5 m/s^2 (0.95 m of travel) driven as is: the stroke stops it; the ramp from there."""
    config, block = tables["default"]
    history = 1.5 * np.sin(2 * np.pi * 0.2 * np.arange(4000) * DT)
    guard, plan, trace, end, _ = drive_and_ramp(config, block, history)
    assert guard.counts()["limited_stroke"] > 0  # it was pressed against the stroke
    at_rest, text = guard.rest_report(end, plan.duration)
    assert plan.within_limits and at_rest, (plan.reason, text)
    assert np.max(np.abs(trace[:, 0])) <= config.limits.stroke
