"""The C++ command governor: bit for bit the Python original, and the limits it promises."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rtdsst.errors import ModelError
from rtdsst.table.limits import CommandGovernor


class PythonGovernor:
    """The governor as first written in Python (rtdsst 0.x), kept as the oracle of the C++ port."""

    def __init__(self, stroke, velocity, acceleration, dt):
        self.dt, self.acceleration, self.velocity = float(dt), float(acceleration), float(velocity)
        self.stroke = max(float(stroke) - 0.5 * acceleration * dt * dt, 0.5 * float(stroke))
        self.displacement_command = self.velocity_command = 0.0
        self.n_limited = self.n_limited_acceleration = self.n_limited_velocity = self.n_limited_stroke = 0
        self.n_invalid = 0
        self.last_limited = False

    def _braking_bound(self, d, v):
        a, dt = self.acceleration, self.dt
        c0 = d + 0.5 * v * dt - self.stroke
        if c0 > 0.0:
            return -a
        w_max = a * (-0.5 * dt + math.sqrt(0.25 * dt * dt - 2.0 * c0 / a))
        return (w_max - v) / dt

    def step(self, command):
        if not math.isfinite(command):
            command = 0.0
            self.n_invalid += 1
        d, v, dt, a = self.displacement_command, self.velocity_command, self.dt, self.acceleration
        hi_v, lo_v = (self.velocity - v) / dt, (-self.velocity - v) / dt
        hi_s, lo_s = self._braking_bound(d, v), -self._braking_bound(-d, -v)
        u = command
        la = lv = ls = False
        if u > a:
            u, la = a, True
        elif u < -a:
            u, la = -a, True
        if u > hi_v:
            u, lv = hi_v, True
        elif u < lo_v:
            u, lv = lo_v, True
        if u > hi_s:
            u, ls = hi_s, True
        elif u < lo_s:
            u, ls = lo_s, True
        u = min(max(u, -a), a)
        self.velocity_command = v + u * dt
        self.displacement_command = d + v * dt + 0.5 * u * dt * dt
        self.last_limited = la or lv or ls
        if self.last_limited:
            self.n_limited += 1
            self.n_limited_acceleration += la
            self.n_limited_velocity += lv
            self.n_limited_stroke += ls
        return u


def _violent_commands(rng, n=6000):
    """Random drive of every size, long pushes against each stroke end, and non-finite values."""
    parts = [rng.normal(0.0, 2.0, n), np.full(400, 80.0), rng.normal(0.0, 40.0, n), np.full(400, -80.0),
             [math.nan, math.inf, -math.inf], rng.uniform(-200.0, 200.0, n)]
    return np.concatenate(parts)


@pytest.mark.parametrize("limits", [(0.2, 0.5, 10.0, 1 / 2000), (0.05, 0.2, 30.0, 1 / 4096), (1.0, 2.0, 5.0, 1 / 500)])
def test_the_cpp_governor_is_the_python_original_bit_for_bit(limits):
    cpp, python = CommandGovernor(*limits), PythonGovernor(*limits)
    assert cpp.stroke == python.stroke
    for u in _violent_commands(np.random.default_rng(7)):
        assert cpp.step(float(u)) == python.step(float(u))
        assert (cpp.displacement_command, cpp.velocity_command, cpp.last_limited) == \
            (python.displacement_command, python.velocity_command, python.last_limited)
    for name in ("n_limited", "n_limited_acceleration", "n_limited_velocity", "n_limited_stroke", "n_invalid"):
        assert getattr(cpp, name) == getattr(python, name), name
    assert cpp.n_limited > 1000 and cpp.n_limited_stroke > 0 and cpp.n_invalid == 3


def test_the_commanded_motion_stays_within_the_limits_and_small_commands_pass_unchanged():
    stroke, velocity, acceleration, dt = 0.2, 0.5, 10.0, 1 / 2000
    g = CommandGovernor(stroke, velocity, acceleration, dt)
    for u in _violent_commands(np.random.default_rng(8)):
        out = g.step(float(u))
        assert abs(out) <= acceleration and abs(g.velocity_command) <= velocity + 1e-12
        assert abs(g.displacement_command) <= stroke
    g.reset()
    assert (g.displacement_command, g.velocity_command, g.n_limited, g.n_invalid) == (0.0, 0.0, 0, 0)
    small = 0.5 * np.sin(np.linspace(0.0, 20.0, 2000))  # 0.5 m/s^2 for 1 s: far from every limit
    assert [g.step(float(u)) for u in small] == small.tolist() and g.n_limited == 0


@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan, math.inf])
def test_a_limit_that_is_not_a_positive_number_is_a_model_error(bad):
    with pytest.raises(ModelError, match="table limits: velocity must be a positive number"):
        CommandGovernor(0.2, bad, 10.0, 0.001)
    with pytest.raises(ModelError, match="table limits: dt must be a positive number"):
        CommandGovernor(0.2, 0.5, 10.0, bad)
