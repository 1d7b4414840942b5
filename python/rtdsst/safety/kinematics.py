"""The commanded table state and the limiter on the command path (compensator output).

The drive is an acceleration held over each sample; its double integral is the
*commanded* velocity and displacement, the state a ramp-down starts from.
"""

from __future__ import annotations

from rtdsst.bridge.wire import AbortCause
from rtdsst.safety.faults import Fault
from rtdsst.table.limits import LIMIT_KINDS, limit_kind


class CommandedState:
    """(x [m], v [m/s], a [m/s^2]) of the commanded motion, integrated as the table governor does.

    Parameters
    ----------
    dt : float
        Sample time [s] over which each command is held.
    """

    def __init__(self, dt: float):
        self.dt = float(dt)
        self.reset()

    def reset(self) -> None:
        self.x = self.v = self.a = 0.0

    def advance(self, u: float) -> None:
        """Apply the held acceleration ``u`` over one sample."""
        dt = self.dt
        self.x += self.v * dt + 0.5 * u * dt * dt
        self.v += u * dt
        self.a = u

    def state(self) -> tuple[float, float, float]:
        return self.x, self.v, self.a


def table_governor(block):
    """(governor, table) of an emulator block: its :class:`rtdsst.table.limits.CommandGovernor`
    (or None) and the object whose ``applied_command`` is the governed command."""
    plant = getattr(block, "plant", None)
    if plant is not None:
        return plant.governor, plant
    table = getattr(getattr(block, "table", None), "table", None)
    return getattr(table, "governor", None), table


class CommandLimiter:
    """Stroke, velocity and acceleration limits on the drive (the compensator's output).

    Parameters
    ----------
    limits : LimitsSpec
        ``stroke`` [m], ``velocity`` [m/s], ``acceleration`` [m/s^2], ``on_limit``.
    dt : float
        Sample time [s].

    Notes
    -----
    Uses the table's own viability governor (:class:`rtdsst.table.limits.CommandGovernor`):
    a drive that would take the commanded motion beyond the stroke or the velocity
    limit (or that cannot brake in time) is saturated. Every changed sample is counted
    once in ``n_limited`` and once under one kind by the rule the table's guard uses
    (:func:`rtdsst.table.limits.limit_kind`), so the kinds add up to the total. A drive
    the compensator block already clipped (the row's ``limited`` flag) counts as
    ``acceleration`` (the block clips at ``limits.acceleration``), or ``invalid`` when
    the block replaced a non-finite drive by 0.

    With ``on_limit = "abort"`` the first one raises a LIMIT fault (after saturating,
    so the value sent is inside the limits).
    """

    def __init__(self, limits, dt: float):
        from rtdsst.table.limits import CommandGovernor

        self.limits = limits
        self.dt = float(dt)
        self.governor = CommandGovernor(limits.stroke, limits.velocity, limits.acceleration, dt)
        self.state = CommandedState(dt)
        self.n_limited = 0
        self.by_kind = dict.fromkeys(LIMIT_KINDS, 0)

    def reset(self) -> None:
        """At rest, counters cleared."""
        self.governor.reset()
        self.state.reset()
        self.n_limited = 0
        self.by_kind = dict.fromkeys(LIMIT_KINDS, 0)

    def apply(self, k: int, row) -> None:
        """Limit the command row (drive, reference, measured, limited) of step ``k`` in place."""
        drive = row.item(0)  # Python floats: the governor's scalar math is ~2x slower on numpy scalars
        g = self.governor
        v = g.velocity_command  # before the step: the state the kind is judged from
        u = g.step(drive)
        if row.item(3) != 0.0:  # the block clipped it at the acceleration limit, or replaced a NaN by 0
            kind = "invalid" if drive == 0.0 else "acceleration"
        else:
            kind = limit_kind(drive, u, v, self.dt, g.velocity, g.acceleration)
        row[0] = u  # what leaves is the governed command (equal to the drive when unchanged, or off by rounding)
        if kind is not None:
            row[3] = 1.0
            self.n_limited += 1
            self.by_kind[kind] += 1
        self.state.advance(u)
        if kind is not None and self.limits.on_limit == "abort":
            lim = self.limits
            raise Fault(AbortCause.LIMIT, f"compensator: drive {drive:.4g} m/s^2 at step {k} beyond the table's "
                        f"limits ({kind} limit met; stroke {lim.stroke:g} m, velocity {lim.velocity:g} m/s, "
                        f"acceleration {lim.acceleration:g} m/s^2)", k)

    def counts(self) -> dict:
        """``limited`` (samples changed) = the sum of ``limited_<kind>`` (:data:`rtdsst.table.limits.LIMIT_KINDS`)."""
        out = {"limited": self.n_limited}
        out.update({f"limited_{kind}": n for kind, n in self.by_kind.items()})
        return out
