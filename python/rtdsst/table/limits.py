"""Keep a table inside its stroke, velocity and acceleration limits, whatever it is commanded.

The command is an acceleration held over each sample. Its double integral (the *commanded*
velocity and displacement) is a discrete double integrator; the table's true motion is
G applied to those commanded kinematics (G maps acceleration to acceleration, so the same
impulse response g maps commanded velocity to true velocity and commanded displacement to
true displacement, from rest). Hence sup|true| <= ||g||_1 sup|commanded| for each of the
three quantities, and keeping the commanded kinematics inside limit / ||g||_1 keeps the
true platen inside the limits. The governor does that by clipping each command to the
range that leaves the commanded state able to brake (at the acceleration limit) before the
stroke end and under the velocity limit.
"""

from __future__ import annotations

import math

from rtdsst.errors import ModelError


class CommandGovernor:
    """Clip acceleration commands so the commanded motion stays viable.

    Parameters
    ----------
    stroke, velocity, acceleration
        Limits on the commanded |displacement| [m], |velocity| [m/s], |acceleration| [m/s^2]
        (already divided by the table's ||g||_1 by the caller).
    dt
        Sample time [s].

    Notes
    -----
    Counters (``n_limited`` and the per-reason ones) count the samples whose command was
    changed. A non-finite command is replaced by 0 and counted in ``n_invalid``.
    """

    def __init__(self, stroke: float, velocity: float, acceleration: float, dt: float) -> None:
        for name, value in (("stroke", stroke), ("velocity", velocity), ("acceleration", acceleration), ("dt", dt)):
            if not (math.isfinite(value) and value > 0.0):
                raise ModelError(f"table limits: {name} must be a positive number, got {value!r}")
        self.dt = float(dt)
        self.acceleration = float(acceleration)
        self.velocity = float(velocity)
        # the position may overshoot a sample's end points by at most a dt^2 / 2 inside it
        self.stroke = max(float(stroke) - 0.5 * acceleration * dt * dt, 0.5 * float(stroke))
        self.reset()

    def reset(self) -> None:
        self.displacement_command = 0.0
        self.velocity_command = 0.0
        self.n_limited = 0
        self.n_limited_acceleration = 0
        self.n_limited_velocity = 0
        self.n_limited_stroke = 0
        self.n_invalid = 0
        self.last_limited = False

    def _braking_bound(self, d: float, v: float) -> float:
        """Largest u with which the state can still stop before +stroke (braking at -A)."""
        a, dt = self.acceleration, self.dt
        c0 = d + 0.5 * v * dt - self.stroke
        if c0 > 0.0:
            return -a
        w_max = a * (-0.5 * dt + math.sqrt(0.25 * dt * dt - 2.0 * c0 / a))
        return (w_max - v) / dt

    def step(self, command: float) -> float:
        """Return the limited command and advance the commanded kinematics."""
        if not math.isfinite(command):
            command = 0.0
            self.n_invalid += 1
        d, v, dt, a = self.displacement_command, self.velocity_command, self.dt, self.acceleration
        hi_v = (self.velocity - v) / dt
        lo_v = (-self.velocity - v) / dt
        hi_s = self._braking_bound(d, v)
        lo_s = -self._braking_bound(-d, -v)
        u = command
        limited_a = limited_v = limited_s = False
        if u > a:
            u, limited_a = a, True
        elif u < -a:
            u, limited_a = -a, True
        if u > hi_v:
            u, limited_v = hi_v, True
        elif u < lo_v:
            u, limited_v = lo_v, True
        if u > hi_s:
            u, limited_s = hi_s, True
        elif u < lo_s:
            u, limited_s = lo_s, True
        # braking may ask for more than A after a violent command history: A wins
        u = min(max(u, -a), a)
        self.velocity_command = v + u * dt
        self.displacement_command = d + v * dt + 0.5 * u * dt * dt
        self.last_limited = limited_a or limited_v or limited_s
        if self.last_limited:
            self.n_limited += 1
            self.n_limited_acceleration += limited_a
            self.n_limited_velocity += limited_v
            self.n_limited_stroke += limited_s
        return u
