"""A specimen of any number of DOFs runs through the loop: the wire carries its DOFs.

A 3-storey and a 10-DOF specimen run split (four processes in lockstep) and equal the
in-process loop bit for bit; the recording holds their measurement layout and the run
report reads it; the link's sensor layout is checked against the specimen.
"""

from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest

import test_loop_standin as standin
from rtdsst.bridge import wire
from rtdsst.config import load_config as read_config
from rtdsst.errors import ConfigError
from rtdsst.loop import LoopTrace, run_blocks
from rtdsst.loop.summary import compared

#: A 3-storey frame, storeys of the paper's magnitudes.
THREE_STOREYS = """
[structure]
labels = ["storey 1", "storey 2", "storey 3"]
masses = [1700.0, 1700.0, 1540.0]
stiffnesses = [2423080.0, 3833120.0, 3833120.0]
dampings = [4463.0, 7061.0, 7061.0]
heights = [0.68, 1.31, 1.94]
steel_yield_strains = [1.68e-3, 1.68e-3, 1.68e-3]
"""


def ten_dofs() -> str:
    """A 9-storey frame with a light equipment item on top (10 DOFs)."""
    n = 10
    masses = [1700.0] * 9 + [90.0]
    stiff = [3.8e6] * 9 + [9.3e4]
    damp = [7.0e3] * 9 + [42.0]
    heights = [0.63 * (i + 1) for i in range(9)] + [0.63 * 9 + 0.5]
    as_list = lambda xs: "[" + ", ".join(f"{x!r}" for x in xs) + "]"  # noqa: E731
    return (f"\n[structure]\nlabels = {json.dumps([f'storey {i + 1}' for i in range(9)] + ['equipment'])}\n"
            f"masses = {as_list(masses)}\nstiffnesses = {as_list(stiff)}\ndampings = {as_list(damp)}\n"
            f"heights = {as_list(heights)}\nsteel_yield_strains = {as_list([1.68e-3] * n)}\n")


def _config(tmp_path, structure: str, name: str):
    path = tmp_path / f"{name}.toml"
    path.write_text(structure)
    return path, read_config(path)


@pytest.mark.parametrize("structure, n", [(THREE_STOREYS, 3), (ten_dofs(), 10)], ids=["3-storey", "10-dof"])
def test_the_in_process_loop_runs_any_specimen_with_its_own_measurement_row(tmp_path, structure, n):
    _path, config = _config(tmp_path, structure, f"s{n}")
    assert config.structure.n_dofs == n
    blocks = standin.build_blocks(config)
    trace = run_blocks(blocks, n_steps=400)
    assert trace.measurement.shape == (400, 2 * n + 6) and trace.n_dofs == n
    assert np.all(np.isfinite(trace.measurement))
    # the base shear of the row is sum m_i a_i of its own floors
    masses = np.asarray(config.structure.masses)
    np.testing.assert_allclose(trace.column("measurement", "base_shear"),
                               trace.measurement[:, 1:1 + n] @ masses, rtol=1e-12, atol=1e-9)
    # with the load as measured, the soil's interface load of step k is the one of measurement k-1's floors
    _path, config = _config(tmp_path, structure + "\n[loop]\nload_filter_hz = 0.0\n", f"m{n}")
    trace = run_blocks(standin.build_blocks(config), n_steps=400)
    heights = np.asarray(config.structure.heights)
    k = np.arange(1, 400)
    np.testing.assert_allclose(trace.column("reference", "V")[k], trace.measurement[k - 1, 1:1 + n] @ masses,
                               rtol=1e-9, atol=1e-6)
    np.testing.assert_allclose(trace.column("reference", "M")[k],
                               trace.measurement[k - 1, 1:1 + n] @ (masses * heights), rtol=1e-9, atol=1e-6)
    # the summary compares the specimen's top equipment DOF and its top storey
    from rtdsst.models.es import ESModel

    es = ESModel.from_spec(config.structure)
    assert compared(es) == (("equipment_top", f"a{n}", n - 1), ("structure_top", f"a{n - 1}", n - 2))  # the default


@pytest.mark.slow
@pytest.mark.realtime
@pytest.mark.parametrize("structure, n", [(THREE_STOREYS, 3), (ten_dofs(), 10)], ids=["3-storey", "10-dof"])
def test_a_split_run_of_any_specimen_equals_the_in_process_loop_and_its_recording_reads(tmp_path, structure, n):
    from rtdsst.recording import read_run
    from rtdsst.report.run_data import load_run

    path, _config_read = _config(tmp_path, structure, f"s{n}")
    out = tmp_path / "run"
    proc = subprocess.run(standin.up_command(out, str(path), "--duration", "1", "--mode", "lockstep"),
                          env=standin.subprocess_env(), capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0, proc.stderr[-2000:]
    config = read_config(out / "config.json")
    trace = LoopTrace.load(out / "trace.npz")
    ref = run_blocks(standin.build_blocks(config))
    assert trace.n_steps == ref.n_steps == 1001
    for channel in ("reference", "command", "measurement"):
        np.testing.assert_array_equal(getattr(trace, channel), getattr(ref, channel))
    summary = json.loads((out / "summary.json").read_text())
    assert summary["peaks"][f"measurement.a{n}"]["value"] == np.max(np.abs(ref.column("measurement", f"a{n}")))
    assert f"measurement.a{n + 1}" not in summary["peaks"]
    # the recording keeps the run's layouts, and its measurement has the specimen's fields
    recording = read_run(out / "run.mcap")
    layouts = json.loads(recording.metadata["rtdsst.layouts"]["json"])
    assert [f["name"] for f in layouts["measurement"]["fields"]] == list(wire.measurement_layout(n).field_names)
    measured = recording.channel("measurement")
    assert len(measured) == 1001 and f"a{n}" in measured.fields and f"a{n + 1}" not in measured.fields
    np.testing.assert_array_equal(np.asarray(measured.fields[f"d{n}"]), ref.column("measurement", f"d{n}"))
    # the report's reader rebuilds the same trace from the recording alone
    run = load_run(out)
    np.testing.assert_array_equal(run.trace.measurement, ref.measurement)


def test_the_links_sensor_layout_must_feed_every_floor_of_the_specimen_and_no_other(tmp_path):
    link = """
[table.link]
kind = "udp"
"""
    # the paper's default layout feeds a1..a5: a 3-storey specimen has no a4, a5
    path = tmp_path / "three.toml"
    path.write_text(THREE_STOREYS + link)
    with pytest.raises(ConfigError, match=r"table\.link\.sensors\[10\]\.feeds\] = 'a4'.*3-DOF specimen"):
        read_config(path)
    # a layout of its own three floors is accepted
    head = [("magic", "u32", "value = 1397904466\n"), ("version", "u16", "value = 1\n"), ("status", "u16", ""),
            ("step", "u32", ""), ("command_step", "u32", ""), ("sample_time", "f64", "")]
    sensors = "".join(f'[[table.link.sensors]]\nname = "{name}"\ntype = "{t}"\n' + extra for name, t, extra in head)
    sensors += "".join(f'[[table.link.sensors]]\nname = "channel"\ntype = "f64"\nfeeds = "{f}"\n'
                       for f in ("a_table", "a1", "a2", "a3", "x_table", "v_table"))
    path.write_text(THREE_STOREYS + link + sensors)
    config = read_config(path)
    assert [f.feeds for f in config.table.link.sensors if f.name == "channel"][1:4] == ["a1", "a2", "a3"]
    # a floor left out is named
    path.write_text(THREE_STOREYS + link + sensors.replace('feeds = "a3"', 'feeds = "d3"'))
    with pytest.raises(ConfigError, match="missing: a3"):
        read_config(path)
