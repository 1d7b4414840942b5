"""The link node on the bus: rtdsst-up drives the reference controller (a lab's table stand-in) over UDP.

The soil is the stand-in loop's toy soil (``--blocks test_loop_standin``); the table and
specimen are the reference controller's (``cpp/reference_controller``), which model the
emulator's to ~1e-12. Numbers are compared in lockstep, where a run does not depend on
the host's load; the real-time runs only have to complete.
"""

from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest

import test_loop_standin as standin
from rtdsst.bridge.wire import measurement_row
from rtdsst.config import load_config
from rtdsst.link.controller import ReferenceController, controller_arguments

#: Where each quantity sits in a measurement row of the paper's specimen.
ROW = measurement_row()

pytestmark = [pytest.mark.slow, pytest.mark.realtime]  # rtdsst-up runs against a controller that keeps the clock

#: Sensor noise of the stand-in table [m/s^2, m, m/s]: a live sensor never reads a constant (the
#: sensor check refuses a dead channel), far below the response (peaks ~1 m/s^2).
NOISE = ("--noise", "1e-4", "--channel-noise", "x_table:1e-7", "--channel-noise", "v_table:1e-6")
#: The controller's watchdog [periods]: in lockstep the loop runs as fast as the host lets it,
#: slower than the controller's clock under load, and a lost sample is waited for 50 periods; in
#: real time a loaded shared host can stall the loop for tens of ms (the default is 50 periods).
LOCKSTEP_WATCHDOG = ("--watchdog", "5000")
REALTIME_WATCHDOG = ("--watchdog", "500")


def _toml(path, mode="lockstep", duration=2.0, port=25000, kind="udp", armed=True, **link) -> object:
    link.setdefault("bind_port", 0)
    lines = [f'[loop]\nmode = "{mode}"\n[motion]\nduration = {duration}\n[table.link]\nkind = "{kind}"\n',
             f"port = {port}\narmed = {'true' if armed else 'false'}\n"]
    lines += [f"{k} = {json.dumps(v)}\n" for k, v in link.items()]
    path.write_text("".join(lines))
    return path


def _controller(binary, toml, *extra, clock=None):
    config = load_config(toml)
    watchdog = list(LOCKSTEP_WATCHDOG if config.loop.mode == "lockstep" else REALTIME_WATCHDOG)
    return ReferenceController(controller_arguments(config, clock=clock) + list(NOISE) + watchdog + list(extra),
                               binary=binary, max_seconds=240.0)


def _up(toml, out, *extra, timeout=240):
    cmd = standin.up_command(out, "--config", str(toml), *extra)
    return subprocess.run(cmd, env=standin.subprocess_env(), capture_output=True, text=True, timeout=timeout)


def _run_with_controller(binary, tmp_path, name, *flags, clock=None, **toml_kw):
    """(rtdsst-up's result, run dir, controller summary): the test through the controller started with ``flags``."""
    if clock is not None:
        toml_kw["clock"] = clock
    probe = _toml(tmp_path / f"{name}-probe.toml", **toml_kw)
    with _controller(binary, probe, *flags, clock=clock) as ctl:
        toml = _toml(tmp_path / f"{name}.toml", port=ctl.port, **toml_kw)
        out = tmp_path / name
        proc = _up(toml, out)
    return proc, out, ctl.summary


def test_the_lab_table_through_the_link_gives_the_emulator_s_result(binary, tmp_path):
    proc, out, _ = _run_with_controller(binary, tmp_path, "link")
    assert proc.returncode == 0, proc.stderr[-3000:]
    emu_toml = _toml(tmp_path / "emulator.toml", kind="emulator")
    emu = _up(emu_toml, tmp_path / "emulator")
    assert emu.returncode == 0, emu.stderr[-3000:]
    link_summary = json.loads((out / "summary.json").read_text())
    emu_summary = json.loads((tmp_path / "emulator" / "summary.json").read_text())
    for system in ("ess-eq", "ess"):
        for dof in ("equipment_top", "structure_top"):
            a, b = link_summary["comparison"][system][dof], emu_summary["comparison"][system][dof]
            assert abs(a["nrms_pct"] - b["nrms_pct"]) <= 0.5, (system, dof, a, b)
            assert abs(a["peak_error_pct"] - b["peak_error_pct"]) <= 0.5, (system, dof, a, b)
    link_rows = np.load(out / "link.npz")["measurement"]
    emu_rows = np.load(tmp_path / "emulator" / "emulator.npz")["measurement"]
    assert link_rows.shape == emu_rows.shape
    # the same table and specimen: only the stand-in's sensor noise apart
    np.testing.assert_allclose(link_rows[:, 0], emu_rows[:, 0], atol=2e-3)
    counts = json.loads((out / "link.json").read_text())
    assert counts["link"]["ok"] == link_rows.shape[0] and counts["link"]["held"] == 0
    assert counts["sensor_check"]["ok"] and len(counts["sensor_check"]["channels"]) == 8
    from rtdsst.recording import read_run

    run = read_run(out / "run.mcap")
    assert len(run.channel("measurement").steps) == link_rows.shape[0]


def test_faults_the_link_rides_through_are_counted(binary, tmp_path):
    # each once: a lost sample, a copy, two samples swapped, a NaN sensor reading
    # (after the sensor check's 100 samples: the controller numbers the test's samples from 0 again)
    # a silence limit of 1 s: a loaded host's stall of 0.1 s must not end a test about counted faults
    proc, out, ctl = _run_with_controller(binary, tmp_path, "ridden", "--drop", "300", "--duplicate", "500",
                                          "--reorder", "700", "--malformed", "900:nan", sensor_check_samples=100,
                                          silence_periods=1000)
    assert proc.returncode == 0, proc.stderr[-3000:]
    counts = json.loads((out / "link.json").read_text())["link"]
    assert counts["duplicate"] == 1
    assert counts["malformed_not_finite"] == 1
    assert counts["held"] >= 3  # the lost one, the late one of the swap, the NaN one: each held, none used
    assert counts["out_of_order"] + counts["late"] >= 1
    summary = json.loads((out / "summary.json").read_text())
    assert summary["steps"] == summary["n_steps"]


@pytest.mark.parametrize("flags, words", [
    (("--stop", "400"), ("link", "silent", "127.0.0.1")),  # the controller goes silent
    # 20 samples each 70 ms late: past the lockstep wait (50 ms), within the silence limit (100 ms):
    # each is held, and the run of holds passes hold_limit (10)
    (("--delay", "400:20:70000"), ("link", "hold limit")),
])
def test_a_link_that_cannot_go_on_ends_in_the_safe_stop_naming_it(binary, tmp_path, flags, words):
    proc, out, _ = _run_with_controller(binary, tmp_path, "fault", *flags, sensor_check_samples=100)
    assert proc.returncode == 1, proc.stderr[-3000:]
    last = proc.stderr.strip().splitlines()[-3:]
    assert any(all(w in line for w in words) for line in proc.stderr.splitlines()), proc.stderr[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["fault"]["process"] == "link", last
    from rtdsst.recording import read_run

    run = read_run(out / "run.mcap")
    assert run.events and any("ramp-down" in e.message for e in run.events)
    assert len(run.channel("abort").steps) >= 1


def test_the_dry_run_reads_every_channel_and_moves_nothing(binary, tmp_path):
    proc, out, _ = _run_with_controller(binary, tmp_path, "dry", armed=False)
    assert proc.returncode == 0, proc.stderr[-3000:]
    rows = np.load(out / "link.npz")["measurement"]

    assert np.all(rows[:, ROW.command_applied] == 0.0)  # what left the PC: zero
    assert np.max(np.abs(rows[:, 0])) < 1e-2  # the table at rest: only its sensor noise
    check = json.loads((out / "link.json").read_text())["dry_run"]
    assert check["ok"] and {c["feeds"] for c in check["channels"]} >= {"a_table", "a1", "a5", "x_table"}
    log = (out / "logs" / "link.log").read_text()
    assert "rms noise" in log and "a_table" in log


@pytest.mark.parametrize("fault, verdict", [("--dead", "dead"), ("--nan", "not a number")])
def test_an_armed_test_refuses_to_arm_on_a_dead_or_nan_channel(binary, tmp_path, fault, verdict):
    proc, out, ctl = _run_with_controller(binary, tmp_path, "refuse", fault, "a3")
    assert proc.returncode == 1
    assert f"refusing to arm: a3 ({verdict})" in proc.stderr, proc.stderr[-3000:]
    assert not (out / "link.npz").exists() or np.load(out / "link.npz")["measurement"].shape[0] == 0
    assert ctl.get("commands", 0) > 0  # the check read the controller; the test itself never started


@pytest.mark.parametrize("clock", ["rtdsst", "controller"])
def test_a_real_time_test_through_the_link_runs_to_its_end(binary, tmp_path, clock):
    proc, out, _ = _run_with_controller(binary, tmp_path, f"rt-{clock}", "--priority", "50", clock=clock,
                                        mode="realtime", duration=1.0)
    if proc.returncode != 0 and "no heartbeat from recorder" in proc.stderr:
        pytest.skip("the recorder was starved by the host's load (not the link): " + proc.stderr.splitlines()[-1])
    reason = json.loads((out / "link.json").read_text()).get("reason", "") if (out / "link.json").exists() else ""
    if proc.returncode != 0 and clock == "controller" and "samples behind its clock" in reason:
        # the loop's cycle is longer than the controller's period on this host: the stop that must come
        pytest.skip("the loaded host's loop cannot keep the controller's clock: " + reason)
    assert proc.returncode == 0, proc.stderr[-3000:]
    counts = json.loads((out / "link.json").read_text())
    assert counts["clock"] == clock and counts["link"]["ok"] > 0


def test_bad_link_settings_are_refused_before_anything_starts(tmp_path):
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as busy:
        busy.bind(("127.0.0.1", 0))
        toml = _toml(tmp_path / "busy.toml", bind_port=busy.getsockname()[1])
        proc = _up(toml, tmp_path / "busy", timeout=120)
    assert proc.returncode == 2, proc.stderr[-2000:]
    assert "in use" in proc.stderr and "Traceback" not in proc.stderr
    assert not (tmp_path / "busy" / "logs").exists()  # refused before any process started
    toml = _toml(tmp_path / "gain.toml", sensors=[{"name": "magic", "type": "u32", "value": 1},
                                                  {"name": "step", "type": "u32"},
                                                  {"name": "channel", "feeds": "a_table", "gain": 0.0}])
    proc = _up(toml, tmp_path / "gain", timeout=120)
    assert proc.returncode == 2 and "gain" in proc.stderr and "Traceback" not in proc.stderr, proc.stderr[-2000:]


def test_an_outside_table_node_joins_a_supervised_test(tmp_path):
    import socket
    import sys

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        endpoint = f"tcp/127.0.0.1:{s.getsockname()[1]}"
    toml = _toml(tmp_path / "outside.toml", kind="outside")
    out = tmp_path / "outside"
    up = subprocess.Popen(standin.up_command(out, "--config", str(toml), "--endpoint", endpoint, "--run-id", "lab1"),
                          env=standin.subprocess_env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    # the lab's own table node, started by hand in another shell (here: the emulator standing in for it)
    table = subprocess.Popen([sys.executable, "-m", "rtdsst.cli.node_cmd", "emulator", "--config", str(toml),
                              "--run-id", "lab1", "--zenoh", "local", "--connect", endpoint,
                              "--blocks", "test_loop_standin", "--out", str(tmp_path / "table")],
                             env=standin.subprocess_env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                             text=True)
    try:
        err = up.communicate(timeout=240)[1]
        table_err = table.communicate(timeout=60)[1]
    finally:
        for p in (up, table):
            if p.poll() is None:
                p.kill()
                p.wait()
    assert up.returncode == 0, err[-3000:]
    assert table.returncode == 0, table_err[-2000:]
    assert "waiting for the table node started elsewhere" in err
    assert "rtdsst node emulator --run-id lab1" in err
    assert (tmp_path / "table" / "emulator.json").exists()
    from rtdsst.recording import read_run

    run = read_run(out / "run.mcap")
    assert len(run.channel("measurement").steps) == json.loads((out / "summary.json").read_text())["n_steps"]
