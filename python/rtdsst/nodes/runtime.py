"""A loop node's bus: its Zenoh session, inboxes, handshake, pacing, status and aborts.

:class:`NodeRuntime` is what :mod:`rtdsst.nodes.runner` gives a node as ``node.io``:

* publishers and subscribers on the keys of :mod:`rtdsst.bridge.wire`: the loop's
  data keys with ``CongestionControl.BLOCK`` (the ring's back-pressure), every other
  key (status, events, aborts, the recorder's taps, the ramp) with ``DROP``, so that a
  stalled recorder or viewer can never stall the loop; each data subscriber feeds an
  :class:`Inbox` (Zenoh's own ``recv()`` has no timeout) or a :class:`ChannelInbox`;
* the start handshake (probes until every input is heard, READY, wait for START);
* :meth:`receive` of step k of a channel (sequence checked: gaps are lost and a fault,
  duplicates and out-of-order steps are counted, an old step is never used) and
  :meth:`latest` (the newest already received, no wait);
* :meth:`publish` and, for the node that owns the clock, :meth:`publish_paced`, which
  waits for the step's absolute deadline and places the bookkeeping before it when
  there is time (:data:`TICK_SLACK_NS`), after the put when there is not;
* :meth:`tick`: the status heartbeat (``safety.heartbeat_period``, from the loop: no
  extra thread), the watchdog on the peers' heartbeats (:mod:`rtdsst.safety`), control
  STOP and the ``abort`` key: a fault seen anywhere raises :class:`rtdsst.safety.Fault`
  in every node, which then goes to its safe state.
"""

from __future__ import annotations

import collections
import json
import os
import queue
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rtdsst.bridge import wire
from rtdsst.config.schema import SafetySpec
from rtdsst.nodes.session import (
    LAUNCHER_NAME,
    Heartbeat,
    StopSignals,
    close_session,
    loop_publisher_options,
    open_session,
    side_bus,
    side_publisher_options,
    status_values,
)
from rtdsst.rt.clock import Pacer, abs_sleeper, epoch_to_monotonic_ns, pacer_wait_for
from rtdsst.safety.faults import Fault
from rtdsst.safety.sequence import Arrival, SequenceCounter
from rtdsst.safety.watchdog import PeerWatchdog

PROBE_PERIOD_S = 0.02
#: A time never reached [ns] (a tap that is off is never due).
NEVER_NS = (1 << 63) - 1
#: Peer heartbeats held between two reads (a few per read: 4 peers, one heartbeat period apart).
STATUS_RING_CAPACITY = 64
#: Empty payload pushed into the inboxes to wake a blocked wait (an abort arrived).
WAKE = b""
#: The channels of the loop's ring: published with back-pressure (every other key drops instead).
LOOP_PATH = ("reference", "command", "measurement")
#: Least time before the deadline for the bookkeeping to run before it [ns]: a tick
#: that puts the recorder's batch and a heartbeat takes 60-90 us in the loop.
TICK_SLACK_NS = 150_000


class NodeStopped(Exception):
    """The node was asked to stop (control STOP, SIGINT/SIGTERM) before the end."""


class NodeFailure(RuntimeError):
    """The node cannot go on (an input timed out, a limit, a broken contract)."""


@dataclass(frozen=True)
class NodeOptions:
    """How a node process was started (from ``rtdsst node NAME ...``).

    Attributes
    ----------
    name : str
        soil, compensator, emulator or recorder.
    config : TestConfig
        The effective test description (overrides applied).
    profile : str
        Zenoh profile (``ZenohSpec.profile`` unless overridden).
    connect : tuple of str
        Endpoints replacing the profile's ``connect`` (rtdsst-up's rendezvous, or the
        sockets of the processes started before this one in a ``mesh``).
    listen : tuple of str
        Endpoints replacing the profile's ``listen`` (this process's socket in a ``mesh``).
    side_listen, side_connect : tuple of str or None
        The ``mesh``'s side bus (:data:`rtdsst.bridge.zenoh_config.SIDE_PROFILE`): this
        process's socket and the ones it connects to. ``None``: one session carries every key.
    out_dir : Path or None
        Where the node writes its trace/stats at the end (``RUN_DIR``).
    timeout : float
        Longest wait for one input once running [s].
    start_timeout : float
        Longest wait for the handshake (the other nodes may still build their models) [s].
    blocks : str
        module building the loop blocks (see :func:`rtdsst.nodes.runner.blocks_module`).
    realtime_settings : bool
        Apply ``config.realtime`` to this process: True in the node processes
        (``rtdsst node``); False, the default, for a runtime inside another process
        (a test must not pin or re-schedule itself).
    """

    name: str
    config: object
    profile: str = "local"
    connect: tuple[str, ...] | None = None
    listen: tuple[str, ...] | None = None
    side_listen: tuple[str, ...] | None = None
    side_connect: tuple[str, ...] | None = None
    out_dir: Path | None = None
    timeout: float = 20.0
    start_timeout: float = 300.0
    blocks: str = "rtdsst.loop.build"
    realtime_settings: bool = False
    extra: dict = field(default_factory=dict)


class Inbox:
    """FIFO of raw payloads fed by a Zenoh subscriber callback, with timed waits.

    The control channel's inbox, and the data inputs' with ``realtime.wait = "callback"``;
    the data inputs otherwise read Zenoh's channel (:class:`ChannelInbox`).
    """

    def __init__(self):
        self._q: queue.SimpleQueue = queue.SimpleQueue()

    def callback(self, sample) -> None:
        self._q.put(sample.payload.to_bytes())

    def wake(self) -> None:
        """Make a blocked :meth:`get` return at once (with :data:`WAKE`)."""
        self._q.put(WAKE)

    def get(self, timeout: float):
        """Next payload, or ``None`` after ``timeout`` seconds."""
        try:
            return self._q.get(timeout=timeout)
        except queue.Empty:
            return None

    def get_nowait(self):
        try:
            return self._q.get_nowait()
        except queue.Empty:
            return None

    def push_back(self, data) -> None:
        """Return a payload taken too early (it goes behind those already queued)."""
        self._q.put(data)


class ChannelInbox:
    """Payloads of one subscription read from Zenoh's own FIFO channel: no callback thread.

    The indirect Python callback of :class:`Inbox` costs every message a hand-over
    between two threads (measured on the bare ring, warm core, one Zenoh thread,
    2 kHz: cycle p50 180 vs 164 us with ``recv()``). ``recv()`` has no timeout, so a
    blocked :meth:`get` is ended by an empty payload put on the same key by this
    session only (``Locality.SESSION_LOCAL``: no other process sees it): by
    :meth:`wake` (an abort, a signal) or by the runtime's :class:`Waker` once the wait
    is longer than asked.
    """

    #: Messages held before Zenoh's receiving thread would wait (a stalled node; ~10 MB at most).
    CAPACITY = 1 << 16

    def __init__(self, session, key: str, wait: str = "block"):
        import zenoh

        self.wait = wait
        self._pending: collections.deque = collections.deque()  # pushed back by latest() / the handshake
        self.blocked_since_ns = 0  # monotonic time a get() entered recv(); 0 when not blocked
        self.wake_after_ns = 0
        self.subscriber = session.declare_subscriber(key, zenoh.handlers.FifoChannel(self.CAPACITY))
        self._wake = session.declare_publisher(key, allowed_destination=zenoh.Locality.SESSION_LOCAL)

    def wake(self) -> None:
        """Make a blocked :meth:`get` return at once (with :data:`WAKE`)."""
        self._wake.put(WAKE)

    def push_back(self, data) -> None:
        """Return a payload taken too early; the next gets see it first."""
        self._pending.append(data)

    def get_nowait(self):
        if self._pending:
            return self._pending.popleft()
        sample = self.subscriber.try_recv()
        return None if sample is None else sample.payload.to_bytes()

    def get(self, timeout: float):
        """Next payload, :data:`WAKE`, or ``None`` after ``timeout`` seconds (polling waits)."""
        data = self.get_nowait()
        if data is not None:
            return data
        if self.wait == "block":  # the Waker ends it about timeout later (within its period)
            self.wake_after_ns = int(timeout * 1e9)
            self.blocked_since_ns = time.monotonic_ns()
            try:
                return self.subscriber.recv().payload.to_bytes()
            finally:
                self.blocked_since_ns = 0
        end = time.monotonic() + timeout
        while True:
            sample = self.subscriber.try_recv()
            if sample is not None:
                return sample.payload.to_bytes()
            if time.monotonic() >= end:
                return None
            if self.wait == "sleep":
                time.sleep(50e-6)


class Waker(threading.Thread):
    """Ends every blocked :meth:`ChannelInbox.get` that lasts longer than it asked for.

    It wakes every ``period`` seconds (the heartbeat's pace, not the loop's: a few
    tens of wake-ups per second on the critical core, each a few microseconds).
    """

    def __init__(self, inboxes, period: float):
        super().__init__(name="rtdsst-waker", daemon=True)
        self.inboxes = [i for i in inboxes if isinstance(i, ChannelInbox) and i.wait == "block"]
        self.period = float(period)
        self._halt = threading.Event()

    def run(self) -> None:
        while not self._halt.wait(self.period):
            now = time.monotonic_ns()
            for inbox in self.inboxes:
                since = inbox.blocked_since_ns
                if since and now - since >= inbox.wake_after_ns:
                    try:
                        inbox.wake()
                    except Exception:  # a closing session: nothing left to wake
                        return

    def stop(self) -> None:
        self._halt.set()


class NodeRuntime:
    """Session, keys, inboxes and counters of one node; use as a context manager."""

    def __init__(self, options: NodeOptions, inputs=None, outputs=None, extra_inputs=(), extra_outputs=()):
        import zenoh

        self.options = options
        self.name = options.name
        self.config = options.config
        self.keys = wire.Keys(self.config.zenoh.run_id)
        #: the run's layouts: its measurement carries the specimen's DOFs
        self.layouts = wire.run_layouts(self.config.structure.n_dofs)
        channels = self.layouts.channels
        self.inputs = tuple(wire.NODE_INPUTS[self.name] if inputs is None else inputs)
        self.outputs = tuple(wire.NODE_OUTPUTS[self.name] if outputs is None else outputs)
        self.state = wire.NodeState.STARTING
        self.counts = dict(steps=0, late=0, lost=0, held=0, overruns=0)
        self.cycle_last = 0.0
        self.cycle_max = 0.0
        self.stop_requested = False
        self.reason = ""
        self.sequence = {ch: SequenceCounter() for ch in self.inputs}
        self.abort_received: wire.Message | None = None
        self.abort_sent = False
        self.events_sent: list[dict] = []  # every event published: the node's file keeps them for the recording
        self.t0_ns = 0
        self.n_steps = 0
        self.pacer: Pacer | None = None
        self._paced_step = -1  # the last step whose bookkeeping publish_paced did
        self._late_deadline = -1  # the deadline of the last step counted late (pipelined: once per step)
        self.deadline_ns = 0  # the clock owner's deadline of its current step (pipelined; monotonic)
        safety = getattr(self.config, "safety", None) or SafetySpec()  # the schema's defaults, not a second set
        period = safety.heartbeat_period
        self._wait_slice_s = min(0.1, period)  # a blocked receive keeps the heartbeat at this pace
        limit = safety.watchdog_periods * period
        # the loop's peers and the launcher; not the recorder: off the loop, its loss must not stop a test
        # (the launcher completes its file from the nodes' own files)
        watched = [n for n in wire.NODES + (LAUNCHER_NAME,) if n not in (self.name, "recorder")]
        self.watchdog = PeerWatchdog(watched, limit)
        self._t_send = self._t_done = None
        self._buffers = {ch: bytearray(channels[ch].layout.size) for ch in self.outputs}
        self.signals = StopSignals(self.request_stop)

        # Real-time settings now: the model is built (mlockall and FIFO would slow the
        # build > 10x) and Zenoh's threads, started when the session opens, inherit them.
        self.applied = self._apply_settings()
        self.session = open_session(options.profile, listen=options.listen, connect=options.connect,
                                    zenoh_threads=self.config.realtime.zenoh_threads)
        # Every key but the loop's data on the side bus when there is one (the mesh): its
        # links are queued, so a stalled recorder or viewer drops messages, never blocks a put.
        bus = side_bus(options)
        self.side = self.session if bus is None else open_session(
            bus[0], listen=bus[1], connect=bus[2], zenoh_threads=self.config.realtime.zenoh_threads)
        wait = self.config.realtime.wait
        self.inboxes = {}
        self._subscribers = []
        for ch in self.inputs + tuple(extra_inputs):
            if wait == "callback":  # a Python callback thread hands every payload to a queue
                inbox = Inbox()
                self._subscribers.append(self.session.declare_subscriber(self.keys.data(ch), inbox.callback))
            else:  # read from Zenoh's channel itself
                inbox = ChannelInbox(self.session, self.keys.data(ch), wait)
                self._subscribers.append(inbox.subscriber)
            self.inboxes[ch] = inbox
        self._waker = Waker(self.inboxes.values(), self._wait_slice_s)
        if self._waker.inboxes:
            self._waker.start()
        self.control = Inbox()
        self._subscribers.append(self.side.declare_subscriber(self.keys.control, self.control.callback))
        # The peers' heartbeats are read when the watchdog is checked, not by a Python
        # callback per message: with the callbacks, a data message arriving with a
        # heartbeat was received up to ~250 us late (docs/timing.md).
        self._status = self.side.declare_subscriber(self.keys.status("*"),
                                                    zenoh.handlers.RingChannel(STATUS_RING_CAPACITY))
        self._subscribers.append(self._status)
        self._subscribers.append(self.side.declare_subscriber(self.keys.abort, self._on_abort))
        loop, side = loop_publisher_options(), side_publisher_options()
        self.publishers = {ch: (self.session.declare_publisher(self.keys.data(ch), **loop) if ch in LOOP_PATH
                                else self.side.declare_publisher(self.keys.data(ch), **side))
                           for ch in self.outputs + tuple(extra_outputs)}
        self._buffers.update({ch: bytearray(channels[ch].layout.size) for ch in extra_outputs})
        self._layouts = {ch: channels[ch].layout for ch in self._buffers}
        self.heartbeat = Heartbeat(self.side.declare_publisher(self.keys.status(self.name), **side), period)
        self._init_tap(side)
        self.abort_publisher = self.side.declare_publisher(self.keys.abort, **side)
        self.event_publisher = self.side.declare_publisher(self.keys.event(self.name), **side)
        self._open_mailboxes()
        self.state = wire.NodeState.WAITING

    def _open_mailboxes(self) -> None:
        """The loop's data through shared memory, on the pipelined schedule in real time.

        This node's loop outputs are created now, before READY, so that each exists
        when the test starts; its inputs are attached when first read. Zenoh still
        carries the handshake's probes on the loop keys, and everything else.
        """
        from rtdsst.bridge.mailbox import Mailbox, mailbox_path
        from rtdsst.loop.schedule import clock_schedule

        self._mail_out, self._mail_in = {}, {}
        config = self.config
        if clock_schedule(config) != "pipelined":
            return

        channels = self.layouts.channels
        for ch in self.outputs:
            if ch in LOOP_PATH:
                self._mail_out[ch] = Mailbox.create(mailbox_path(config.zenoh.run_id, ch), channels[ch].layout.size)
        self._mail_in = {ch: None for ch in self.inputs if ch in LOOP_PATH}

    def _mailbox_in(self, channel: str):
        box = self._mail_in[channel]
        if box is None:
            from rtdsst.bridge.mailbox import Mailbox, mailbox_path

            box = self._mail_in[channel] = Mailbox.attach(mailbox_path(self.config.zenoh.run_id, channel),
                                                          self.layouts.channels[channel].layout.size)
        return box

    def _init_tap(self, pub: dict) -> None:
        """The recording tap (``recorder.tap``): this node's data messages, batched for the recorder.

        It holds the messages this node publishes *and* the ones it consumes, so that
        every data message is in two taps (its sender's and its receiver's): a process
        killed before its batch went out loses nothing from the record.
        """
        recorder = getattr(self.config, "recorder", None)
        self.tap_publisher = None
        self._tap_len = 0
        self._tap_due_ns = NEVER_NS  # no tap: never due
        if recorder is None or not recorder.tap or not self.outputs:
            return
        self._tap_due_ns = 0
        largest = max(self.layouts.channels[ch].layout.size for ch in self.outputs + self.inputs)
        self._tap = bytearray(wire.TAP_CAPACITY * largest)
        self._tap_room = len(self._tap) - largest  # flush before a message could not fit
        self.tap_publisher = self.side.declare_publisher(self.keys.tap(self.name), **pub)

    def _to_tap(self, buf) -> None:
        """Hold one data message for the recorder; the batch goes out from :meth:`tick` when due.

        Only a full batch is put here: a put in a receive or a publish would lengthen
        the hop it is in (measured: +75-90 us on the cycle it lands in).
        """
        end = self._tap_len + len(buf)
        self._tap[self._tap_len:end] = buf
        self._tap_len = end
        if end > self._tap_room:
            self.flush_tap()

    def flush_tap(self, now_ns: int | None = None) -> None:
        """Put the batch of data messages held for the recorder (no-op when empty or tap off)."""
        if self.tap_publisher is None:
            return
        self._tap_due_ns = (time.time_ns() if now_ns is None else now_ns) + wire.TAP_PERIOD_NS
        if self._tap_len:
            self.tap_publisher.put(bytes(self._tap[:self._tap_len]))
            self._tap_len = 0

    def _apply_settings(self):
        spec = getattr(self.config, "realtime", None)
        if spec is None or not self.options.realtime_settings:
            return None
        import warnings

        from rtdsst.loop.schedule import clock_schedule
        from rtdsst.rt.settings import RealtimeSettingWarning, apply_realtime

        with warnings.catch_warnings():  # printed once on stderr by us, not as a Python warning
            warnings.simplefilter("ignore", RealtimeSettingWarning)
            # the pipelined placement is for its own clocks; in lockstep the nodes run flat out and
            # on the recorder's core they starved it (taps dropped)
            applied = apply_realtime(spec, self.name, schedule=clock_schedule(self.config))
        if applied.not_applied:
            print(f"rtdsst node {self.name}: warning: real-time settings not applied, running without them: "
                  + "; ".join(applied.not_applied), file=sys.stderr, flush=True)
        return applied

    # --- heartbeats and aborts ---------------------------------------------------------
    def read_heartbeats(self) -> None:
        """Note every peer heartbeat received since the last call (no wait).

        A peer counts as heard when its status is read here, at most one check of the
        watchdog after it arrived (the node checks at every heartbeat of its own).
        """
        status = self._status
        while (sample := status.try_recv()) is not None:
            self.watchdog.heard(str(sample.key_expr).rsplit("/", 2)[-2])

    def _on_abort(self, sample) -> None:
        try:
            msg = wire.ABORT.unpack(sample.payload.to_bytes())
        except wire.WireError:
            return
        if self.abort_received is None and not self.abort_sent:
            self.abort_received = msg
            for inbox in self.inboxes.values():
                inbox.wake()
            self.control.wake()

    # --- lifecycle --------------------------------------------------------------------
    def request_stop(self, reason: str) -> None:
        """Stop at the next step (a signal, control STOP): waits are woken at once."""
        self.stop_requested = True
        self.reason = reason
        for inbox in getattr(self, "inboxes", {}).values():
            inbox.wake()

    def __enter__(self) -> NodeRuntime:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Last tap batch, final status, session closed (never raises)."""
        if getattr(self, "_waker", None) is not None:
            self._waker.stop()
        try:
            self.flush_tap()  # before the final status: the recorder has every message once it sees it
            self.publish_status(force=True)
        except Exception:  # closing must not mask the node's own error
            pass
        for box in list(getattr(self, "_mail_out", {}).values()) + list(getattr(self, "_mail_in", {}).values()):
            if box is not None:
                box.close()
        side = getattr(self, "side", None)
        close_session(getattr(self, "session", None), getattr(self, "_subscribers", ()))
        if side is not None and side is not getattr(self, "session", None):
            close_session(side)
        self.session = self.side = None

    # --- handshake --------------------------------------------------------------------
    def handshake(self, timeout: float | None = None) -> tuple[int, int]:
        """Probe outputs until every input is heard, report READY, wait for START.

        Returns
        -------
        (t0_ns, n_steps) : tuple of int
            Start time (``time.time_ns()`` epoch: deadline of step 0) and step count.
        """
        timeout = self.options.start_timeout if timeout is None else timeout
        heard = {ch: False for ch in self.inputs}
        probe = wire.PROBE.pack(0, 0, 0, ())
        end = time.monotonic() + timeout
        while True:
            for pub in self.publishers.values():
                pub.put(probe)
            if self.tap_publisher is not None:  # the recorder's route to the tap exists before START
                self.tap_publisher.put(probe)
            for ch, inbox in self.inboxes.items():
                if self._drain_probes(inbox):
                    heard[ch] = True
            if all(heard.values()):
                self.state = wire.NodeState.READY
            self.publish_status(force=True)
            data = self.control.get(PROBE_PERIOD_S)
            if self.abort_received is not None:
                raise NodeStopped(f"abort before START ({self._abort_text(self.abort_received)})")
            if data:
                msg = wire.CONTROL.unpack(data)
                if msg.values[0] == wire.ControlCode.START and self.state == wire.NodeState.READY:
                    self.state = wire.NodeState.RUNNING
                    for inbox in self.inboxes.values():
                        self._drain_probes(inbox)
                    self.read_heartbeats()  # the peers heard so far are the ones watched
                    self.watchdog.arm()
                    self.t0_ns, self.n_steps = int(msg.sample_time_ns), int(msg.values[1])
                    return self.t0_ns, self.n_steps
                if msg.values[0] == wire.ControlCode.STOP:
                    raise NodeStopped("control STOP during the handshake")
            if self.stop_requested:
                raise NodeStopped(self.reason)
            if time.monotonic() > end:
                missing = [ch for ch, ok in heard.items() if not ok]
                raise NodeFailure(
                    f"handshake not done after {timeout:g} s: no probe heard on {', '.join(missing) or '-'}"
                    if missing else f"handshake not done after {timeout:g} s: no START from rtdsst-up"
                )

    @staticmethod
    def _drain_probes(inbox) -> bool:
        """Take the probes out of ``inbox``, keep everything else; True if a probe was there.

        Data can come before this node's START: a peer that got START first (its copy
        of the control message came sooner, or this node's was lost while the route
        settled and rtdsst-up repeats it) may already have sent step 0, and in lockstep
        it sends at once. It is kept for :meth:`receive`, never dropped with the probes.
        """
        probed = False
        pending = []
        while (data := inbox.get_nowait()) is not None:
            if data and wire.unpack_header(data).type_id == wire.MessageType.PROBE:
                probed = True
            elif data:
                pending.append(data)
        for data in pending:
            inbox.push_back(data)
        return probed

    # --- data -------------------------------------------------------------------------
    def allocate_timing(self, n: int) -> None:
        """Preallocate the per-step timing trace of ``n`` steps (``time.time_ns()`` stamps).

        ``input_ns[k]``: every input of step k received (the node stamps it);
        ``send_ns[k]``: the output of step k stamped and packed (its ``send_time_ns``);
        ``done_ns[k]``: the put returned. compute = send - input, put = done - send.
        A node may add its own arrays to :attr:`timing` (the soil: ``computed_ns``,
        before it waits for the deadline, and ``lateness_ns``).
        """
        self.timing = {name: np.zeros(n, dtype=np.int64) for name in ("input_ns", "send_ns", "done_ns")}
        self._t_send = self.timing["send_ns"]
        self._t_done = self.timing["done_ns"]

    def timing_arrays(self, steps: int) -> dict:
        """The first ``steps`` entries of the timing trace (for the node's .npz)."""
        return {name: a[:steps] for name, a in getattr(self, "timing", {}).items()}

    # --- clocks -----------------------------------------------------------------------
    def start_clock(self, clock: str, step_ns: int, realtime: bool) -> None:
        """Set up the node's clock after START (``t0_ns`` known).

        ``paced``: the node owns the loop's clock; in real time :meth:`publish_paced`
        waits for the deadline t0 + k dt of each step (``realtime.pacer``). ``follows``:
        the node is driven by its inputs and, in real time, accounts for lateness
        against the owner's grid (:meth:`account`). ``wall``: the node samples at its own
        instants (:meth:`sleep_until`). In lockstep no clock is waited for.
        """
        self.step_ns = int(step_ns)
        self._slip = 0
        if clock == "paced":
            n = self.n_steps
            self.timing["computed_ns"] = np.zeros(n, dtype=np.int64)
            self.timing["lateness_ns"] = np.zeros(n, dtype=np.int64)
            if realtime:
                wait = self.config.realtime.pacer
                if wait == "auto":
                    wait = pacer_wait_for(self.applied.policy if self.applied is not None else "other")
                # the Pacer's first deadline is its t0 + one period: start its grid one period early
                self.pacer = Pacer(self.step_ns, epoch_to_monotonic_ns(self.t0_ns) - self.step_ns, wait=wait)
        elif clock == "grid" and realtime:  # its own deadlines t0 + (k + slip) dt (the pipelined schedule)
            self.timing["lateness_ns"] = np.zeros(self.n_steps, dtype=np.int64)
            self.pacer = Pacer(self.step_ns, epoch_to_monotonic_ns(self.t0_ns), wait="block")  # it counts only
            self._grid_t0_ns = self.pacer.t0_ns
            self._sleep_until = abs_sleeper()
        elif clock == "follows" and realtime:
            # deadline of step k: the end of the period its input opened, t0 + (k + 1 + slip) dt
            self.pacer = Pacer(self.step_ns, epoch_to_monotonic_ns(self.t0_ns), wait="block")
            self._first_deadline_ns = self.pacer.next_deadline_ns

    def publish_paced(self, channel: str, step: int, values) -> int:
        """Publish step ``step`` of ``channel`` at its deadline; the bookkeeping goes where there is time.

        The bookkeeping (heartbeat, STOP, aborts, the recorder's batch) runs before the
        deadline when the pacer's slack allows it, else after the put, so that a node
        downstream never waits for it. Without a pacer (lockstep) it runs before the put.
        Returns the send time [ns].
        """
        pacer = self.pacer
        self.timing["computed_ns"][step] = time.time_ns()
        early = pacer is None or pacer.slack_ns() > TICK_SLACK_NS
        if early:
            self.tick(step)
        slip = 0
        if pacer is not None:
            self.timing["lateness_ns"][step] = pacer.wait_next()
            if step:  # step 0 waits for START's t0; it cannot be late
                self.counts["late"] = pacer.late
                self.counts["overruns"] = pacer.overruns
            slip = pacer.skipped
        sent = self.publish(channel, step, step * self.step_ns, values, slip)
        if early:
            self.counts["steps"] = step + 1
        else:
            self.tick(step + 1)
        self._paced_step = step
        return sent

    def account(self, step: int, slip_header: int) -> int:
        """Count step ``step``'s lateness against the clock owner's grid (``follows``); returns the slip.

        ``slip_header`` is the header's ``slip`` of the input (the owner's skipped
        periods, mod 65536): the grid moves on when the owner skips periods, so the
        deadline is judged on its grid, never on one of this node's own (two grids that
        each move only on their own overruns part after a skip).
        """
        self._slip = wire.unwrap_slip(self._slip, slip_header)
        if self.pacer is not None:
            self.pacer.account(self._first_deadline_ns + (step + self._slip) * self.step_ns)
            self.counts["late"] = self.pacer.late
            self.counts["overruns"] = self.pacer.overruns
        return self._slip

    def wait_deadline(self, step: int) -> int:
        """The clock owner on the pipelined schedule: wait for step ``step``'s deadline; returns the slip.

        Its input is then taken (:meth:`take_input`, against :attr:`deadline_ns`) and
        its output published at once (:meth:`publish`). The late and skip rules are
        :meth:`publish_paced`'s. Without a pacer (lockstep) it returns at once.
        """
        pacer = self.pacer
        if pacer is None:
            return 0
        late, overruns = pacer.late, pacer.overruns
        self.deadline_ns = pacer.next_deadline_ns
        self.timing["computed_ns"][step] = time.time_ns()
        self.timing["lateness_ns"][step] = pacer.wait_next()
        if step:  # step 0 waits for START's t0; it cannot be late
            self.counts["late"] += pacer.late - late
            self.counts["overruns"] += pacer.overruns - overruns
            if pacer.late > late:
                self._late_deadline = self.deadline_ns
        return pacer.skipped

    def wait_grid(self, step: int) -> int:
        """A follower on the pipelined schedule: wait for its own deadline t0 + (step + slip) dt.

        ``slip`` is the clock owner's skipped periods, from the newest input taken
        (:meth:`follow_slip`): its grid moves on with the owner's. Returns the
        deadline (monotonic ns; 0 without a pacer). The wake-up's
        lateness goes into the timing trace and the pacer's histogram, and a full
        period or more is an overrun; the step is counted *late* only when its input
        was not there (:meth:`take_input`): a follower's step has its whole period to
        reach the next node, which takes it at its own deadline. Behind its grid it
        does not sleep but yields: the other follower on its core runs at the same
        FIFO priority, and a process that never blocks would hold it off until it
        had caught up. Without a pacer (lockstep) it returns at once.
        """
        pacer = self.pacer
        if pacer is None:
            return 0
        deadline = self._grid_t0_ns + (step + self._slip) * self.step_ns
        if time.monotonic_ns() < deadline:
            self._sleep_until(deadline)
        else:
            os.sched_yield()
        overruns = pacer.overruns
        self.timing["lateness_ns"][step] = pacer.account(deadline)
        self.counts["overruns"] += pacer.overruns - overruns
        return deadline

    def take_input(self, channel: str, step: int, deadline_ns: int) -> wire.Message:
        """A node's input on the pipelined schedule in real time: message ``step``, taken at its deadline.

        It is normally there: its writer had the whole period before. When it is not,
        the node waits for it (:meth:`receive`) and never computes with an older one,
        so the run equals lockstep's bit for bit; the step is then *late* when the
        message came more than the pacer's threshold (10 % of a period) after the
        deadline (``deadline_ns``, monotonic; a step the pacer already counted late
        for its wake-up is not counted twice).
        """
        msg = self.latest(channel, step)
        if msg is not None and msg.step == step:
            return msg
        msg = self.receive(channel, step)
        pacer = self.pacer
        if pacer is not None and self._late_deadline != deadline_ns \
                and time.monotonic_ns() - deadline_ns > pacer.late_threshold_ns:
            self.counts["late"] += 1
            self._late_deadline = deadline_ns
        return msg

    def follow_slip(self, msg) -> int:
        """The clock owner's skipped periods, from the header of the input ``msg`` taken (None: unchanged)."""
        if msg is not None:
            self._slip = wire.unwrap_slip(self._slip, msg.slip)
        return self._slip

    def end_step(self, step: int) -> None:
        """After step ``step``: its bookkeeping, unless :meth:`publish_paced` did it."""
        if self._paced_step != step:
            self.tick(step + 1)

    def note_cycle(self, latency_ns: int) -> None:
        """The loop's cycle latency seen by the clock owner (reference sent to measurement back)."""
        self.cycle_last = latency_ns * 1e-9
        if self.cycle_last > self.cycle_max:
            self.cycle_max = self.cycle_last

    def mark_input(self, step: int) -> None:
        """Every input of step ``step`` is here (the timing trace's ``input_ns``)."""
        self.timing["input_ns"][step] = time.time_ns()

    def publish(self, channel: str, step: int, sample_time_ns: int, values, slip: int = 0) -> int:
        """Pack and put one message; returns its send time [ns].

        ``values`` in field order, fastest as a list of floats (``row.tolist()``).
        ``slip``: the soil's skipped periods at this step (the header's ``slip``).

        The step's send and put-done times go into the timing trace (when allocated
        and ``channel`` is the node's first output).
        """
        buf = self._buffers[channel]
        now = time.time_ns()
        self._layouts[channel].pack_into(buf, step, sample_time_ns, now, values, slip)
        box = self._mail_out.get(channel)
        if box is not None:
            box.write(step, buf)
        else:
            self.publishers[channel].put(bytes(buf))
        if self._t_send is not None and channel == self.outputs[0] and 0 <= step < len(self._t_send):
            self._t_send[step] = now
            self._t_done[step] = time.time_ns()
        if self.tap_publisher is not None and channel in self.outputs:
            self._to_tap(buf)
        return now

    def receive(self, channel: str, step: int, timeout: float | None = None) -> wire.Message:
        """The message of ``step`` on ``channel``, waiting at most ``timeout`` [s].

        Older messages (duplicates, out of order) are counted and dropped, never used
        as stale data; a newer one means the expected message was lost: counted, and
        the node fails with a SEQUENCE fault (the loop cannot be completed correctly
        without it). A step that comes again with other contents has a second writer
        (:class:`~rtdsst.safety.sequence.SequenceCounter`): a SEQUENCE fault naming the
        key. While it waits it keeps its heartbeat and watches its peers'.
        """
        if channel in self._mail_in:
            return self._receive_mailbox(channel, step, timeout)
        layout = self.layouts.channels[channel].layout
        inbox = self.inboxes[channel]
        seq = self.sequence[channel]
        limit = self.options.timeout if timeout is None else timeout
        data = inbox.get_nowait()  # hot path: no clock read when the message is already there
        end = None
        while True:
            if data is None:
                if end is None:
                    end = time.monotonic() + limit
                data = inbox.get(min(self._wait_slice_s, max(0.0, end - time.monotonic())))
            if data:
                if len(data) != layout.size and wire.unpack_header(data).type_id == wire.MessageType.PROBE:
                    data = inbox.get_nowait()
                    continue
                msg = layout.unpack(data)  # one struct call; a message that breaks the contract raises
                kind = seq.classify(msg.step, data)
                if kind is Arrival.CONFLICT:
                    raise self._second_writer(channel, msg.step)
                if msg.step < step or kind is Arrival.DUPLICATE or kind is Arrival.OLD:
                    data = inbox.get_nowait()
                    continue
                if msg.step > step:
                    self.counts["lost"] += msg.step - step
                    raise Fault(wire.AbortCause.SEQUENCE, f"{self.name}: {channel} message {step} lost "
                                f"(got {msg.step} next: lost, or another writer ahead of the loop on "
                                f"{self.keys.data(channel)})", step)
                if self.tap_publisher is not None:  # inputs too: a killed sender's last messages survive
                    self._to_tap(data)
                return msg
            data = None
            self._while_waiting(channel, step, end, limit)

    def _while_waiting(self, channel: str, step: int, end: float | None, limit: float) -> None:
        """A receive that waits: heartbeat (and the recorder's batch) kept, STOP, aborts, peers, its time limit."""
        self.poll_control()
        self.publish_status()
        if time.time_ns() >= self._tap_due_ns:
            self.flush_tap()
        self.check_safety()
        if self.stop_requested:
            raise NodeStopped(self.reason)
        if end is not None and time.monotonic() >= end:
            raise Fault(wire.AbortCause.PEER_LOST, f"{self.name}: no {channel} message {step} within {limit:g} s",
                        step)

    def latest(self, channel: str, max_step: int):
        """Newest message with step <= ``max_step`` already received, or ``None`` (no wait).

        Messages older than the newest one are dropped and counted as ``late`` by the
        caller's policy; newer ones stay queued for later, and are classified (sequence,
        second writer) when a later call takes them.
        """
        if channel in self._mail_in:
            return self._latest_mailbox(channel, max_step)
        inbox = self.inboxes[channel]
        layout = self.layouts.channels[channel].layout
        best = None
        keep = []
        seq = self.sequence[channel]
        while (data := inbox.get_nowait()) is not None:
            if not data:
                continue
            head = wire.unpack_header(data)
            if head.type_id == wire.MessageType.PROBE:
                continue
            if head.step > max_step:  # classified when taken: a later call sees it again
                keep.append(data)
                continue
            kind = seq.classify(head.step, data)
            if kind is Arrival.CONFLICT:
                for held in keep:
                    inbox.push_back(held)
                raise self._second_writer(channel, head.step)
            if kind is Arrival.DUPLICATE or kind is Arrival.OLD:
                continue
            best = layout.unpack(data)
            if self.tap_publisher is not None:
                self._to_tap(data)
        for data in keep:
            inbox.push_back(data)
        return best

    def _latest_mailbox(self, channel: str, max_step: int):
        """:meth:`latest` from the channel's mailbox: its newest message <= ``max_step``, if not taken before."""
        box = self._mailbox_in(channel)
        data = None if box is None else box.read(max_step)
        if data is None:
            return None
        head = wire.unpack_header(data)
        kind = self.sequence[channel].classify(head.step, data)
        if kind is Arrival.CONFLICT:
            raise self._second_writer(channel, head.step)
        if kind is Arrival.DUPLICATE or kind is Arrival.OLD:  # taken before
            return None
        if self.tap_publisher is not None:
            self._to_tap(data)
        return self.layouts.channels[channel].layout.unpack(data)

    def _receive_mailbox(self, channel: str, step: int, timeout: float | None):
        """:meth:`receive` from a mailbox: poll it until message ``step`` is there.

        The sample-clock emulator on the pipelined schedule (it waits for its command,
        so its result stays exact) and the soil's last measurement. It polls every
        eighth of a period and, as :meth:`receive` does while it waits, keeps its
        heartbeat and watches its peers, STOP and aborts.
        """
        limit = self.options.timeout if timeout is None else timeout
        poll_s = max(self.step_ns / 8e9, 20e-6)
        end = due = None
        while True:
            msg = self._latest_mailbox(channel, step)
            if msg is not None and msg.step == step:
                return msg
            now = time.monotonic()
            if end is None:
                end, due = now + limit, now + self._wait_slice_s
            if now >= due or now >= end:
                due = now + self._wait_slice_s
                self._while_waiting(channel, step, end, limit)
            time.sleep(poll_s)

    def _second_writer(self, channel: str, step: int) -> Fault:
        """The SEQUENCE fault of a loop key with two writers (a step that came twice, different)."""
        return Fault(wire.AbortCause.SEQUENCE,
                     f"{self.name}: a second writer on {self.keys.data(channel)}: {channel} step {step} came twice "
                     "with different contents (only its own node may publish on a loop key: another process on "
                     "the bus, see docs/security.md)", step)

    # --- control and status -----------------------------------------------------------
    def poll_control(self) -> None:
        """Note a control STOP (no wait)."""
        while (data := self.control.get_nowait()) is not None:
            if not data:
                continue
            msg = wire.CONTROL.unpack(data)
            if msg.values[0] == wire.ControlCode.STOP:
                self.request_stop("control STOP")

    def tick(self, steps: int) -> None:
        """Per-step bookkeeping: steps done, STOP requests, aborts, heartbeat and watchdog when due."""
        self.counts["steps"] = steps
        if self.abort_received is not None:
            self.check_safety()
        now = time.time_ns()
        if now >= self._tap_due_ns:
            self.flush_tap(now)
        if self.heartbeat.due(now):
            self.poll_control()
            self.publish_status(now=now)
            self.check_safety()
        if self.stop_requested:
            raise NodeStopped(self.reason)

    # --- faults -------------------------------------------------------------------------
    @staticmethod
    def _abort_text(msg: wire.Message) -> str:
        cause = wire.AbortCause(int(msg.values[0])) if int(msg.values[0]) in wire.AbortCause._value2member_map_ \
            else wire.AbortCause.UNKNOWN
        return f"{cause.name.lower().replace('_', ' ')} in {wire.node_name(int(msg.values[1]))}"

    def check_safety(self) -> None:
        """Raise :class:`Fault` if an abort arrived or a watched peer went silent."""
        msg = self.abort_received
        if msg is not None:
            code = int(msg.values[0])
            fault = Fault(wire.AbortCause(code) if code in wire.AbortCause._value2member_map_
                          else wire.AbortCause.UNKNOWN,
                          f"abort received: {self._abort_text(msg)}", int(msg.values[2]),
                          node=wire.node_name(int(msg.values[1])))
            fault.external = True
            raise fault
        self.read_heartbeats()
        lost = self.watchdog.silent()
        if lost is not None:
            name, silence = lost
            raise Fault(wire.AbortCause.PEER_LOST, f"{self.name}: no heartbeat from {name} for {silence:.2f} s "
                        f"(watchdog {self.watchdog.limit_s:g} s)", self.counts["steps"], node=name)

    def publish_abort(self, fault: Fault) -> None:
        """Announce a fault this node saw: the ``abort`` message and a JSON event (once)."""
        if self.abort_sent or self.abort_received is not None or getattr(fault, "external", False):
            return
        self.abort_sent = True
        node = fault.node or self.name
        try:
            self.abort_publisher.put(wire.ABORT.pack(max(fault.step, 0), 0, time.time_ns(),
                                                     (int(fault.cause), wire.node_index(node), fault.step)))
            self.event(f"{self.name}: {fault.describe()}", "error", fault.step)
        except Exception:  # a closed session must not hide the fault itself
            pass

    def event(self, message: str, level: str = "info", step: int = -1) -> None:
        """A text event (recorded in the MCAP's events channel, and kept for the node's file)."""
        record = {"message": message, "level": level, "step": int(step)}
        self.events_sent.append(dict(record, time_ns=time.time_ns()))
        self.event_publisher.put(json.dumps(record).encode())

    def publish_status(self, force: bool = False, now: int | None = None) -> None:
        """The heartbeat (this node's state and counters) when due, or now with ``force``."""
        c = self.counts
        self.heartbeat.beat(status_values(self.state, c["steps"], c["late"], c["lost"], c["held"], c["overruns"],
                                          self.cycle_last, self.cycle_max), c["steps"], force=force, now_ns=now)

    def stats(self) -> dict:
        """Counters for the run summary."""
        sequence = {ch: seq.counts() for ch, seq in self.sequence.items()}
        return dict(self.counts, state=wire.NodeState(self.state).name.lower(), reason=self.reason,
                    realtime=self.applied.as_dict() if getattr(self, "applied", None) is not None else None,
                    cycle_max_s=self.cycle_max, sequence=sequence,
                    duplicates=sum(c["duplicates"] for c in sequence.values()),
                    out_of_order=sum(c["out_of_order"] for c in sequence.values()),
                    threads=thread_names(), events=self.events_sent,
                    **({"pacer": self.pacer.stats(), "skipped": self.pacer.skipped} if self.pacer is not None else {}))


def thread_names() -> dict:
    """How many threads of each name this process runs (``/proc/self/task``; {} elsewhere).

    Every one of them shares the critical core with the loop: the node's JSON lists
    them, so that a new one (a library's watchdog, a pool) is seen, not guessed.
    """
    names: dict = {}
    try:
        for task in Path("/proc/self/task").iterdir():
            try:
                name = (task / "comm").read_text().strip()
            except OSError:  # the thread ended meanwhile
                continue
            names[name] = names.get(name, 0) + 1
    except OSError:
        return {}
    return dict(sorted(names.items()))
