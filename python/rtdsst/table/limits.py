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

The governor itself is C++ (:class:`rtdsst._soil_kernel.CommandGovernor`): it runs
in every sample of the compensator (the command limiter) and of the emulator, where
a Python version cost several microseconds per call on a cold cache. Its arithmetic
is the Python original's, in the same order (tests/test_command_governor.py keeps
that original as the oracle and compares bit for bit).

A command the governor changed is counted under one kind (:data:`LIMIT_KINDS`) by
:func:`limit_kind`, the one rule every process that governs a command uses (the
compensator's command limiter, the emulator's and the link's table guard), so the
counts ``limited_<kind>`` mean the same everywhere and add up to ``limited``.
"""

from __future__ import annotations

import math

from rtdsst._soil_kernel import CommandGovernor

__all__ = ["CHANGE_TOLERANCE", "LIMIT_KINDS", "CommandGovernor", "limit_kind"]

#: The limits a changed command can have met, in the order the governor applies them.
LIMIT_KINDS = ("invalid", "acceleration", "velocity", "stroke")
#: Relative change of a command below which it was not changed (rounding of a command at its limit).
CHANGE_TOLERANCE = 1.0e-9


def limit_kind(command: float, applied: float, velocity: float, dt: float, velocity_limit: float,
               acceleration_limit: float) -> str | None:
    """The kind of limit (:data:`LIMIT_KINDS`) that changed ``command`` into ``applied``; None if unchanged.

    The first limit the command breaks, in the governor's order: ``invalid`` (not
    finite), ``acceleration`` (beyond ``acceleration_limit``), ``velocity`` (it would take
    the commanded ``velocity`` before the sample beyond ``velocity_limit``), else
    ``stroke`` (the governor braked before the stroke end). Scalar arithmetic only: it
    runs in every sample.

    Parameters
    ----------
    command, applied : float
        The command the governor received and the one it applied [m/s^2].
    velocity : float
        Commanded velocity before the sample [m/s].
    dt : float
        Sample time [s].
    velocity_limit, acceleration_limit : float
        The governor's limits [m/s], [m/s^2].

    Returns
    -------
    str or None
        One of :data:`LIMIT_KINDS`, or None when ``applied`` equals ``command``.
    """
    if abs(applied - command) <= CHANGE_TOLERANCE * abs(command):  # nan: changed
        return None
    if not math.isfinite(command):
        return "invalid"
    if abs(command) > acceleration_limit:
        return "acceleration"
    # the governor's own bounds, in its arithmetic: (+-V - v) / dt
    if command > (velocity_limit - velocity) / dt or command < (-velocity_limit - velocity) / dt:
        return "velocity"
    return "stroke"
