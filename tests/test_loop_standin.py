"""Small stand-in models for the loop tests (importable by node subprocesses via --blocks).

The soil is the hand-made toy column of :mod:`rtdsst.sim.toy_soil` (not the FE
pipeline, which is slow to build), the ground motion a smooth windowed sine; the
compensator, table and specimen are the real ones when their modules import,
otherwise trivial stand-ins. Also usable as ``--blocks test_loop_standin``.
"""

from __future__ import annotations

import numpy as np

from rtdsst.loop import build as real
from rtdsst.loop.blocks import CompensatorBlock, LoopBlocks

DEFAULT_DURATION = 2.0


def loop_dt(config) -> float:
    return real.loop_dt(config)


def windowed_sine(config) -> np.ndarray:
    """0.7 m/s^2 sine at 2.3 Hz under a sin^2 window, sampled at k dt for the duration."""
    T = config.motion.duration or DEFAULT_DURATION
    dt = loop_dt(config)
    t = np.arange(int(np.floor(T / dt + 1e-9)) + 1) * dt
    return 0.7 * np.sin(2 * np.pi * 2.3 * t) * np.sin(np.pi * t / T) ** 2


def loop_motion(config):
    from rtdsst.motion import GroundMotion

    return GroundMotion(dt=loop_dt(config), acceleration=windowed_sine(config), name="windowed-sine")


def state_space(config):
    from rtdsst.models.coupling import SoilBlock, SoilStateSpace
    from rtdsst.models.es import ESModel
    from rtdsst.sim.toy_soil import toy_soil_model

    toy = toy_soil_model(rocking_inertia=2.0e5, rocking_stiffness=4.0e8)
    soil = SoilBlock.reduced(toy, np.eye(toy.K.shape[0]))
    return SoilStateSpace.build(soil, ESModel.from_spec(config.structure), loop_dt(config))


def build_soil_block(config):
    return real.build_soil_block(config, state_space=state_space(config), ground=windowed_sine(config))


class _Follow:
    """Stand-in compensator: drive = reference + gain * (reference - measured)."""

    def __init__(self, gain):
        self.gain = gain

    def reset(self):
        pass

    def step(self, reference, measured):
        return reference + self.gain * (reference - measured)


def build_compensator_block(config):
    try:
        return real.build_compensator_block(config)
    except ImportError:
        return CompensatorBlock(_Follow(config.compensator.feedback_gain), config.limits)


def build_emulator_block(config):
    return real.build_emulator_block(config)


def build_blocks(config):
    return LoopBlocks(build_soil_block(config), build_compensator_block(config), build_emulator_block(config),
                      loop_dt(config))


def test_ground_motion_is_the_windowed_sine_on_the_loop_grid():
    from rtdsst.config import TestConfig

    config = TestConfig()
    ug = windowed_sine(config)
    assert ug.size == 2001 and ug[0] == 0.0 and abs(ug[-1]) < 1e-12
    assert 0.5 < np.max(np.abs(ug)) <= 0.7


def integrated_solutions(config, ground=None):
    """ess-eq and ess integrated solutions of the toy system (same grid as the loop)."""
    from types import SimpleNamespace

    from rtdsst.models.coupling import SoilBlock
    from rtdsst.models.es import ESModel
    from rtdsst.sim.toy_soil import toy_soil_model

    toy = toy_soil_model(rocking_inertia=2.0e5, rocking_stiffness=4.0e8)
    model = SimpleNamespace(es=ESModel.from_spec(config.structure),
                            soil_block=SoilBlock.reduced(toy, np.eye(toy.K.shape[0])))
    from rtdsst.sim.integrated import simulate

    dt = loop_dt(config)
    ug = windowed_sine(config) if ground is None else ground
    return {s: simulate(s, model.es, ug, dt, soil=model.soil_block, dt=dt) for s in real.COMPARED_SYSTEMS}


# --- helpers for the process tests ------------------------------------------------------
TESTS_DIR = __import__("pathlib").Path(__file__).resolve().parent


def subprocess_env() -> dict:
    """Environment for rtdsst-up and its nodes: this directory importable (for --blocks)."""
    import os

    env = dict(os.environ)
    inherited = [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p]
    env["PYTHONPATH"] = os.pathsep.join([str(TESTS_DIR)] + inherited)
    return env


def up_command(out_dir, *extra) -> list[str]:
    import sys

    return [sys.executable, "-m", "rtdsst.cli.up", "--blocks", "test_loop_standin", "--out", str(out_dir),
            "--timeout", "20", "--start-timeout", "60", *extra]


def alive(pid: int) -> bool:
    """True while process ``pid`` exists and is not a zombie (via /proc, no psutil)."""
    import os

    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def node_pids(out_dir) -> dict:
    """pid of each node started for ``out_dir`` (scanning /proc cmdlines; nodes sharing a process, its pid)."""
    import os

    found = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/cmdline", "rb") as f:
                argv = f.read().split(b"\0")
        except OSError:
            continue
        if b"rtdsst.cli.node_cmd" in argv and str(out_dir).encode() in argv:
            names = [argv[argv.index(b"rtdsst.cli.node_cmd") + 1]]  # and the nodes sharing its process
            names += [argv[i + 1] for i, arg in enumerate(argv[:-1]) if arg == b"--and"]
            found.update((name.decode(), int(entry)) for name in names)
    return found


def launch_up(out_dir, *extra, blocks="test_loop_standin", env_extra=None, config=None):
    """Start rtdsst-up (realtime, 30 s of test) with its stderr streamed into a queue: (proc, lines)."""
    import queue
    import subprocess
    import threading

    cmd = up_command(out_dir, "--duration", "30", "--mode", "realtime", *extra)
    cmd[cmd.index("--blocks") + 1] = blocks
    if config is not None:
        cmd.append(str(config))
    env = subprocess_env()
    env.update(env_extra or {})
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    lines: queue.Queue = queue.Queue()
    threading.Thread(target=lambda: [lines.put(line) for line in proc.stderr], daemon=True).start()
    return proc, lines


def wait_running(proc, lines, out_dir, names, timeout=120.0):
    """Wait for rtdsst-up's first progress line; check exactly ``names`` run: (pids, stderr lines so far)."""
    import queue
    import time

    import pytest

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
            pids = node_pids(out_dir)
            assert set(pids) == set(names), pids
            return pids, seen
    pytest.fail("rtdsst-up did not start running in time:\n" + "".join(seen))
