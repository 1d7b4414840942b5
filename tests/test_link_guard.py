"""The link node's table guard against the reference controller (a lab's table stand-in) on loopback.

The node runs in this process with a scripted runtime in place of Zenoh (the commands it
receives are the test's, what it publishes is kept), lockstep: each command is sent when
the last sample came, so nothing depends on the host's load. The guard is the emulator's
(:class:`rtdsst.safety.guard.TableGuard`): limits counted by kind, the force interlock,
the ramp-down.
"""

from __future__ import annotations

import math
import time
from types import SimpleNamespace

import numpy as np
import pytest

from rtdsst.bridge import wire
from rtdsst.bridge.wire import measurement_row
from rtdsst.config import parse_config
from rtdsst.link.controller import ReferenceController, controller_arguments
from rtdsst.nodes.link import LinkNode
from rtdsst.safety.faults import Fault
from rtdsst.table.limits import LIMIT_KINDS

#: Where each quantity sits in a measurement row of the paper's specimen.
ROW = measurement_row()

RATE = 1000.0
#: A live sensor never reads a constant (the armed node's sensor check refuses a dead channel).
NOISE = ["--noise", "1e-4", "--channel-noise", "x_table:1e-7", "--channel-noise", "v_table:1e-6"]
PATIENT = ["--watchdog", "5000"]


def _config(port: int = 25000, **limits):
    toml = f'[loop]\nrate = {RATE}\nmode = "lockstep"\n[table.link]\nkind = "udp"\nbind_port = 0\n' \
           f'port = {port}\narmed = true\nsensor_check_samples = 100\n' \
           + ("[limits]\n" + "".join(f"{k} = {v!r}\n".replace("'", '"') for k, v in limits.items()) if limits else "")
    return parse_config(toml, source="link-guard.toml")


class ScriptedRuntime:
    """What the node sees of its runtime: the commands it receives, what it publishes, its events."""

    def __init__(self, drives):
        self.drives = drives
        self.counts = dict(steps=0, held=0, late=0)
        self.published = {"measurement": [], "ramp": []}
        self.events = []
        self.t0_ns = time.time_ns()  # START's t0: now (the silence limit counts from it)

    def receive(self, channel, k):
        return SimpleNamespace(values=(self.drives[k], 0.0, 0.0, 0.0), slip=0)

    def mark_input(self, k):
        pass

    def account(self, k, slip):
        return slip

    def publish(self, channel, k, t_ns, values, slip=0):
        self.published[channel].append((k, list(values)))

    def publish_status(self):
        pass

    def event(self, text, level, step):
        self.events.append((level, text))


def _run_node(binary, drives, controller_limits=None, **limits):
    """Run the link node over ``drives`` as the runner does: (node, runtime, fault or None, controller summary)."""
    probe = _config(**(controller_limits or limits))
    with ReferenceController(controller_arguments(probe) + NOISE + PATIENT, binary=binary) as ctl:
        config = _config(port=ctl.port, **limits)
        node = LinkNode()
        node.step_ns = int(round(1e9 / RATE))
        node.build(config)
        node.io = io = ScriptedRuntime(drives)
        node.start(len(drives))
        fault = None
        try:
            for k in range(len(drives)):
                node.step(k)
                io.counts["steps"] += 1
        except Fault as exc:
            fault = exc
            node.safe_stop(exc)
    return node, io, fault, ctl.summary


@pytest.mark.parametrize("on_limit", ["saturate", "abort"])
def test_a_payload_force_beyond_the_limit_stops_the_test_and_ramps_the_table_down(binary, on_limit):
    # 1 m/s^2 at 2 Hz: the payload (6.7 t) answers with several kN of base shear; the limit is 2 kN
    n = 1500
    drives = (1.0 * np.sin(2 * np.pi * 2.0 * np.arange(n) / RATE)).tolist()
    node, io, fault, summary = _run_node(binary, drives, force=2000.0, on_limit=on_limit)
    assert fault is not None and fault.cause == wire.AbortCause.LIMIT and "force interlock" in str(fault)
    # independent of the guard: the first published-or-faulted sample whose |base shear| passed 2 kN
    shear = np.abs(node.trace["measurement"][:, ROW.base_shear])
    first = int(np.argmax(shear > 2000.0))
    assert shear[first] > 2000.0 and fault.step == first and io.counts["steps"] == first
    assert [k for k, _ in io.published["measurement"]] == list(range(first))  # the faulted sample never went out
    assert node.guard.counts()["force_exceeded"] >= 1 and node.guard.counts()["limited"] == 0
    # the safe stop: the ramp went through the controller and the commanded motion is at rest
    info = node.ramp_info
    assert info["cause"] == "limit" and 0 < info["samples"] == len(node.ramp_rows)
    assert info["duration_s"] <= node.config.limits.ramp_down + 1e-9
    assert abs(node.link.shaper.velocity) < 1e-9 and abs(node.link.shaper.acceleration) < 1e-9
    assert len(io.published["ramp"]) > 0.5 * info["samples"]
    assert any("ramp-down" in text for _level, text in io.events)
    assert summary["commands"] >= first + 1 + info["samples"]
    assert summary["trips"] == 0 and summary["watchdog_ramps"] == 0  # rtdsst stopped it, not the controller


def test_the_link_node_counts_each_changed_command_once_by_the_limit_it_met(binary):
    # the PC's limits tight, the controller's (the table's own trips) the defaults: only the governor acts
    limits = dict(stroke=0.02, velocity=0.1, acceleration=5.0)
    drives = [0.0] * 50
    drives += [20.0, -20.0] * 3  # beyond the acceleration limit
    drives += [math.nan]  # not a number: replaced by 0
    drives += [3.0] * 800  # up to the velocity limit, then braking before the stroke end
    drives += [-3.0] * 800
    node, io, fault, summary = _run_node(binary, drives, controller_limits={}, **limits)
    assert fault is None and io.counts["steps"] == len(drives)
    counts = node.stats()
    sent = np.array([row[wire.MEASUREMENT.field_names.index("command_applied")]
                     for _k, row in io.published["measurement"]])
    asked = np.array(drives)
    changed = int(np.sum(~(sent == asked)))  # independent of the guard: every command not sent as asked
    assert counts["limited"] == changed == sum(counts[f"limited_{kind}"] for kind in LIMIT_KINDS)
    assert counts["limited_acceleration"] == 6 and counts["limited_invalid"] == 1
    assert counts["limited_velocity"] > 0 and counts["limited_stroke"] > 0
    assert np.max(np.abs(sent)) <= 5.0 and counts["force_exceeded"] == 0
    assert summary["trips"] == 0


def test_with_on_limit_abort_a_changed_command_stops_the_link_node_after_it_was_sent_saturated(binary):
    drives = [0.0] * 200 + [7.5] + [0.0] * 100
    node, io, fault, summary = _run_node(binary, drives, acceleration=5.0, on_limit="abort")
    assert fault is not None and fault.cause == wire.AbortCause.LIMIT and fault.step == 200
    assert "acceleration limit" in str(fault) and node.stats()["limited_acceleration"] == 1
    assert node.ramp_info["samples"] > 0 and abs(node.link.shaper.velocity) < 1e-9
