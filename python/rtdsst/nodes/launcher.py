"""The launcher (the ``rtdsst-up`` command): start a split test's processes, supervise them, stop them safely.

Without options it runs the built-in default test (the paper's system under the
default El Centro record, realtime at 1 kHz) and writes ``runs/<timestamp>/``:
``run.mcap`` (every message, by the recorder), ``summary.json``, ``config.json``
(the effective test description), one ``<node>.json``/``.npz`` per node and
``logs/<process>.log`` (``emulator+compensator.log`` for the two followers that
share a process on the pipelined schedule in real time:
:func:`rtdsst.nodes.runner.process_groups`).

Sequence: resolve the ground motion once (``RUN_DIR/motion.csv``, at the loop's
samples, named in ``config.json`` as ``motion.resolved``: every process reads that
record), open a Zenoh session, start every node as ``python -m rtdsst.cli.node_cmd
NAME`` (``NAME ... --and NAME ...`` for nodes sharing a process), wait until each
reports READY (its subscribers heard a probe on every input: no message lost at
start), send START with t0, show progress on stderr, and stop
everything at the end, on Ctrl-C/SIGTERM, or as soon as any process dies (exit
code 1, naming it and why).

Safe stop (the same path for every cause: a process that dies, a fault a node
announces on ``abort``, SIGINT/SIGTERM): rtdsst-up sees a death at once (a pidfd per
child, no heartbeat timeout), publishes ``abort`` (cause, failed process), waits for
the loop nodes to reach their safe state (the emulator ramps the table to rest
and exits), then STOPs the recorder so ``run.mcap`` holds everything up to the
fault and the ramp, writes ``summary.json`` with a ``fault`` record, and exits 1
(130 for a signal) naming the process. Anything still running after its grace
period gets SIGTERM, then SIGKILL.
"""

from __future__ import annotations

import ctypes
import json
import os
import queue
import select
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

from rtdsst.bridge import wire
from rtdsst.bridge.zenoh_config import LINKS_DIR_PREFIX, check_run_endpoint, plan_run_links, resolve_auto_profile
from rtdsst.config import replace_in, write_config_json
from rtdsst.config.run_id import resolve_run_id
from rtdsst.errors import ConfigError, DemandError, OutputError, RtdsstError
from rtdsst.json_io import json_default
from rtdsst.nodes.runner import DEFAULT_BLOCKS, blocks_module, check_split_schedule, process_groups
from rtdsst.nodes.session import (
    LAUNCHER_NAME,
    ExitCode,
    Heartbeat,
    StopSignals,
    close_session,
    open_session,
    side_publisher_options,
    status_values,
)

#: The loop's processes besides the table node (``[table.link]``: the emulator, the link, or one started elsewhere).
LOOP_NODES = ("soil", "compensator")
START_DELAY_NS = 300_000_000  # t0 lies this far after START: every node gets it first
PROGRESS_PERIOD_S = 0.5
#: A start that takes longer than this [s] (a model build) shows what it waits for, then every
#: STARTUP_NOTE_PERIOD_S.
STARTUP_NOTE_S = 2.0
STARTUP_NOTE_PERIOD_S = 5.0
#: Longest wait for the words of an announced fault (the node's event follows its abort
#: message at once, but this process, off the critical core, may read it much later: once
#: over 50 ms in CI). It is waited for after the abort went out, never before.
EVENT_WAIT_S = 1.0
#: How long a process's safe stop (exit code 3: it followed another's abort, a STOP or a
#: signal) waits for the cause before it is reported as the fault itself. The abort
#: reaches the loop's FIFO processes on the critical core before this one (SCHED_OTHER,
#: the other core): the soil can be gone before the abort is read here.
FOLLOWER_GRACE_S = 0.5
SAFE_STOP_GRACE_S = 3.0  # beyond the ramp, for the loop nodes to reach their safe state
RECORDER_CLOSE_S = 10.0  # for the recorder to close run.mcap after STOP, after a fault
RECORDER_STOP_S = 30.0  # ... and at the end of a test (it may be behind on a long one)
STOP_REPEAT_S = 0.5  # STOP is put again this often while a process is waited for
#: The live view exits by itself once it has served the closed run file (and its linger after the
#: footer); rtdsst-up waits this long for it (a loaded host's viewer may be seconds behind), then stops it.
LIVE_DRAIN_S = 30.0
#: The run's ground motion at the loop's samples, in the run directory.
MOTION_FILE = "motion.csv"
#: Files of a run: a run directory that holds one of them is not reused.
PREVIOUS_RUN_FILES = ("summary.json", "run.mcap", "config.json")


class UpFailure(RuntimeError):
    """A process died or the test could not start: the message names it and why."""


class UpFault:
    """What stopped a running test: the failed process, the cause, a message, when it was seen."""

    def __init__(self, process: str, cause: wire.AbortCause, message: str, step: int = -1, follower: bool = False):
        self.process = process
        self.cause = wire.AbortCause(cause)
        self.message = message
        self.step = int(step)
        self.follower = follower  # a safe stop after someone else's fault: the cause is elsewhere
        self.detected_ns = time.time_ns()
        self.awaiting_words = False  # announced on the abort key; the node's event (its words) not read yet

    def record(self) -> dict:
        return dict(process=self.process, cause=self.cause.name.lower(), message=self.message, step=self.step,
                    detected_ns=self.detected_ns)


#: Compensators that invert the table's dynamics: they amplify the reference's high
#: frequencies, and so the accelerometers' noise that the soil feeds through (docs/fidelity.md).
INVERTING_COMPENSATORS = ("idcs", "inverse_ff", "adaptive")


def divergence_hint(fault: UpFault, config) -> str:
    """What to try when the compensator's drive diverged with the load unfiltered ("" otherwise)."""
    if (fault.cause != wire.AbortCause.DIVERGENCE or fault.process != "compensator"
            or config.compensator.method not in INVERTING_COMPENSATORS or config.loop.load_filter_hz > 0.0):
        return ""
    return (f"{config.compensator.method} amplifies noise on the accelerometers ~1e4 near 200 Hz (it reaches the "
            "reference through the soil) and this test feeds the soil the load as measured (loop.load_filter_hz = 0); "
            "the default, loop.load_filter_hz = 15 with loop.load_complement = \"specimen\", takes the load above "
            "15 Hz from the specimen model instead (docs/fidelity.md, section 4)")


#: Profiles on which, without ``--endpoint``, no process but rtdsst-up's own can join the run
#: (a lab's multi-host or secured profile may have a recorder elsewhere).
NO_OUTSIDE_PEER_PROFILES = ("mesh", "local")


def materialise_motion(config, module, run_dir: Path):
    """(config, motion): the test's motion resolved once, written to ``RUN_DIR/motion.csv``, named ``motion.resolved``.

    ``module`` is the blocks module (its ``loop_motion``). The record is written with 17
    significant digits, so every process reads back exactly the samples resolved here.
    """
    from rtdsst.motion import write_motion

    motion = module.loop_motion(config)
    path = write_motion(motion, Path(run_dir) / MOTION_FILE, digits=17)
    return replace_in(config, "motion.resolved", str(path.resolve()), source="rtdsst-up"), motion


def _steps_done(nodes: dict, loop_nodes) -> int:
    """Steps the loop completed, from the node files there are (a killed node writes none)."""
    counts = [int(nodes.get(n, {}).get("steps", 0) or 0) for n in loop_nodes if nodes.get(n)]
    return max(counts, default=0)


def _read_json(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return {}


def _remove_stale_mesh_dirs() -> None:
    """The links directories (unix sockets, profiles) of launchers that were killed (their pid no longer runs)."""
    for d in Path(tempfile.gettempdir()).glob(f"{LINKS_DIR_PREFIX}*-*"):
        pid = d.name[len(LINKS_DIR_PREFIX):].split("-", 1)[0]
        if pid.isdigit() and int(pid) != os.getpid() and not Path(f"/proc/{pid}").exists():
            shutil.rmtree(d, ignore_errors=True)


def _default_run_dir() -> Path:
    return Path("runs") / datetime.now(UTC).strftime("%Y%m%dT%H%M%SZ")


def _die_with_parent() -> None:
    # PR_SET_PDEATHSIG: a node gets SIGTERM if rtdsst-up itself is killed.
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM, 0, 0, 0)
    except OSError:
        pass


@dataclass(frozen=True)
class LaunchOptions:
    """What to launch and how (``rtdsst-up``'s options, parsed by :mod:`rtdsst.cli.up`).

    Attributes
    ----------
    config : TestConfig
        The test description with the command line's overrides applied.
    out : Path or None
        Run directory (default ``runs/<UTC timestamp>``).
    endpoint : str or None
        The watch endpoint outside tools connect to, read-only (``tcp/127.0.0.1:PORT``;
        with the ``secure`` profile the router's ``tls/`` endpoint; with ``local`` and a
        table node started elsewhere, the rendezvous that node joins).
    allow_remote_watch : bool
        Accept an ``endpoint`` other machines can reach (``0.0.0.0``); a warning is printed.
    no_recorder : bool
        Start no recorder.
    timeout, start_timeout : float
        Longest wait for one message once running, and for the handshake [s].
    blocks : str
        Module building the loop blocks (tests swap it).
    quiet : bool
        No progress line.
    live_port : int or None
        Serve the run to a viewer (Foxglove WebSocket protocol) on this loopback port
        while it runs (``python -m rtdsst.live --follow RUN_DIR/run.mcap``: it only
        reads the run file, never the bus).
    strict : bool
        A run with any late step or limited sample exits non-zero (``ExitCode.FAULT``).
    force : bool
        Run a test whose predicted demand exceeds the table's limits (with a warning).
    off_critical : bool
        Keep this process and its Zenoh threads off the critical core (the
        ``rtdsst-up`` process; never a launcher inside a test).
    """

    config: object
    out: Path | None = None
    endpoint: str | None = None
    allow_remote_watch: bool = False
    no_recorder: bool = False
    timeout: float = 20.0
    start_timeout: float = 300.0
    blocks: str = DEFAULT_BLOCKS
    quiet: bool = False
    off_critical: bool = False
    live_port: int | None = None
    strict: bool = False
    force: bool = False


class Launcher:
    """One launch: the processes, the control session and the monitoring."""

    def __init__(self, options: LaunchOptions):
        from rtdsst.rt.settings import critical_core

        self.options = args = options
        self.off_critical = options.off_critical
        # a new run id per launch (zenoh.run_id = "auto"): two tests on one host never share keys
        config = resolve_run_id(options.config)
        check_split_schedule(config)  # refused before anything starts
        link = config.table.link
        self.outside = link.kind == "outside"  # the table node is started elsewhere: it joins, it is not started
        # zenoh.profile = "auto": the unix-socket mesh (with --endpoint, a read-only watch endpoint on its side
        # bus), or the local rendezvous when the table node joins from elsewhere or the recorder records without
        # the taps (the data keys themselves, which the mesh keeps on the loop's own links)
        untapped = not config.recorder.tap and not args.no_recorder
        profile = resolve_auto_profile(config.zenoh.profile, table_joins=self.outside, untapped=untapped)
        if untapped and profile == "mesh":
            raise ConfigError("recorder.tap = false: the recorder subscribes to the loop's data keys, which the mesh "
                              "profile keeps on the loop's own links; expected zenoh.profile = 'auto' or "
                              "'local' (or recorder.tap = true)")
        self.config = replace_in(config, "zenoh.profile", profile, source="rtdsst-up") \
            if profile != config.zenoh.profile else config
        self.critical_core = critical_core(self.config.realtime)  # now: before this process leaves that core
        if args.endpoint:  # refused before anything starts: a watch endpoint, loopback unless allowed
            warning = check_run_endpoint(profile, args.endpoint, args.allow_remote_watch, table_joins=self.outside)
            if warning:
                print(f"rtdsst-up: warning: {warning}", file=sys.stderr, flush=True)
        if args.no_recorder and not args.endpoint and self.config.zenoh.profile in NO_OUTSIDE_PEER_PROFILES \
                and self.config.recorder.tap:
            # No recorder and none can join: the taps' batches would go to nobody, at 14-23 us
            # of every cycle's p50 (docs/timing.md, `recorder.tap`). config.json shows it.
            self.config = replace_in(self.config, "recorder.tap", False, source="rtdsst-up --no-recorder")
        if self.outside and self.config.zenoh.profile == "mesh":
            raise ConfigError("table.link.kind = \"outside\": the table node joins from elsewhere, which the mesh "
                              "profile's unix sockets cannot take; expected zenoh.profile = \"auto\" (the local "
                              "rendezvous, --endpoint on loopback to place it), \"local\", \"secure\" (a table "
                              "node on another host, with the emulator's certificate: docs/security.md), "
                              "\"multihost\" or a lab's own profile")
        if args.live_port is not None:
            import importlib.util

            if importlib.util.find_spec("foxglove") is None:
                raise ConfigError("--live: the live view needs the foxglove-sdk package (pip install 'rtdsst[live]')")
            if not 0 <= args.live_port <= 65535:
                raise ConfigError(f"--live {args.live_port}: expected a TCP port 0..65535")
        self.run_dir = Path(args.out) if args.out else _default_run_dir()
        self.table = link.node
        self.loop_nodes = LOOP_NODES + (self.table,)  # the processes of the loop, started or not
        self.names = self.loop_nodes + (() if args.no_recorder else ("recorder",))  # everyone in the handshake
        self.started = tuple(n for n in self.names if not (self.outside and n == self.table))
        self.procs: dict[str, subprocess.Popen] = {}  # by node: nodes sharing a process share its entry
        self.groups = process_groups(self.config, self.started)
        self.label = {name: "+".join(group) for group in self.groups for name in group}  # its process, logs/
        self.status: dict[str, tuple] = {}
        self.interrupted = ""
        self.keys = wire.Keys(self.config.zenoh.run_id)
        self.session = None
        self.tty = sys.stderr.isatty()
        self.fault: UpFault | None = None
        self.pidfds: dict[str, int] = {}
        self.events: dict[str, str] = {}
        self.heard_at: dict[str, float] = {}  # monotonic time of each process's last status
        self.recorder_lost = ""  # why the recorder stopped before the end ("" while it records)

    # --- main sequence ----------------------------------------------------------------
    def run(self) -> int:
        """Run the test; a user error before any process started leaves no run directory behind."""
        created = not self.run_dir.exists()
        self._nodes_started = False
        try:
            return self._run()
        except RtdsstError:
            if created and not self._nodes_started:
                shutil.rmtree(self.run_dir, ignore_errors=True)
            raise

    def _run(self) -> int:
        previous = [name for name in PREVIOUS_RUN_FILES if (self.run_dir / name).exists()]
        if previous:  # its files would mix into this run's summary, and the earlier run would be lost
            raise OutputError(f"--out {self.run_dir}: holds a previous run ({', '.join(previous)}); expected a new "
                              "or empty directory (remove it, or give another --out)")
        try:
            (self.run_dir / "logs").mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise OutputError(f"{self.run_dir}: cannot create the run directory ({exc})") from None
        _remove_stale_mesh_dirs()
        module = blocks_module(self.options.blocks)
        # first: a watcher learns which keys to subscribe to before anything else is printed
        print(f"rtdsst-up: run {self.config.zenoh.run_id} (keys {self.keys.all()}) in {self.run_dir}",
              file=sys.stderr, flush=True)
        self._check_link()
        n_steps = self._resolve_motion(module)
        self._check_demand(module)
        config_path = write_config_json(self.config, self.run_dir / "config.json")
        signals = StopSignals(self._on_stop)
        t_start = time.monotonic()
        try:
            self._open_session()
            self._remove_mailboxes()  # one a killed run of this id left would stop its writer
            self._start_nodes(config_path)
            if self.off_critical:  # after the nodes started: they must not inherit it
                from rtdsst.loop.schedule import clock_schedule
                from rtdsst.rt.settings import apply_off_critical

                apply_off_critical(self.config.realtime, "rtdsst-up", nice=0, schedule=clock_schedule(self.config))
            self._wait_ready()
            self._start_live_view()
            self._start_warm_core()
            self._start(n_steps)
            if self.interrupted:
                self.fault = UpFault("rtdsst-up", wire.AbortCause.SIGNAL, f"interrupted ({self.interrupted})")
            else:
                self.fault = self._monitor(n_steps)
            if self.fault is None:
                self._stop_recorder()
                code = 0
            else:
                code = self._safe_stop(self.fault)
        except UpFailure as exc:
            print(f"rtdsst-up: failed: {exc}", file=sys.stderr)
            code = ExitCode.FAULT
        finally:
            self._shutdown()
            signals.restore()
        self._complete_recording()
        if self.interrupted and code == 0:
            print(f"rtdsst-up: interrupted ({self.interrupted}); processes stopped", file=sys.stderr)
            code = ExitCode.INTERRUPTED
        if self.fault is not None:
            self._fault_summary(n_steps, time.monotonic() - t_start, code)
            return int(code)
        summary = self._summary(n_steps, module, time.monotonic() - t_start, code)
        self._print_summary(summary)
        if code == 0 and summary["loop_lost_total"] > 0:
            print(f"rtdsst-up: {summary['loop_lost_total']} loop messages lost; exit {int(ExitCode.FAULT)}",
                  file=sys.stderr)
            code = ExitCode.FAULT
        if code == 0 and self.options.strict and (summary["late_total"] or summary["limited"]):
            print(f"rtdsst-up: --strict: {summary['late_total']} late steps, "
                  f"{sum(c['limited'] for c in summary['limited'].values())} limited samples; exit "
                  f"{int(ExitCode.FAULT)}", file=sys.stderr)
            code = ExitCode.FAULT
        return int(code)

    def _resolve_motion(self, module) -> int:
        """Resolve the ground motion once, save it as ``RUN_DIR/motion.csv``, name it in the config; the step count.

        Every process then reads the same record at the loop's samples (``motion.resolved``),
        and the run directory holds the exact ground motion of the test. The rest of
        ``[motion]`` stays as the user described it.
        """
        from rtdsst.motion import scaling_text

        self.config, self.motion = materialise_motion(self.config, module, self.run_dir)
        scaled = scaling_text(self.motion)
        print(f"rtdsst-up: motion {self.motion.name}, {self.motion.npts} samples at {self.motion.dt * 1e3:g} ms"
              + (f", {scaled}" if scaled else ", not scaled"), file=sys.stderr, flush=True)
        return int(self.motion.npts)

    def _check_demand(self, module) -> None:
        """Predict what the test asks of the table and refuse it, before anything moves, beyond a limit.

        From the integrated ``ess-eq`` solution (:mod:`rtdsst.analysis.table_demand`), by the
        blocks module's ``table_demand`` (a module without one, e.g. a stand-in, is not checked).
        ``--force`` runs it anyway, with the warning.
        """
        predict = getattr(module, "table_demand", None)
        if predict is None:
            return
        from rtdsst.analysis.table_demand import check_demand
        from rtdsst.progress import StderrProgress

        # the first run builds the soil model here (the default one: ~10 s, longer on a busy machine): its stages
        # and time left are shown
        demand = predict(self.config, ground=self.motion.acceleration,
                         progress=StderrProgress("rtdsst-up: soil model "))
        limits = self.config.limits
        print(f"rtdsst-up: table demand: stroke {demand.stroke:.3g} of {limits.stroke:g} m, velocity "
              f"{demand.velocity:.3g} of {limits.velocity:g} m/s, drive {demand.drive:.3g} of "
              f"{limits.acceleration:g} m/s^2, payload force {demand.force / 1e3:.3g} of {limits.force / 1e3:g} kN",
              file=sys.stderr, flush=True)
        problems = check_demand(demand, limits)
        if not problems:
            return
        if not self.options.force:
            raise DemandError("the test would exceed the table's limits: " + "; ".join(problems))
        print("rtdsst-up: warning (--force): " + "; ".join(problems), file=sys.stderr, flush=True)

    def _check_link(self) -> None:
        """A lab's table over UDP: its socket opens (port free, address reachable) before any process starts."""
        link = self.config.table.link
        if link.kind != "udp":
            return
        from rtdsst.link import UdpLink

        UdpLink(link, 1.0 / self.config.loop.rate, self.config.limits).open().close()  # LinkError: exit 2

    def _on_stop(self, reason: str) -> None:
        self.interrupted = reason.removeprefix("signal ")

    def _open_session(self) -> None:
        spec = self.config.zenoh
        # each process's profile and endpoints (the mesh's two buses, the watch endpoint, the secure router)
        self.links = plan_run_links(spec.profile, (LAUNCHER_NAME,) + self.started, loop=self.loop_nodes,
                                    run=spec.run_id, endpoint=self.options.endpoint,
                                    allow_remote=self.options.allow_remote_watch, tls_dir=spec.tls_dir,
                                    table_joins=self.outside)
        self.links.open(self.config.realtime.zenoh_threads)
        profile, listen, connect = self.links.own
        # zenoh_threads: for this process and the nodes it starts (they inherit the environment);
        # Zenoh's default threads when this process routes for others (links.zenoh_threads says why)
        self.session = open_session(profile, listen=listen, connect=connect,
                                    zenoh_threads=self.links.zenoh_threads(self.config.realtime.zenoh_threads))
        if self.links.watch:
            print(f"rtdsst-up: watch endpoint {self.links.watch} (read-only)", file=sys.stderr, flush=True)
        self.status_queue: queue.SimpleQueue = queue.SimpleQueue()
        self._sub = self.session.declare_subscriber(
            self.keys.status("*"), lambda s: self.status_queue.put((str(s.key_expr), s.payload.to_bytes()))
        )
        pub = side_publisher_options()  # off the loop's path: a stalled peer must not stall the supervisor
        self.control = self.session.declare_publisher(self.keys.control, **pub)
        self.abort_pub = self.session.declare_publisher(self.keys.abort, **pub)
        self.heartbeat = Heartbeat(self.session.declare_publisher(self.keys.status(LAUNCHER_NAME), **pub),
                                   self.config.safety.heartbeat_period)
        self.abort_queue: queue.SimpleQueue = queue.SimpleQueue()
        self._abort_sub = self.session.declare_subscriber(
            self.keys.abort, lambda s: self.abort_queue.put(s.payload.to_bytes()))
        self._event_sub = self.session.declare_subscriber(self.keys.event("*"), self._on_event)

    def _on_event(self, sample) -> None:
        name = str(sample.key_expr).rsplit("/", 2)[-2]
        try:
            record = json.loads(sample.payload.to_bytes())
        except ValueError:
            return
        if isinstance(record, dict) and record.get("level") == "error":  # a fault, in words
            self.events[name] = str(record.get("message", ""))

    def _heartbeat(self, state: int = wire.NodeState.RUNNING) -> None:
        """rtdsst-up's own heartbeat (the nodes watch it like any peer's)."""
        if self.session is None:
            return
        try:
            self.heartbeat.beat(status_values(state))
        except Exception:
            pass

    def _start_nodes(self, config_path: Path) -> None:
        self._nodes_started = True
        if self.outside:
            where = f" {self.links.join}" if self.links.join else ""
            print(f"rtdsst-up: waiting for the table node started elsewhere (table.link.kind = outside), e.g. "
                  f"rtdsst node {self.table} --run-id {self.config.zenoh.run_id}{where} --config <this test's TOML>; "
                  f"--start-timeout {self.options.start_timeout:g} s", file=sys.stderr, flush=True)
        for group in self.groups:
            cmd = [sys.executable, "-m", "rtdsst.cli.node_cmd"]
            for i, name in enumerate(group):  # the others step after the first, in its process (--and)
                cmd += (["--and"] if i else []) + [
                    name, "--config", str(config_path), "--out", str(self.run_dir),
                    "--timeout", str(self.options.timeout), "--start-timeout", str(self.options.start_timeout),
                    "--blocks", self.options.blocks] + self.links.node_args[name]
            log = open(self.run_dir / "logs" / f"{self.label[group[0]]}.log", "wb")
            proc = subprocess.Popen(
                cmd, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
                start_new_session=True,  # Ctrl-C reaches rtdsst-up only; it stops the nodes in order
                preexec_fn=_die_with_parent,
            )
            log.close()
            for name in group:
                self.procs[name] = proc
            try:  # readable the moment the process ends: death is seen at once
                self.pidfds[group[0]] = os.pidfd_open(proc.pid)
            except (AttributeError, OSError):
                pass

    def _processes(self) -> list:
        """Each process started, once (nodes sharing a process share its entry in :attr:`procs`)."""
        return list({id(p): p for p in self.procs.values()}.values())

    # --- status -----------------------------------------------------------------------
    def _read_status(self, timeout: float) -> None:
        self._heartbeat()
        try:
            key, data = self.status_queue.get(timeout=timeout)
        except queue.Empty:
            return
        while True:
            name = key.split("/")[-2]
            try:
                self.status[name] = wire.STATUS.unpack(data).values
                self.heard_at[name] = time.monotonic()
            except wire.WireError:
                pass
            try:
                key, data = self.status_queue.get_nowait()
            except queue.Empty:
                return

    def _state(self, name: str) -> int:
        values = self.status.get(name)
        return int(values[0]) if values else wire.NodeState.STARTING

    def _check_processes(self, allow_exit=()) -> None:
        for name, proc in self.procs.items():
            code = proc.poll()
            if code is None or (code == 0 and name in allow_exit):
                continue
            raise UpFailure(f"process {self.label.get(name, name)} (pid {proc.pid}) {self._exit_text(code)}: "
                            f"{self._last_log_line(name)}")

    @staticmethod
    def _exit_text(code: int) -> str:
        if code < 0:
            return f"was killed by {signal.Signals(-code).name}"
        return f"exited with code {code}"

    def _last_log_line(self, name: str) -> str:
        try:
            lines = (self.run_dir / "logs" / f"{self.label.get(name, name)}.log").read_text(
                errors="replace").strip().splitlines()
        except OSError:
            lines = []
        return lines[-1] if lines else "no output"

    # --- phases -----------------------------------------------------------------------
    def _wait_ready(self) -> None:
        start = time.monotonic()
        end = start + self.options.start_timeout
        next_note = start + STARTUP_NOTE_S  # a quick start prints nothing
        noted = False
        while not all(self._state(n) == wire.NodeState.READY for n in self.names):
            self._read_status(0.05)
            self._check_processes()
            if self.interrupted:
                return
            now = time.monotonic()
            if now > end:
                waiting = [n + (" (the table node started elsewhere: table.link.kind = outside)"
                                if self.outside and n == self.table else "")
                           for n in self.names if self._state(n) != wire.NodeState.READY]
                raise UpFailure(f"handshake not done after {self.options.start_timeout:g} s: "
                                f"{', '.join(waiting)} not READY")
            if not self.options.quiet and now >= next_note:  # whole lines: the text is wider than a terminal
                next_note = now + STARTUP_NOTE_PERIOD_S
                noted = True
                print(f"rtdsst-up: starting, {now - start:.0f} s: {self._startup_text()}", file=sys.stderr, flush=True)
        if noted:
            print(f"rtdsst-up: all processes ready after {time.monotonic() - start:.0f} s", file=sys.stderr, flush=True)

    def _startup_text(self) -> str:
        """Which processes the start waits for, and why (a node is silent while it builds its model)."""
        building = [n for n in self.started if n not in self.status]
        joining = [n for n in self.names if n in self.status and self._state(n) != wire.NodeState.READY]
        parts = []
        if self.outside and self.table not in self.status:
            parts.append(f"{self.table} (the table node started elsewhere) not heard yet")
        if building:  # silent until its session opens: imports, then its model
            parts.append(f"{', '.join(building)} starting (imports, then {'its' if len(building) == 1 else 'their'} "
                         "model from the cache)")
        if joining:
            parts.append(f"{', '.join(joining)} joining the handshake")
        return "; ".join(parts) or "every process ready"

    def _start(self, n_steps: int) -> None:
        if self.interrupted:
            return
        t0 = time.time_ns() + START_DELAY_NS
        start = wire.CONTROL.pack(0, t0, time.time_ns(), (wire.ControlCode.START, n_steps))
        end = time.monotonic() + 10.0
        # START is repeated until every node runs: the control route may still be settling.
        while not all(self._state(n) >= wire.NodeState.RUNNING for n in self.names):
            self.control.put(start)
            self._read_status(0.05)
            if any(self.procs[n].poll() == ExitCode.SAFE_STOP for n in self.loop_nodes if n in self.procs):
                return  # one already stopped, following another's fault at its first steps: the monitor names it
            self._check_processes(allow_exit=self.names)
            if time.monotonic() > end:
                raise UpFailure("START not acknowledged within 10 s by "
                                + ", ".join(n for n in self.names if self._state(n) < wire.NodeState.RUNNING))

    def _wait_events(self, timeout: float) -> None:
        """Sleep until a child ends or ``timeout`` [s] passes (pidfds; a plain sleep without them)."""
        fds = [fd for name, fd in self.pidfds.items() if self.procs[name].returncode is None]
        if fds:
            try:
                select.select(fds, [], [], timeout)
            except InterruptedError:
                pass
        else:
            time.sleep(timeout)

    def _exited(self) -> UpFault | None:
        """The failed process if one ended badly (killed by a signal first, then its own error, then a safe stop)."""
        bad = []
        for name, proc in self.procs.items():
            code = proc.poll()
            if code is None or (code == 0 and name in self.loop_nodes):
                continue
            if name == "recorder":  # off the loop: the test goes on, the nodes' files keep everything
                self._recorder_stopped(f"{self._exit_text(code)}: {self._last_log_line(name)}")
                continue
            rank = 0 if code < 0 else (2 if code == 3 else 1)
            bad.append((rank, name, proc, code))
        if not bad:
            return None
        rank, name, proc, code = min(bad, key=lambda b: b[0])
        cause = wire.AbortCause.PROCESS_DIED
        return UpFault(name, cause,
                       f"process {self.label.get(name, name)} (pid {proc.pid}) {self._exit_text(code)}: "
                       f"{self._last_log_line(name)}",
                       follower=rank == 2)

    def _abort_seen(self) -> UpFault | None:
        """A fault a node announced on the ``abort`` key."""
        try:
            data = self.abort_queue.get_nowait()
        except queue.Empty:
            return None
        try:
            msg = wire.ABORT.unpack(data)
        except wire.WireError:
            return None
        cause = int(msg.values[0])
        cause = wire.AbortCause(cause) if cause in wire.AbortCause._value2member_map_ else wire.AbortCause.UNKNOWN
        fault = UpFault(wire.node_name(int(msg.values[1])), cause, "", int(msg.values[2]))
        self._put_words(fault)
        return fault

    def _put_words(self, fault: UpFault) -> None:
        """The message of an announced fault: the reporting node's words when its event has come."""
        # (a lost peer is reported by another node than the one named)
        text = self.events.get(fault.process) or next(iter(self.events.values()), "")
        kind = fault.cause.name.lower().replace("_", " ")
        fault.awaiting_words = not text
        fault.message = f"process {fault.process} reported {kind}: {text or f'{kind} at step {fault.step}'}"

    def _wait_for_words(self, fault: UpFault) -> None:
        end = time.monotonic() + EVENT_WAIT_S
        while not self.events and time.monotonic() < end:
            self._heartbeat(wire.NodeState.STOPPED)  # the nodes watch this process while they stop
            time.sleep(0.002)
        self._put_words(fault)

    def _monitor(self, n_steps: int) -> UpFault | None:
        next_progress = 0.0
        dt = 1.0 / self.config.loop.rate
        follower_seen = None
        while True:
            self._wait_events(0.02)
            self._read_status(0.0)
            # a process killed by a signal is the cause; else a fault a node announced; else an
            # exit (a safe stop only once its cause had time to arrive: FOLLOWER_GRACE_S)
            died = self._exited()
            fault = died if died is not None and "killed by" in died.message else (self._abort_seen() or died)
            if fault is not None and fault.follower:
                follower_seen = follower_seen or time.monotonic()
                if time.monotonic() - follower_seen < FOLLOWER_GRACE_S:
                    continue
            if fault is not None:
                return fault
            if self.interrupted:
                return UpFault("rtdsst-up", wire.AbortCause.SIGNAL, f"interrupted ({self.interrupted})")
            if all(self.procs[n].poll() == 0 for n in self.loop_nodes if n in self.procs):
                break
            now = time.monotonic()
            if not self.options.quiet and now >= next_progress:
                next_progress = now + (PROGRESS_PERIOD_S if self.tty else 5.0)
                step = int(self.status.get("soil", (0, 0))[1])
                late = sum(int(v[2]) for v in self.status.values())
                print(f"\rrtdsst-up: step {step}/{n_steps}  t = {step * dt:7.3f} s  late {late}   ",
                      end="" if self.tty else "\n", file=sys.stderr, flush=True)
        if not self.options.quiet:
            print(f"\rrtdsst-up: step {n_steps}/{n_steps}  t = {n_steps * dt:7.3f} s  done" + " " * 12,
                  file=sys.stderr, flush=True)
        return None

    def _safe_stop(self, fault: UpFault) -> int:
        """The one safe path: abort on the bus, loop nodes to their safe state, recorder closed; exit code."""
        abort = wire.ABORT.pack(max(fault.step, 0), 0, time.time_ns(),
                                (int(fault.cause), wire.node_index(fault.process), fault.step))
        try:
            self.abort_pub.put(abort)
        except Exception:
            pass
        if fault.awaiting_words:  # only now: the abort is out
            self._wait_for_words(fault)
        if not self.options.quiet:
            print(file=sys.stderr)
        print(f"rtdsst-up: fault: {fault.message}; stopping the test safely", file=sys.stderr, flush=True)
        # the emulator ramps the table down first: in real time with the wall clock
        ramp = self.config.limits.ramp_down if self.config.emulator.clock == "wall" else 0.0
        end = time.monotonic() + ramp + SAFE_STOP_GRACE_S
        # a process named as silent (hung) is not waited for: it cannot be trusted to stop itself
        hung = fault.process if fault.cause == wire.AbortCause.PEER_LOST else None
        loop = [self.procs[n] for n in self.loop_nodes if n in self.procs and n != hung]
        while any(p.poll() is None for p in loop) and time.monotonic() < end:
            self._wait_events(0.02)
            self._heartbeat(wire.NodeState.STOPPED)
        if hung in self.procs and self.procs[hung].poll() is None:
            print(f"rtdsst-up: {hung} (pid {self.procs[hung].pid}) is hung: killed", file=sys.stderr)
            self.procs[hung].kill()
            self.procs[hung].wait(timeout=5.0)
        self.safe_ns = time.time_ns()
        slow = [n for n in self.loop_nodes if n in self.procs and self.procs[n].poll() is None]
        if slow:
            print(f"rtdsst-up: {', '.join(slow)} did not reach a safe state within "
                  f"{ramp + SAFE_STOP_GRACE_S:g} s; terminating", file=sys.stderr)
        self._close_recorder(RECORDER_CLOSE_S)
        if fault.cause == wire.AbortCause.SIGNAL:
            print(f"rtdsst-up: interrupted ({self.interrupted or 'signal'}); table ramped down, processes stopped",
                  file=sys.stderr, flush=True)
            return ExitCode.INTERRUPTED
        if fault.awaiting_words:  # they may have come during the safe stop
            self._put_words(fault)
        print(f"rtdsst-up: failed: {fault.message}", file=sys.stderr, flush=True)
        hint = divergence_hint(fault, self.config)
        if hint:
            print(f"rtdsst-up: hint: {hint}", file=sys.stderr, flush=True)
        return ExitCode.FAULT

    def _fault_summary(self, n_steps: int, wall_s: float, code: int) -> None:
        """``summary.json`` after a fault: the fault, every process's end, counters (no comparison: fast)."""
        from rtdsst.loop.summary import limit_counts, limits_text

        nodes = {}
        for name in self.names:
            path = self.run_dir / f"{name}.json"
            try:
                nodes[name] = json.loads(path.read_text())
            except (OSError, ValueError):
                nodes[name] = {}
        rec = self.run_dir / "recorder.json"
        summary = dict(
            exit_code=code, n_steps=n_steps, steps=_steps_done(nodes, self.loop_nodes),
            interrupted=self.interrupted, wall_time_s=wall_s, fault=self.fault.record(),
            recorder_lost=self.recorder_lost or None,
            safe_ns=getattr(self, "safe_ns", None), exit_ns=time.time_ns(),
            ramp=nodes.get(self.table, {}).get("ramp"), nodes=nodes, limited=limit_counts(nodes),
            processes={n: {"pid": p.pid, "exit_code": p.returncode} for n, p in self.procs.items()},
            recorder=json.loads(rec.read_text()) if rec.exists() else None,
        )
        try:
            (self.run_dir / "summary.json").write_text(json.dumps(summary, indent=2, default=json_default) + "\n")
        except OSError as exc:
            print(f"rtdsst-up: {self.run_dir / 'summary.json'}: cannot be written ({exc})", file=sys.stderr)
        limited = summary["limited"]
        if limited:  # what the limits did before the fault (the console's clause of a complete run)
            print(f"rtdsst-up: limits: {limits_text(limited)}", file=sys.stderr)
        print(f"rtdsst-up: wrote {self.run_dir / 'summary.json'}", file=sys.stderr)

    def _complete_recording(self) -> None:
        """Give ``run.mcap`` what the recorder missed (it died, hung, or dropped taps), from the nodes' files.

        Run after every process has ended, when the recording may lack something: a fault,
        a recorder that did not end DONE, or one that counted lost messages. The file is
        then complete (footer, index) whatever happened, with the abort and the ramp in it.
        """
        rec = self.procs.get("recorder")
        if rec is None:
            return
        report = _read_json(self.run_dir / "recorder.json")
        clean = rec.returncode == 0 and report.get("state") == "done" and not any(report.get("lost", {}).values())
        if clean and self.fault is None:
            return
        from rtdsst.recording import complete_run
        from rtdsst.recording.reader import RecordingError

        try:
            done = complete_run(self.run_dir, self.fault.record() if self.fault is not None else None)
        except (RecordingError, OSError) as exc:
            print(f"rtdsst-up: {self.run_dir / 'run.mcap'} could not be completed: {exc}", file=sys.stderr)
            return
        if done.rewritten:
            print(f"rtdsst-up: {done.summary_text()}", file=sys.stderr, flush=True)

    def _recorder_stopped(self, why: str) -> None:
        """The recorder ended early or hangs: say so once; its file is completed at the end (not a fault)."""
        if self.recorder_lost:
            return
        self.recorder_lost = why
        print(f"\nrtdsst-up: warning: the recorder {why}; the test goes on: run.mcap will be completed from the "
              "nodes' own files at its end", file=sys.stderr, flush=True)

    def _recorder_silent(self) -> bool:
        """True if the recorder's heartbeat is older than the nodes' watchdog limit (it hangs)."""
        last = self.heard_at.get("recorder")
        limit = self.config.safety.watchdog_periods * self.config.safety.heartbeat_period
        return last is not None and time.monotonic() - last > limit

    def _close_recorder(self, timeout: float) -> None:
        """STOP the recorder and wait for its file; a hung or dying one is killed (its file is completed)."""
        proc = self.procs.get("recorder")
        if proc is None or proc.poll() is not None:
            return
        if self._recorder_silent():
            self._recorder_stopped("is silent (hung)")
        elif self._stop_and_wait(proc, timeout):
            if proc.returncode != 0:
                self._recorder_stopped(f"{self._exit_text(proc.returncode)}: {self._last_log_line('recorder')}")
            return
        else:
            self._recorder_stopped(f"did not close run.mcap within {timeout:g} s")
        proc.kill()
        try:
            proc.wait(timeout=5.0)
        except subprocess.TimeoutExpired:
            pass

    def _stop_recorder(self) -> None:
        if "recorder" not in self.procs or self.interrupted:
            return
        self._close_recorder(RECORDER_STOP_S)

    def _stop_and_wait(self, proc, timeout: float) -> bool:
        """Control STOP, repeated until ``proc`` exits (the bus drops rather than blocks); True if it did."""
        end = time.monotonic() + timeout
        while proc.poll() is None and time.monotonic() < end:
            try:
                self.control.put(wire.CONTROL.pack(0, 0, time.time_ns(), (wire.ControlCode.STOP, 0)))
            except Exception:
                pass
            try:
                proc.wait(timeout=min(STOP_REPEAT_S, max(0.0, end - time.monotonic())))
            except subprocess.TimeoutExpired:
                pass
        return proc.poll() is not None

    def _start_warm_core(self) -> None:
        """The SCHED_IDLE busy loop on the critical core (``realtime.keep_warm``, :mod:`rtdsst.rt.warm`)."""
        spec = self.config.realtime
        core = self.critical_core
        if not spec.keep_warm or core is None or self.config.loop.mode != "realtime":
            return
        self.warm_proc = subprocess.Popen(
            [sys.executable, "-m", "rtdsst.rt.warm", str(core)], stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
            preexec_fn=_die_with_parent,
        )

    def _start_live_view(self) -> None:
        """The live view (``--live``): reads run.mcap as the recorder flushes it; off the bus and the critical core."""
        port = self.options.live_port
        if port is None:
            return
        if "recorder" not in self.procs:
            print("rtdsst-up: warning: --live without a recorder: nothing to serve", file=sys.stderr)
            return
        cmd = [sys.executable, "-m", "rtdsst.live", "--follow", str(self.run_dir / "run.mcap"), "--config",
               str(self.run_dir / "config.json"), "--port", str(port), "--quiet"]
        log = open(self.run_dir / "logs" / "live.log", "wb")
        self.live_proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
                                          start_new_session=True, preexec_fn=_die_with_parent)
        log.close()
        print(f"rtdsst-up: live view on ws://127.0.0.1:{port} (open it in Foxglove; layout: "
              "rtdsst/recording/foxglove_layout.json)", file=sys.stderr, flush=True)

    def _stop_live_view(self) -> None:
        proc = getattr(self, "live_proc", None)
        if proc is None or proc.poll() is not None:
            return
        # it stops by itself once it has served the closed file; a file without its footer
        # (no recorder, or a lost one) is never closed for it: it is told to at once
        closed = "recorder" in self.procs and not self.recorder_lost and self.procs["recorder"].poll() == 0
        try:
            proc.wait(timeout=LIVE_DRAIN_S if closed else 1.0)
        except subprocess.TimeoutExpired:
            proc.terminate()
            try:
                proc.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                proc.kill()

    def _stop_warm_core(self) -> None:
        proc = getattr(self, "warm_proc", None)
        if proc is not None and proc.poll() is None:
            proc.kill()  # holds nothing: no grace needed
            try:
                proc.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                pass

    def _remove_mailboxes(self) -> None:
        """The loop's shared-memory files of this run (:mod:`rtdsst.bridge.mailbox`), when it uses them."""
        from rtdsst.bridge.mailbox import remove_mailboxes
        from rtdsst.loop.schedule import clock_schedule
        from rtdsst.nodes.runtime import LOOP_PATH

        if clock_schedule(self.config) == "pipelined":
            remove_mailboxes(self.config.zenoh.run_id, LOOP_PATH)

    def _shutdown(self) -> None:
        """STOP on the bus, then SIGTERM, then SIGKILL: no process left behind (nor a mailbox file)."""
        self._stop_warm_core()
        try:
            self._shutdown_processes()
            self._remove_mailboxes()
        finally:
            self._stop_live_view()  # after the recorder: it serves the run file to its end
            if getattr(self, "links", None) is not None:
                self.links.close()  # after the nodes: the secure router carries their last messages

    def _shutdown_processes(self) -> None:
        alive = [p for p in self._processes() if p.poll() is None]
        if alive and self.session is not None:
            try:
                self.control.put(wire.CONTROL.pack(0, 0, time.time_ns(), (wire.ControlCode.STOP, 0)))
            except Exception:
                pass
        # after a fault the safe stop already waited for the nodes: escalate sooner
        graces = (0.2, 2.0, 5.0) if self.fault is not None else (5.0, 5.0, 5.0)
        for sig, grace in zip((None, signal.SIGTERM, signal.SIGKILL), graces):
            alive = [p for p in self._processes() if p.poll() is None]
            if not alive:
                break
            for p in alive:
                if sig is not None:
                    try:
                        p.send_signal(sig)
                    except ProcessLookupError:
                        pass
            end = time.monotonic() + grace
            for p in alive:
                try:
                    p.wait(timeout=max(0.0, end - time.monotonic()))
                except subprocess.TimeoutExpired:
                    pass
        for fd in self.pidfds.values():
            try:
                os.close(fd)
            except OSError:
                pass
        self.pidfds = {}
        close_session(self.session)
        self.session = None

    # --- summary ----------------------------------------------------------------------
    def _summary(self, n_steps: int, module, wall_s: float, code: int) -> dict:
        from rtdsst.loop.summary import build_summary

        summary = build_summary(self.run_dir, self.config, module, self.names, n_steps, ground=self.motion.acceleration)
        summary.update(
            exit_code=code,
            run_id=self.config.zenoh.run_id,
            interrupted=self.interrupted,
            recorder_lost=self.recorder_lost or None,
            wall_time_s=wall_s,
            processes={n: {"pid": p.pid, "exit_code": p.returncode} for n, p in self.procs.items()},
        )
        try:
            (self.run_dir / "summary.json").write_text(json.dumps(summary, indent=2, default=json_default) + "\n")
        except OSError as exc:
            raise OutputError(f"{self.run_dir / 'summary.json'}: cannot be written ({exc})") from None
        return summary

    def _print_summary(self, s: dict) -> None:
        per = ", ".join(f"{n}: {v.get('late', 0)} late / {v.get('lost', 0)} lost" for n, v in s["nodes"].items())
        print(f"rtdsst-up: {s['steps']} of {s['n_steps']} steps; {per}", file=sys.stderr)
        lat = s.get("cycle_latency_us") or {}
        if lat:
            print(f"rtdsst-up: cycle latency p50 {lat['p50']:.0f} us, p99 {lat['p99']:.0f} us, "
                  f"max {lat['max']:.0f} us", file=sys.stderr)
        from rtdsst.loop.summary import limits_text

        print(f"rtdsst-up: limits: {limits_text(s.get('limited') or {})}", file=sys.stderr)
        drive = s.get("drive") or {}
        if "peak_ratio" in drive:
            from rtdsst.analysis.drive_quality import DriveQuality

            print(f"rtdsst-up: {DriveQuality(**drive).summary()}", file=sys.stderr)
        cmp = s.get("comparison") or {}
        for system, errs in cmp.items():
            if isinstance(errs, dict) and "equipment_top" in errs:
                e, t = errs["equipment_top"], errs["structure_top"]
                print(f"rtdsst-up: vs integrated {system}: equipment top peak {e['peak_error_pct']:+.2f} %, "
                      f"NRMS {e['nrms_pct']:.2f} %; structure top peak {t['peak_error_pct']:+.2f} %, "
                      f"NRMS {t['nrms_pct']:.2f} %", file=sys.stderr)
        print(f"rtdsst-up: wrote {self.run_dir / 'summary.json'}", file=sys.stderr)


