"""Integrated simulation (Newmark) of es / ess / full / ess-eq against independent solutions.

References are written out here: continuous first-order systems of the equations in
docs/model.md §2, run by scipy.signal.lsim (exact for a linearly interpolated input).
"""


import numpy as np
import pytest
import scipy.linalg as sla
import scipy.signal as sig

from _shared import GROUNDMOTIONS
from rtdsst.config.schema import NonlinearSpec, StructureSpec
from rtdsst.constants import STANDARD_GRAVITY
from rtdsst.errors import ConfigError, ModelError
from rtdsst.models.coupling import SoilBlock
from rtdsst.models.es import ESModel
from rtdsst.sim.integrated import simulate
from rtdsst.sim.toy_soil import toy_soil_model

PAPER = StructureSpec()
ELCENTRO = GROUNDMOTIONS / "elcentro_1940_NS_chopra_dt0.02.csv"


@pytest.fixture(scope="module")
def es():
    return ESModel.from_spec(PAPER)


@pytest.fixture(scope="module")
def soil():
    return toy_soil_model()


@pytest.fixture(scope="module")
def modes(soil):
    return sla.eigh(soil.K.toarray(), soil.M.toarray())[1]


def _motion(dt=0.02, n=500, seed=2):
    rng = np.random.default_rng(seed)
    a = np.convolve(rng.standard_normal(n), np.hanning(7), mode="same") * np.sin(np.pi * np.arange(n) / n)
    return 0.7 * a / np.abs(a).max(), dt


def _eq5(soil, Phi, heights_es):
    """Eq. [5] with the ES rows driven through ``heights_es`` (true h_i, or h-bar for ess-eq)."""
    es = ESModel.from_spec(PAPER)
    Md, Cd, Kd = soil.M.toarray(), soil.C.toarray(), soil.K.toarray()
    n = Md.shape[0]

    def R_of(h):
        R = np.zeros((5, n))
        R[:, soil.dof_h], R[:, soil.dof_phi] = 1.0, h
        return R

    R, R_es = R_of(np.array(PAPER.heights)), R_of(np.asarray(heights_es))
    ms = np.diag(PAPER.masses)
    M = np.block([[Phi.T @ (Md + R.T @ ms @ R) @ Phi, Phi.T @ R.T @ ms], [ms @ R_es @ Phi, ms]])
    Z = np.zeros((Phi.shape[1], 5))
    C = np.block([[Phi.T @ Cd @ Phi, Z], [Z.T, es.C]])
    K = np.block([[Phi.T @ Kd @ Phi, Z], [Z.T, es.K]])
    f = -np.concatenate([Phi.T @ (Md @ soil.iota + R.T @ ms @ np.ones(5)), ms @ np.ones(5)])
    return M, C, K, f


def _fine(acc, dt, step=1e-3):
    """The record linearly interpolated on the simulation's grid (peaks fall between samples)."""
    t = np.arange(acc.size) * dt
    tf = np.arange(int(round(t[-1] / step)) + 1) * step
    return np.interp(tf, t, acc), step


def _lsim_second_order(M, C, K, f, acc, dt):
    """Displacements and accelerations of M a + C v + K u = f ug by lsim (exact, piecewise-linear ug)."""
    acc, dt = _fine(acc, dt)
    n = M.shape[0]
    Minv = np.linalg.inv(M)
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-Minv @ K, -Minv @ C]])
    B = np.concatenate([np.zeros(n), Minv @ f])[:, None]
    Cc = np.vstack([np.hstack([np.eye(n), np.zeros((n, n))]), np.hstack([-Minv @ K, -Minv @ C])])
    D = np.concatenate([np.zeros(n), Minv @ f])[:, None]
    t = np.arange(acc.size) * dt
    _, y, _ = sig.lsim((A, B, Cc, D), acc, t)
    return y[:, :n], y[:, n:]


def _peak(x):
    return np.max(np.abs(x), axis=0)


def test_es_on_rigid_base_matches_lsim_to_0p1_percent(es):
    acc, dt = _motion()
    r = simulate("es", es, acc, dt, dt=1e-3)
    u, a = _lsim_second_order(es.M, es.C, es.K, -np.array(PAPER.masses), acc, dt)
    np.testing.assert_allclose(_peak(r.absolute_acceleration), _peak(a + _fine(acc, dt)[0][:, None]), rtol=1e-3)
    np.testing.assert_allclose(_peak(r.displacement), _peak(u), rtol=1e-3)
    shear_ref = (a + _fine(acc, dt)[0][:, None]) @ np.array(PAPER.masses)
    assert _peak(r.base_shear) == pytest.approx(_peak(shear_ref), rel=1e-3)
    assert np.all(r.foundation_acc_h == 0.0)


@pytest.mark.skipif(not ELCENTRO.exists(), reason="shared El Centro record not available")
def test_es_under_el_centro_matches_lsim(es):
    data = np.loadtxt(ELCENTRO, delimiter=",", skiprows=1)
    acc = data[:, 1] * STANDARD_GRAVITY
    acc *= 0.70 / np.abs(acc).max()
    r = simulate("es", es, acc, 0.02, dt=1e-3)
    _, a = _lsim_second_order(es.M, es.C, es.K, -np.array(PAPER.masses), acc, 0.02)
    np.testing.assert_allclose(_peak(r.absolute_acceleration), _peak(a + _fine(acc, 0.02)[0][:, None]), rtol=1e-3)


def test_reduced_ess_matches_lsim_of_eq5(es, soil, modes):
    Phi = modes[:, :6]
    acc, dt = _motion()
    r = simulate("ess", es, acc, dt, soil=SoilBlock.reduced(soil, Phi), dt=1e-3)
    u, a = _lsim_second_order(*_eq5(soil, Phi, PAPER.heights), acc, dt)
    acc = _fine(acc, dt)[0]
    ah = a[:, :6] @ Phi[soil.dof_h]
    aphi = a[:, :6] @ Phi[soil.dof_phi]
    abs_ref = acc[:, None] + ah[:, None] + aphi[:, None] * np.array(PAPER.heights) + a[:, 6:]
    np.testing.assert_allclose(_peak(r.absolute_acceleration), _peak(abs_ref), rtol=1e-3)
    np.testing.assert_allclose(_peak(r.displacement), _peak(u[:, 6:]), rtol=1e-3)
    assert _peak(r.foundation_abs_acc) == pytest.approx(_peak(acc + ah), rel=1e-3)
    assert _peak(r.foundation_acc_phi) == pytest.approx(_peak(aphi), rel=1e-3)


def test_full_soil_equals_reduced_with_the_complete_basis(es, soil, modes):
    acc, dt = _motion(n=300)
    full = simulate("full", es, acc, dt, soil=SoilBlock.full(soil), dt=2e-3)
    red = simulate("ess", es, acc, dt, soil=SoilBlock.reduced(soil, modes), dt=2e-3)
    scale = np.abs(full.absolute_acceleration).max()
    np.testing.assert_allclose(red.absolute_acceleration, full.absolute_acceleration, atol=1e-8 * scale)
    np.testing.assert_allclose(red.foundation_acc_phi, full.foundation_acc_phi,
                               atol=1e-8 * np.abs(full.foundation_acc_phi).max())


def test_equivalent_translation_system_matches_lsim(es, soil, modes):
    Phi = modes[:, :6]
    acc, dt = _motion()
    r = simulate("ess-eq", es, acc, dt, soil=SoilBlock.reduced(soil, Phi), dt=1e-3)
    h_bar = np.dot(PAPER.masses, PAPER.heights) / np.sum(PAPER.masses)
    u, a = _lsim_second_order(*_eq5(soil, Phi, np.full(5, h_bar)), acc, dt)
    a_eq = _fine(acc, dt)[0] + a[:, :6] @ Phi[soil.dof_h] + h_bar * (a[:, :6] @ Phi[soil.dof_phi])
    np.testing.assert_allclose(_peak(r.absolute_acceleration), _peak(a_eq[:, None] + a[:, 6:]), rtol=1e-3)
    # and it is not the same as the true coupling (rocking is really approximated)
    true = simulate("ess", es, acc, dt, soil=SoilBlock.reduced(soil, Phi), dt=1e-3)
    assert np.abs(true.absolute_acceleration - r.absolute_acceleration).max() > 1e-4


def test_soil_changes_the_response(es, soil, modes):
    acc, dt = _motion()
    rigid = simulate("es", es, acc, dt, dt=2e-3)
    ess = simulate("ess", es, acc, dt, soil=SoilBlock.reduced(soil, modes[:, :6]), dt=2e-3)
    assert not np.allclose(_peak(rigid.absolute_acceleration), _peak(ess.absolute_acceleration), rtol=0.01)


def test_nonlinear_with_large_yield_equals_linear(soil, modes):
    spec = StructureSpec(nonlinear=NonlinearSpec(model="bilinear", yield_displacements=(1.0,) * 5))
    es_nl = ESModel.from_spec(spec)
    acc, dt = _motion(n=200)
    blk = SoilBlock.reduced(soil, modes[:, :4])
    lin = simulate("ess", es_nl, acc, dt, soil=blk, dt=2e-3)
    nl = simulate("ess", es_nl, acc, dt, soil=blk, dt=2e-3, nonlinear=True)
    np.testing.assert_allclose(nl.absolute_acceleration, lin.absolute_acceleration,
                               atol=1e-7 * np.abs(lin.absolute_acceleration).max())


def test_yielding_lowers_the_peak_drift():
    spec = StructureSpec(nonlinear=NonlinearSpec(model="bouc-wen"))
    es_nl = ESModel.from_spec(spec)
    acc, dt = _motion(n=150)
    acc = acc * 6.0
    lin = simulate("es", es_nl, acc, dt, dt=4e-3)
    nl = simulate("es", es_nl, acc, dt, dt=4e-3, nonlinear=True)
    assert _peak(lin.drift)[0] > es_nl.yield_displacements()[0]
    assert _peak(nl.absolute_acceleration)[3] < _peak(lin.absolute_acceleration)[3]


def test_errors(es, soil):
    acc, dt = _motion(n=50)
    with pytest.raises(ConfigError):
        simulate("rigid", es, acc, dt)
    with pytest.raises(ModelError):
        simulate("ess", es, acc, dt)
    with pytest.raises(ModelError):
        simulate("ess", es, acc, dt, soil=SoilBlock.full(soil))
    with pytest.raises(ConfigError):
        simulate("full", es, acc, dt, soil=SoilBlock.full(soil), nonlinear=True)


@pytest.mark.parametrize("ext", [".npz", ".csv"])
def test_time_histories_are_written(tmp_path, es, ext):
    acc, dt = _motion(n=50)
    r = simulate("es", es, acc, dt, dt=5e-3)
    path = r.save(tmp_path / f"out{ext}")
    if ext == ".npz":
        z = np.load(path)
        np.testing.assert_allclose(z["abs_acc_5"], r.absolute_acceleration[:, 4])
        assert str(z["system"]) == "es"
    else:
        data = np.genfromtxt(path, delimiter=",", names=True)
        np.testing.assert_allclose(data["base_shear"], r.base_shear, rtol=1e-12)
    with pytest.raises(ConfigError):
        r.save(tmp_path / "out.txt")
