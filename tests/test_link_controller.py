"""The UDP link against the reference controller program (C, cpp/reference_controller) on loopback.

A Python driver loop (rtdsst.link, no Zenoh) exchanges datagrams with the program.
No timing is asserted: the fault runs give the link generous hold and silence limits
(a loaded host only makes samples late, which is counted apart), and the runs that
compare numbers go in lockstep (each command sent when the last sample came).
"""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from _link_layouts import LOOP_FEEDS, SENSOR_HEAD, channels, layout_toml
from _udp_socket import dropped
from rtdsst.config import load_config, parse_config
from rtdsst.config.loader import replace_in
from rtdsst.link.codec import SENSOR_RAMPING, Check, DatagramLayout
from rtdsst.link.controller import ReferenceController, controller_arguments
from rtdsst.link.driver import LinkRecord, drive_link
from rtdsst.link.errors import SensorCheckError
from rtdsst.link.sensor_check import run_sensor_check
from rtdsst.link.udp import UdpLink

pytestmark = pytest.mark.realtime  # the reference controller keeps the wall clock


def udp_config(rate: float = 1000.0, clock: str = "rtdsst", armed: bool = True, sensors: str = "", **link):
    toml = f'[loop]\nrate = {rate}\n[table.link]\nkind = "udp"\nbind_port = 0\nclock = "{clock}"\n' \
           f'armed = {"true" if armed else "false"}\n' + "".join(f"{k} = {v!r}\n".replace("'", '"')
                                                              for k, v in link.items()) + sensors
    return parse_config(toml, source="link-test.toml")


#: The controller's watchdog (50 periods by default) must not take a stall of the test process on a
#: loaded host for a silent rtdsst (but in the watchdog's own test).
PATIENT = ["--watchdog", "5000"]


def run(binary, config, drives, extra=(), pace=True, timeout=None, controller_clock=None, guarded=False):
    """Drive ``drives`` through the program; return (record, controller summary, controller output).

    ``guarded``: each step checked by the link node's :class:`TableGuard` (its counts in the record's).
    """
    from rtdsst.safety.guard import TableGuard

    extra = list(extra) + PATIENT
    with ReferenceController(controller_arguments(config, controller_clock) + extra, binary=binary) as ctl:
        spec = dataclasses.replace(config.table.link, port=ctl.port)
        with UdpLink(spec, 1.0 / config.loop.rate, config.limits, config.safety,
                     masses=config.structure.masses).open() as link:
            guard = TableGuard.for_lab_table(config, link.dt, link.shaper.governor) if guarded else None
            record = drive_link(link, drives, pace=pace, timeout=timeout, guard=guard)
    return record, ctl.summary, ctl.output


def sweep(n: int, dt: float, amplitude: float = 0.5) -> np.ndarray:
    t = np.arange(n) * dt
    return amplitude * np.sin(2 * np.pi * (1.0 + 10.0 * t) * t) * np.minimum(1.0, t / 0.2)


# every channel the program measures, f64, so that the whole response is compared
ALL_CHANNELS = layout_toml("sensors", *SENSOR_HEAD, dict(name="command_step", type="u32"),
                           dict(name="status", type="u16"),
                           *channels(*LOOP_FEEDS, "d1", "d2", "d3", "d4", "d5", "x_table", "v_table"))


def emulator_response(config, commands) -> np.ndarray:
    """The emulator's table + specimen (rtdsst.table.EmulatedTable + ESStepper) under ``commands``."""
    from rtdsst.config.schema import EmulatorSpec
    from rtdsst.models.es import ESModel, ESStepper
    from rtdsst.table import EmulatedTable

    dt = 1.0 / config.loop.rate
    table = EmulatedTable(config.table, EmulatorSpec(), None, dt, substeps=1)
    es = ESStepper(ESModel.from_spec(config.structure), dt)
    out = np.zeros((len(commands), 13))
    start = 0.0
    for k, u in enumerate(commands):
        measured = table.step(float(u))
        end = table.true_acceleration
        es.step(start, end)
        start = end
        out[k] = (measured, *es.absolute_acceleration, *es.displacement, table.displacement, table.velocity)
    return out


FIELDS = ("a_table", "a1", "a2", "a3", "a4", "a5", "d1", "d2", "d3", "d4", "d5", "x_table", "v_table")


def errors_against_emulator(config, record) -> tuple[np.ndarray, np.ndarray]:
    """The emulator's response to the commands ``record`` sent, and each field's largest error / its peak."""
    want = emulator_response(config, record.command)
    got = np.column_stack([record.column(f) for f in FIELDS])
    peak = np.max(np.abs(want), axis=0)
    assert np.all(peak > 0)
    return want, np.max(np.abs(got - want), axis=0) / peak


def test_the_programs_default_layouts_are_the_specifications(binary):
    out = subprocess.run([str(binary), "--print-layouts"], capture_output=True, text=True, check=True).stdout
    link = load_config().table.link
    assert out.splitlines() == [f"command {DatagramLayout(link.command).controller_spec()}",
                                f"sensors {DatagramLayout(link.sensors).controller_spec()}"]


@pytest.mark.parametrize("rate", [1000.0, 2000.0])
def test_the_controllers_table_and_specimen_agree_with_the_emulators(binary, rate):
    # a 2 s sweep, lockstep: the program's exact discretisation (its own matrix exponential in C)
    # against the emulator's (scipy) for the same commands; tolerance 1e-6 of each channel's peak
    config = udp_config(rate, sensors=ALL_CHANNELS)
    n = int(2.0 * rate)
    record, summary, _ = run(binary, config, sweep(n, 1.0 / rate), pace=False, timeout=2.0)
    assert record.fault == "" and record.counters["ok"] == n and summary["commands"] == n
    _want, error = errors_against_emulator(config, record)
    assert np.all(error < 1e-6), dict(zip(FIELDS, error))
    assert np.array_equal(record.column("command_applied"), record.command)


def test_with_the_controllers_clock_each_sample_paces_the_loop_and_matches_the_emulator(binary):
    config = udp_config(1000.0, clock="controller", sensors=ALL_CHANNELS, hold_limit=1000, silence_periods=1000)
    n = 2000
    record, summary, _ = run(binary, config, sweep(n, 0.001))
    assert record.fault == "" and record.counters["ok"] == n
    # each sample says which command was applied over it (an older one when the host was late):
    # the emulator driven by those commands gives the same response
    applied = record.column("command_applied")
    assert np.all(np.isfinite(applied))
    steps = record.column("command_step")
    held = np.count_nonzero(steps < np.arange(n))
    assert np.all(steps <= np.arange(n)) and summary["late_commands"] >= held  # it ticks on after the last one
    want = emulator_response(config, applied)
    got = np.column_stack([record.column(f) for f in FIELDS])
    error = np.max(np.abs(got - want), axis=0) / np.max(np.abs(want), axis=0)
    assert np.all(error < 1e-6), dict(zip(FIELDS, error))


# --------------------------------------------------------------------------- faults

RIDE_THROUGH = dict(hold_limit=1000, silence_periods=1000)  # a loaded host never ends these runs
N_FAULT = 1000
K_FAULT = 400


@pytest.mark.parametrize("clock", ["rtdsst", "controller"])
@pytest.mark.parametrize("flags, counter", [
    (["--drop", f"{K_FAULT}:1"], "lost"),
    (["--duplicate", f"{K_FAULT}:1"], "duplicate"),
    (["--reorder", f"{K_FAULT}"], "out_of_order"),
    (["--malformed", f"{K_FAULT}:length"], "malformed_length"),
    (["--malformed", f"{K_FAULT}:magic"], "malformed_magic"),
    (["--malformed", f"{K_FAULT}:version"], "malformed_version"),
    (["--malformed", f"{K_FAULT}:nan"], "malformed_not_finite"),
])
def test_each_injected_fault_is_classified_counted_and_ridden_through(binary, flags, counter, clock):
    if clock == "controller" and counter.startswith("malformed_") and counter != "malformed_not_finite":
        pytest.skip("the same decoder path as the rtdsst clock")
    config = udp_config(clock=clock, **RIDE_THROUGH)
    record, summary, _ = run(binary, config, sweep(N_FAULT, 0.001, 0.2), extra=flags)
    c = record.counters
    assert record.fault == "" and record.steps == N_FAULT
    assert c[counter] == 1, c
    expected = dict(lost=0, duplicate=0, out_of_order=0, malformed=0)
    expected[counter if counter in expected else "malformed"] = 1
    if counter in ("malformed_length", "malformed_magic", "malformed_version"):
        expected["lost"] = 1  # a datagram that is not a sample says nothing of its step: that step never came
    assert {name: c[name] for name in expected} == expected, c
    assert not record.received[K_FAULT] or counter in ("duplicate", "out_of_order")  # the step itself was held
    assert c["ok"] + c["held"] == N_FAULT


def test_a_delay_past_the_hold_limit_ends_the_test_naming_the_link(binary):
    config = udp_config(hold_limit=50, silence_periods=1000)
    record, _, _ = run(binary, config, sweep(N_FAULT, 0.001, 0.2), extra=["--delay", f"{K_FAULT}:200:300000"])
    # the run of holds trips the hold limit at its 51st step; on a host that also held now and then before
    # the delay, the frequent-holds rule (a tenth of the last 500 steps) can trip a few steps earlier
    assert record.fault.startswith("hold: link: "), record.fault
    assert "no usable sample from the controller at 127.0.0.1:" in record.fault and "hold limit 50" in record.fault
    assert not record.received[K_FAULT:].any() and record.steps <= K_FAULT + 50
    assert record.counters["held_run_max"] >= record.steps - K_FAULT
    # the step that tripped was the 51st hold: of the run, or of the last 500 steps (10 x the limit)
    assert np.count_nonzero(~record.received[max(0, record.steps - 499):record.steps]) >= 50


def test_a_controller_that_stops_ends_the_test_by_the_silence_limit(binary):
    config = udp_config(hold_limit=100_000, silence_periods=200)
    record, summary, _ = run(binary, config, sweep(N_FAULT, 0.001, 0.2), extra=["--stop", f"{K_FAULT}"])
    assert record.fault.startswith("controller: link: the controller at 127.0.0.1:")
    assert "silent" in record.fault and "silence limit 200 periods" in record.fault
    assert K_FAULT < record.steps < N_FAULT and not record.received[K_FAULT:].any()


# --------------------------------------------------------------------------- the watchdog


def _drive_then_listen(binary, config, drives):
    """Drive, stop, and read what the controller sends on its own: (record, its samples, its summary)."""
    with ReferenceController(controller_arguments(config) + ["--watchdog", "50", "--ramp-time", "0.5"],
                             binary=binary) as ctl:
        spec = dataclasses.replace(config.table.link, port=ctl.port)
        with UdpLink(spec, 0.001, config.limits, config.safety).open() as link:
            # rtdsst clock in lockstep: the drive takes tens of ms (the controller's clock paces its own)
            record = drive_link(link, drives, pace=False, timeout=1.0)
            samples = []
            end = time.monotonic() + 10.0
            while time.monotonic() < end:
                n_bytes = link._receive(time.monotonic_ns() + 200_000_000)
                if n_bytes < 0:
                    break  # at rest, silent
                if link.decoder.decode(link._rx_view, n_bytes) is Check.OK:
                    samples.append((link.decoder.status, *link.decoder.physical))
    return record, samples, ctl.summary


@pytest.mark.parametrize("clock", ["rtdsst", "controller"])
def test_the_controllers_watchdog_ramps_the_table_down_when_the_driver_stops(binary, clock):
    config = udp_config(clock=clock, **RIDE_THROUGH)
    n = 625
    drives = 3.0 * np.cos(2 * np.pi * 2.0 * np.arange(n) * 0.001)  # stopped at full speed, no acceleration
    for _attempt in range(3):  # a stall of this process past the 50 periods during the drive: the watchdog acts early
        record, samples, summary = _drive_then_listen(binary, config, drives)
        if record.fault == "":
            break
    assert record.fault == "", record.fault  # the watchdog acted after the drive, not during it
    v_last = record.column("v_table")[np.isfinite(record.column("v_table"))][-1]
    assert summary["watchdog_ramps"] == 1
    ramp = [s for s in samples if s[0] & SENSOR_RAMPING]
    assert len(ramp) == 500  # every sample of the 0.5 s ramp, flagged
    v = np.array([s[1 + 7] for s in ramp])  # v_table
    assert abs(v_last) > 0.1 and abs(v[-1]) < 1e-3 * abs(v_last)
    assert np.max(np.abs(v)) <= 1.05 * 3.0 / (4 * np.pi)  # brought down from the commanded peak, never driven


# --------------------------------------------------------------------------- the dry run

LIVE = ["--noise", "0.02", "--channel-noise", "x_table:1e-5", "--channel-noise", "v_table:1e-4",
        "--bias", "a_table:0.05"]


def dry_run(binary, extra):
    config = udp_config(armed=False, hold_limit=10)
    with ReferenceController(controller_arguments(config) + LIVE + extra + PATIENT, binary=binary) as ctl:
        spec = dataclasses.replace(config.table.link, port=ctl.port)
        with UdpLink(spec, 0.001, config.limits, config.safety).open() as link:
            check, record = run_sensor_check(link, 1000, pace=False, timeout=2.0)
    return check, record


def test_the_dry_run_reports_every_channel_moves_nothing_and_arms_when_all_are_live(binary):
    check, record = dry_run(binary, [])
    assert [c.feeds for c in check.channels] == ["a_table", "a1", "a2", "a3", "a4", "a5", "x_table", "v_table"]
    assert check.ok, check.table()
    assert np.all(record.command == 0.0)
    a_table = check.channels[0]
    n = a_table.samples
    assert n == 1000
    assert abs(a_table.bias - 0.05) < 5 * 0.02 / math.sqrt(n)
    assert a_table.rms_noise == pytest.approx(0.02, rel=0.15)
    assert abs(check.channels[6].bias) < 5e-5  # the table did not move
    check.require_ok()


@pytest.mark.parametrize("flag, channel, verdict", [("--dead", "a3", "dead"), ("--nan", "a1", "not a number")])
def test_the_dry_run_refuses_to_arm_on_a_dead_or_nan_channel(binary, flag, channel, verdict):
    check, record = dry_run(binary, [flag, channel])
    verdicts = {c.feeds: c.verdict for c in check.channels}
    assert verdicts.pop(channel) == verdict and set(verdicts.values()) == {"ok"}, check.table()
    assert record.fault == "" and record.steps == 1000  # every sample read, however many were unusable
    with pytest.raises(SensorCheckError, match=rf"refusing to arm: {channel} \({verdict}\)"):
        check.require_ok()


# --------------------------------------------------------------------------- identification


@pytest.mark.slow  # a 60 s sweep in lockstep, then the fit (~20 s)
def test_a_sweep_through_the_link_identifies_the_controllers_table(binary, tmp_path):
    from rtdsst.identify.fit import compare_models
    from rtdsst.identify.from_run import identify_from_run
    from rtdsst.identify.sweep import sine_sweep
    from rtdsst.table import TableModel

    config = udp_config(**RIDE_THROUGH)
    nominal = TableModel.from_spec(config.table)
    true = nominal.perturbed((0.0, 0.15, -0.1, 0.1, -0.15), gain_error=0.05)  # the lab's table is not nominal
    lab = replace_in(replace_in(config, "table.numerator", [float(x) for x in true.numerator]),
                     "table.denominator", [float(x) for x in true.denominator])
    s = sine_sweep(60.0, 0.001, f_end=40.0, amplitude=1.0)
    with ReferenceController(controller_arguments(lab) + PATIENT, binary=binary) as ctl:
        spec = dataclasses.replace(config.table.link, port=ctl.port)
        with UdpLink(spec, 0.001, config.limits, config.safety).open() as link:
            record = drive_link(link, s.acceleration, pace=False, timeout=2.0)
    assert record.fault == "" and record.counters["held"] == 0
    record.save(tmp_path / "sweep")
    assert LinkRecord.load(tmp_path / "sweep").steps == record.steps
    result = identify_from_run(tmp_path / "sweep", reference=true)
    c = result.comparison
    # against the controller's own G, the tolerances of the procedure on the emulator (tests/test_identify.py):
    # poles 5 %, DC gain 3 %, magnitude 3 % and phase 1 deg over 0.5-40 Hz (the sweep's band; the fastest
    # pole, ~150 Hz, is the least determined)
    assert np.all(c.pole_errors_percent < 5.0), c
    assert abs(c.dc_gain_error_percent) < 3.0 and c.max_magnitude_error_percent < 3.0 and c.max_phase_error_deg < 1.0
    assert np.max(compare_models(nominal, true).pole_errors_percent) > 15.0  # the nominal G would not do

    # the command line writes a [table] fragment that a test description takes
    out = subprocess.run([sys.executable, "-m", "rtdsst.cli.main", "study", "identify", "--from",
                          str(tmp_path / "sweep"), "--toml", str(tmp_path / "g.toml")],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert "identified_table" not in out.stderr and "g.toml" in out.stderr
    table = parse_config((tmp_path / "g.toml").read_text(), source="g.toml").table
    assert np.allclose(table.numerator, result.fit.numerator, rtol=1e-15)
    assert np.allclose(table.denominator, result.fit.denominator, rtol=1e-15)
    assert "| pole [rad/s]" in out.stdout


def test_the_links_safe_stop_ramps_the_commanded_motion_to_rest_through_the_controller(binary):
    from rtdsst.link.codec import CMD_RAMP

    config = udp_config(**RIDE_THROUGH)
    n = 625
    drives = 3.0 * np.cos(2 * np.pi * 2.0 * np.arange(n) * 0.001)
    with ReferenceController(controller_arguments(config) + PATIENT, binary=binary) as ctl:
        spec = dataclasses.replace(config.table.link, port=ctl.port)
        with UdpLink(spec, 0.001, config.limits, config.safety).open() as link:
            drive_link(link, drives)
            v0 = link.shaper.velocity
            rows = link.ramp_down(n, config.limits.ramp_down)
            assert link.status_word() & CMD_RAMP
            link.close(final_step=n + len(rows))
        # a stall of the controller longer than its receive buffer lasts drops commands on arrival
        lost = dropped(ctl.port)
    assert v0 == pytest.approx(3.0 / (4 * np.pi), rel=1e-2)
    assert len(rows) == round(config.limits.ramp_down * 1000)
    assert abs(link.shaper.velocity) < 1e-12 and abs(link.shaper.acceleration) < 1e-12  # commanded: at rest
    v = rows[:, 12]  # v_table of the samples that came
    v = v[np.isfinite(v)]
    assert v.size > 0.5 * len(rows) and abs(v[-1]) < 0.05 * abs(v0)
    assert link.counters.sent == n + len(rows) + 1  # and the FINAL datagram
    assert ctl.summary["duplicate_commands"] == ctl.summary["bad_commands"] == 0
    assert ctl.summary["commands"] + lost == link.counters.sent - link.counters.refused  # each one came
    assert ctl.summary["watchdog_ramps"] == 0


def test_a_drive_beyond_the_limits_leaves_the_pc_saturated_and_aborts_when_asked(binary):
    config = replace_in(replace_in(udp_config(**RIDE_THROUGH), "limits.acceleration", 1.0),
                        "limits.on_limit", "abort")
    drives = np.zeros(500)
    drives[300] = 2.5
    record, summary, _ = run(binary, config, drives, guarded=True)
    assert record.fault.startswith("limit: link: command 2.5 m/s^2 at step 300 saturated at the table's "
                                   "acceleration limit")
    assert record.steps == 300 and record.counters["limited"] == record.counters["limited_acceleration"] == 1
    assert summary["limited"] == 0 and summary["commands"] == 301  # the controller got it inside its limits
    saturate = replace_in(config, "limits.on_limit", "saturate")
    record, summary, _ = run(binary, saturate, drives, guarded=True)
    assert record.fault == "" and record.counters["limited"] >= 1 and summary["limited"] == 0
    assert np.max(np.abs(record.command)) <= 1.0


def write_config(tmp_path, port: int, **link) -> Path:
    path = tmp_path / "lab.toml"
    lines = ['[table.link]', 'kind = "udp"', 'bind_port = 0', f'port = {port}'] + \
        [f"{k} = {v!r}".replace("'", '"').replace("True", "true").replace("False", "false") for k, v in link.items()]
    path.write_text("\n".join(lines) + "\n")
    return path


def link_cli(capsys, *args):
    """``python -m rtdsst.link ARGS`` in this process: (exit code, stdout, stderr)."""
    from rtdsst.link.__main__ import main

    code = main([str(a) for a in args])
    out = capsys.readouterr()
    return subprocess.CompletedProcess(args, code, out.out, out.err)


def test_the_lab_commands_check_the_sensors_and_record_a_sweep(binary, tmp_path, capsys):
    config = load_config()
    with ReferenceController(controller_arguments(config) + LIVE + ["--dead", "a2"] + PATIENT, binary=binary) as ctl:
        path = write_config(tmp_path, ctl.port, silence_periods=5000)
        out = link_cli(capsys, "check", path, "--samples", 300)
    assert out.returncode == 2, out.stderr
    assert [ln for ln in out.stderr.splitlines() if "error" in ln] == \
        ["python -m rtdsst.link: error: sensor check: refusing to arm: a2 (dead)"]
    assert "a2" in out.stdout and "dead" in out.stdout and out.stdout.count(" ok") == 7

    with ReferenceController(controller_arguments(config) + PATIENT, binary=binary) as ctl:
        path = write_config(tmp_path, ctl.port, hold_limit=5000, silence_periods=5000)
        refused = link_cli(capsys, "sweep", path, "--out", tmp_path / "s", "--duration", 2.5)
        done = link_cli(capsys, "sweep", path, "--out", tmp_path / "s", "--duration", 2.5, "--arm")
        lost = dropped(ctl.port)
    assert refused.returncode == 2 and "armed = true or pass --arm" in refused.stderr
    assert done.returncode == 0, done.stderr
    record = LinkRecord.load(tmp_path / "s")
    assert record.steps == 2500 and record.info["armed"] and record.info["sweep"]["duration"] == 2.5
    assert np.max(np.abs(record.command)) > 0.1
    assert ctl.summary["commands"] + lost == 2501  # the sweep and its FINAL datagram
