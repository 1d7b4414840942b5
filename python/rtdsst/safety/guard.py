"""The table guard: per-sample checks of what drives the table and how it responds.

It is the last line of defence of the process that drives the table (the emulator,
or a node that drives a lab's table through its controller) and sees only what such
a process sees: each sample's command, the command its governor applied, and the
measured row (the run's measurement layout, :func:`rtdsst.bridge.wire.measurement_layout`).

Per sample (:meth:`TableGuard.check`):

* the commanded state (x, v, a) is advanced with the applied command (the state a
  ramp-down starts from);
* the measured row is checked for divergence (non-finite, beyond
  ``safety.max_acceleration`` / ``safety.max_displacement``): a DIVERGENCE fault;
* a command the governor changed is counted by the limit it met
  (:func:`rtdsst.table.limits.limit_kind`: invalid, acceleration, velocity, stroke)
  and, with ``limits.on_limit = "abort"``, is a LIMIT fault;
* the payload force (base shear) beyond ``limits.force`` is a LIMIT fault whatever
  ``on_limit`` says: a force cannot be saturated by clipping the command (it is the
  specimen's response, which lags it), so a lab's controller trips a force interlock
  and so does this guard.

During the ramp-down (:meth:`TableGuard.follow`) the same is counted, never raised.
"""

from __future__ import annotations

import math

from rtdsst.bridge import wire
from rtdsst.bridge.wire import AbortCause
from rtdsst.safety.divergence import check_values, row_bounds
from rtdsst.safety.faults import Fault
from rtdsst.safety.kinematics import CommandedState
from rtdsst.safety.ramp import MotionLimits, RampDown, RestTolerance, plan_ramp, rest_report, settle_time
from rtdsst.table.limits import LIMIT_KINDS, limit_kind


class TableGuard:
    """Per-sample checks of the table's command and response, with counts by kind.

    Parameters
    ----------
    limits : LimitsSpec
        ``force`` [N] and ``on_limit`` (and the kinematic limits when
        ``command_limits`` is not given).
    safety : SafetySpec
        Divergence bounds of the measured row.
    dt : float
        Sample time [s].
    command_limits : MotionLimits, optional
        The limits the governor keeps the commanded motion in
        (:meth:`MotionLimits.of_governor`); default the kinematic ``limits``.
    who : str
        The process, for the fault messages (``"emulator"``).
    settle : float, optional
        Time the platen needs to settle once the command is at rest [s]
        (:func:`rtdsst.safety.ramp.settle_time`; :meth:`for_table` computes it); None:
        not known (:func:`rtdsst.safety.ramp.plan_ramp` keeps a share of the ramp for it).
    tolerance : RestTolerance
        What "at rest" means at the end of a ramp-down.
    n_dofs : int
        The specimen's DOFs: the measured row's layout (:func:`rtdsst.bridge.wire.measurement_row`).

    Attributes
    ----------
    limited : dict
        Commands the governor changed, by kind (:data:`rtdsst.table.limits.LIMIT_KINDS`); they add up to
        ``n_limited``.
    force_exceeded : int
        Samples whose base shear was beyond ``limits.force``.
    """

    def __init__(self, limits, safety, dt: float, command_limits: MotionLimits | None = None, who: str = "emulator",
                 settle: float | None = None, tolerance: RestTolerance = RestTolerance(),
                 n_dofs: int = wire.PAPER_DOFS):
        self.limits = limits
        self.command_limits = command_limits or MotionLimits(limits.stroke, limits.velocity, limits.acceleration)
        self.dt = float(dt)
        self.who = who
        self.state = CommandedState(dt)
        layout = wire.measurement_layout(n_dofs)
        self.row = wire.measurement_row(n_dofs)
        self.bounds = row_bounds(layout, safety)
        self.names = layout.field_names
        self.limited = dict.fromkeys(LIMIT_KINDS, 0)
        self.force_exceeded = 0
        self.settle = None if settle is None else float(settle)
        self.tolerance = tolerance

    @classmethod
    def for_table(cls, config, dt: float, governor=None, model=None, delay: float = 0.0,
                  who: str = "emulator") -> TableGuard:
        """The guard of a table driven through ``governor``, whose dynamics are ``model`` (+ ``delay`` [s]).

        Parameters
        ----------
        config : TestConfig
            ``limits``, ``safety`` and the sensor's noise (``emulator.noise_rms``,
            ``emulator.quantization``) for the rest tolerance.
        dt : float
            Sample time [s].
        governor : CommandGovernor, optional
            The table's command governor (its limits are the commanded motion's).
        model : rtdsst.table.TableModel, optional
            The table's G (the emulator's true one; for a lab's table the identified one),
            for the settle time; None: not known.
        delay : float
            Pure delay of the table on top of G [s].
        who : str
            The process, for the messages.
        """
        limits = config.limits
        command_limits = MotionLimits.of_governor(governor) if governor is not None else \
            MotionLimits(limits.stroke, limits.velocity, limits.acceleration)
        tolerance = RestTolerance.for_sensor(config.emulator.noise_rms, config.emulator.quantization)
        settle = settle_time(model, command_limits, delay, tolerance) if model is not None else None
        return cls(limits, config.safety, dt, command_limits, who, settle, tolerance, config.structure.n_dofs)

    @classmethod
    def for_lab_table(cls, config, dt: float, governor) -> TableGuard:
        """The guard of a lab's table driven through ``governor`` (the link's command shaper's).

        The settle time comes from the G of ``[table]``, the lab's identified one (the
        compensator's model, docs/lab.md); None when it is not a valid model. The lab's
        own delay is not known here (0).
        """
        from rtdsst.errors import ModelError
        from rtdsst.table.model import TableModel

        try:
            model = TableModel.from_spec(config.table)
        except ModelError:
            model = None
        return cls.for_table(config, dt, governor=governor, model=model, who="link")

    @property
    def commanded(self) -> tuple[float, float, float]:
        """Commanded (x [m], v [m/s], a [m/s^2]) after the last sample: where a ramp-down starts."""
        return self.state.state()

    @property
    def n_limited(self) -> int:
        return sum(self.limited.values())

    def check(self, k: int, command: float, applied: float, row) -> None:
        """Check sample ``k``: ``command`` received, ``applied`` by the governor [m/s^2], the measured ``row``.

        Raises
        ------
        Fault
            DIVERGENCE for a diverged row; LIMIT for the force interlock, or for a changed
            command with ``limits.on_limit = "abort"``.
        """
        kind = self._advance(command, applied)
        check_values(row, self.names, self.bounds, f"{self.who} measurement", k)
        if kind is not None and self.limits.on_limit == "abort":
            lim = self.command_limits
            raise Fault(AbortCause.LIMIT, f"{self.who}: command {command:.4g} m/s^2 at step {k} saturated at the "
                        f"table's {kind} limit (stroke {lim.stroke:.4g} m, velocity {lim.velocity:.4g} m/s, "
                        f"acceleration {lim.acceleration:.4g} m/s^2 for the commanded motion)", k)
        force = row[self.row.base_shear]
        if abs(force) > self.limits.force:
            self.force_exceeded += 1
            raise Fault(AbortCause.LIMIT, f"{self.who}: force interlock: payload force {force:.4g} N at step {k} "
                        f"beyond the table's force limit {self.limits.force:g} N (a force cannot be saturated: "
                        "the test stops whatever limits.on_limit says)", k)

    def follow(self, command: float, applied: float, row) -> None:
        """Count a ramp-down sample like :meth:`check` and advance the state; never raises."""
        self._advance(command, applied)
        force = row[self.row.base_shear]
        if abs(force) > self.limits.force:
            self.force_exceeded += 1

    def _advance(self, command: float, applied: float) -> str | None:
        """Advance the commanded state; the kind of limit met if the governor changed the command."""
        lim = self.command_limits
        kind = limit_kind(command, applied, self.state.v, self.dt, lim.velocity, lim.acceleration)
        if kind is not None:
            self.limited[kind] += 1
        self.state.advance(applied if math.isfinite(applied) else 0.0)
        return kind

    def sync(self, governor, applied: float) -> None:
        """Take the commanded state from the table's ``governor`` and the last ``applied`` command [m/s^2].

        A fault raised inside a sample (after the governor stepped, before :meth:`check`)
        leaves the guard one sample behind the table; a ramp-down starts where the table is.
        """
        self.state.x, self.state.v = governor.displacement_command, governor.velocity_command
        self.state.a = applied

    def plan_ramp(self, ramp_down: float) -> RampDown:
        """The ramp-down from the commanded state, within the commanded motion's limits and ``ramp_down`` [s].

        Run it in closed loop: ``u = plan.command(j, guard.commanded[1])`` for each
        ramp sample j, then :meth:`follow` with the command applied.
        """
        lim = self.command_limits
        return plan_ramp(*self.commanded, self.dt, ramp_down, lim.stroke, lim.velocity, lim.acceleration,
                         settle=self.settle)

    def rest_report(self, row, elapsed: float) -> tuple[bool, str]:
        """(at rest, event text) of the measured end ``row`` of a ramp-down lasting ``elapsed`` [s]."""
        return rest_report(row[self.row.x_table], row[self.row.v_table], row[0], elapsed, self.limits.stroke,
                           self.tolerance, who=f"{self.who}: table")

    def counts(self) -> dict:
        """``limited`` (total), ``limited_<kind>`` per kind (they add up), ``force_exceeded``."""
        out = {"limited": self.n_limited}
        out.update({f"limited_{kind}": n for kind, n in self.limited.items()})
        out["force_exceeded"] = self.force_exceeded
        return out
