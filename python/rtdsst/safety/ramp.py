"""Ramp-down: bring the table from whatever state it is in to rest, within its limits.

Two states matter. The *commanded* state (x, v, a) is the double integral of the
held acceleration commands, kept inside the governor's limits by the table's command
governor (:class:`rtdsst.table.limits.CommandGovernor`). The *platen* follows it through
the table's dynamics G (and any pure delay): its motion is g * (commanded motion), so
it lags, and it keeps moving for a while after the command has stopped.

The ramp therefore has two parts within ``ramp_down``:

1. a *stop* of the commanded motion, (x0, v0, a0) -> (v = 0, a = 0), that keeps the
   governor's stroke, velocity and acceleration limits (so the governor does not change
   it, but for the last braking sample from the governor's own braking boundary: see
   :func:`_excess`; and the platen stays inside the table's limits: sup|platen| <=
   ||g||_1 sup|commanded|, see :mod:`rtdsst.table.limits`);
2. a *settle* of :func:`settle_time`: the commanded state is at rest, the platen
   catches up. Once the command has stopped, |v_platen| <= V tail(s) and |a_platen| <= A
   tail(s), with tail(s) the integral of |g| beyond the time s since the stop and V, A
   the largest commanded velocity and acceleration; the settle time is the s at which
   those bounds fall below the rest tolerance (:data:`REST_VELOCITY`,
   :data:`REST_ACCELERATION`), whatever the table did before.

The stop is the smoothest one that fits, tried in order:

* the minimum-jerk quartic x(t) = x0 + v0 t + a0 t^2 / 2 + c3 t^3 + c4 t^4 with
  v(T) = a(T) = 0 (Euler-Lagrange of the integral of jerk^2 gives a quintic; a free end
  position x(T) adds x'''''(T) = 0, so a quartic), over the longest T that keeps the
  limits, from the whole stop window down;
* the jerk-limited stop: the acceleration moves from a0 to a braking peak at a constant
  jerk J, holds and returns to 0 as v reaches 0, with the lowest peak (the least force
  on the specimen) and then the lowest J that keep the limits and fit the window; at the
  acceleration limit and an infinite jerk it is the governor's own braking, which it
  keeps viable from any state it lets the table reach.

Sample j commands the mean acceleration of the stop over [j dt, (j+1) dt], so the
commanded velocity is exactly the stop's at the sample instants. Executed in closed loop
(:meth:`RampDown.command`), each command aims the commanded velocity at the plan's next
sample from the velocity actually reached: a command that the governor did change is
made up at the next sample, and after the stop the command holds v at 0 (an open-loop
plan would leave the table moving if one command was ever changed).

:func:`rest_report` says, from the measured end state, whether the table is at rest
within the limits; never "at rest" when it is not.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: Largest |velocity| of a table "at rest" [m/s].
REST_VELOCITY = 1.0e-3
#: Largest |acceleration| of a table "at rest" [m/s^2] (5 milli-g: above a good accelerometer's noise).
REST_ACCELERATION = 0.05
#: Commanded |velocity| [m/s] below which the stop is over (the rounding of its last command).
REST_ROUNDING = 1.0e-9
#: Share of ``ramp_down`` kept for the platen to settle when its settle time is not known.
SETTLE_SHARE = 0.4
#: Shortening factor between the quartic stops tried.
SHORTEN = 0.8
#: Ratio between the jerks of the jerk-limited stops tried.
JERK_STEP = 1.5
#: Ratio between the braking peaks of the jerk-limited stops tried.
PEAK_STEP = 1.5
#: Relative slack allowed on a limit in the plan's check (rounding of the sampled profile).
LIMIT_SLACK = 1.0e-9


@dataclass(frozen=True)
class MotionLimits:
    """Limits of the commanded motion (inf: no limit).

    Parameters
    ----------
    stroke : float
        Largest |displacement| [m].
    velocity : float
        Largest |velocity| [m/s].
    acceleration : float
        Largest |acceleration| [m/s^2].
    """

    stroke: float = math.inf
    velocity: float = math.inf
    acceleration: float = math.inf

    @classmethod
    def of_governor(cls, governor) -> MotionLimits:
        """The limits a :class:`rtdsst.table.limits.CommandGovernor` keeps (its stroke net of its margin)."""
        return cls(float(governor.stroke), float(governor.velocity), float(governor.acceleration))


@dataclass(frozen=True)
class RestTolerance:
    """What "at rest" means.

    Parameters
    ----------
    velocity : float
        Largest |velocity| at rest [m/s].
    acceleration : float
        Largest |acceleration| at rest [m/s^2].
    """

    velocity: float = REST_VELOCITY
    acceleration: float = REST_ACCELERATION

    @classmethod
    def for_sensor(cls, noise_rms: float = 0.0, quantization: float = 0.0) -> RestTolerance:
        """The tolerance with the acceleration raised above a sensor's noise (4 sigma) and LSB."""
        return cls(REST_VELOCITY, max(REST_ACCELERATION, 4.0 * noise_rms + quantization))


# ---------------------------------------------------------------------------
# The settle time of a table
# ---------------------------------------------------------------------------


def impulse_tail(model, delay: float = 0.0, n: int = 4096):
    """(s, tail(s)): the integral of |g| beyond each time s [s] for the table G (plus a pure ``delay`` [s]).

    ``g`` is sampled exactly (ZOH-free: e^{A t} b, by repeated squaring) on n points up to
    the time where the slowest pole has decayed by e^-25, finer than its fastest pole.
    """
    import scipy.linalg

    a, b, c, d = model.state_space()
    poles = np.roots(model.denominator)
    slowest, fastest = float(np.min(np.abs(poles.real))), float(np.max(np.abs(poles)))
    horizon = 25.0 / slowest
    n = max(int(n), int(math.ceil(horizon * fastest / 0.2)))
    h = horizon / n
    step = scipy.linalg.expm(a * h)
    states = b.astype(float).copy()
    power = step
    # [b, e^{Ah} b, e^{2Ah} b, ...] by doubling; einsum, not BLAS: OpenBLAS's threads spin for
    # seconds on the one core a pinned real-time process may use
    while states.shape[1] < n + 1:
        states = np.hstack([states, np.einsum("ij,jk->ik", power, states)])
        power = np.einsum("ij,jk->ik", power, power)
    g = np.abs(np.einsum("j,jk->k", c[0], states[:, : n + 1]))
    pieces = 0.5 * (g[1:] + g[:-1]) * h  # trapezoid
    tail = np.concatenate((np.cumsum(pieces[::-1])[::-1], [0.0]))
    s = np.arange(n + 1) * h + float(delay)
    return np.concatenate(([0.0], s)), np.concatenate(([tail[0] + abs(float(d[0, 0]))], tail))


def settle_time(model, limits: MotionLimits, delay: float = 0.0, tolerance: RestTolerance = RestTolerance()) -> float:
    """Time [s] after the command stops at which the platen is surely at rest within ``tolerance``.

    The platen's velocity and acceleration are g * (commanded ones); once the command is
    at rest, they are bounded by ``limits.velocity`` and ``limits.acceleration`` times the
    tail of |g| (:func:`impulse_tail`), whatever the commanded motion was before.

    Parameters
    ----------
    model : rtdsst.table.TableModel
        The table's G (for the emulator: its true, perturbed one).
    limits : MotionLimits
        The commanded motion's limits (the governor's).
    delay : float
        Pure delay of the table [s] on top of G.
    tolerance : RestTolerance
        What "at rest" means.

    Returns
    -------
    float
        The settle time [s].
    """
    fraction = min(tolerance.velocity / limits.velocity, tolerance.acceleration / limits.acceleration)
    s, tail = impulse_tail(model, delay)
    i = int(np.argmax(tail <= fraction)) if tail[-1] <= fraction else s.size - 1
    return float(s[i])


def minimum_ramp_down(config) -> float:
    """Shortest ``limits.ramp_down`` [s] that brings the test's table to rest from any state.

    The quickest stop from the velocity limit at the acceleration limit (V / A), then the
    settle time of the emulated table (G with the emulator's errors and delay; for a lab's
    table, its identified G in ``[table]``), with the limits of ``[limits]``.
    """
    from rtdsst.table import TableModel

    emulator = config.emulator
    model = TableModel.from_spec(config.table).perturbed(tuple(emulator.denominator_errors), emulator.gain_error)
    lim = config.limits
    limits = MotionLimits(lim.stroke, lim.velocity, lim.acceleration)
    tolerance = RestTolerance.for_sensor(emulator.noise_rms, emulator.quantization)
    return settle_time(model, limits, emulator.delay, tolerance) + lim.velocity / lim.acceleration


def check_ramp_down(config, source: str = "config") -> None:
    """Raise :class:`rtdsst.errors.ConfigError` if ``limits.ramp_down`` is shorter than :func:`minimum_ramp_down`."""
    from rtdsst.errors import ConfigError

    need = minimum_ramp_down(config)
    if not config.limits.ramp_down >= need:
        raise ConfigError(f"{source}: [limits.ramp_down] = {config.limits.ramp_down!r}: expected at least {need:.3g} s "
                          f"for this table (a stop from the velocity limit, {config.limits.velocity:g} m/s at "
                          f"{config.limits.acceleration:g} m/s^2, then the time its platen needs to come to rest)")


# ---------------------------------------------------------------------------
# Stops of the commanded motion
# ---------------------------------------------------------------------------


def quartic_stop(x0: float, v0: float, a0: float, T: float):
    """Coefficients (c3, c4) of the quartic stop from (x0, v0, a0) to v = a = 0 at ``T`` [s]."""
    c4 = (v0 + 0.5 * a0 * T) / (2.0 * T**3)
    c3 = -(2.0 * a0 / 3.0 + v0 / T) / T
    return c3, c4


def _quartic_velocity(v0: float, a0: float, n: int, dt: float) -> np.ndarray:
    """Velocity of the quartic stop over n samples at the n + 1 sample instants (exactly 0 at the end)."""
    T = n * dt
    c3, c4 = quartic_stop(0.0, v0, a0, T)
    t = np.arange(n + 1) * dt
    v = v0 + a0 * t + 3.0 * c3 * t**2 + 4.0 * c4 * t**3
    v[-1] = 0.0
    return v


def _jerk_limited_velocity(v0: float, a0: float, jerk: float, peak: float, dt: float) -> np.ndarray:
    """Velocity at the sample instants of a stop at constant ``jerk`` braking at most at ``peak``.

    The acceleration goes linearly from a0 to the braking peak -a_p (a_p <= ``peak``),
    holds it, and returns linearly to 0 as the velocity reaches 0. With braking taken as
    negative: without a hold a_p^2 = J v0 + a0^2 / 2; with one (a_p = ``peak``) the phases
    last |a0 + a_p| / J, (v0 + dv1 - a_p^2 / (2J)) / a_p and a_p / J, dv1 = (a0 - a_p)
    |a0 + a_p| / (2J) the velocity change of the first. An infinite jerk brakes at ``peak``
    from the first sample (the last sample partial).
    """
    if math.isinf(jerk):
        t = np.arange(int(math.ceil(abs(v0) / (peak * dt) - 1e-9)) + 1) * dt
        v = math.copysign(1.0, v0) * np.maximum(abs(v0) - peak * t, 0.0)
        return v if v.size > 1 else np.zeros(2)
    # brake against the velocity left once a0 has been brought back to 0 at this jerk
    sign = 1.0 if v0 + a0 * abs(a0) / (2.0 * jerk) >= 0.0 else -1.0
    v0, a0 = sign * v0, sign * a0
    a_p = math.sqrt(max(jerk * v0 + 0.5 * a0 * a0, 0.0))  # >= -a0 by the choice of sign
    a_p = min(a_p, peak)
    t1 = abs(a0 + a_p) / jerk
    j1 = -jerk if a0 + a_p >= 0.0 else jerk  # towards -a_p
    v1 = v0 + a0 * t1 + 0.5 * j1 * t1 * t1
    hold = max((v1 - a_p * a_p / (2.0 * jerk)) / a_p, 0.0) if a_p > 0.0 else 0.0
    t3 = a_p / jerk
    n = max(1, int(math.ceil((t1 + hold + t3) / dt - 1e-9)))
    t = np.arange(n + 1) * dt
    v2 = v1 - a_p * hold
    tau3 = np.clip(t - t1 - hold, 0.0, t3)
    v = np.where(t < t1, v0 + a0 * t + 0.5 * j1 * t * t,
                 np.where(t < t1 + hold, v1 - a_p * (t - t1), v2 - a_p * tau3 + 0.5 * jerk * tau3 * tau3))
    v[-1] = 0.0
    return sign * v


def _positions(x0: float, v: np.ndarray, dt: float) -> np.ndarray:
    """Commanded displacement at the sample instants (the governor's integrator: held accelerations)."""
    return x0 + np.concatenate(([0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * dt)))


def _excess(x0: float, v: np.ndarray, dt: float, limits: MotionLimits) -> tuple[float, str]:
    """(largest ratio of a quantity to its limit, what it is) over a stop's samples.

    The displacement counted is the *braking reach* x + v|v| / (2A): where braking at the
    acceleration limit A from that sample would stop. Keeping it inside the stroke at
    every sample is the viability the governor keeps (:mod:`rtdsst.table.limits`: its
    bound is this reach after the sample), so it does not change the stop's commands;
    braking at A keeps the reach where it is, sample after sample. Only the rest
    position, after the stop's last and partial sample, may pass the stroke, by up to
    A dt^2 / 8 (that sample travels that much more than braking continuously; so does the
    governor's own braking, inside its margin of A dt^2 / 2). A slop granted at every
    sample let a stop that eased its braking on the governor's boundary have three of
    its commands raised by the governor.
    """
    u = np.diff(v) / dt
    x = _positions(x0, v, dt)
    finite = math.isfinite(limits.acceleration)
    reach = x + v * np.abs(v) / (2.0 * limits.acceleration) if finite else x
    room = np.full(reach.size, limits.stroke)
    if finite:
        room[-1] += 0.125 * limits.acceleration * dt * dt  # the rest position
    i = int(np.argmax(np.abs(reach) / room))
    ratios = ((abs(float(reach[i])) / room[i], f"braking reach {float(reach[i]):.4g} m",
               limits.stroke, "m"),
              (float(np.max(np.abs(v))) / limits.velocity, f"velocity {float(v[np.argmax(np.abs(v))]):.4g} m/s",
               limits.velocity, "m/s"),
              (float(np.max(np.abs(u))) / limits.acceleration,
               f"acceleration {float(u[np.argmax(np.abs(u))]):.4g} m/s^2", limits.acceleration, "m/s^2"))
    worst = max(ratios, key=lambda r: r[0])
    return worst[0], f"{worst[1]} beyond its limit {worst[2]:.4g} {worst[3]}"


def _gentlest_braking(x0: float, v0: float, a0: float, dt: float, window: float, limits: MotionLimits,
                      ok: float) -> tuple[np.ndarray | None, str]:
    """The jerk-limited stop with the lowest braking peak (the least force on the specimen), then the lowest jerk.

    Peaks from |v0| / window up to the acceleration limit by :data:`PEAK_STEP`; a peak is
    tried only if braking at it from the first sample (infinite jerk, the quickest and
    shortest stop with that peak) fits; then jerks from 4 peak / window up by
    :data:`JERK_STEP`, the first that fits. (None, "") if no peak fits.
    """
    amax = limits.acceleration
    fastest = 2.0 * amax / dt  # beyond: a step within one sample
    peak = min(max(abs(v0) / window, amax / 64.0), amax)
    while True:
        if _fits(x0, _jerk_limited_velocity(v0, a0, math.inf, peak, dt), dt, window, limits, ok):
            jerk = 4.0 * peak / window
            while True:
                v = _jerk_limited_velocity(v0, a0, jerk, peak, dt)
                if _fits(x0, v, dt, window, limits, ok):
                    kind = f"jerk-limited stop (jerk {jerk:.4g} m/s^3" if math.isfinite(jerk) else \
                        "braking stop (a step"
                    return v, f"{kind}, braking at up to {peak:.4g} m/s^2) over {(v.size - 1) * dt:.4g} s"
                jerk = jerk * JERK_STEP if jerk < fastest else math.inf
        if peak >= amax:
            return None, ""
        peak = min(peak * PEAK_STEP, amax)


def _fits(x0: float, v: np.ndarray, dt: float, window: float, limits: MotionLimits, ok: float) -> bool:
    return (v.size - 1) * dt <= window + 1e-12 and _excess(x0, v, dt, limits)[0] <= ok


# ---------------------------------------------------------------------------
# The plan
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class RampDown:
    """A planned ramp-down: the stop's commanded velocity per sample, run in closed loop.

    Attributes
    ----------
    velocity : ndarray
        Read-only; the commanded velocity at the sample instants, ``len(self) + 1``
        values from v0, exactly 0 from sample ``n_command`` on.
    dt : float
        Sample time [s].
    n_command : int
        Samples of the stop (the rest of the ramp lets the platen settle).
    start : tuple of float
        Commanded (x0 [m], v0 [m/s], a0 [m/s^2]) it starts from.
    limits : MotionLimits
        Limits the stop keeps.
    settle : float
        Time reserved after the stop for the platen to settle [s].
    within_limits : bool
        True if the stop keeps the limits and ends ``settle`` before the end of the ramp.
    reason : str
        Which stop was taken, or why none fits (the state and the limit or the time).
    """

    velocity: np.ndarray
    dt: float
    n_command: int
    start: tuple
    limits: MotionLimits
    settle: float
    within_limits: bool
    reason: str

    @property
    def commands(self) -> np.ndarray:
        """The open-loop commands [m/s^2]: mean acceleration of the stop over each sample, then zeros.

        Within the acceleration limit: a stop braking at the limit differences back to it
        only to the rounding of the velocities (4e-14 beyond it was seen).
        """
        a = self.limits.acceleration
        return np.clip(np.diff(self.velocity) / self.dt, -a, a)

    @property
    def duration(self) -> float:
        """Total ramp-down time [s]."""
        return len(self) * self.dt

    def __len__(self) -> int:
        return int(self.velocity.size - 1)

    def command(self, j: int, velocity: float) -> float:
        """Command [m/s^2] of ramp sample ``j`` from the commanded ``velocity`` [m/s] reached before it.

        It takes the commanded velocity to the plan's at sample j + 1 (0 after the stop),
        within the acceleration limit; if ``velocity`` is not finite, the plan's own command.
        """
        target = self.velocity[min(j + 1, self.velocity.size - 1)]
        if not math.isfinite(velocity):
            velocity = self.velocity[min(j, self.velocity.size - 1)]
        if target == 0.0 and abs(velocity) <= REST_ROUNDING:  # at rest: hold it with exactly 0
            return 0.0
        u = (target - velocity) / self.dt
        a = self.limits.acceleration
        return float(min(max(u, -a), a))


def plan_ramp(x0: float, v0: float, a0: float, dt: float, ramp_down: float,
              stroke: float = math.inf, velocity: float = math.inf, acceleration: float = math.inf,
              settle: float | None = None) -> RampDown:
    """Plan the ramp from the commanded state (x0 [m], v0 [m/s], a0 [m/s^2]) to rest within ``ramp_down`` [s].

    Parameters
    ----------
    x0, v0, a0 : float
        Commanded state at the abort (the governor's displacement and velocity, the last
        applied command). Non-finite values are taken as 0 (a diverged command must not
        drive the ramp).
    dt : float
        Sample time [s].
    ramp_down : float
        Time to be at rest [s] (``limits.ramp_down``).
    stroke, velocity, acceleration : float
        Limits of the commanded motion (the governor's: :meth:`MotionLimits.of_governor`).
    settle : float, optional
        Time the platen needs after the command stops [s] (:func:`settle_time`); the stop
        must end that long before ``ramp_down``. None: not known, :data:`SETTLE_SHARE`
        of ``ramp_down`` is kept for it.

    Returns
    -------
    RampDown
        ``within_limits`` False (and ``reason`` why) when no stop keeps the limits and
        ends in time; the plan is then the governor's braking at the acceleration limit,
        the quickest stop there is.
    """
    x0, v0, a0 = (float(s) if math.isfinite(s) else 0.0 for s in (x0, v0, a0))
    limits = MotionLimits(float(stroke), float(velocity), float(acceleration))
    n_total = max(2, int(round(ramp_down / dt)))
    if settle is None:
        settle = SETTLE_SHARE * n_total * dt
    window = n_total * dt - settle  # the stop must end by then
    start = (x0, v0, a0)
    state = f"from x = {x0:.4g} m, v = {v0:.4g} m/s, a = {a0:.4g} m/s^2"
    ok = 1.0 + LIMIT_SLACK

    best, why = None, ""
    n = int(math.floor(window / dt + 1e-9))
    if v0 == 0.0 and a0 == 0.0 and _excess(x0, np.zeros(2), dt, limits)[0] <= ok:
        best, why = np.zeros(2), f"commanded motion already at rest at x = {x0:.4g} m"
        n = 0
    while n >= 2:  # quartics, longest first
        v = _quartic_velocity(v0, a0, n, dt)
        excess, what = _excess(x0, v, dt, limits)
        if excess <= ok:
            best, why = v, f"quartic stop over {n * dt:.4g} s {state}"
            break
        n = min(n - 1, int(n * SHORTEN))
    if best is None and math.isfinite(acceleration) and window > 0.0:
        best, why = _gentlest_braking(x0, v0, a0, dt, window, limits, ok)
        if best is not None:
            why = f"{why} {state}"
    within = best is not None
    if best is None:  # nothing fits: the quickest stop, and say why
        if math.isfinite(acceleration):
            best = _jerk_limited_velocity(v0, a0, math.inf, acceleration, dt)
        else:
            best = _quartic_velocity(v0, a0, 2, dt)
        excess, what = _excess(x0, best, dt, limits)
        stop_time = (best.size - 1) * dt
        if excess > ok:
            why = f"no stop within the limits {state}: the quickest one reaches {what}"
        else:
            why = f"no stop in time {state}: the quickest takes {stop_time:.4g} s and the platen needs " \
                  f"{settle:.4g} s more to settle, beyond ramp_down {n_total * dt:.4g} s"
    n_command = best.size - 1
    velocities = np.zeros(max(n_total, n_command) + 1)
    velocities[: best.size] = best
    velocities.setflags(write=False)
    return RampDown(velocities, float(dt), int(n_command), start, limits, float(settle), bool(within), why)


# ---------------------------------------------------------------------------
# What the end state says
# ---------------------------------------------------------------------------


def rest_report(x: float, v: float, a: float, elapsed: float, stroke: float,
                tolerance: RestTolerance = RestTolerance(), who: str = "table") -> tuple[bool, str]:
    """(at rest, text) of a measured end state: never "at rest" unless it is, within the stroke.

    Parameters
    ----------
    x, v, a : float
        Measured platen displacement [m], velocity [m/s], acceleration [m/s^2] at the end.
    elapsed : float
        Time since the ramp started [s].
    stroke : float
        The table's stroke [m].
    tolerance : RestTolerance
        What "at rest" means.
    who : str
        What is reported on (the start of the text).

    Returns
    -------
    bool
        Whether the state is at rest within the tolerance and the stroke.
    str
        The state and the rule, for the lab engineer.
    """
    values = f"x = {x:.4g} m, v = {v:.3g} m/s, a = {a:.3g} m/s^2"
    rule = f"at rest: |v| <= {tolerance.velocity:g} m/s, |a| <= {tolerance.acceleration:g} m/s^2, |x| <= {stroke:g} m"
    off = []
    if not abs(v) <= tolerance.velocity:
        off.append("velocity")
    if not abs(a) <= tolerance.acceleration:
        off.append("acceleration")
    if not abs(x) <= stroke:
        off.append("displacement beyond the stroke")
    if not off:
        return True, f"{who} at rest after {elapsed:g} s ({values}; {rule})"
    return False, f"{who} NOT at rest after {elapsed:g} s: {', '.join(off)} off ({values}; {rule})"
