"""The rigid-base response of any specimen against scipy's lsim of its equation of motion.

M q'' + C q' + K q = -M 1 a_g is assembled here spring by spring (or read from the files
with scipy), not through :class:`rtdsst.models.es.ESModel`, for a 3-storey chain with damping
ratios, a 10-DOF tree with two equipment items on different storeys, and a specimen from
matrix files; ``lsim`` integrates it. The emulator's specimen (:class:`ESStepper`: the exact
linear step and the C++ Newmark-Newton step of the nonlinear path with linear springs) must
agree within 0.1 % NRMS on every DOF.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import scipy.io
import scipy.signal as sig

from rtdsst.config.loader import parse_config
from rtdsst.models.es import ESModel, ESStepper

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _specimens import CHAIN3, TREE10, modal_damping, spring_matrices, toml_of, write_files_specimen  # noqa: E402

DT = 1e-3
NRMS_LIMIT = 1e-3


def _ground(n: int = 3000, seed: int = 7) -> tuple[np.ndarray, np.ndarray]:
    """A smooth, tapered random base acceleration [m/s^2] on the loop's 1 ms grid."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * DT
    a = np.convolve(rng.standard_normal(n), np.ones(15) / 15, mode="same") * np.sin(np.pi * t / t[-1]) ** 2
    return t, 2.0 * a / np.abs(a).max()


def _lsim(M, K, C, t, ag):
    """Relative displacement and absolute acceleration of M q'' + C q' + K q = -M 1 a_g (linear input)."""
    n = M.shape[0]
    Minv = np.linalg.inv(M)
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-Minv @ K, -Minv @ C]])
    B = np.concatenate([np.zeros(n), -np.ones(n)])[:, None]
    out = np.vstack([np.hstack([np.eye(n), np.zeros((n, n))]), np.hstack([-Minv @ K, -Minv @ C])])
    _, y, _ = sig.lsim((A, B, out, np.zeros((2 * n, 1))), ag, t)
    return y[:, :n], y[:, n:]


def _stepped(es, ag, *, nonlinear: bool):
    st = ESStepper(es, DT, n_substeps=20, nonlinear=nonlinear)
    q, acc = np.zeros((ag.size, es.n_dofs)), np.zeros((ag.size, es.n_dofs))
    for k in range(1, ag.size):
        st.step(ag[k - 1], ag[k])
        q[k], acc[k] = st.displacement, st.absolute_acceleration
    return q, acc


def _nrms(x, ref):
    """Largest over the DOFs of rms(x - ref) / rms(ref)."""
    return float(np.max(np.sqrt(np.mean((x - ref) ** 2, axis=0)) / np.sqrt(np.mean(ref**2, axis=0))))


def _chain3():
    M, K, _ = spring_matrices(CHAIN3["masses"], CHAIN3["stiffnesses"], [0.0] * 3)
    return parse_config(toml_of(CHAIN3)).structure, (M, K, modal_damping(M, K, CHAIN3["damping_ratios"]))


def _tree10():
    return parse_config(toml_of(TREE10)).structure, spring_matrices(TREE10["masses"], TREE10["stiffnesses"],
                                                                    TREE10["dampings"], TREE10["attached_to"])


def _files(folder: Path):
    spec, _ = write_files_specimen(folder)
    structure = parse_config(toml_of(spec, "files"), base_dir=folder).structure
    mats = [scipy.io.mmread(str(folder / spec["files"][key])).toarray() for key in ("mass", "stiffness", "damping")]
    return structure, tuple(mats)


@pytest.mark.parametrize("case", ["chain3", "tree10", "files"])
def test_the_emulator_s_specimen_follows_lsim_of_the_equation_of_motion(case, tmp_path):
    structure, (M, K, C) = {"chain3": _chain3, "tree10": _tree10, "files": lambda: _files(tmp_path)}[case]()
    es = ESModel.from_spec(structure)
    t, ag = _ground()
    q_ref, acc_ref = _lsim(M, K, C, t, ag)
    assert np.abs(q_ref).max() > 1e-4  # the specimen really moves
    q, acc = _stepped(es, ag, nonlinear=False)
    assert _nrms(q, q_ref) < NRMS_LIMIT and _nrms(acc, acc_ref) < NRMS_LIMIT
    if es.has_springs:  # the C++ Newmark-Newton path (hysteretic storeys, here linear springs)
        q, acc = _stepped(es, ag, nonlinear=True)
        assert _nrms(q, q_ref) < NRMS_LIMIT and _nrms(acc, acc_ref) < NRMS_LIMIT


def test_the_tree_s_base_shear_is_its_table_springs_force():
    """Base shear = sum m_i a_i = the force of the springs and dashpots on the table (DOF 1 alone here)."""
    es = ESModel.from_spec(_tree10()[0])
    _, ag = _ground(800)
    st = ESStepper(es, DT)
    for k in range(1, ag.size):
        st.step(ag[k - 1], ag[k])
    k1, c1 = TREE10["stiffnesses"][0], TREE10["dampings"][0]
    assert st.base_shear[0] == pytest.approx(-(k1 * st.displacement[0] + c1 * st.velocity[0]), rel=1e-8)


def test_the_report_s_spring_shear_on_a_tree_is_the_spring_and_dashpot_force():
    """shear_i = -sum of m a over DOF i and what hangs from it, = k_i drift_i + c_i drift_rate_i."""
    from rtdsst.report.signals import storey_shear_and_drift

    es = ESModel.from_spec(_tree10()[0])
    _, ag = _ground(600)
    st = ESStepper(es, DT)
    acc, q, v = (np.zeros((ag.size, 10)) for _ in range(3))
    for k in range(1, ag.size):
        st.step(ag[k - 1], ag[k])
        acc[k], q[k], v[k] = st.absolute_acceleration, st.displacement, st.velocity
    shear, drift = storey_shear_and_drift(es.masses, acc, q, es.parents)
    parent = np.array(TREE10["attached_to"]) - 1
    base = np.zeros((ag.size, 1))
    below_q = np.hstack([q, base])[:, parent]  # index -1: the base's column of zeros
    below_v = np.hstack([v, base])[:, parent]
    force = np.array(TREE10["stiffnesses"]) * (q - below_q) + np.array(TREE10["dampings"]) * (v - below_v)
    np.testing.assert_allclose(drift, q - below_q, rtol=0, atol=1e-15)
    np.testing.assert_allclose(shear, force, rtol=0, atol=1e-8 * np.abs(force).max())
