"""The one lifecycle of a loop node (soil, compensator, table): the runner owns it, the node fills it in.

As in ros2_control, a manager owns the loop and a controller only configures and
updates. Here :func:`run_node` owns everything a process's life needs: the session
(:class:`rtdsst.nodes.runtime.NodeRuntime`), the handshake, the clock and where the
bookkeeping goes, the heartbeats, every way the loop can end and the exit code it
maps to (:class:`rtdsst.nodes.session.ExitCode`), and the node's files. A node is a
:class:`LoopNode` that provides:

``build(config)``
    its models and checks, before the session opens (a bad test description stops
    it here with exit code 2, before any peer waits for it);
``step(k)``
    one step: receive its inputs of step k through ``self.io``, compute, publish;
``safe_stop(fault)``
    its safe state after any early end (the table node ramps the table down; the
    others stop sending, which is their safe state).

Life of a node process, in order:

1. ``build``; 2. the session opens and the real-time settings are applied; 3. the
handshake (READY, then START with t0 and the step count); 4. the traces are
allocated (:meth:`LoopNode.start`) and the clock is set up; 5. ``step(k)`` for every
k, each followed by the bookkeeping of :meth:`NodeRuntime.end_step`; 6. on any
exception while running: the fault is announced on ``abort`` (unless it came from
elsewhere) and ``safe_stop`` runs; 7. the session closes (last tap batch, final
status) and ``RUN_DIR/<name>.json`` / ``.npz`` are written, whatever happened.

The followers of the pipelined schedule in real time may share a process
(:func:`process_groups`, :func:`run_nodes`): the same life for each of them, their
steps k in turn on one wake-up.
"""

from __future__ import annotations

import importlib
import json
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from rtdsst.bridge import wire
from rtdsst.errors import ConfigError, RtdsstError
from rtdsst.nodes.runtime import NodeOptions, NodeRuntime, NodeStopped
from rtdsst.nodes.session import ExitCode
from rtdsst.safety.faults import Fault

#: The module that builds the loop blocks, unless ``--blocks`` names another.
DEFAULT_BLOCKS = "rtdsst.loop.build"


class LoopNode:
    """One process of the loop: what it builds, what one step does, how it stops safely.

    Attributes set by the runner: ``io`` (the :class:`NodeRuntime`, after ``build``),
    ``factory`` (the blocks module), ``step_ns`` (the sample time [ns]) and
    ``realtime_settings`` (whether this process applies ``[realtime]``) before
    ``build``, and ``trace`` (the arrays
    declared in :attr:`traces`, allocated at START with one row per step).
    """

    #: Process name: its keys and files (``wire.NODE_INPUTS`` / ``NODE_OUTPUTS``).
    name = ""
    #: Channels it publishes beyond ``wire.NODE_OUTPUTS[name]`` (the table's ramp).
    extra_outputs: tuple[str, ...] = ()
    #: ``paced`` (owns the loop's clock), ``follows`` (driven by its inputs) or ``wall``.
    clock = "follows"
    #: Arrays of one row per step: name -> columns (0: one int64 value a step).
    traces: dict[str, int] = {}
    #: Keep its clock in real time (default: ``loop.mode == "realtime"``); a node may set it in ``build``.
    realtime: bool | None = None
    #: The process applies the ``[realtime]`` settings (when its session opens; a node may apply them sooner).
    realtime_settings = False

    def build(self, config) -> None:
        raise NotImplementedError

    def start(self, n_steps: int) -> None:
        """Allocate :attr:`trace` for ``n_steps`` steps (a node may check ``n_steps`` first)."""
        self.trace = {name: np.zeros((n_steps, width)) if width else np.zeros(n_steps, dtype=np.int64)
                      for name, width in self.traces.items()}

    def step(self, k: int) -> None:
        raise NotImplementedError

    def safe_stop(self, fault: Fault) -> None:
        """Reach the safe state after an early end (default: stop sending, nothing more to do)."""

    def stats(self) -> dict:
        """Counters beyond the runtime's for ``<name>.json``."""
        return {}

    def arrays(self) -> dict:
        """Arrays beyond the traces for ``<name>.npz``."""
        return {}


def blocks_module(spec: str):
    """The module building the loop blocks (default :mod:`rtdsst.loop.build`).

    It provides ``build_soil_block(config)``, ``build_compensator_block(config)``,
    ``build_emulator_block(config)``, ``build_blocks(config)`` and
    ``integrated_solutions(config, ...)``.
    """
    try:
        return importlib.import_module(spec)
    except ImportError as exc:
        raise ConfigError(f"--blocks {spec!r}: cannot import the block factory module ({exc})") from None


def check_split_schedule(config, node: str = "") -> None:
    """The schedules the split processes run: the ring always, ``pipelined`` with rtdsst's own table on one host.

    ``pipelined`` (:mod:`rtdsst.loop.schedule`; each node's step k takes step k-1 of
    its input) runs in lockstep, and in real time with each node on its own clock and
    the loop's data in shared memory (:mod:`rtdsst.bridge.mailbox`): one host, so not
    on the ``multihost`` profile. The lab's table (``table.link.kind = "udp"``, the
    link node) runs the ring only: its controller applies command k over sample k.

    Parameters
    ----------
    config : TestConfig
        The effective test description.
    node : str, optional
        The process checking (the link node refuses ``pipelined`` whatever the config says).

    Raises
    ------
    ConfigError
        ``loop.schedule`` is a schedule this process (or the test's table) cannot run.
    """
    schedule = config.loop.schedule
    if schedule == "ring":
        return
    if node == "link" or config.table.link.kind == "udp":
        raise ConfigError(f'loop.schedule: found {schedule!r}, expected "ring" with a lab\'s table '
                          f'(table.link.kind = "udp": its controller applies command k over sample k, the '
                          f"ring's timing; the in-process loop, rtdsst loop, runs {schedule!r})")
    if config.loop.mode == "realtime" and config.zenoh.profile == "multihost":
        raise ConfigError(f'zenoh.profile: found "multihost" with loop.schedule = {schedule!r} in real time, '
                          'expected a profile of one host ("auto", "mesh", "local" or "secure"): the pipelined '
                          "loop passes its data through shared memory")


#: The followers that share one process on the pipelined schedule in real time
#: (``realtime.followers = "one-process"``), in step order: the emulator's measurement
#: goes to the soil, the clock owner, so it is put first; the compensator's command is
#: for the emulator's next step.
COHOSTED_FOLLOWERS = ("emulator", "compensator")


def process_groups(config, names) -> tuple[tuple[str, ...], ...]:
    """The processes that run the nodes ``names``: each a tuple of the nodes it steps, in order.

    One node a process, except on the pipelined schedule in real time with the
    sample-clock emulator and ``realtime.followers = "one-process"``: the compensator
    and the emulator then share one (:data:`COHOSTED_FOLLOWERS`, :func:`run_nodes`), so
    their core wakes once a step instead of twice (a paced wake-up alone costs a
    process 20-35 us of CPU on a VM; docs/realtime.md).

    Parameters
    ----------
    config : TestConfig
        The effective test description.
    names : sequence of str
        The processes to start, in start order.

    Returns
    -------
    tuple of tuple of str
        The groups, in the order of their first node in ``names``.
    """
    from rtdsst.loop.schedule import clock_schedule

    names = tuple(names)
    shared = (clock_schedule(config) == "pipelined" and config.realtime.followers == "one-process"
              and config.emulator.clock != "wall" and all(n in names for n in COHOSTED_FOLLOWERS))
    groups = []
    for name in names:
        group = COHOSTED_FOLLOWERS if shared and name in COHOSTED_FOLLOWERS else (name,)
        if group not in groups:  # the shared one where its first node is
            groups.append(group)
    return tuple(groups)


def run_node(node: LoopNode, options: NodeOptions, runtime=NodeRuntime) -> int:
    """Run ``node`` as the process ``options.name`` from build to files; returns the exit code.

    ``runtime`` makes the node's bus from ``(options, extra_outputs=...)`` (tests give a fake one).
    """
    return run_nodes([(node, options)], runtime)


def run_nodes(members, runtime=NodeRuntime) -> int:
    """Run the loop nodes ``members`` in this process, each step in their order; returns the exit code.

    ``members`` is a list of ``(node, options)``; one is the usual process
    (:func:`run_node`). Several share the process's clock (:func:`check_cohosted`:
    followers on the pipelined schedule in real time, :func:`process_groups`): each
    keeps its own session, handshake, heartbeat, traces and files, and step k of each
    runs in turn, so the process wakes once a step. The first node's ``[realtime]``
    settings are the process's. An early end of one ends the others at once, each in
    its safe state (they only followed it: exit code SAFE_STOP), and the process exits
    with the worst code of its nodes.

    ``runtime`` makes each node's bus from ``(options, extra_outputs=...)`` (tests give a fake one).
    """
    members = [(node, options if i == 0 else replace(options, realtime_settings=False))
               for i, (node, options) in enumerate(members)]
    names = [options.name or node.name for node, options in members]
    ios: list = [None] * len(members)
    codes = [ExitCode.OK] * len(members)
    try:
        for (node, options), name in zip(members, names):
            config = options.config
            check_split_schedule(config, name)
            node.factory = blocks_module(options.blocks)
            node.step_ns = config.loop.period_ns
            node.realtime_settings = options.realtime_settings
            node.build(config)
        check_cohosted(members, names)
        for i, (node, options) in enumerate(members):
            ios[i] = node.io = runtime(options, extra_outputs=node.extra_outputs)
        _handshake(ios, names)
        for (node, options), io in zip(members, ios):
            io.allocate_timing(io.n_steps)
            node.start(io.n_steps)
            realtime = options.config.loop.mode == "realtime" if node.realtime is None else node.realtime
            io.start_clock(node.clock, node.step_ns, realtime)
        steppers = [(node.step, io.end_step) for (node, _), io in zip(members, ios)]
        current = 0
        try:
            for k in range(ios[0].n_steps):
                for current in range(len(steppers)):  # which one, should it end the loop
                    step, end_step = steppers[current]
                    step(k)
                    end_step(k)
            for io in ios:
                io.state = wire.NodeState.DONE
        except Exception as exc:  # any early end while running: announce it, then the safe states
            codes[current], fault = _end_running(ios[current], names[current], exc)
            members[current][0].safe_stop(fault)
            for i, (node, _) in enumerate(members):
                if i != current:
                    codes[i], followed = _end_running(ios[i], names[i], _cohost_ended(names[current], fault))
                    node.safe_stop(followed)
    except NodeStopped as exc:  # before START (a signal, STOP, an abort): nothing moved
        for i, io in enumerate(ios):
            if io is not None:
                io.state = wire.NodeState.STOPPED
                io.reason = str(exc)
            codes[i] = ExitCode.SAFE_STOP
    except Exception as exc:  # before START: it could not join the test
        for i, name in enumerate(names):
            codes[i] = _end_before_start(ios[i], name, exc)
    finally:
        for io in ios:
            if io is not None:
                io.close()
        if members[0][1].realtime_settings:
            # the loop, its safe stop and its last messages are over (the session closed at its
            # priority, so they all left): the files at the normal policy. At the chain's priority on
            # the critical core this work held off the kernel's deferred network work (its softirq
            # thread runs at the normal policy): the link's FINAL datagram reached the controller
            # after its 50-period watchdog had ramped the table, in 8 of 12 runs (0 of 6 written here).
            from rtdsst.rt import settings

            settings.restore_normal()
        for (node, options), name, io in zip(members, names, ios):
            if io is not None:
                if getattr(io, "applied", None) is None and getattr(ios[0], "applied", None) is not None:
                    io.applied = ios[0].applied  # the process's settings, applied once
                _write_files(options.out_dir, name, node, io)
    return int(_worst(codes))


def check_cohosted(members, names) -> None:
    """Several nodes share a process only as followers on the pipelined schedule in real time.

    Each then keeps its own deadlines on the soil's grid (the ``grid`` clock, set by its
    ``build``) and takes step k-1 of its inputs, so stepping them in turn never waits
    for a node further on in the same process. A ring, lockstep, the clock owner or the
    wall-clock emulator would: refused.

    Raises
    ------
    ConfigError
        A node of several in one process is not on the ``grid`` clock.
    """
    if len(members) < 2:
        return
    for (node, _), name in zip(members, names):
        if node.clock != "grid":
            raise ConfigError(f"rtdsst node {' --and '.join(names)}: {name} runs on the {node.clock!r} clock, "
                              'expected "grid": nodes share a process only as followers on the pipelined '
                              'schedule in real time (loop.schedule = "pipelined", --mode realtime, the '
                              'emulator on its sample clock)')


def _handshake(ios, names) -> None:
    """Every node's handshake at once (each waits for START on its own session; threads for several)."""
    if len(ios) == 1:
        ios[0].handshake()
        return
    import threading

    errors: list = [None] * len(ios)

    def run(i):
        try:
            ios[i].handshake()
        except BaseException as exc:  # handed to the main thread
            errors[i] = exc
            for j, other in enumerate(ios):  # the others stop waiting for a START that will not help
                if j != i:
                    other.request_stop(f"{names[j]}: {names[i]} in this process could not join ({exc})")

    threads = [threading.Thread(target=run, args=(i,), name=f"handshake-{name}") for i, name in enumerate(names)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    first = next((e for e in errors if e is not None and not isinstance(e, NodeStopped)), None)
    first = first or next((e for e in errors if e is not None), None)
    if first is not None:
        raise first


def _cohost_ended(name: str, fault: Fault) -> Fault:
    """What a node whose process companion ``name`` ended early with ``fault`` follows (external)."""
    followed = Fault(fault.cause, f"{name} in this process ended: {fault.describe()}", fault.step,
                     node=fault.node or name)
    followed.external = True
    return followed


def _worst(codes) -> ExitCode:
    """The exit code of a process from its nodes': a fault, then a user error, then a safe stop, then OK."""
    for code in (ExitCode.FAULT, ExitCode.USAGE, ExitCode.SAFE_STOP):
        if code in codes:
            return code
    return max(codes, default=ExitCode.OK)


def _as_fault(exc: BaseException, name: str, step: int) -> Fault:
    """Any way a node's loop can end early, as a :class:`Fault` (cause, message, step)."""
    from rtdsst.loop.blocks import LimitExceeded

    if isinstance(exc, Fault):
        return exc
    if isinstance(exc, NodeStopped):
        return Fault(wire.AbortCause.SIGNAL, f"{name} stopped: {exc}", step)
    if isinstance(exc, LimitExceeded):
        return Fault(wire.AbortCause.LIMIT, f"{name}: {exc}", step)
    return Fault(wire.AbortCause.ERROR, f"{name}: {type(exc).__name__}: {exc}", step)


def _end_running(io: NodeRuntime, name: str, exc: BaseException) -> tuple[ExitCode, Fault]:
    """Final state, announcement and exit code of a node whose loop ended early with ``exc``.

    A node that only followed (another process's abort, a STOP or a signal) ends with
    :attr:`ExitCode.SAFE_STOP`; one that saw the fault itself with :attr:`ExitCode.FAULT`.
    """
    fault = _as_fault(exc, name, io.counts["steps"])
    follower = getattr(fault, "external", False) or fault.cause == wire.AbortCause.SIGNAL
    print(f"rtdsst node {name}: {'safe stop' if follower else 'error'}: {fault.describe()}", file=sys.stderr,
          flush=True)
    io.state = wire.NodeState.STOPPED if follower else wire.NodeState.FAILED
    io.reason = fault.describe()
    io.publish_abort(fault)
    return (ExitCode.SAFE_STOP if follower else ExitCode.FAULT), fault


def _end_before_start(io: NodeRuntime | None, name: str, exc: BaseException) -> ExitCode:
    """A node that could not join: its message on stderr and in its last status."""
    print(f"rtdsst node {name}: error: {exc}", file=sys.stderr, flush=True)
    if io is not None:
        io.state = wire.NodeState.FAILED
        io.reason = str(exc)
    return ExitCode.USAGE if isinstance(exc, RtdsstError) else ExitCode.FAULT


def _write_files(out_dir, name: str, node: LoopNode, io: NodeRuntime) -> None:
    steps = io.counts["steps"]
    arrays = {key: a[:steps] for key, a in getattr(node, "trace", {}).items()}
    arrays.update(node.arrays())
    arrays.update(io.timing_arrays(steps))
    write_node_files(out_dir, name, dict(io.stats(), **node.stats()), **arrays)


def write_node_files(out_dir, name: str, stats: dict, **arrays) -> None:
    """``RUN_DIR/<name>.json`` (counters) and ``RUN_DIR/<name>.npz`` (its time histories)."""
    if out_dir is None:
        return
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / f"{name}.json").write_text(json.dumps(stats, indent=2, default=float) + "\n")
    np.savez(out / f"{name}.npz", **arrays)
