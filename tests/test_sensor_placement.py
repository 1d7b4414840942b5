"""A specimen instrumented on some DOFs only: the interface load estimates the others, as [sensors] says."""

from __future__ import annotations

import numpy as np
import pytest

import test_loop_standin as standin
from rtdsst.config import load_config as read_config
from rtdsst.errors import ConfigError
from rtdsst.loop import run_blocks
from rtdsst.loop.load_estimate import interpolation

PAPER_HEIGHTS = (0.68, 1.31, 1.94, 2.57, 3.07)


def test_a_dof_without_an_accelerometer_is_interpolated_in_height_between_its_neighbours():
    P = interpolation(PAPER_HEIGHTS, instrumented=(1, 4))  # storey 2 and the equipment
    h = PAPER_HEIGHTS
    want = np.zeros((5, 6))  # columns: a_table, a1..a5
    want[0, 0], want[0, 2] = 1 - h[0] / h[1], h[0] / h[1]  # storey 1: between the table (height 0) and storey 2
    want[1, 2] = 1.0
    for j in (2, 3):  # storeys 3, 4: between storey 2 and the equipment
        w = (h[j] - h[1]) / (h[4] - h[1])
        want[j, 2], want[j, 5] = 1 - w, w
    want[4, 5] = 1.0
    np.testing.assert_allclose(P, want, rtol=0, atol=1e-15)
    # above the highest accelerometer: its reading; a linear profile is reproduced exactly
    P = interpolation(PAPER_HEIGHTS, instrumented=(0, 2))
    assert P[3, 3] == P[4, 3] == 1.0
    profile = 0.3 + 0.7 * np.array((0.0, *PAPER_HEIGHTS))  # a_table at height 0, then the floors
    np.testing.assert_allclose((interpolation(PAPER_HEIGHTS, (0, 4)) @ profile), profile[1:], rtol=1e-12)


def _config(tmp_path, text: str):
    path = tmp_path / "sensors.toml"
    path.write_text("[loop]\nload_filter_hz = 0.0\n" + text)
    return read_config(path)


def _true_load(config, trace):
    m = np.asarray(config.structure.masses)
    h = np.asarray(config.structure.heights)
    a = trace.measurement[:, 1:6]  # the emulator knows every floor
    return a @ m, a @ (m * h)


@pytest.mark.parametrize("accelerometers", [(1, 3), (2, 5), (5,)])
def test_with_the_specimens_model_the_load_of_uninstrumented_dofs_is_the_true_one(tmp_path, accelerometers):
    config = _config(tmp_path, f'[sensors]\naccelerometers = {list(accelerometers)}\nuninstrumented = "model"\n')
    trace = run_blocks(standin.build_blocks(config), n_steps=600)
    V, M = _true_load(config, trace)
    k = np.arange(1, 600)
    # the emulator's specimen is the model, driven by the same (noise-free) table acceleration
    np.testing.assert_allclose(trace.column("reference", "V")[k], V[k - 1], rtol=0, atol=1e-6 * np.max(np.abs(V)))
    np.testing.assert_allclose(trace.column("reference", "M")[k], M[k - 1], rtol=0, atol=1e-6 * np.max(np.abs(M)))


def test_interpolated_floors_give_a_load_near_the_true_one_and_every_floor_gives_it_exactly(tmp_path):
    every = run_blocks(standin.build_blocks(_config(tmp_path, "")), n_steps=600)
    config = _config(tmp_path, "[sensors]\naccelerometers = [2, 4, 5]\n")
    trace = run_blocks(standin.build_blocks(config), n_steps=600)
    V, _M = _true_load(config, trace)
    k = np.arange(1, 600)
    np.testing.assert_allclose(every.column("reference", "V")[k], _true_load(config, every)[0][k - 1], rtol=1e-12)
    error = trace.column("reference", "V")[k] - V[k - 1]
    rel = np.sqrt(np.mean(error ** 2) / np.mean(V[k - 1] ** 2))
    assert 1e-4 < rel < 0.2  # an estimate, not the truth: storeys 1 and 3 are interpolated


def test_accelerometers_must_be_dofs_of_the_specimen_and_each_needs_a_link_channel(tmp_path):
    with pytest.raises(ConfigError, match=r"sensors\.accelerometers.*1 to 5"):
        _config(tmp_path, "[sensors]\naccelerometers = [1, 6]\n")
    with pytest.raises(ConfigError, match=r"sensors\.accelerometers.*increasing"):
        _config(tmp_path, "[sensors]\naccelerometers = [3, 1]\n")
    with pytest.raises(ConfigError, match=r"sensors\.uninstrumented"):
        _config(tmp_path, '[sensors]\nuninstrumented = "guess"\n')
    # with floors 1 and 5 instrumented, the link needs channels for a_table, a1 and a5 only
    channels = "".join(f'[[table.link.sensors]]\nname = "channel"\nfeeds = "{f}"\n' for f in ("a_table", "a1", "a5"))
    text = '[sensors]\naccelerometers = [1, 5]\n[table.link]\nkind = "udp"\n' \
           '[[table.link.sensors]]\nname = "step"\ntype = "u32"\n'
    config = _config(tmp_path, text + channels)
    assert config.sensors.instrumented(5) == (0, 4)
    with pytest.raises(ConfigError, match="missing: a5"):
        _config(tmp_path, text + channels.replace('"a5"', '"d5"'))


def test_a_sensor_on_a_dof_that_does_not_exist_exits_2_with_one_line_naming_the_key(tmp_path):
    import subprocess
    import sys

    path = tmp_path / "bad.toml"
    path.write_text("[sensors]\naccelerometers = [2, 7]\n")
    for argv in (["-m", "rtdsst.cli.main", "simulate", str(path), "--system", "es", "--duration", "0.1"],
                 ["-m", "rtdsst.cli.up", str(path), "--dry-run"]):
        done = subprocess.run([sys.executable, *argv], capture_output=True, text=True, timeout=120)
        assert done.returncode == 2, done.stderr
        lines = done.stderr.strip().splitlines()
        assert len(lines) == 1 and "Traceback" not in done.stderr, done.stderr
        assert "bad.toml" in lines[0] and "sensors.accelerometers" in lines[0] and "1 to 5" in lines[0]
