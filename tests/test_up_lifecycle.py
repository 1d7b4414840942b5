"""rtdsst-up process lifecycle: Ctrl-C and a killed node stop everything, leaving no process."""

from __future__ import annotations

import queue
import signal
import subprocess
import threading
import time

import pytest

import test_loop_standin as standin

pytestmark = pytest.mark.slow


def _start(out):
    # realtime, 30 s of test: long enough to interrupt it while it runs
    proc = subprocess.Popen(standin.up_command(out, "--duration", "30", "--mode", "realtime", "--no-recorder"),
                            env=standin.subprocess_env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    lines: queue.Queue = queue.Queue()
    threading.Thread(target=lambda: [lines.put(line) for line in proc.stderr], daemon=True).start()
    return proc, lines


def _wait_running(proc, lines, out, timeout=120.0):
    end = time.monotonic() + timeout
    seen = []
    while time.monotonic() < end:
        try:
            line = lines.get(timeout=0.5)
        except queue.Empty:
            assert proc.poll() is None, "rtdsst-up ended early:\n" + "".join(seen)
            continue
        seen.append(line)
        if line.startswith("rtdsst-up: step"):
            pids = standin.node_pids(out)
            assert set(pids) == {"soil", "compensator", "emulator"}, pids
            return pids, seen
    pytest.fail("rtdsst-up did not start running in time:\n" + "".join(seen))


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
    pids, seen = _wait_running(proc, lines, tmp_path)
    proc.send_signal(signal.SIGINT)
    text = _finish(proc, lines, seen)
    assert proc.returncode == 130, text
    assert "interrupted (SIGINT)" in text
    _assert_all_gone(pids)
    assert (tmp_path / "summary.json").exists()


def test_a_killed_node_stops_the_test_and_is_named(tmp_path):
    proc, lines = _start(tmp_path)
    pids, seen = _wait_running(proc, lines, tmp_path)
    import os

    os.kill(pids["emulator"], signal.SIGKILL)
    text = _finish(proc, lines, seen)
    assert proc.returncode == 1, text
    assert "process emulator" in text and "SIGKILL" in text, text
    _assert_all_gone(pids)
