"""The recorder process: every message of a run, from the bus to ``RUN_DIR/run.mcap``.

It never slows the loop: it only listens (no data outputs), on a core of its own
choosing, and its Zenoh callback does nothing but append ``(key, bytes, receive
time)`` to a deque. The calling thread drains the deque in batches and writes MCAP
(:class:`rtdsst.recording.RunWriter`).

Lifecycle (the handshake of :mod:`rtdsst.bridge.wire`):

1. subscribe to every message of the run (``wire.Keys.recorded``): with
   ``recorder.tap`` (default) the loop's data messages come in batches on the
   nodes' tap keys and are written as if received one by one (same bytes, same
   topics; log time = the message's send time); status ``WAITING`` every 20 ms;
2. ``READY`` once a probe was heard on every tap key of the loop nodes (without the
   tap: on every key of ``wire.NODE_INPUTS["recorder"]``);
3. ``RUNNING`` at control START (recorded with the rest);
4. stop at control STOP (after a short linger, and once each loop node's final
   status was heard or the node has gone quiet: STOP may overtake their last
   messages), SIGINT/SIGTERM, ``stop_event``, when no START came within ``start_timeout``, or
   when no data message arrived for ``timeout`` seconds after START; drain,
   close the file (index and footer), write ``recorder.json``;
5. only then publish the last status (``DONE``, or ``STOPPED`` / ``FAILED``), so
   ``rtdsst-up`` can wait for it to know the file is complete.

If the process is killed instead, ``run.mcap`` has no footer; :func:`read_run`
recovers every chunk on disk. The recorder writes a chunk at least every
``flush_interval`` seconds, which bounds what a kill loses.

Probes are counted, not recorded. Any key ``rtdsst/<run>/node/<name>/event``
carrying UTF-8 text (or JSON ``{"message", "level", "step"}``) goes to the events
channel ``rtdsst/<run>/events``.
"""

from __future__ import annotations

import collections
import json
import struct
import sys
import threading
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from rtdsst.bridge import wire
from rtdsst.errors import OutputError
from rtdsst.nodes.session import (
    ExitCode,
    Heartbeat,
    StopSignals,
    close_session,
    open_session,
    side_bus,
    side_publisher_options,
    status_values,
)
from rtdsst.recording import RunWriter
from rtdsst.recording.schemas import EVENT_LEVELS

RUN_FILE = "run.mcap"
REPORT_FILE = "recorder.json"
#: The recorder's heartbeat until START (READY is seen at once); after it, every
#: ``safety.heartbeat_period`` like every process: each heartbeat wakes all three
#: loop processes on the critical core.
HANDSHAKE_STATUS_PERIOD_S = 0.02
IDLE_SLEEP_S = 0.002
STOP_LINGER_S = 0.2
#: Linger after STOP once a fault was announced: rtdsst-up sends STOP only after the
#: loop nodes reached their safe state and exited, so their messages are already sent.
ABORT_LINGER_S = 0.05
#: Sent is not received: STOP comes straight from rtdsst-up while a loaded recorder may
#: still be behind on a loop node's last messages (its ramp-down, its last tap). After
#: the linger it waits until each loop node's final status was heard (a node publishes
#: it last, on the same route, so everything before it is here) or the node was silent
#: this long (killed: nothing more is coming), at most ``STOP_WAIT_MAX_S``.
STOP_QUIET_S = 0.3
STOP_WAIT_MAX_S = 5.0
_FINAL_STATES = (wire.NodeState.DONE, wire.NodeState.STOPPED, wire.NodeState.FAILED)
#: ``rtdsst node recorder`` writes a chunk at least this often: a SIGKILL loses at most this much.
NODE_FLUSH_INTERVAL_S = 0.1

_PREFIX = struct.Struct("<HH")  # version, type_id
_STEP = struct.Struct("<Q")
_SEND = struct.Struct("<q")  # send_time_ns at offset 24


@dataclass
class RecorderReport:
    """What the recorder did, returned by :func:`run_recorder` and saved as ``recorder.json``.

    Attributes
    ----------
    path : str
        The run file.
    state : str
        Final node state: done, stopped or failed.
    reason : str
        Why it stopped (control STOP, a signal, idle, an error).
    messages : dict
        Messages recorded per topic (key expression).
    probes, malformed, lost : dict
        Per key: probes heard (not recorded), payloads that were not valid wire
        messages (kept raw), and gaps in step numbers on the data topics.
    events : int
        Text events written.
    max_lag_s : float
        Largest delay from receipt to hand-over to the MCAP writer [s].
    max_status_gap_s : float
        Longest time between two of the recorder's own heartbeats once the test ran [s]:
        the loop nodes stop the test when it exceeds their watchdog (``safety``). A gap
        near the watchdog with short iterations points at scheduling (the recorder runs
        off the critical core, at nice 10), a long iteration at the recorder's own work.
    max_iteration_s : float
        Longest pass of the recorder's loop (drain, write, flush, heartbeat) [s].
    """

    path: str
    state: str = "failed"
    reason: str = ""
    messages: dict = field(default_factory=dict)
    probes: dict = field(default_factory=dict)
    malformed: dict = field(default_factory=dict)
    lost: dict = field(default_factory=dict)
    events: int = 0
    max_lag_s: float = 0.0
    max_status_gap_s: float = 0.0
    max_iteration_s: float = 0.0

    def summary_text(self) -> str:
        """One line per topic, for the console."""
        lines = [f"recorder: {self.state} ({self.reason}); {self.path}"]
        for topic, n in sorted(self.messages.items()):
            extra = f", {self.lost[topic]} lost" if self.lost.get(topic) else ""
            lines.append(f"  {topic}: {n} messages{extra}")
        return "\n".join(lines)


class _Recorder:
    """State of one recording: the queue, the writer, the handshake and the counters."""

    def __init__(self, config: Any, run_dir: Path, argv, flush_interval: float):
        self.keys = wire.Keys(config.zenoh.run_id)
        self.run_dir = Path(run_dir)
        self.queue: collections.deque = collections.deque()
        self.writer = RunWriter(
            self.run_dir / RUN_FILE,
            compression=config.recorder.compression,
            chunk_size=config.recorder.chunk_size,
            events_topic=f"{wire.PREFIX}/{self.keys.run}/events",
        )
        self.writer.write_run_metadata(config, self.keys.run, time.time_ns(), argv)
        self.report = RecorderReport(path=str(self.writer.path))
        self.flush_interval = flush_interval
        self.status_period = float(config.safety.heartbeat_period)
        self.state = wire.NodeState.WAITING
        self.tap = bool(config.recorder.tap)
        self.table_node = table = config.table.link.node  # the emulator, or the link to a lab's table
        data_keys = [self.keys.data(ch) for ch in wire.NODE_INPUTS["recorder"]]
        if self.tap:  # key of a tap -> the data key of each message type it carries
            self.inputs = {self.keys.tap(wire.publisher(ch, table)): False for ch in wire.NODE_INPUTS["recorder"]}
            self.tapped = {int(wire.CHANNELS[ch].layout.type_id): self.keys.data(ch)
                           for ch in wire.NODE_INPUTS["recorder"]}
        else:
            self.inputs = {key: False for key in data_keys}
        self.next_step: dict[str, int] = {key: 0 for key in data_keys}
        self.n_steps = 0
        self.last_data_step = -1
        self.stop_at: float | None = None
        self.stop_by: float | None = None  # the latest the STOP wait may last
        self.aborted = False
        # loop node -> monotonic time of its last message; the ones whose final status came
        self.loop_nodes = tuple(dict.fromkeys(wire.publisher(ch, table) for ch in wire.NODE_INPUTS["recorder"]))
        self.heard_at = {name: 0.0 for name in self.loop_nodes}
        self.finished: set[str] = set()
        self.last_data_at = time.monotonic()
        self.status_prefix = f"{wire.PREFIX}/{self.keys.run}/node/"

    # Runs on Zenoh's thread: append only.
    def callback(self, sample) -> None:
        self.queue.append((str(sample.key_expr), sample.payload.to_bytes(), time.time_ns()))

    def drain(self, max_batch: int = 20_000) -> int:
        """Hand queued messages (at most ``max_batch``) to the writer; returns how many."""
        n = 0
        oldest_ns = self.queue[0][2] if self.queue else 0
        pop = self.queue.popleft
        while self.queue and n < max_batch:
            key, data, t_ns = pop()
            self._handle(key, data, t_ns)
            n += 1
        if n:
            self.report.max_lag_s = max(self.report.max_lag_s, (time.time_ns() - oldest_ns) * 1e-9)
        return n

    def drain_all(self) -> None:
        while self.drain():
            pass

    def _handle(self, key: str, data: bytes, t_ns: int) -> None:
        if key.startswith(self.status_prefix):
            self._heard(key, data)
            if key.endswith("/event"):
                self._event(key, data, t_ns)
                return
        elif key == self.keys.ramp:
            self.heard_at[wire.publisher("ramp", self.table_node)] = time.monotonic()
        if (self.tap and key in self.inputs and len(data) >= 4
                and _PREFIX.unpack_from(data)[1] != wire.MessageType.PROBE):
            self._batch(key, data, t_ns)
            return
        type_id = _PREFIX.unpack_from(data)[1] if len(data) >= 4 else -1
        if type_id == wire.MessageType.PROBE:
            self.report.probes[key] = self.report.probes.get(key, 0) + 1
            if key in self.inputs:
                self.inputs[key] = True
                if self.state == wire.NodeState.WAITING and all(self.inputs.values()):
                    self.state = wire.NodeState.READY
                    self.writer.log_event("handshake: a probe heard on every data key", time_ns=t_ns)
            return
        if not self.writer.write_wire(key, data, t_ns):
            if self.writer.malformed[key] == 1:
                self.writer.log_event(f"{key}: a payload that is not a valid wire message (kept raw)", "warning")
            return
        if key in self.next_step:
            step = _STEP.unpack_from(data, 8)[0]
            expected = self.next_step[key]
            if step > expected:
                self.report.lost[key] = self.report.lost.get(key, 0) + step - expected
            self.next_step[key] = max(expected, step + 1)
            self.last_data_at = time.monotonic()
            if key == self.keys.measurement:
                self.last_data_step = max(self.last_data_step, step)
        elif key == self.keys.control and type_id == wire.MessageType.CONTROL:
            self._control(data, t_ns)
        elif key == self.keys.abort and type_id == wire.MessageType.ABORT:
            self.aborted = True

    def _heard(self, key: str, data: bytes) -> None:
        """A message under ``node/<name>/``: when a loop node was last heard, and whether it finished."""
        name, _, tail = key[len(self.status_prefix):].partition("/")
        if name not in self.heard_at:
            return
        self.heard_at[name] = time.monotonic()
        if tail == "status" and len(data) == wire.STATUS.size:
            try:
                state = int(wire.STATUS.unpack(data).values[0])
            except wire.WireError:
                return
            if state in _FINAL_STATES:
                self.finished.add(name)

    def stop_due(self, now: float) -> bool:
        """Whether a requested stop may happen now: past the linger, and nothing more to wait for."""
        if self.stop_at is None or now < self.stop_at:
            return False
        if self.stop_by is None or now >= self.stop_by:
            return True
        return all(name in self.finished or now - self.heard_at[name] >= STOP_QUIET_S for name in self.loop_nodes)

    def _batch(self, key: str, data: bytes, t_ns: int) -> None:
        """A tap batch: each message to its data topic, logged at its own send time.

        Every data message comes twice (in its sender's and its receiver's tap);
        each tap is in step order, so a step below the next one expected is a copy.
        """
        try:
            messages = wire.split_batch(data)
        except wire.WireError as exc:
            self.writer.write_wire(key, data, t_ns)  # kept raw, counted as malformed
            self.writer.log_event(f"{key}: {exc} (kept raw)", "warning", time_ns=t_ns)
            return
        for msg in messages:
            type_id = _PREFIX.unpack_from(msg)[1]
            topic = self.tapped.get(type_id)
            if topic is None:
                self.writer.write_wire(key, msg, t_ns)
                continue
            if _STEP.unpack_from(msg, 8)[0] < self.next_step[topic]:
                continue  # already recorded from the other tap (its sender's or its receiver's)
            self._handle(topic, msg, _SEND.unpack_from(msg, 24)[0])

    def _control(self, data: bytes, t_ns: int) -> None:
        message = wire.CONTROL.unpack(data)
        code = int(message.values[0])
        if code == wire.ControlCode.START:
            if self.state == wire.NodeState.RUNNING:
                return  # rtdsst-up repeats START until every node runs: log it once
            self.n_steps = int(message.values[1])
            self.state = wire.NodeState.RUNNING
            self.last_data_at = time.monotonic()
            self.writer.log_event(f"control START: {self.n_steps} steps, t0 = {message.sample_time_ns} ns",
                                  time_ns=t_ns)
        elif code == wire.ControlCode.STOP:
            self.writer.log_event("control STOP", time_ns=t_ns)
            self.request_stop("control STOP", linger=ABORT_LINGER_S if self.aborted else STOP_LINGER_S, settle=True)

    def _event(self, key: str, data: bytes, t_ns: int) -> None:
        source = key[len(self.status_prefix) :].split("/")[0]
        text = data.decode("utf-8", errors="replace")
        level, step = "info", -1
        try:
            record = json.loads(text)
        except ValueError:
            record = None
        if isinstance(record, dict) and "message" in record:
            text = str(record["message"])
            level = record.get("level", "info") if record.get("level") in EVENT_LEVELS else "info"
            try:
                step = int(record.get("step", -1))
            except (TypeError, ValueError):
                step = -1
        self.writer.log_event(text, level=level, source=source, step=step, time_ns=t_ns)

    def request_stop(self, reason: str, linger: float = 0.0, settle: bool = False) -> None:
        """Stop after ``linger`` s; with ``settle`` also wait for the loop nodes' last messages."""
        if self.stop_at is None:
            self.report.reason = reason
            self.stop_at = time.monotonic() + linger
            if settle:
                self.stop_by = self.stop_at + STOP_WAIT_MAX_S

    def status_values(self) -> tuple:
        lost = sum(self.report.lost.values())
        return status_values(self.state, self.last_data_step + 1, lost=lost, cycle_max=self.report.max_lag_s)

    def final_state(self) -> wire.NodeState:
        if self.report.reason == "handshake timeout":  # the run never started: a failure
            return wire.NodeState.FAILED
        if self.report.reason == "control STOP" and self.n_steps and self.last_data_step + 1 >= self.n_steps:
            return wire.NodeState.DONE
        return wire.NodeState.STOPPED

    def close(self, state: wire.NodeState) -> RecorderReport:
        """Drain, close the file, write ``recorder.json``; returns the report."""
        self.drain_all()
        self.state = state
        self.report.state = wire.NodeState(state).name.lower()
        level = "error" if state == wire.NodeState.FAILED else "info"
        self.writer.log_event(f"recorder {self.report.state}: {self.report.reason}", level)
        self.report.messages = dict(self.writer.counts)
        self.report.malformed = dict(self.writer.malformed)
        self.report.events = self.writer.n_events
        self.writer.close({"state": self.report.state, "reason": self.report.reason,
                           "lost": json.dumps(self.report.lost)})
        try:
            (self.run_dir / REPORT_FILE).write_text(json.dumps(asdict(self.report), indent=2, sort_keys=True) + "\n")
        except OSError as exc:
            raise OutputError(f"cannot write {self.run_dir / REPORT_FILE}: {exc.strerror or exc}") from None
        return self.report


def run_recorder(
    config: Any,
    run_dir: str | Path,
    *,
    profile: str | None = None,
    connect: list[str] | tuple[str, ...] | None = None,
    listen: list[str] | tuple[str, ...] | None = None,
    timeout: float | None = 20.0,
    start_timeout: float | None = 300.0,
    flush_interval: float = 1.0,
    stop_event: threading.Event | None = None,
    argv: list[str] | None = None,
    off_critical: bool = False,
) -> RecorderReport:
    """Record every message of run ``config.zenoh.run_id`` to ``run_dir/run.mcap`` until told to stop.

    Parameters
    ----------
    config : rtdsst.config.TestConfig
        The test description (run id, recorder compression and chunk size); stored
        whole in the file's metadata.
    run_dir : path
        Output folder (created); gets ``run.mcap`` and ``recorder.json``.
    profile : str, optional
        Zenoh profile; default ``config.zenoh.profile``.
    connect, listen : list of str, optional
        Endpoints replacing the profile's (``rtdsst-up``'s rendezvous).
    timeout : float or None
        Longest wait [s] for a data message once START was seen (then it stops
        with reason ``idle``); None: wait forever.
    start_timeout : float or None
        Longest wait [s] for the handshake and START (the other nodes may still
        be building their models); None: wait forever.
    flush_interval : float
        Write the chunk in progress at least this often [s] (bounds what a kill loses).
    stop_event : threading.Event, optional
        Set it to stop the recorder from another thread (tests, embedding).
    argv : list of str, optional
        Command line to record; default ``sys.argv``.
    off_critical : bool
        Move this process (Zenoh's threads included) off the critical core with a
        raised nice value (:func:`rtdsst.rt.settings.apply_off_critical`); the
        ``rtdsst node recorder`` process does, tests do not.

    Returns
    -------
    RecorderReport
        Messages per topic, probes, lost steps, final state and reason.

    Notes
    -----
    SIGINT and SIGTERM stop it cleanly when it runs in the main thread.
    """
    recorder = _Recorder(config, Path(run_dir), argv, flush_interval)
    stop_event = stop_event or threading.Event()
    # The handlers stay until the file is closed: a second SIGTERM must not cut the recording.
    signals = StopSignals(recorder.request_stop)
    session = heartbeat = None
    subscribers = []
    state = wire.NodeState.FAILED
    failed = False
    try:
        session = open_session(profile or config.zenoh.profile, listen=listen, connect=connect,
                               zenoh_threads=config.realtime.zenoh_threads)
        if off_critical:  # after open: Zenoh's threads exist and are moved too
            from rtdsst.loop.schedule import clock_schedule
            from rtdsst.rt.settings import apply_off_critical

            apply_off_critical(config.realtime, "recorder", schedule=clock_schedule(config))
        recorded = recorder.keys.recorded(recorder.tap)
        subscribers = [session.declare_subscriber(key, recorder.callback) for key in recorded]
        # the recorder's period changes at START (HANDSHAKE_STATUS_PERIOD_S before): _loop paces it
        heartbeat = Heartbeat(session.declare_publisher(recorder.keys.status("recorder"), **side_publisher_options()),
                              0.0)
        recorder.writer.log_event(f"recorder subscribed to {', '.join(recorded)}")
        _loop(recorder, heartbeat, stop_event, timeout, start_timeout, flush_interval)
        state = recorder.final_state()
    except OSError as exc:
        recorder.report.reason = f"error: {exc}"
        failed = True
        if isinstance(exc, OutputError):
            raise
        raise OutputError(f"{recorder.writer.path}: cannot write the run file ({exc.strerror or exc})") from None
    except BaseException as exc:
        recorder.report.reason = f"error: {exc!r}"
        failed = True
        raise
    finally:
        try:
            report = recorder.close(state)
        except Exception:
            if not failed:  # else the first error is the one to report
                raise
        finally:
            if heartbeat is not None:  # the last status: the file is complete
                try:
                    heartbeat.beat(recorder.status_values(), recorder.last_data_step + 1, force=True)
                except Exception:  # closing must not mask the recorder's own error
                    pass
            close_session(session, subscribers)
            signals.restore()  # only now: the file is closed
    return report


def _loop(recorder: _Recorder, heartbeat: Heartbeat, stop_event: threading.Event, timeout, start_timeout,
          flush_interval: float) -> None:
    begin = time.monotonic()
    next_status = next_flush = 0.0
    last_status = None  # monotonic time of the last heartbeat once RUNNING
    report = recorder.report
    now = begin
    while True:
        previous, now = now, time.monotonic()
        report.max_iteration_s = max(report.max_iteration_s, now - previous)
        if not recorder.drain():
            time.sleep(IDLE_SLEEP_S)  # releases the GIL for Zenoh's callback thread
        if stop_event.is_set():
            recorder.request_stop("stop requested")
        if recorder.stop_at is None:
            waiting = recorder.state in (wire.NodeState.WAITING, wire.NodeState.READY)
            if waiting and start_timeout is not None and now - begin > start_timeout:
                missing = [k for k, heard in recorder.inputs.items() if not heard]
                recorder.writer.log_event(
                    f"no START within {start_timeout:g} s" + (f"; no probe on {', '.join(missing)}" if missing else ""),
                    "error",
                )
                recorder.request_stop("handshake timeout")
            elif not waiting and timeout is not None and now - recorder.last_data_at > timeout:
                recorder.writer.log_event(f"no data message for {timeout:g} s after START", "warning")
                recorder.request_stop("idle")
        if recorder.stop_due(now):
            return
        if now >= next_status:
            running = recorder.state == wire.NodeState.RUNNING
            next_status = now + (recorder.status_period if running else HANDSHAKE_STATUS_PERIOD_S)
            heartbeat.beat(recorder.status_values(), recorder.last_data_step + 1, force=True)
            if running:
                if last_status is not None:
                    report.max_status_gap_s = max(report.max_status_gap_s, now - last_status)
                last_status = now
        if now >= next_flush:
            next_flush = now + flush_interval
            recorder.writer.flush()


def run_node(options) -> int:
    """Entry of ``rtdsst node recorder`` (:class:`rtdsst.nodes.runtime.NodeOptions`); exit code.

    Records to ``options.out_dir`` (default ``runs/<run_id>``), prints the messages
    per topic on stderr, returns 0 when stopped cleanly, 1 otherwise.
    """
    out_dir = options.out_dir if options.out_dir is not None else Path("runs") / options.config.zenoh.run_id
    # the mesh: the recorder is on its side bus only
    profile, listen, connect = side_bus(options) or (options.profile, getattr(options, "listen", None),
                                                     options.connect)
    report = run_recorder(
        options.config,
        out_dir,
        profile=profile,
        connect=list(connect) if connect else None,
        listen=list(listen) if listen else None,
        timeout=options.timeout,
        start_timeout=getattr(options, "start_timeout", 300.0),
        flush_interval=NODE_FLUSH_INTERVAL_S,
        off_critical=True,
    )
    print(report.summary_text(), file=sys.stderr, flush=True)
    return int(ExitCode.OK if report.state in ("done", "stopped") else ExitCode.FAULT)


def main(argv: list[str] | None = None) -> int:
    """``python -m rtdsst.nodes.recorder RUN_DIR [CONFIG.toml] [--connect EP]``: a minimal launcher.

    ``rtdsst node recorder`` (the CLI) is the usual way; this one is for tests and
    for running a recorder by hand.
    """
    import argparse

    from rtdsst.config import load_config

    parser = argparse.ArgumentParser(prog="python -m rtdsst.nodes.recorder")
    parser.add_argument("run_dir")
    parser.add_argument("config", nargs="?", default=None)
    parser.add_argument("--connect", action="append", default=None)
    parser.add_argument("--listen", action="append", default=None)
    parser.add_argument("--profile", default=None)
    parser.add_argument("--run-id", default=None)
    parser.add_argument("--timeout", type=float, default=20.0)
    parser.add_argument("--start-timeout", type=float, default=300.0)
    parser.add_argument("--flush-interval", type=float, default=1.0)
    args = parser.parse_args(argv)
    config = load_config(args.config)
    if args.run_id:
        from rtdsst.config import replace_in

        config = replace_in(config, "zenoh.run_id", args.run_id)
    from rtdsst.config.run_id import require_run_id

    config = require_run_id(config, "python -m rtdsst.nodes.recorder")
    report = run_recorder(
        config, args.run_dir, profile=args.profile, connect=args.connect, listen=args.listen,
        timeout=args.timeout, start_timeout=args.start_timeout, flush_interval=args.flush_interval,
        argv=sys.argv if argv is None else argv,
    )
    print(report.summary_text(), file=sys.stderr, flush=True)
    return int(ExitCode.OK if report.state in ("done", "stopped") else ExitCode.FAULT)


if __name__ == "__main__":
    sys.exit(main())
