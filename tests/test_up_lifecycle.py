"""rtdsst-up process lifecycle: Ctrl-C and a killed node stop everything, leaving no process."""

from __future__ import annotations

import signal
import time

import pytest

import test_loop_standin as standin

pytestmark = pytest.mark.slow


def _start(out):
    # realtime, 30 s of test: long enough to interrupt it while it runs
    return standin.launch_up(out, "--no-recorder")


def _finish(proc, lines, seen, timeout=60.0):
    try:
        proc.wait(timeout=timeout)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    time.sleep(0.2)
    while not lines.empty():
        seen.append(lines.get())
    return "".join(seen)


def _assert_all_gone(pids, timeout=10.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end and any(standin.alive(p) for p in pids.values()):
        time.sleep(0.1)
    assert not [n for n, p in pids.items() if standin.alive(p)], "processes left behind"


def test_ctrl_c_stops_every_process(tmp_path):
    proc, lines = _start(tmp_path)
    pids, seen = standin.wait_running(proc, lines, tmp_path, ("soil", "compensator", "emulator"))
    proc.send_signal(signal.SIGINT)
    text = _finish(proc, lines, seen)
    assert proc.returncode == 130, text
    assert "interrupted (SIGINT)" in text
    _assert_all_gone(pids)
    assert (tmp_path / "summary.json").exists()


def test_a_killed_node_stops_the_test_and_is_named(tmp_path):
    proc, lines = _start(tmp_path)
    pids, seen = standin.wait_running(proc, lines, tmp_path, ("soil", "compensator", "emulator"))
    import os

    os.kill(pids["emulator"], signal.SIGKILL)
    text = _finish(proc, lines, seen)
    assert proc.returncode == 1, text
    assert "process emulator" in text and "SIGKILL" in text, text
    _assert_all_gone(pids)
