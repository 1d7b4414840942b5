"""The live-view process: subscribe to a run's keys, serve them to Foxglove over WebSocket.

:func:`serve` opens a Zenoh session, subscribes to what the recorder subscribes
to (``wire.Keys.recorded``: the loop nodes' taps, heartbeats, control, abort,
ramp, events) and feeds a :class:`~rtdsst.live.view.LiveView`, whose channels a
Foxglove SDK WebSocket server (the Foxglove WebSocket protocol) serves to any
viewer that connects: Foxglove opens ``ws://127.0.0.1:PORT`` with no plug-in.

Off the real-time path, like the recorder: it declares no publisher at all (the
server advertises no client-publish capability either, so a viewer cannot write
to the bus through it), takes the loop's data from the taps (a batch every 50 ms
per node, never one delivery per message), and runs off the critical core at a
raised nice value (:func:`rtdsst.rt.settings.apply_off_critical`). Its Zenoh
callback only appends to a queue; one thread drains it. On the bus it is a client of
rtdsst-up's read-only watch endpoint, on the side bus, where the taps are the only way
the loop's data comes (the data keys stay on the loop's own bus); the side bus's queued
links drop what a stopped live view does not take (docs/recording.md).
:func:`follow` reads the run file instead and opens no Zenoh session.
"""

from __future__ import annotations

import ipaddress
import queue
import signal
import sys
import threading
import time
from dataclasses import dataclass, field

#: Nice value of the live view: above the recorder's (10); it is the least important process.
LIVE_NICE = 15
#: After the run's end (a control STOP, rtdsst-up's final heartbeat), keep serving this long [s]:
#: the last heartbeats and events still come.
STOP_LINGER_S = 1.0
#: Stop when the bus has been silent this long [s] after the first message (a run whose
#: processes were all killed sends no STOP); before any message it waits (models may build).
IDLE_TIMEOUT_S = 10.0
_WAIT_S = 0.2  # longest sleep of the drain loop when nothing comes (signals are handled between)
#: ``--follow``: how often the run file is read for what its recorder flushed [s].
FOLLOW_POLL_S = 0.1
#: ``--follow``: a channel first named by the file is advertised this long before its messages [s].
ADVERTISE_GRACE_S = 0.25
#: Messages held for each viewer [count]: a viewer that falls further behind loses the oldest.
#: About 5 s of the loop's three channels at 1 kHz with the heartbeats (a few MB): the file
#: comes in bursts of a poll's records, and the SDK's default (1024) dropped some of every
#: burst for a viewer slowed by a loaded machine.
VIEWER_BACKLOG = 16384


@dataclass
class LiveReport:
    """What one live view served: messages per topic, dropped payloads, why it stopped.

    Attributes
    ----------
    port : int
        The WebSocket port it served on.
    reason : str
        Why it stopped.
    counts : dict
        Messages served, per topic.
    dropped : int
        Malformed payloads dropped.
    cpu_s : float
        The process's CPU time (all threads) when it stopped [s].
    wall_s : float
        How long it served [s].
    """

    port: int
    reason: str = ""
    counts: dict = field(default_factory=dict)
    dropped: int = 0
    cpu_s: float = 0.0
    wall_s: float = 0.0

    def closed(self, view, began: float) -> LiveReport:
        """The report once serving ended: ``view``'s counts, the CPU and wall time since ``began``."""
        self.counts, self.dropped = dict(view.counts), view.dropped
        self.cpu_s, self.wall_s = time.process_time(), time.monotonic() - began
        return self

    def summary_text(self) -> str:
        total = sum(self.counts.values())
        return (f"rtdsst live: stopped ({self.reason}); served {total} messages on {len(self.counts)} topics"
                + (f", {self.dropped} malformed dropped" if self.dropped else "")
                + f"; {self.cpu_s:.2f} s CPU in {self.wall_s:.1f} s")


def is_loopback(host: str) -> bool:
    """Whether ``host`` names the loopback interface only."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def serve(config, *, run_id: str, connect=None, listen=None, profile: str = "watch", host: str = "127.0.0.1",
          port: int = 8765, linger: float = STOP_LINGER_S, idle_timeout: float | None = IDLE_TIMEOUT_S,
          stop_event: threading.Event | None = None, off_critical: bool = True, on_ready=None) -> LiveReport:
    """Serve run ``run_id`` to Foxglove viewers until the run stops (see the module notes).

    Parameters
    ----------
    config : rtdsst.config.TestConfig
        The test description: its ``realtime`` section says which core to avoid and
        Zenoh's threads, ``recorder.tap`` where the loop's data is, ``loop.rate`` dt.
    run_id : str
        The run to watch.
    connect, listen : list of str, optional
        Zenoh endpoints replacing the profile's (``rtdsst-up``'s watch endpoint).
    profile : str
        Zenoh profile (``watch``: a client of rtdsst-up's read-only watch endpoint, ``--endpoint``).
    host, port : str, int
        Where the WebSocket server listens (port 0: any free port).
    linger : float
        Keep serving this long after the run's end [s] (a control STOP, or rtdsst-up's
        heartbeat in a final state).
    idle_timeout : float or None
        Stop when nothing was heard for this long [s] once something was; None: never.
    stop_event : threading.Event, optional
        Set it to stop (tests, embedding); SIGINT and SIGTERM stop it in the main thread.
    off_critical : bool
        Move the process off the critical core at nice :data:`LIVE_NICE`.
    on_ready : callable, optional
        Called with the server's port once it serves and is subscribed.

    Returns
    -------
    LiveReport
        What was served and why serving stopped.
    """
    import foxglove
    import zenoh

    from rtdsst.bridge import wire
    from rtdsst.bridge.zenoh_config import load_zenoh_config, set_zenoh_threads
    from rtdsst.live.view import LiveView

    keys = wire.Keys(run_id)
    inbox: queue.SimpleQueue = queue.SimpleQueue()
    stop_event = stop_event or threading.Event()
    restore = _stop_on_signals(stop_event)
    context = foxglove.Context()
    server = session = None
    try:
        # the channels exist before the server: a viewer that connects at once is advertised them
        # together; one advertised while it connects can answer its subscription with "unknown channel"
        view = LiveView(context, run_id, config.loop.period_ns, config.structure.n_dofs)
        server = foxglove.start_server(name=f"rtdsst run {run_id}", host=host, port=port, context=context,
                                       message_backlog_size=VIEWER_BACKLOG)
        report = LiveReport(port=server.port)
        set_zenoh_threads(config.realtime.zenoh_threads)
        session = zenoh.open(load_zenoh_config(profile, listen=listen, connect=connect))
        if off_critical:  # after the server and the session: their threads exist and are moved too
            from rtdsst.rt.settings import apply_off_critical

            apply_off_critical(config.realtime, "live view", nice=LIVE_NICE)

        def heard(sample) -> None:  # Zenoh's thread: append only
            inbox.put((str(sample.key_expr), sample.payload.to_bytes(), time.time_ns()))

        subscribers = [session.declare_subscriber(key, heard) for key in keys.recorded(bool(config.recorder.tap))]
        if on_ready is not None:
            on_ready(server.port)
        began = time.monotonic()
        report.reason = _drain(view, inbox, stop_event, linger, idle_timeout)
        for subscriber in subscribers:
            subscriber.undeclare()
        return report.closed(view, began)
    finally:
        _restore(restore)
        if session is not None:
            session.close()
        if server is not None:
            server.stop()


def follow(config, *, path, host: str = "127.0.0.1", port: int = 8765, linger: float = STOP_LINGER_S,
           poll_s: float = FOLLOW_POLL_S, stop_event: threading.Event | None = None, off_critical: bool = True,
           on_ready=None) -> LiveReport:
    """Serve a run file to Foxglove viewers as its recorder writes it, until the recorder closes it.

    The other way to watch a test: no Zenoh session at all, so nothing the viewer or this
    process does can reach the loop; the run is seen as the recorder flushes it (every
    0.1 s in ``rtdsst node recorder``), a little later than on the bus.

    Parameters
    ----------
    config : rtdsst.config.TestConfig
        Its ``realtime`` section says which core to avoid.
    path : path
        The ``run.mcap`` being written (it may not exist yet).
    host, port : str, int
        Where the WebSocket server listens (port 0: any free port).
    linger : float
        Keep serving this long after the file's footer [s].
    stop_event : threading.Event, optional
        Set it to stop; SIGINT and SIGTERM stop it in the main thread.
    off_critical : bool
        Move the process off the critical core at nice :data:`LIVE_NICE`.
    on_ready : callable, optional
        Called with the server's port once it serves.
    poll_s : float
        How often the file is read for new records [s].

    Returns
    -------
    LiveReport
        What was served and why serving stopped.
    """
    import foxglove
    from mcap.records import Message

    from rtdsst.live.view import FileMirror
    from rtdsst.recording.salvage import Follow

    stop_event = stop_event or threading.Event()
    restore = _stop_on_signals(stop_event)
    server = None
    try:
        context = foxglove.Context()
        mirror, scan = FileMirror(context), Follow(path)  # its channels before the server, as in serve()
        server = foxglove.start_server(name=f"rtdsst {path}", host=host, port=port, context=context,
                                       message_backlog_size=VIEWER_BACKLOG)
        report = LiveReport(port=server.port)
        if off_critical:
            from rtdsst.rt.settings import apply_off_critical

            apply_off_critical(config.realtime, "live view", nice=LIVE_NICE)
        if on_ready is not None:
            on_ready(server.port)
        began = time.monotonic()
        closed_at = None
        while True:
            records, known = list(scan.poll()), mirror.new_channels
            for record in records:
                if type(record) is not Message:
                    mirror.add(record)
            if mirror.new_channels != known:  # advertised just now: let viewers subscribe before its messages
                stop_event.wait(ADVERTISE_GRACE_S)
            for record in records:
                if type(record) is Message:
                    mirror.add(record)
            now = time.monotonic()
            if scan.footer and closed_at is None:
                closed_at = now
            if closed_at is not None and now - closed_at >= linger:
                report.reason = "the run file was closed"
                break
            if stop_event.wait(poll_s):
                report.reason = "stop requested"
                break
        return report.closed(mirror, began)
    finally:
        _restore(restore)
        if server is not None:
            server.stop()


def _drain(view, inbox: queue.SimpleQueue, stop_event: threading.Event, linger: float,
           idle_timeout: float | None) -> str:
    """Feed the view until a stop; returns why it stopped."""
    last_heard = None  # the idle timeout counts from the first message
    stop_at = None
    while True:
        try:
            item = inbox.get(timeout=_WAIT_S)
        except queue.Empty:
            item = None
        now = time.monotonic()
        while item is not None:
            view.handle(*item)
            last_heard = now
            try:
                item = inbox.get_nowait()
            except queue.Empty:
                item = None
        if stop_event.is_set():
            return "stop requested"
        if view.stop_seen and stop_at is None:
            stop_at = now + linger
        if stop_at is not None and now >= stop_at:
            return "the run ended"
        if idle_timeout is not None and last_heard is not None and now - last_heard > idle_timeout:
            return f"nothing heard for {idle_timeout:g} s"


def _stop_on_signals(stop_event: threading.Event) -> dict:
    if threading.current_thread() is not threading.main_thread():
        return {}

    def handler(signum, _frame):
        stop_event.set()

    return {sig: signal.signal(sig, handler) for sig in (signal.SIGINT, signal.SIGTERM)}


def _restore(previous: dict) -> None:
    for sig, old in previous.items():
        signal.signal(sig, old)


def main(argv: list[str] | None = None) -> int:
    """``python -m rtdsst.live --run-id ID --connect ENDPOINT [--port P]`` (or ``--follow RUN_MCAP``); exit code.

    Parameters
    ----------
    argv : list of str or None
        The command's arguments; None: ``sys.argv[1:]``.

    Returns
    -------
    int
        Exit code: 0 once serving stopped; 2 for bad input, a missing ``foxglove-sdk``
        or an address it cannot serve on.
    """
    import argparse

    parser = argparse.ArgumentParser(
        prog="python -m rtdsst.live",
        description="Serve a running test to Foxglove (Foxglove WebSocket protocol): open "
                    "ws://HOST:PORT in Foxglove, and import rtdsst/recording/foxglove_layout.json for the "
                    "standard panels. Read-only and off the real-time path: it reads the run file as the "
                    "recorder writes it (--follow, what rtdsst-up --live starts: no Zenoh session), or listens "
                    "to the bus as a client of rtdsst-up's read-only watch endpoint (--run-id, --connect: "
                    "rtdsst-up --endpoint; docs/security.md).",
    )
    parser.add_argument("--run-id", help="the run to watch on the bus (rtdsst-up prints it at start); with "
                        "--connect to rtdsst-up's --endpoint")
    parser.add_argument("--follow", metavar="RUN_MCAP", default=None,
                        help="instead of the bus: serve RUN_DIR/run.mcap as the recorder writes it "
                             "(rtdsst-up --live; no Zenoh session at all; about 0.1 s later than the bus)")
    parser.add_argument("--connect", action="append", default=None, metavar="ENDPOINT",
                        help="Zenoh endpoint to join, e.g. tcp/127.0.0.1:7447 (rtdsst-up --endpoint); repeatable")
    parser.add_argument("--listen", action="append", default=None, metavar="ENDPOINT",
                        help="Zenoh endpoint to listen on (default: the profile's)")
    parser.add_argument("--profile", default="watch",
                        help="Zenoh profile: watch (default: a client of rtdsst-up's read-only --endpoint), local, "
                             "mesh, multihost or a file")
    parser.add_argument("--config", default=None,
                        help="the run's test description: TOML, or the run directory's config.json "
                             "(default: the built-in one)")
    parser.add_argument("--host", default="127.0.0.1", help="address the viewer connects to (default 127.0.0.1)")
    parser.add_argument("--port", type=int, default=8765, help="WebSocket port (default 8765; 0: any free port)")
    parser.add_argument("--linger", type=float, default=STOP_LINGER_S,
                        help=f"keep serving this long after the run ended [s] (default {STOP_LINGER_S:g})")
    parser.add_argument("--idle-timeout", type=float, default=IDLE_TIMEOUT_S,
                        help="stop when the bus has been silent this long [s] once the run was heard "
                             f"(default {IDLE_TIMEOUT_S:g}; 0: never)")
    parser.add_argument("--quiet", action="store_true", help="no progress lines")
    args = parser.parse_args(argv)
    try:
        config, run_id = _checked(args)
        import foxglove  # noqa: F401 - an optional dependency: say so before anything starts
    except ValueError as exc:
        print(f"python -m rtdsst.live: error: {exc}", file=sys.stderr)
        return 2
    except ImportError:
        print("python -m rtdsst.live: error: the live view needs the foxglove-sdk package "
              "(pip install 'rtdsst[live]')", file=sys.stderr)
        return 2
    if not is_loopback(args.host):
        print(f"python -m rtdsst.live: warning: serving on {args.host}: anyone who reaches it can watch the test",
              file=sys.stderr)

    def ready(port: int) -> None:
        if not args.quiet:
            what = f"run {run_id}" if args.follow is None else args.follow
            print(f"rtdsst live: {what} on ws://{args.host}:{port} (Foxglove: Open connection, "
                  "Foxglove WebSocket)", file=sys.stderr, flush=True)

    try:
        if args.follow is not None:
            report = follow(config, path=args.follow, host=args.host, port=args.port, linger=args.linger,
                            on_ready=ready)
        else:
            report = serve(config, run_id=run_id, connect=args.connect, listen=args.listen, profile=args.profile,
                           host=args.host, port=args.port, linger=args.linger,
                           idle_timeout=args.idle_timeout or None, on_ready=ready)
    except RuntimeError as exc:  # the SDK's error for a port in use or a bad address
        print(f"python -m rtdsst.live: error: cannot serve on {args.host}:{args.port} ({exc})", file=sys.stderr)
        return 2
    if not args.quiet:
        print(report.summary_text(), file=sys.stderr, flush=True)
    return 0


def _checked(args):
    """The config and run id of the command line; ValueError (one line) for bad input."""
    import json
    from pathlib import Path

    from rtdsst.bridge import wire
    from rtdsst.config import config_from_dict, load_config

    if (args.run_id is None) == (args.follow is None):
        raise ValueError("expected --run-id ID (watch the bus) or --follow RUN_DIR/run.mcap (read the run file), "
                         "one of them")
    if args.run_id is not None:
        wire.check_run_id(args.run_id)
    elif args.connect or args.listen:
        raise ValueError("--follow reads the run file only: --connect and --listen are for --run-id")
    if not 0 <= args.port <= 65535:
        raise ValueError(f"--port {args.port}: expected 0..65535")
    for name in ("linger", "idle_timeout"):
        value = getattr(args, name)
        if value is not None and not value >= 0:
            raise ValueError(f"--{name.replace('_', '-')} {value}: expected a duration >= 0 s")
    if args.config is not None and Path(args.config).suffix == ".json":
        try:
            data = json.loads(Path(args.config).read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise ValueError(f"{args.config}: cannot be read as the run's config.json ({exc})") from None
        return config_from_dict(data, source=args.config), args.run_id
    return load_config(args.config), args.run_id
