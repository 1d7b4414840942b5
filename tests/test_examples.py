"""The programs in examples/ run as a user runs them, and what they print is checked independently."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import test_loop_standin as standin

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"


def _run(name: str, *args: str, timeout: float = 300.0) -> dict:
    proc = subprocess.run([sys.executable, str(EXAMPLES / name), *args], capture_output=True, text=True,
                          timeout=timeout, env=standin.subprocess_env())
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_every_example_is_run_by_a_test():
    text = Path(__file__).read_text()
    assert {p.name for p in EXAMPLES.glob("*.py")} == {"soil_from_matrices.py", "soil_files_run.py",
                                                      "campaign.py", "watch_run.py", "specimen_run.py"}
    for path in EXAMPLES.glob("*.py"):
        assert f'"{path.name}"' in text, path.name


def test_a_soil_from_exported_matrices_is_reduced_to_its_own_modes(tmp_path):
    out = _run("soil_from_matrices.py", "--out", str(tmp_path))
    assert (tmp_path / "column_K.mtx").exists() and (tmp_path / "column.toml").exists()
    # the reduced model's first frequencies are the full model's (a dense eigensolution)
    np.testing.assert_allclose(out["reduced_hz"], out["full_hz"], rtol=1e-6)
    # the column alone against the closed form of a uniform shear layer on rigid rock, Vs / 4H
    assert out["closed_form_hz"] == pytest.approx(200.0 / (4 * 30.0))
    assert out["bare_column_hz"] == pytest.approx(out["closed_form_hz"], rel=1e-3)
    # the foundation's mass lowers the first frequency
    assert out["full_hz"][0] < out["bare_column_hz"]


@pytest.mark.slow  # a lockstep and a real-time run of every process, the loop, an integration, the report (~80 s)
@pytest.mark.realtime
def test_a_test_on_a_soil_from_files_runs_split_simulated_and_reported(tmp_path):
    import scipy.io
    import scipy.linalg

    out = _run("soil_files_run.py", "--out", str(tmp_path), "--duration", "2")
    assert out["toml"] == str(tmp_path / "column_test.toml")
    assert out["steps"] == out["n_steps"] == out["realtime_steps"] == 2001  # both split runs: 2 s at 1 kHz
    assert out["bit_for_bit"]  # the split lockstep run is the in-process loop
    assert out["report"] and out["simulated"]
    # the soil the run used is the files': its first frequencies are theirs (dense scipy eigensolution)
    K, M = (scipy.io.mmread(tmp_path / f"column_{m}.mtx").toarray() for m in "KM")
    full_hz = np.sqrt(scipy.linalg.eigh(K, M, eigvals_only=True)[:3]) / (2 * np.pi)
    assert out["soil_dofs"] == K.shape[0] and out["ritz_vectors"] == 16
    np.testing.assert_allclose(out["soil_frequencies_hz"], full_hz, rtol=1e-6)


@pytest.mark.slow  # the default soil's reduced model (cached after the first build)
def test_the_campaign_example_prints_the_reductions_beside_the_paper_s():
    out = _run("campaign.py", "--duration", "5", timeout=900)
    assert out["pga"] == pytest.approx(0.70) and out["duration"] == pytest.approx(5.0, abs=0.01)
    # the paper's stated El Centro minor-stage reductions (section 4.4-4.6 of the paper)
    assert out["paper_pct"] == {"equipment_top_acceleration": 9.2, "structure_top_acceleration": 15.1,
                                "base_shear": 20.3, "equipment_top_displacement": 19.1,
                                "structure_top_displacement": 16.2}
    assert set(out["reductions_pct"]) == set(out["paper_pct"])
    assert all(np.isfinite(v) for v in out["reductions_pct"].values())


@pytest.mark.slow  # a real-time rtdsst-up run with a watcher beside it
@pytest.mark.realtime
def test_the_watcher_example_sees_every_measurement_of_a_run(tmp_path):
    from rtdsst.recording import read_run

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        endpoint = f"tcp/127.0.0.1:{s.getsockname()[1]}"
    out_dir = tmp_path / "run"
    up = subprocess.Popen(standin.up_command(out_dir, "--endpoint", endpoint, "--run-id", "watched"),
                          env=standin.subprocess_env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        seen = _run("watch_run.py", "--connect", endpoint, "--run-id", "watched", "--timeout", "240", timeout=300)
        err = up.communicate(timeout=120)[1]
    finally:
        if up.poll() is None:
            up.kill()
            up.wait()
    assert up.returncode == 0, err[-2000:]
    measured = read_run(out_dir / "run.mcap").channel("measurement")
    a_table = np.asarray(measured.fields["a_table"])
    assert seen["ended"] and seen["measurements"] == len(measured.steps)
    k = int(np.argmax(np.abs(a_table)))
    assert seen["peak_step"] == int(measured.steps[k]) and seen["peak_a_table"] == pytest.approx(a_table[k], abs=0.0)


def _rigid_base_lsim(structure, t, ag) -> np.ndarray:
    """Absolute accelerations of M q'' + C q' + K q = -M 1 ag by scipy.signal.lsim (state space)."""
    import scipy.signal

    from _specimens import spring_matrices

    M, K, C = spring_matrices(structure.masses, structure.stiffnesses, structure.dampings, structure.attached_to)
    n = M.shape[0]
    Minv = np.linalg.inv(M)
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-Minv @ K, -Minv @ C]])
    B = np.concatenate([np.zeros(n), -np.ones(n)])[:, None]
    Cabs = np.hstack([-Minv @ K, -Minv @ C])  # q'' + ag
    _t, y, _x = scipy.signal.lsim((A, B, Cabs, np.zeros((n, 1))), ag, t)
    return y


@pytest.mark.slow  # two 2 s runs of every process (lockstep, real time), the loop, two integrations, the report
@pytest.mark.realtime
@pytest.mark.parametrize("toml", ["three_storey.toml", "ten_storey_two_equipment.toml"])
def test_a_specimen_of_its_own_runs_split_in_both_modes_equals_the_loop_and_its_rigid_base_is_lsims(tmp_path, toml):
    from rtdsst.config import load_config

    path = EXAMPLES / "specimens" / toml
    structure = load_config(path).structure
    n = structure.n_dofs
    out = _run("specimen_run.py", str(path), "--out", str(tmp_path), "--duration", "2", timeout=900)
    assert out["measurement_fields"][1:1 + n] == [f"a{i}" for i in range(1, n + 1)]
    assert len(out["measurement_fields"]) == 2 * n + 6
    assert out["bit_for_bit"]  # the split lockstep run is the in-process loop
    assert out["steps"] == {"lockstep": 2001, "realtime": 2001} and out["n_steps"] == 2001
    assert out["report"] and out["report_names_every_dof"]  # its tables have a row per DOF of the specimen
    # the loop tracks the integrated solution in both modes (a loaded host: real time within a few %)
    assert out["equipment_nrms_pct"]["lockstep"] < 5.0 and out["equipment_nrms_pct"]["realtime"] < 10.0
    # the rigid-base response against scipy's lsim of the same model, written out independently
    rigid = np.load(out["rigid_base"])
    t, ag = rigid["time"], rigid["ground_acc"]
    want = _rigid_base_lsim(structure, t, ag)
    for j in range(n):
        got = rigid[f"abs_acc_{j + 1}"]
        nrms = np.sqrt(np.mean((got - want[:, j]) ** 2) / np.mean(want[:, j] ** 2))
        assert nrms < 1e-3, (j, nrms)
