"""The UDP link to a table controller: one command datagram out per step, one sensor datagram back.

:class:`UdpLink` implements :class:`TableLink`, the interface a table backend offers
the link node (a DAQ backend would implement the same three calls). The protocol and
the timing are specified in ``bridge/datagram.md``; in short:

``clock = "rtdsst"``
    rtdsst paces: it sends command k at its own deadline and the controller answers
    with sample k at once. The answer must arrive by the deadline the caller gives
    (by default ``reply_window`` of a period after the send); otherwise
    :meth:`UdpLink.exchange` returns ``None`` and the caller holds the last sample.
``clock = "controller"``
    the controller paces: it starts its clock on command 0, and at each of its
    ticks latches the newest command and sends the sample of the period that ended.
    :meth:`UdpLink.exchange` sends command k and waits for sample k, as long as the
    silence limit allows.

Every received datagram is classified (:class:`Arrival`) and counted
(:class:`LinkCounters`): ok, late (its step's deadline had passed: not used for its
step, but a hold holds the newest sample received, late or not), duplicate,
out-of-order, malformed (wrong length, magic or version; a channel NaN, out of range
or saturated; a step ahead of the command in the rtdsst clock); steps never answered
are lost. :class:`LinkFault` ends the test when

* more than ``hold_limit`` consecutive steps had no usable sample, or more than
  ``hold_limit`` of the last :data:`HOLD_WINDOW_FACTOR` x ``hold_limit`` steps (HOLD);
* (controller clock) a sample's applied command is more than ``hold_limit`` steps
  old: rtdsst fell that far behind the controller's clock, which held the command
  meanwhile (HOLD; ``command_lag_max`` is the largest lag seen);
* the controller was silent for ``silence_periods`` periods, counted from the later
  of its last datagram and the first command sent since (a stall of this process
  is not the controller's silence) (CONTROLLER);
* the controller reports it tripped (LIMIT) or that its own watchdog took over
  (CONTROLLER).

Waiting: a non-blocking socket and :func:`select.select` with the time left
(microsecond resolution), or a busy poll with ``wait = "spin"``. Deadlines are
``time.monotonic_ns()`` values.
"""

from __future__ import annotations

import enum
import errno
import math
import select
import socket
import time
from typing import Protocol

import numpy as np

from rtdsst.bridge import wire
from rtdsst.link.codec import (
    CMD_ARMED,
    CMD_FINAL,
    CMD_RAMP,
    SENSOR_HELD,
    SENSOR_LIMITED,
    SENSOR_RAMPING,
    SENSOR_TRIPPED,
    Check,
    CommandEncoder,
    SensorDecoder,
    channel_bounds,
    empty_row,
)
from rtdsst.link.command import CommandShaper
from rtdsst.link.errors import LinkError, LinkFault
from rtdsst.safety.sequence import Arrival as SequenceArrival
from rtdsst.safety.sequence import SequenceCounter

#: Sent accelerations remembered to fill ``command_applied`` from the controller's ``command_step``.
COMMAND_RING = 1024
#: Receive buffer [bytes]: any UDP payload fits, so a too-long datagram is seen whole (and counted malformed).
RECEIVE_BUFFER = 65536
#: Holds are also counted over the last ``HOLD_WINDOW_FACTOR * hold_limit`` steps: more than ``hold_limit``
#: there (a tenth of them) ends the test. Frequent single holds feed the compensator stale samples as surely
#: as a long run does: on a loaded host one step in ten held made its drive diverge within 2 s at 2 kHz.
HOLD_WINDOW_FACTOR = 10


class Arrival(enum.IntEnum):
    """The class of one received datagram (``LinkCounters`` counts each)."""

    OK = 0  # the sample of the step awaited
    LATE = 1  # a sample whose step was already given up (held) at its deadline
    DUPLICATE = 2  # a step received before
    OUT_OF_ORDER = 3  # a step older than one received after it
    MALFORMED = 4  # see Check and the ``malformed_*`` counters


class LinkCounters:
    """Counts of a link, for the node's status and the run's summary (:meth:`as_dict`)."""

    FIELDS = ("sent", "received", "ok", "late", "duplicate", "out_of_order", "malformed", "malformed_length",
              "malformed_magic", "malformed_version", "malformed_not_finite", "malformed_out_of_range",
              "malformed_saturated", "malformed_ahead", "held", "held_run_max", "refused",
              "controller_held", "controller_limited", "command_lag_max")

    def __init__(self) -> None:
        for name in self.FIELDS:
            setattr(self, name, 0)
        self.sequence = SequenceCounter()

    @property
    def lost(self) -> int:
        """Steps never received (skipped by a gap and not come since)."""
        return self.sequence.lost - self.sequence.out_of_order

    def as_dict(self) -> dict:
        out = {name: getattr(self, name) for name in self.FIELDS}
        out["lost"] = self.lost
        return out


_MALFORMED_COUNTER = {Check.LENGTH: "malformed_length", Check.MAGIC: "malformed_magic",
                      Check.VERSION: "malformed_version", Check.NOT_FINITE: "malformed_not_finite",
                      Check.OUT_OF_RANGE: "malformed_out_of_range", Check.SATURATED: "malformed_saturated"}


class TableLink(Protocol):
    """What a table backend offers the link node (UDP today; a DAQ later)."""

    counters: LinkCounters
    row: np.ndarray

    def open(self) -> TableLink:
        """Acquire the device or socket; raise :class:`LinkError` (a user error) if it cannot be."""

    def exchange(self, k: int, drive: float, deadline_ns: int | None = None) -> np.ndarray | None:
        """Send step k's command, return its measurement row (a preallocated view) or None (hold)."""

    def close(self) -> None:
        """Tell the controller the test is over (when it can) and release the device."""


class UdpLink:
    """A table controller over UDP (see the module notes).

    Parameters
    ----------
    spec : LinkSpec
        ``[table.link]`` of the test description.
    dt : float
        Sample time [s] (``1 / loop.rate``).
    limits : LimitsSpec
        The commanded motion's limits (the governor).
    safety : SafetySpec, optional
        Divergence bounds of the channels (default: the schema's).
    masses : sequence of float, optional
        ES masses [kg], one per DOF of the specimen: the row's base shear is sum m_i a_i when
        no channel feeds it. The row has the specimen's DOFs (the paper's 5 without ``masses``).
    heights, instrumented : sequence, optional
        The DOFs' heights [m] and the 0-based DOFs with an accelerometer (``[sensors]``): the
        base shear then interpolates the others' accelerations in height
        (:func:`rtdsst.loop.load_estimate.interpolation`). Default: every DOF instrumented.
    armed : bool, optional
        Overrides ``spec.armed`` (``--dry-run``).

    Attributes
    ----------
    row : ndarray
        The measurement row (wire layout) of the last sample received; ``command_applied``
        and ``command_step`` filled from the controller's ``command_step`` word.
    counters : LinkCounters
    shaper : CommandShaper
        The governor and the commanded state.
    channels_step : int
        Step of the last datagram whose channels were decoded, valid or not (the dry
        run's sensor check reads :attr:`decoder` ``.raw`` / ``.physical`` of it).
    enforce_hold : bool
        False: the hold limit is not a fault (the sensor check reads a NaN channel's
        every sample); the silence limit still is.
    """

    def __init__(self, spec, dt: float, limits, safety=None, masses=None, armed: bool | None = None,
                 heights=None, instrumented=None) -> None:
        from rtdsst.config.schema import SafetySpec

        self.spec = spec
        self.dt = float(dt)
        self.period_ns = int(round(self.dt * 1e9))
        self.armed = spec.armed if armed is None else bool(armed)
        self.controller_clock = spec.clock == "controller"
        self.encoder = CommandEncoder(spec.command, self.dt)
        n_dofs = wire.PAPER_DOFS if masses is None else len(masses)
        self.decoder = SensorDecoder(spec.sensors, channel_bounds(safety or SafetySpec(), n_dofs), n_dofs)
        self._i_step, self._i_applied = self.decoder.row.command_step, self.decoder.row.command_applied
        self.shaper = CommandShaper(limits, self.dt, self.armed, spec.drift_corner_hz)
        self.shear = None  # the base shear's plan over the channels (None: fed by a channel, or not known)
        if masses is not None and "base_shear" not in self.decoder.feeds:
            m = np.asarray(masses, dtype=float)
            if instrumented is None:
                weights = np.concatenate([[0.0], m])
            else:
                from rtdsst.loop.load_estimate import interpolation

                weights = m @ interpolation(heights, instrumented)
            self.shear = self.decoder.shear_plan(weights)
        self.counters = LinkCounters()
        self.row = empty_row(n_dofs)
        self.channels_step = -1
        self.last_arrival: Arrival | None = None  # the class of the last datagram received
        self.held_run = 0
        self._held_ring = bytearray(max(1, HOLD_WINDOW_FACTOR * spec.hold_limit))  # 1 where that step was held
        self._held_in_window = 0
        self.ramping = False
        self.enforce_hold = True  # the dry run's sensor check reads every sample, usable or not
        self._sent = [0.0] * COMMAND_RING
        self._rx = bytearray(RECEIVE_BUFFER)
        self._rx_view = memoryview(self._rx)
        self._reply_ns = int(spec.reply_window * self.period_ns)
        self._silence_ns = spec.silence_periods * self.period_ns
        self._spin = spec.wait == "spin"
        self._pending_step = -1  # controller clock: a sample that came before its step (its own later steps lost)
        self._pending_row = empty_row(n_dofs)
        self.sock: socket.socket | None = None
        self.last_heard_ns = 0
        self.asked_ns = 0  # the send of the first command since the controller was last heard (0: none)
        self.last_sent_step = -1
        self.peer = f"{spec.address}:{spec.port}"

    @classmethod
    def for_test(cls, config, dt: float, armed: bool | None = None) -> UdpLink:
        """The link of test description ``config`` (``[table.link]``, ``[limits]``, ``[safety]``), not yet open.

        Its rows carry the specimen's DOFs, and its base shear sums the instrumented
        channels of ``[sensors]`` with the specimen model's masses (a files specimen's too).
        """
        from rtdsst.models.es import ESModel

        s = config.structure
        return cls(config.table.link, dt, config.limits, config.safety, masses=ESModel.from_spec(s).masses,
                   armed=armed, heights=s.heights, instrumented=config.sensors.instrumented(s.n_dofs))

    # --- life cycle -------------------------------------------------------------------
    def open(self) -> UdpLink:
        """Bind the local port and fix the controller as the only peer; raise :class:`LinkError` if not possible."""
        spec = self.spec
        try:
            peer = socket.getaddrinfo(spec.address, spec.port, socket.AF_INET, socket.SOCK_DGRAM)[0][4]
        except socket.gaierror as exc:
            raise LinkError(f"[table.link] address = {spec.address!r}: not an IPv4 address or a known host "
                            f"name ({exc.strerror})") from None
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
            sock.bind((spec.bind_address, spec.bind_port))
        except OSError as exc:
            sock.close()
            if exc.errno == errno.EADDRINUSE:
                raise LinkError(f"[table.link] bind_port = {spec.bind_port}: UDP port {spec.bind_port} on "
                                f"{spec.bind_address} is in use by another program; expected a free port "
                                "(or 0 for any)") from None
            raise LinkError(f"[table.link] bind_address = {spec.bind_address!r}: cannot receive there "
                            f"({exc.strerror}); expected an address of this host") from None
        try:
            sock.connect(peer)  # only the controller's datagrams are received; ICMP errors are reported
        except OSError as exc:
            sock.close()
            raise LinkError(f"[table.link] address = {spec.address!r}, port = {spec.port}: the controller "
                            f"cannot be reached from {spec.bind_address} ({exc.strerror})") from None
        sock.setblocking(False)
        self.sock = sock
        self.last_heard_ns = time.monotonic_ns()
        return self

    @property
    def local_address(self) -> tuple[str, int]:
        """(address, port) the link receives on (the port chosen when ``bind_port = 0``)."""
        return self.sock.getsockname() if self.sock is not None else (self.spec.bind_address, self.spec.bind_port)

    def close(self, final_step: int | None = None) -> None:
        """Send a last datagram with the FINAL bit (zero command) when ``final_step`` is given; close.

        Its step is ``final_step``, or the step after the last command sent when that is later.
        """
        if self.sock is None:
            return
        if final_step is not None:
            try:
                self._send_final(final_step)
            except LinkError:
                pass
        self.sock.close()
        self.sock = None

    def _send_final(self, final_step: int) -> None:
        # newer than every command sent: a controller drops a command not newer than the last it took,
        # and a loop ended by a fault at step k had sent command k already
        step = max(int(final_step), self.last_sent_step + 1)
        self._send(self.encoder.pack(step, CMD_FINAL, 0.0, self.shaper.velocity, self.shaper.displacement))

    def end_test(self, final_step: int, quiet_s: float, longest_s: float = 10.0) -> None:
        """End a test and wait until the controller may start a new one (bridge/datagram.md, section 1).

        Sends the FINAL datagram, then reads (and drops) what the controller still sends
        (its ramp-down's samples) until it has been quiet for ``quiet_s`` seconds, or
        ``longest_s`` passed. The socket stays open; :meth:`reset` makes the link new.
        """
        self._send_final(final_step)
        start = last = time.monotonic_ns()
        quiet_ns, longest_ns = int(quiet_s * 1e9), int(longest_s * 1e9)
        while True:
            deadline = min(last + quiet_ns, start + longest_ns)
            if self._receive(deadline) < 0:
                return
            last = time.monotonic_ns()

    def reset(self) -> None:
        """A new test on the same socket: counters, sequence, commanded state and held sample start again."""
        self.counters = LinkCounters()
        self.shaper.reset()
        self.decoder.step = self.decoder.command_step = self.decoder.status = -1
        self.row[:] = 0.0
        self.channels_step = -1
        self.last_arrival = None
        self.held_run = 0
        self._held_ring[:] = bytes(len(self._held_ring))
        self._held_in_window = 0
        self.ramping = False
        self._pending_step = -1
        self.last_heard_ns = time.monotonic_ns()
        self.asked_ns = 0
        self.last_sent_step = -1

    def __enter__(self) -> UdpLink:
        return self.open() if self.sock is None else self

    def __exit__(self, *exc) -> None:
        self.close()

    # --- the step ---------------------------------------------------------------------
    def status_word(self) -> int:
        return (CMD_ARMED if self.armed else 0) | (CMD_RAMP if self.ramping else 0)

    def exchange(self, k: int, drive: float, deadline_ns: int | None = None) -> np.ndarray | None:
        """Send the command of step ``k`` and wait for its sample.

        Parameters
        ----------
        k : int
            Control step.
        drive : float
            The drive [m/s^2] (the compensator's command); governed, recentred and, in
            a dry run, replaced by zero before it is sent.
        deadline_ns : int, optional
            ``time.monotonic_ns()`` by which the sample must be there. Default: the
            send plus ``reply_window`` periods (rtdsst clock) or the silence limit
            (controller clock).

        Returns
        -------
        ndarray or None
            :attr:`row`, updated with sample k; None when none came in time (hold).

        Raises
        ------
        LinkFault
            Silence, the hold limit, a tripped controller or its watchdog (see the module notes).
            A drive the governor changed is sent saturated; counting it and the abort of
            ``limits.on_limit = "abort"`` are the caller's :class:`rtdsst.safety.guard.TableGuard`'s
            (its ``check`` with :attr:`CommandShaper.requested` and ``acceleration``).
        LinkError
            The socket failed (the network interface went away).
        """
        shaper = self.shaper
        a, v, x = shaper.step(drive)
        self._sent[k % COMMAND_RING] = a
        self._send(self.encoder.pack(k, self.status_word(), a, v, x))
        self.last_sent_step = k
        if not self.asked_ns:
            self.asked_ns = time.monotonic_ns()
        if deadline_ns is None:
            now = time.monotonic_ns()
            deadline_ns = now + (self._silence_ns if self.controller_clock else self._reply_ns)
        return self._await(k, deadline_ns)

    def _send(self, buffer) -> None:
        try:
            self.sock.send(buffer)
        except (BlockingIOError, ConnectionRefusedError):
            self.counters.refused += 1  # a full send buffer, or the controller's port closed (ICMP): silence
        except OSError as exc:
            raise LinkError(f"link to {self.peer}: cannot send ({exc.strerror})") from None
        self.counters.sent += 1

    def _receive(self, deadline_ns: int) -> int:
        """Bytes of the next datagram in :attr:`_rx`, or -1 at the deadline."""
        sock, rx = self.sock, self._rx
        while True:
            try:
                return sock.recv_into(rx)
            except BlockingIOError:
                pass
            except ConnectionRefusedError:  # ICMP port unreachable for an earlier send: nobody listens
                self.counters.refused += 1
                continue
            except OSError as exc:
                raise LinkError(f"link to {self.peer}: cannot receive ({exc.strerror})") from None
            left = deadline_ns - time.monotonic_ns()
            if left <= 0:
                return -1
            if not self._spin:
                select.select((sock,), (), (), left * 1e-9)

    def _await(self, k: int, deadline_ns: int) -> np.ndarray | None:
        c = self.counters
        dec = self.decoder
        if self._pending_step >= 0:
            if self._pending_step == k:
                self._pending_step = -1
                self.row[:] = self._pending_row  # its command fields were filled when it came
                return self._accept(k, fill=False)
            if self._pending_step > k:  # that sample is newer: this step's was lost
                return self._held(k)
        while True:
            n = self._receive(deadline_ns)
            if n < 0:
                return self._held(k)
            self.last_heard_ns = time.monotonic_ns()
            self.asked_ns = 0
            c.received += 1
            check = dec.decode(self._rx_view, n)
            if check is Check.LENGTH or check is Check.MAGIC or check is Check.VERSION:
                self.last_arrival = Arrival.MALFORMED
                c.malformed += 1
                setattr(c, _MALFORMED_COUNTER[check], getattr(c, _MALFORMED_COUNTER[check]) + 1)
                continue
            s = dec.unwrap_step(dec.step, k)
            if s > k and not self.controller_clock:  # no answer to a command not sent yet
                self.last_arrival = Arrival.MALFORMED
                c.malformed += 1
                c.malformed_ahead += 1
                continue
            kind = c.sequence.classify(s)
            if kind is SequenceArrival.DUPLICATE:
                self.last_arrival = Arrival.DUPLICATE
                c.duplicate += 1
                continue
            if kind is SequenceArrival.OLD:
                self.last_arrival = Arrival.OUT_OF_ORDER
                c.out_of_order += 1
                continue
            if s == k or s > k:
                self.channels_step = s
            if check is not Check.OK:
                self.last_arrival = Arrival.MALFORMED
                c.malformed += 1
                setattr(c, _MALFORMED_COUNTER[check], getattr(c, _MALFORMED_COUNTER[check]) + 1)
                if s >= k:  # that step's sample came, unusable: hold now, not at the deadline
                    return self._held(k)
                continue
            if s < k:  # too late for its step, but the newest sample there is: what a hold holds
                self.last_arrival = Arrival.LATE
                c.late += 1
                dec.write_row(self.row, self.shear)
                self._fill_command(self.row, s)
                continue
            self.last_arrival = Arrival.OK
            if s > k:  # controller clock: samples k..s-1 were lost; this one waits for its step
                self._pending_step = s
                dec.write_row(self._pending_row, self.shear)
                self._fill_command(self._pending_row, s)
                return self._held(k)
            dec.write_row(self.row, self.shear)
            return self._accept(k)

    def _fill_command(self, row, step: int) -> None:
        cs = self.decoder.unwrap_step(self.decoder.command_step, step) if self.decoder.command_step >= 0 else step
        row[self._i_step] = float(cs)
        row[self._i_applied] = self._sent[cs % COMMAND_RING] if 0 <= step - cs < COMMAND_RING else math.nan

    def _accept(self, k: int, fill: bool = True) -> np.ndarray:
        c = self.counters
        c.ok += 1
        self.held_run = 0
        self._note_held(k, 0)
        if fill:
            self._fill_command(self.row, k)
        status = self.decoder.status
        if status & SENSOR_HELD:
            c.controller_held += 1
        if status & SENSOR_LIMITED:
            c.controller_limited += 1
        held_step = self.row[self._i_step]
        lag = k - int(held_step) if held_step == held_step else 0
        if lag > c.command_lag_max and not self.ramping:  # the test's, not its ramp-down's
            c.command_lag_max = lag
        if lag > self.spec.hold_limit and self.enforce_hold and not self.ramping:
            # the controller's clock ran ahead: it held an old command this long (the emulator's hold rule)
            raise LinkFault(wire.AbortCause.HOLD, f"link: the controller at {self.peer} applied command "
                            f"{k - lag} to sample {k}: rtdsst is {lag} samples behind its clock (hold limit "
                            f"{self.spec.hold_limit})", k)
        if self.armed and not self.ramping:
            if status & SENSOR_TRIPPED:
                raise LinkFault(wire.AbortCause.LIMIT, f"link: the controller at {self.peer} reports it tripped "
                                f"(status 0x{status:04x}) at step {k}: it no longer follows the command", k)
            if status & SENSOR_RAMPING:
                raise LinkFault(wire.AbortCause.CONTROLLER, f"link: the controller at {self.peer} reports its own "
                                f"watchdog ramping the table down (status 0x{status:04x}) at step {k}", k)
        return self.row

    def _held(self, k: int) -> None:
        c = self.counters
        c.held += 1
        self.held_run += 1
        if self.held_run > c.held_run_max:
            c.held_run_max = self.held_run
        self._note_held(k, 1)
        # silent since it was last heard, or since it was asked when this process stalled in between
        silent_ns = time.monotonic_ns() - max(self.last_heard_ns, self.asked_ns)
        if silent_ns >= self._silence_ns:
            raise LinkFault(wire.AbortCause.CONTROLLER, f"link: the controller at {self.peer} silent for "
                            f"{silent_ns * 1e-9:.3g} s (silence limit {self.spec.silence_periods} periods) "
                            f"at step {k}", k)
        if self.enforce_hold and self.held_run > self.spec.hold_limit:
            raise LinkFault(wire.AbortCause.HOLD, f"link: no usable sample from the controller at {self.peer} "
                            f"for {self.held_run} consecutive steps (hold limit {self.spec.hold_limit}) at step {k}",
                            k)
        if self.enforce_hold and not self.ramping and self._held_in_window > self.spec.hold_limit:
            raise LinkFault(wire.AbortCause.HOLD, f"link: {self._held_in_window} of the last "
                            f"{len(self._held_ring)} steps held, no usable sample from the controller at "
                            f"{self.peer} in time (hold limit {self.spec.hold_limit}) at step {k}", k)
        return None

    def _note_held(self, k: int, held: int) -> None:
        ring = self._held_ring
        i = k % len(ring)
        self._held_in_window += held - ring[i]
        ring[i] = held

    # --- the safe stop ----------------------------------------------------------------
    def ramp_down(self, k0: int, ramp_down_s: float, guard=None, pace: bool = True, on_sample=None) -> np.ndarray:
        """Bring the commanded motion to rest from its state (the emulator's planner); return the rows.

        The plan runs in closed loop: each command aims the commanded velocity reached
        at the plan's next sample, so a command the governor changed is made up at the
        next one. With ``guard`` (the node's :class:`rtdsst.safety.guard.TableGuard`) the
        plan is the guard's (:meth:`~rtdsst.safety.guard.TableGuard.plan_ramp`: the
        governor's limits and the table's settle time) and each ramp sample is counted by
        it (:meth:`~rtdsst.safety.guard.TableGuard.follow`); without, the plan
        (:func:`rtdsst.safety.ramp.plan_ramp`) is within the governor's limits. Steps
        continue from ``k0``; every ramp command goes out with the RAMP bit, a sample is
        awaited each period (a missing one is not a fault here: the controller's own
        watchdog is the last line). The governor stays in the path. ``on_sample(j, row)``
        is called with each ramp sample received (the node publishes it).
        """
        from rtdsst.safety.ramp import MotionLimits, plan_ramp

        shaper = self.shaper
        if guard is not None:
            guard.sync(shaper.governor, shaper.acceleration)
            plan = guard.plan_ramp(ramp_down_s)
        else:
            lim = MotionLimits.of_governor(shaper.governor)
            plan = plan_ramp(*shaper.state(), self.dt, ramp_down_s, lim.stroke, lim.velocity, lim.acceleration)
        self.ramping = True
        rows = np.full((len(plan), self.row.size), math.nan)
        start = time.monotonic_ns()
        for j in range(len(plan)):
            deadline = start + (j + 1) * self.period_ns if pace else time.monotonic_ns() + self._reply_ns
            try:
                row = self.exchange(k0 + j, plan.command(j, shaper.velocity), deadline)
            except LinkFault:
                row = None
                self.held_run = 0
            if guard is not None:
                guard.follow(shaper.requested, shaper.acceleration, self.row)
            if row is not None:
                rows[j] = row
                if on_sample is not None:
                    on_sample(j, rows[j])
            if pace:
                left = deadline - time.monotonic_ns()
                if left > 0:
                    time.sleep(left * 1e-9)
        return rows
