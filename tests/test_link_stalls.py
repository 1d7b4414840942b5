"""How the UDP link takes a stall: of this process, of the controller's answer, during the sensor check.

Against the reference controller program on loopback. Lockstep throughout (each command sent
when the last sample came or its wait ended): the assertions rest on lower bounds of waiting
(a wait of w seconds lasts at least w), never on how fast a loaded host runs.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import pytest

from rtdsst.bridge.wire import measurement_row
from rtdsst.config import parse_config
from rtdsst.link import SensorCheckError
from rtdsst.link.controller import ReferenceController, controller_arguments
from rtdsst.link.driver import drive_link
from rtdsst.link.udp import UdpLink
from rtdsst.nodes.link import SENSOR_CHECK_ATTEMPTS, LinkNode

#: Where each quantity sits in a measurement row of the paper's specimen.
ROW = measurement_row()

#: A live sensor never reads a constant (the armed node's sensor check refuses a dead channel).
NOISE = ["--noise", "1e-4", "--channel-noise", "x_table:1e-7", "--channel-noise", "v_table:1e-6"]
PATIENT = ["--watchdog", "5000"]  # the controller's own watchdog out of the way (but where it is the subject)


def _config(**link):
    toml = '[loop]\nrate = 1000.0\nmode = "lockstep"\n[table.link]\nkind = "udp"\nbind_port = 0\narmed = true\n' \
           + "".join(f"{k} = {v!r}\n" for k, v in link.items())
    return parse_config(toml, source="link-stalls.toml")


def _opened(config, port):
    spec = dataclasses.replace(config.table.link, port=port)
    return UdpLink(spec, 1e-3, config.limits, config.safety, masses=config.structure.masses).open()


def test_a_hold_holds_the_newest_sample_even_one_that_came_too_late_for_its_step(binary):
    k_late, dropped = 300, 100
    config = _config(hold_limit=1000, silence_periods=1000)
    # sample K 20 ms late, the next 100 never sent: steps K..K+100 are held; each held step waits
    # 0.3 ms at least, so sample K has come before the last of them
    flags = ["--delay", f"{k_late}:1:20000", "--drop", f"{k_late + 1}:{dropped}"]
    held_row_step = {}
    with ReferenceController(controller_arguments(config) + NOISE + PATIENT + flags, binary=binary) as ctl:
        with _opened(config, ctl.port) as link:
            record = drive_link(link, np.zeros(k_late + dropped + 50), pace=False, timeout=3e-4,
                                on_step=lambda k, row: held_row_step.__setitem__(k, link.row[ROW.command_step]))
    assert record.fault == ""
    assert not record.received[k_late:k_late + dropped + 1].any()  # sample K was never used for its step
    assert record.counters["late"] >= 1
    assert held_row_step[k_late] == k_late - 1  # at its own step, K had not come: K-1 held
    assert held_row_step[k_late + dropped] == k_late  # once it came, the hold holds it, not K-1


def test_a_stall_of_this_process_is_not_the_controllers_silence(binary):
    k = 200
    config = _config(hold_limit=1000, silence_periods=100)  # 0.1 s
    with ReferenceController(controller_arguments(config) + NOISE + PATIENT + ["--drop", str(k)],
                             binary=binary) as ctl:
        with _opened(config, ctl.port) as link:
            for j in range(k):
                assert link.exchange(j, 0.0, time.monotonic_ns() + 50_000_000) is not None
            time.sleep(0.3)  # this process stalls three silence limits; the controller was asked nothing
            assert link.exchange(k, 0.0, time.monotonic_ns() + 5_000_000) is None  # its sample dropped: held
            assert link.exchange(k + 1, 0.0, time.monotonic_ns() + 50_000_000) is not None
    assert link.counters.held == 1


def _node(config):
    node = LinkNode()
    node.step_ns = 1_000_000
    node.build(config)
    return node


def test_a_sensor_check_the_controllers_watchdog_stopped_is_run_again_from_step_0(binary, monkeypatch):
    config = _config(sensor_check_samples=200)
    stalled = []
    exchange = UdpLink.exchange

    def stall_once(self, k, drive, deadline_ns=None):
        if k == 100 and not stalled:  # the node's process stalls past the controller's watchdog, once
            stalled.append(k)
            time.sleep(0.3)
        return exchange(self, k, drive, deadline_ns)

    monkeypatch.setattr(UdpLink, "exchange", stall_once)
    with ReferenceController(controller_arguments(config) + NOISE + ["--watchdog", "40"], binary=binary) as ctl:
        node = _node(dataclasses.replace(config, table=dataclasses.replace(
            config.table, link=dataclasses.replace(config.table.link, port=ctl.port))))
        node.link.close()
    assert stalled and ctl.summary["watchdog_ramps"] == 1
    assert node.sensor_check_restarts == 1
    assert node.sensor_check.ok and node.sensor_check.samples == 200  # the second run, whole
    assert node.stats()["sensor_check"]["restarts"] == 1


def test_a_sensor_check_that_never_runs_to_its_end_refuses_to_arm(binary):
    # every run of the check loses its samples from 50 on: the controller silent past the limit, each time
    config = _config(sensor_check_samples=200, silence_periods=100)
    with ReferenceController(controller_arguments(config) + NOISE + PATIENT + ["--drop", "50:1000"],
                             binary=binary) as ctl:
        with pytest.raises(SensorCheckError, match=f"never ran to its end in {SENSOR_CHECK_ATTEMPTS} attempts"
                                                   r" \(last: controller: link: the controller at 127\.0\.0\.1"):
            _node(dataclasses.replace(config, table=dataclasses.replace(
                config.table, link=dataclasses.replace(config.table.link, port=ctl.port))))
    assert ctl.summary["commands"] >= SENSOR_CHECK_ATTEMPTS * 50


@pytest.mark.parametrize("hold_limit", [10, 1000])
def test_with_the_controllers_clock_a_loop_that_falls_behind_past_the_hold_limit_stops(binary, hold_limit):
    config = _config(clock="controller", hold_limit=hold_limit, silence_periods=1000)

    def stall(k, row):
        if k == 300:
            time.sleep(0.05)  # 50 of the controller's ticks: it holds command 300 meanwhile

    with ReferenceController(controller_arguments(config) + NOISE + PATIENT, binary=binary) as ctl:
        with _opened(config, ctl.port) as link:
            record = drive_link(link, np.zeros(600), on_step=stall)
    if hold_limit == 10:
        assert record.fault.startswith("hold: link: the controller at 127.0.0.1:"), record.fault
        assert "samples behind its clock (hold limit 10)" in record.fault
        assert record.steps <= 320  # at the stall (or, on a loaded host, at one of its own before it)
    else:  # the loop catches up (this driver is faster than the controller's clock): ridden through
        assert record.fault == "" and record.steps == 600
        assert record.counters["command_lag_max"] >= 40


@pytest.mark.parametrize("every, fault_step", [(5, 50), (12, None)])
def test_frequent_single_holds_past_a_tenth_of_the_window_stop_the_test(binary, monkeypatch, every, fault_step):
    config = _config(hold_limit=10, silence_periods=1000)  # the window: the last 100 steps
    wait = UdpLink._await

    def late_now_and_then(self, k, deadline_ns):
        if k % every == 0:  # as if the answer missed its window: held (it is read, late, next step)
            return self._held(k)
        return wait(self, k, deadline_ns)

    monkeypatch.setattr(UdpLink, "_await", late_now_and_then)
    with ReferenceController(controller_arguments(config) + NOISE + PATIENT, binary=binary) as ctl:
        with _opened(config, ctl.port) as link:
            record = drive_link(link, np.zeros(600), pace=False, timeout=0.05)
    assert record.counters["held_run_max"] == 1  # never two in a row: the consecutive rule never acts
    if fault_step is None:  # one in 12: at most 9 in any 100 steps
        assert record.fault == "" and record.steps == 600
    else:  # one in 5: the 11th hold, at step 50, is the 11th of the last 100 steps
        assert record.fault.startswith("hold: link: 11 of the last 100 steps held"), record.fault
        assert record.steps == fault_step
