"""The fault matrix: kill each process mid-test, signal rtdsst-up, inject a divergence or a limit.

For every case: the others reach their safe state (the emulator ramps the table to
rest and says why), ``rtdsst-up`` exits non-zero naming the failed process, no
process is left, and ``run.mcap`` is readable with every message up to the fault.
Each case prints one row of the fault matrix (run pytest with ``-s`` to see it):
time from the fault to the emulator's ramp start and end, to the safe state of the
loop nodes and to rtdsst-up's exit, its exit code and the messages recorded.
"""

from __future__ import annotations

import json
import os
import signal
import sys
import time

import numpy as np
import pytest

import test_loop_standin as standin
from rtdsst.nodes.launcher import SAFE_STOP_GRACE_S

pytestmark = [pytest.mark.slow, pytest.mark.realtime]

#: rtdsst-up must not fall back on a wait: with every node stopping as it should it exits
#: well before the safe stop's grace. The 0.5 s target of docs/realtime.md is a wall-clock
#: number, measured by bench/fault_exit.py, not asserted here (a shared machine: 0.594 s once
#: under load, against 67-385 ms usually).
EXIT_BOUND_S = SAFE_STOP_GRACE_S
DATA = ("reference", "command", "measurement")


def _finish(proc, lines, seen, timeout=60.0):
    try:
        proc.wait(timeout=timeout)
        exit_ns = time.time_ns()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    time.sleep(0.2)
    while not lines.empty():
        seen.append(lines.get())
    return exit_ns, "".join(seen)


def _assert_all_gone(pids, timeout=5.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end and any(standin.alive(p) for p in pids.values()):
        time.sleep(0.05)
    assert not [n for n, p in pids.items() if standin.alive(p)], "processes left behind"


def _read_mcap(out):
    from rtdsst.recording import read_run

    return read_run(out / "run.mcap")


def _run_id(out):
    """The run id rtdsst-up chose for this launch (zenoh.run_id = "auto"), from the run's config.json."""
    return json.loads((out / "config.json").read_text())["zenoh"]["run_id"]


def _topic(rec, run, channel):
    key = f"rtdsst/{run}/" + {"reference": "soil/reference", "command": "table/command",
                              "measurement": "table/measurement", "ramp": "table/ramp"}[channel]
    return rec[key] if key in rec else None


def _check_recording(out, killed):
    """Every data message up to the fault: contiguous steps; all a survivor sent; all the killed one's used."""
    rec = _read_mcap(out)
    n = {}
    run = _run_id(out)
    assert run != "auto"
    for ch in DATA:
        topic = _topic(rec, run, ch)
        steps = np.asarray(topic.steps) if topic is not None else np.zeros(0, dtype=np.uint64)
        assert np.array_equal(steps, np.arange(steps.size)), f"{ch}: steps not contiguous from 0"
        n[ch] = int(steps.size)
    sent = {}
    for name, (ch, key) in {"soil": ("reference", "reference"), "compensator": ("command", "command"),
                            "emulator": ("measurement", "measurement")}.items():
        path = out / f"{name}.npz"
        if path.exists():
            sent[ch] = int(np.load(path)[key].shape[0])
    if killed != "recorder":
        for ch, count in sent.items():
            assert n[ch] == count, f"{ch}: {count} sent by a surviving process, {n[ch]} recorded"
        # what the killed process sent and was used downstream is recorded too
        assert n["reference"] >= n["command"] >= n["measurement"] - 1 >= 0
    else:  # the recorder itself was killed: what reached the disk (chunks every 0.1 s) is readable
        assert rec.truncated
        for ch in DATA:
            assert sent[ch] - n[ch] >= 0
    return rec, n, sent


def _check_ramp(out, summary, rec):
    """The emulator's ramp: started at the fault, smooth, at rest within limits.ramp_down, recorded."""
    ramp = summary["ramp"]
    assert ramp is not None, "no ramp-down"
    meas = np.load(out / "emulator.npz")
    rows = meas["ramp"]
    dt = 1e-3
    assert rows.shape[0] == ramp["samples"] == round(0.5 / dt)
    last = meas["measurement"][-1] if meas["measurement"].size else np.zeros(rows.shape[1])
    path = np.vstack([last[None, :], rows])
    a_cmd, a, v = path[:, 14], path[:, 0], path[:, 12]
    scale = max(np.max(np.abs(a)), 1e-3)
    assert np.max(np.abs(np.diff(a_cmd))) <= 0.05 * max(np.max(np.abs(a_cmd)), 1e-3) + 1e-9
    assert np.max(np.abs(np.diff(a))) <= 0.1 * scale + 1e-6
    assert np.max(np.abs(np.diff(v))) <= scale * dt * 1.5 + 1e-9
    assert abs(v[-1]) < 1e-3 and abs(a_cmd[-1]) == 0.0
    topic = _topic(rec, _run_id(out), "ramp") if rec is not None else None
    if topic is not None:
        assert len(topic) == rows.shape[0]
    if rec is not None:
        texts = " | ".join(e.message for e in rec.events)
        assert "ramp-down" in texts and "at rest" in texts, texts


MATRIX = {}


def _row(case, fault_ns, exit_ns, code, summary, n):
    ramp = summary.get("ramp") or {}
    ms = lambda t: None if not t else round((t - fault_ns) * 1e-6, 1)  # noqa: E731
    MATRIX[case] = dict(exit_code=code, ramp_start_ms=ms(ramp.get("start_ns")), ramp_end_ms=ms(ramp.get("end_ns")),
                        safe_ms=ms(summary.get("safe_ns")), exit_ms=ms(exit_ns),
                        detected_ms=ms(summary["fault"]["detected_ns"]), recorded=n)
    print(f"\nFAULT MATRIX {case}: {json.dumps(MATRIX[case])}", file=sys.stderr)


@pytest.mark.parametrize("name", ["soil", "compensator", "emulator"])
def test_sigkill_of_one_process_stops_the_test_safely_and_names_it(tmp_path, name):
    names = ("soil", "compensator", "emulator", "recorder")
    proc, lines = standin.launch_up(tmp_path)
    pids, seen = standin.wait_running(proc, lines, tmp_path, names)
    time.sleep(1.0)  # mid-test, with data flowing
    fault_ns = time.time_ns()
    os.kill(pids[name], signal.SIGKILL)
    exit_ns, text = _finish(proc, lines, seen)
    assert proc.returncode == 1, text
    assert f"process {name}" in text and "SIGKILL" in text, text
    after_s = (exit_ns - fault_ns) * 1e-9
    assert after_s < EXIT_BOUND_S, f"rtdsst-up exited {after_s:.3f} s after the kill"
    _assert_all_gone(pids)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["fault"]["process"] == name
    rec, n, _sent = _check_recording(tmp_path, name)
    if name != "emulator":
        _check_ramp(tmp_path, summary, rec)
    for survivor in set(names) - {name}:
        code = summary["processes"][survivor]["exit_code"]
        assert code in (0, 3), f"{survivor} exited with {code}"  # safe stop, not a crash
    _row(f"SIGKILL {name}", fault_ns, exit_ns, proc.returncode, summary, n)


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGSTOP])
def test_a_killed_or_hung_recorder_never_stops_the_test_and_its_recording_is_completed(tmp_path, sig):
    """Off the loop: the test runs to its end; the launcher completes run.mcap from the nodes' own files."""
    names = ("soil", "compensator", "emulator", "recorder")
    proc, lines = standin.launch_up(tmp_path, "--duration", "4")
    pids, seen = standin.wait_running(proc, lines, tmp_path, names)
    time.sleep(1.0)
    os.kill(pids["recorder"], sig)
    try:
        exit_ns, text = _finish(proc, lines, seen, timeout=120.0)
    finally:
        if standin.alive(pids["recorder"]):
            os.kill(pids["recorder"], signal.SIGKILL)
    assert proc.returncode == 0, text
    assert "warning: the recorder" in text and "completed from the nodes' own files" in text, text
    _assert_all_gone(pids)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["recorder_lost"] and summary["steps"] == summary["n_steps"]
    from mcap.reader import make_reader

    with open(tmp_path / "run.mcap", "rb") as f:  # the standard reader opens it: footer and summary
        assert make_reader(f).get_summary() is not None
    rec = _read_mcap(tmp_path)
    for ch in DATA:  # every step of the loop, recorded or rebuilt from the nodes' files
        assert len(_topic(rec, _run_id(tmp_path), ch)) == summary["n_steps"], ch
    _row(f"{sig.name} recorder", time.time_ns(), exit_ns, proc.returncode, dict(summary, fault={"detected_ns": 0}),
         {ch: len(_topic(rec, _run_id(tmp_path), ch)) for ch in DATA})


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_ctrl_c_and_sigterm_go_through_the_same_safe_path(tmp_path, sig):
    names = ("soil", "compensator", "emulator", "recorder")
    proc, lines = standin.launch_up(tmp_path)
    pids, seen = standin.wait_running(proc, lines, tmp_path, names)
    time.sleep(1.0)
    fault_ns = time.time_ns()
    proc.send_signal(sig)
    exit_ns, text = _finish(proc, lines, seen)
    assert proc.returncode == 130, text
    assert f"interrupted ({sig.name})" in text and "ramped down" in text, text
    _assert_all_gone(pids)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["fault"]["cause"] == "signal"
    rec, n, _ = _check_recording(tmp_path, None)
    _check_ramp(tmp_path, summary, rec)
    assert summary["processes"]["recorder"]["exit_code"] == 0 and not rec.truncated
    _row(sig.name, fault_ns, exit_ns, proc.returncode, summary, n)


@pytest.mark.parametrize("block,kind", [("soil", "nan"), ("compensator", "big"), ("emulator", "nan")])
def test_a_divergence_aborts_safely_and_is_named(tmp_path, block, kind):
    names = ("soil", "compensator", "emulator", "recorder")
    fault_step = 400
    proc, lines = standin.launch_up(tmp_path, blocks="test_fault_blocks",
                                    env_extra={"RTDSST_TEST_FAULT": f"{block}:{kind}:{fault_step}"})
    pids, seen = standin.wait_running(proc, lines, tmp_path, names)
    exit_ns, text = _finish(proc, lines, seen)
    assert proc.returncode == 1, text
    assert f"process {block}" in text and "divergence" in text and f"step {fault_step}" in text, text
    _assert_all_gone(pids)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["fault"]["process"] == block and summary["fault"]["cause"] == "divergence"
    rec, n, _ = _check_recording(tmp_path, None)
    # the diverged value never went out: every recorded data value is finite
    for ch in DATA:
        topic = _topic(rec, _run_id(tmp_path), ch)
        assert all(np.all(np.isfinite(v)) for v in topic.fields.values())
    assert n["measurement"] <= fault_step + 1
    _check_ramp(tmp_path, summary, rec)
    assert any("divergence" in e.message and e.source == block for e in rec.events)


def test_a_divergence_in_the_followers_shared_process_still_ramps_the_table_to_rest(tmp_path):
    """Pipelined in real time the compensator and the emulator share a process: its fault ends the emulator at once,
    which ramps the table down as it does for a fault that comes over the bus."""
    names = ("soil", "compensator", "emulator", "recorder")
    fault_step = 400
    toml = tmp_path / "pipelined.toml"
    toml.write_text('[loop]\nschedule = "pipelined"\n')
    out = tmp_path / "run"
    proc, lines = standin.launch_up(out, blocks="test_fault_blocks", config=toml,
                                    env_extra={"RTDSST_TEST_FAULT": f"compensator:big:{fault_step}"})
    pids, seen = standin.wait_running(proc, lines, out, names)
    assert pids["compensator"] == pids["emulator"] != pids["soil"]  # one process for the two followers
    exit_ns, text = _finish(proc, lines, seen)
    assert proc.returncode == 1, text
    assert "process compensator" in text and "divergence" in text and f"step {fault_step}" in text, text
    _assert_all_gone(pids)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["fault"]["process"] == "compensator" and summary["fault"]["cause"] == "divergence"
    emulator = json.loads((out / "emulator.json").read_text())
    assert emulator["state"] == "stopped" and "compensator in this process ended" in emulator["reason"]
    assert json.loads((out / "compensator.json").read_text())["state"] == "failed"
    rec, n, _ = _check_recording(out, None)
    assert n["measurement"] <= fault_step + 1
    _check_ramp(out, summary, rec)


def test_sigkill_of_the_followers_shared_process_stops_the_test_and_names_both(tmp_path):
    """Pipelined in real time: one kill ends the compensator and the emulator; rtdsst-up names the process by both."""
    names = ("soil", "compensator", "emulator", "recorder")
    toml = tmp_path / "pipelined.toml"
    toml.write_text('[loop]\nschedule = "pipelined"\n')
    out = tmp_path / "run"
    proc, lines = standin.launch_up(out, config=toml)
    pids, seen = standin.wait_running(proc, lines, out, names)
    assert pids["compensator"] == pids["emulator"]
    time.sleep(1.0)
    os.kill(pids["emulator"], signal.SIGKILL)
    exit_ns, text = _finish(proc, lines, seen)
    assert proc.returncode == 1, text
    assert "process emulator+compensator" in text and "SIGKILL" in text, text
    _assert_all_gone(pids)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["fault"]["process"] in ("compensator", "emulator")
    assert summary["processes"]["soil"]["exit_code"] in (0, 3)
    assert summary["processes"]["compensator"]["exit_code"] == summary["processes"]["emulator"]["exit_code"] < 0
    rec = _read_mcap(out)  # completed from the soil's file: it opens, each data channel contiguous from 0
    for ch in DATA:
        topic = _topic(rec, _run_id(out), ch)
        steps = np.asarray(topic.steps) if topic is not None else np.zeros(0, dtype=np.uint64)
        assert np.array_equal(steps, np.arange(steps.size)), ch


def test_a_limit_with_on_limit_abort_stops_the_test_at_the_compensator(tmp_path):
    config = tmp_path / "limits.toml"
    # the stand-in's windowed 0.7 m/s^2 sine (4 s) needs more than 0.3 m/s^2 of drive after ~1 s
    config.write_text('[limits]\nacceleration = 0.3\non_limit = "abort"\n')
    out = tmp_path / "run"
    proc, lines = standin.launch_up(out, "--duration", "4", config=config)
    pids, seen = standin.wait_running(proc, lines, out, ("soil", "compensator", "emulator", "recorder"))
    exit_ns, text = _finish(proc, lines, seen)
    assert proc.returncode == 1, text
    assert "process compensator" in text and "limit" in text, text
    _assert_all_gone(pids)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["fault"]["cause"] == "limit"
    rec, n, _ = _check_recording(out, None)
    _check_ramp(out, summary, rec)
    commands = _topic(rec, _run_id(out), "command")
    assert np.max(np.abs(commands.fields["drive"])) <= 0.3  # nothing beyond the limit was sent
    assert np.max(np.abs(np.load(out / "emulator.npz")["ramp"][:, 14])) <= 0.3  # nor by the ramp


def test_a_silent_process_is_caught_by_the_heartbeat_watchdog(tmp_path):
    """SIGSTOP (alive, silent): the peers' watchdogs trip, the table ramps down, the silent one is named."""
    names = ("soil", "compensator", "emulator", "recorder")
    proc, lines = standin.launch_up(tmp_path)
    pids, seen = standin.wait_running(proc, lines, tmp_path, names)
    time.sleep(1.0)
    fault_ns = time.time_ns()
    os.kill(pids["compensator"], signal.SIGSTOP)
    try:
        exit_ns, text = _finish(proc, lines, seen)
    finally:
        if standin.alive(pids["compensator"]):
            os.kill(pids["compensator"], signal.SIGKILL)
    assert proc.returncode == 1, text
    assert "compensator" in text and "heartbeat" in text, text
    _assert_all_gone(pids)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["fault"]["process"] == "compensator" and summary["fault"]["cause"] == "peer_lost"
    # the table went to rest on the watchdog (or on the abort of a peer whose watchdog tripped)
    assert "peer lost" in summary["ramp"]["reason"], summary["ramp"]
    rec, n, _ = _check_recording(tmp_path, "compensator")
    _check_ramp(tmp_path, summary, rec)
    _row("SIGSTOP compensator (watchdog)", fault_ns, exit_ns, proc.returncode, summary, n)
