"""The one node lifecycle (rtdsst.nodes.runner): every way a node's life ends maps to one exit code and its files."""

from __future__ import annotations

import json

import numpy as np
import pytest

from rtdsst.bridge import wire
from rtdsst.config import TestConfig, replace_in
from rtdsst.errors import ConfigError
from rtdsst.nodes.runner import LoopNode, run_node
from rtdsst.nodes.runtime import NodeOptions, NodeStopped
from rtdsst.nodes.session import ExitCode
from rtdsst.safety.faults import Fault


class FakeRuntime:
    """The bus a node sees, without Zenoh: START with ``n`` steps, records what the runner does."""

    instances: list = []

    def __init__(self, options, extra_outputs=(), n=5, fail_handshake=None):
        self.options = options
        self.counts = dict(steps=0, late=0, lost=0, held=0, overruns=0)
        self.state = wire.NodeState.WAITING
        self.reason = ""
        self.n_steps, self.t0_ns = n, 0
        self.fail_handshake = fail_handshake
        self.calls = []
        self.announced = None
        FakeRuntime.instances.append(self)

    def handshake(self):
        if self.fail_handshake is not None:
            raise self.fail_handshake
        self.state = wire.NodeState.RUNNING
        return self.t0_ns, self.n_steps

    def allocate_timing(self, n):
        self.timing = {"input_ns": np.zeros(n, dtype=np.int64)}

    def timing_arrays(self, steps):
        return {k: a[:steps] for k, a in getattr(self, "timing", {}).items()}

    def start_clock(self, clock, step_ns, realtime):
        self.calls.append(("clock", clock, realtime))

    def end_step(self, k):
        self.counts["steps"] = k + 1
        self.calls.append(("end_step", k))

    def publish_abort(self, fault):
        self.announced = fault

    def close(self):
        self.calls.append(("close",))

    def stats(self):
        return dict(self.counts, state=wire.NodeState(self.state).name.lower(), reason=self.reason)


class CountingNode(LoopNode):
    """Writes k into its trace; fails at ``fail_at`` with ``error`` (None: runs to the end)."""

    name = "compensator"
    traces = {"command": 2}

    def __init__(self, fail_at=None, error=None, build_error=None):
        self.fail_at, self.error, self.build_error = fail_at, error, build_error
        self.stopped_with = None

    def build(self, config):
        if self.build_error is not None:
            raise self.build_error

    def step(self, k):
        if k == self.fail_at:
            raise self.error
        self.trace["command"][k] = (k, -k)

    def safe_stop(self, fault):
        self.stopped_with = fault

    def stats(self):
        return {"extra": 1}


def _run(node, tmp_path, **runtime_kw):
    FakeRuntime.instances.clear()
    options = NodeOptions(node.name, TestConfig(), out_dir=tmp_path, blocks="rtdsst.loop.build")
    code = run_node(node, options, runtime=lambda o, extra_outputs=(): FakeRuntime(o, extra_outputs, **runtime_kw))
    rt = FakeRuntime.instances[0] if FakeRuntime.instances else None
    return code, rt


def _files(tmp_path, name="compensator"):
    with np.load(tmp_path / f"{name}.npz") as data:  # read whole and closed
        arrays = {key: data[key] for key in data.files}
    return json.loads((tmp_path / f"{name}.json").read_text()), arrays


def test_a_run_to_the_end_is_done_exit_0_with_every_step_in_its_files(tmp_path):
    node = CountingNode()
    code, rt = _run(node, tmp_path)
    assert code == ExitCode.OK == 0
    assert [c for c in rt.calls if c[0] == "end_step"] == [("end_step", k) for k in range(5)]
    assert rt.calls[0] == ("clock", "follows", True) and rt.calls[-1] == ("close",)
    stats, arrays = _files(tmp_path)
    assert stats["state"] == "done" and stats["steps"] == 5 and stats["extra"] == 1
    assert arrays["command"][:, 0].tolist() == [0, 1, 2, 3, 4] and arrays["input_ns"].shape == (5,)
    assert node.stopped_with is None


def test_its_own_fault_is_announced_ends_in_the_safe_state_and_exit_1(tmp_path):
    node = CountingNode(fail_at=3, error=Fault(wire.AbortCause.DIVERGENCE, "drive diverged", 3))
    code, rt = _run(node, tmp_path)
    assert code == ExitCode.FAULT == 1
    assert rt.announced is node.stopped_with and node.stopped_with.cause == wire.AbortCause.DIVERGENCE
    stats, arrays = _files(tmp_path)
    assert stats["state"] == "failed" and "drive diverged" in stats["reason"]
    assert arrays["command"].shape == (3, 2)  # the steps done, not the ones allocated


def test_following_another_process_s_abort_or_a_signal_is_a_safe_stop_exit_3(tmp_path):
    external = Fault(wire.AbortCause.PEER_LOST, "abort received: peer lost in soil", 2, node="soil")
    external.external = True
    for error in (external, NodeStopped("signal SIGTERM")):
        node = CountingNode(fail_at=2, error=error)
        code, _rt = _run(node, tmp_path)
        assert code == ExitCode.SAFE_STOP == 3
        assert node.stopped_with is not None
        assert _files(tmp_path)[0]["state"] == "stopped"


def test_any_other_exception_while_running_is_this_node_s_fault(tmp_path):
    node = CountingNode(fail_at=1, error=ZeroDivisionError("x"))
    code, rt = _run(node, tmp_path)
    assert code == ExitCode.FAULT
    assert node.stopped_with.cause == wire.AbortCause.ERROR and "ZeroDivisionError" in node.stopped_with.describe()


def test_a_bad_test_description_stops_the_build_with_exit_2_and_no_session(tmp_path, capsys):
    code, rt = _run(CountingNode(build_error=ConfigError("structure.masses: found -1; expected > 0")), tmp_path)
    assert code == ExitCode.USAGE == 2 and rt is None
    assert "rtdsst node compensator: error: structure.masses" in capsys.readouterr().err
    assert not (tmp_path / "compensator.json").exists()


@pytest.mark.parametrize("error, code, state", [
    (NodeStopped("control STOP during the handshake"), ExitCode.SAFE_STOP, "stopped"),
    (RuntimeError("handshake not done after 5 s"), ExitCode.FAULT, "failed"),
])
def test_an_end_before_start_moves_nothing_and_still_writes_the_node_s_files(tmp_path, error, code, state):
    node = CountingNode()
    got, rt = _run(node, tmp_path, fail_handshake=error)
    assert got == code and node.stopped_with is None  # nothing moved: no safe state to reach
    assert rt.calls == [("close",)]
    assert _files(tmp_path)[0]["state"] == state


@pytest.mark.parametrize("applied", [True, False])
def test_a_placed_node_writes_its_files_at_the_normal_policy_after_its_session_closed(tmp_path, monkeypatch, applied):
    """The session closes at the node's priority (its abort and last status leave before a follower's exit is
    seen), the files are written at the normal policy: at the chain's priority on the critical core that work
    held off the delivery of the link's FINAL datagram until the controller's watchdog ramped."""
    from rtdsst.rt import settings

    order = []
    monkeypatch.setattr(settings, "restore_normal", lambda **kw: order.append("normal"))
    monkeypatch.setattr("rtdsst.nodes.runner.write_node_files", lambda *a, **kw: order.append("files"))
    monkeypatch.setattr(FakeRuntime, "close", lambda self: order.append("close"))
    node = CountingNode(fail_at=3, error=Fault(wire.AbortCause.DIVERGENCE, "drive diverged", 3))
    node.safe_stop = lambda fault: order.append("safe stop")
    FakeRuntime.instances.clear()
    options = NodeOptions(node.name, TestConfig(), out_dir=tmp_path, blocks="rtdsst.loop.build",
                          realtime_settings=applied)
    run_node(node, options, runtime=lambda o, extra_outputs=(): FakeRuntime(o, extra_outputs))
    assert order == (["safe stop", "close", "normal", "files"] if applied else ["safe stop", "close", "files"])


# --- several nodes in one process (the followers of the pipelined schedule in real time) -------------------------


class GridNode(CountingNode):
    """A follower on the pipelined schedule's grid; notes each step in the shared ``order``."""

    clock = "grid"

    def __init__(self, name, order, **kw):
        super().__init__(**kw)
        self.name, self.order = name, order
        self.traces = {name: 2}

    def step(self, k):
        self.order.append((self.name, k))
        if k == self.fail_at:
            raise self.error
        self.trace[self.name][k] = (k, -k)


class StoppableRuntime(FakeRuntime):
    def request_stop(self, reason):
        self.stop_reason = reason


def _run_together(nodes, tmp_path, **runtime_kw):
    from rtdsst.nodes.runner import run_nodes

    FakeRuntime.instances.clear()
    members = [(n, NodeOptions(n.name, TestConfig(), out_dir=tmp_path, blocks="rtdsst.loop.build")) for n in nodes]
    code = run_nodes(members, runtime=lambda o, extra_outputs=(): StoppableRuntime(o, extra_outputs, **runtime_kw))
    return code, list(FakeRuntime.instances)


def test_nodes_sharing_a_process_step_in_turn_each_with_its_own_files(tmp_path):
    order = []
    emulator, compensator = GridNode("emulator", order), GridNode("compensator", order)
    code, ios = _run_together([emulator, compensator], tmp_path)
    assert code == ExitCode.OK
    assert order == [(name, k) for k in range(5) for name in ("emulator", "compensator")]
    for name in ("emulator", "compensator"):
        stats, arrays = _files(tmp_path, name)
        assert stats["state"] == "done" and stats["steps"] == 5
        assert arrays[name][:, 0].tolist() == [0, 1, 2, 3, 4]
    assert [rt.options.realtime_settings for rt in ios] == [False, False]  # only the first would apply them


def test_a_fault_of_one_node_ends_the_other_in_its_safe_state_at_once(tmp_path):
    order = []
    emulator = GridNode("emulator", order)
    compensator = GridNode("compensator", order, fail_at=3, error=Fault(wire.AbortCause.DIVERGENCE,
                                                                        "drive diverged", 3))
    code, ios = _run_together([emulator, compensator], tmp_path)
    assert code == ExitCode.FAULT  # the process's worst: the compensator's own fault
    assert order[-2:] == [("emulator", 3), ("compensator", 3)]  # nothing stepped after it
    assert ios[1].announced is compensator.stopped_with  # its fault is announced, by it
    assert ios[0].announced is None or getattr(ios[0].announced, "external", False)
    followed = emulator.stopped_with  # the table node ramps the table down: its safe state
    assert followed is not None and followed.external and followed.cause == wire.AbortCause.DIVERGENCE
    assert "compensator in this process ended" in followed.describe()
    assert _files(tmp_path, "emulator")[0]["state"] == "stopped"
    assert _files(tmp_path, "compensator")[0]["state"] == "failed"


def test_only_followers_on_the_grid_clock_share_a_process(tmp_path, capsys):
    order = []
    soil = GridNode("soil", order)
    soil.clock = "paced"  # the clock owner: stepping it in turn would hold its deadline for the others
    code, ios = _run_together([GridNode("emulator", order), soil], tmp_path)
    assert code == ExitCode.USAGE and ios == [] and order == []
    err = capsys.readouterr().err
    assert "soil runs on the 'paced' clock" in err and 'expected "grid"' in err


def test_a_node_that_cannot_join_stops_the_other_s_handshake(tmp_path):
    code, ios = _run_together([GridNode("emulator", []), GridNode("compensator", [])], tmp_path,
                              fail_handshake=RuntimeError("handshake not done after 5 s"))
    assert code == ExitCode.FAULT
    assert all("could not join" in rt.stop_reason for rt in ios)
    assert all(_files(tmp_path, n)[0]["state"] == "failed" for n in ("emulator", "compensator"))


def test_the_followers_share_a_process_only_pipelined_in_real_time_with_the_sample_clock():
    from rtdsst.nodes.runner import process_groups

    names = ("soil", "compensator", "emulator", "recorder")
    pipelined = replace_in(replace_in(TestConfig(), "loop.schedule", "pipelined"), "loop.mode", "realtime")
    assert process_groups(pipelined, names) == (("soil",), ("emulator", "compensator"), ("recorder",))
    alone = ((n,) for n in names)
    assert process_groups(replace_in(pipelined, "realtime.followers", "separate"), names) == tuple(alone)
    for key, value in (("loop.mode", "lockstep"), ("loop.schedule", "ring"), ("emulator.clock", "wall")):
        assert process_groups(replace_in(pipelined, key, value), names) == tuple((n,) for n in names), key
    assert process_groups(pipelined, ("soil", "compensator", "recorder")) == (("soil",), ("compensator",),
                                                                               ("recorder",))


def test_every_stop_signal_handler_of_a_process_hears_a_signal():
    import os
    import signal

    from rtdsst.nodes.session import StopSignals

    heard = []
    first = StopSignals(lambda why: heard.append(("first", why)))
    second = StopSignals(lambda why: heard.append(("second", why)))
    try:
        os.kill(os.getpid(), signal.SIGTERM)
    finally:
        second.restore()
        first.restore()
    assert heard == [("second", "signal SIGTERM"), ("first", "signal SIGTERM")]
