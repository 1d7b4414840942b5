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
"""

from __future__ import annotations

from rtdsst._soil_kernel import CommandGovernor

__all__ = ["CommandGovernor"]
