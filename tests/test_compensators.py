"""Compensators: registry and parameters, method-level facts, stability at 0.5-5 kHz on perturbed tables."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.signal

from _tracking import earthquake_like_reference, run_loop
from rtdsst.analysis.metrics import delay_ms, nrms_error
from rtdsst.compensation import Compensator, available_methods, make_compensator
from rtdsst.compensation.adaptive import inverse_taylor_coefficients
from rtdsst.compensation.polynomial import lagrange_extrapolation_weights
from rtdsst.config.schema import CompensatorSpec, EmulatorSpec, LimitsSpec, TableSpec
from rtdsst.errors import ConfigError
from rtdsst.table import EmulatedTable, TableModel

METHODS = ("none", "idcs", "polynomial", "inverse_ff", "adaptive")  # the built-in ones, named here
PERTURBED = {
    "nominal": EmulatorSpec(),
    "den +20%": EmulatorSpec(denominator_errors=(0.2, 0.2, 0.2, 0.2)),
    "den -+20%": EmulatorSpec(denominator_errors=(-0.2, 0.2, -0.2, 0.2)),
    "delay+noise": EmulatorSpec(delay=0.005, noise_rms=0.02, seed=3),
}


def _make(method, dt, **kw):
    return make_compensator(CompensatorSpec(method=method, **kw), TableSpec(), dt)


def test_every_method_is_registered():
    assert set(METHODS) <= set(available_methods())
    for method in METHODS:
        comp = _make(method, 1e-3)
        assert isinstance(comp, Compensator)
        assert comp.name == method


def test_unknown_method_and_parameters_are_config_errors():
    with pytest.raises(ConfigError, match="compensator.method"):
        _make("magic", 1e-3)
    with pytest.raises(ConfigError, match="compensator.params.gain"):
        _make("idcs", 1e-3, params={"gain": 2.0})
    with pytest.raises(ConfigError, match="compensator.params.virtual_bandwidth_hz"):
        _make("idcs", 1e-3, params={"virtual_bandwidth_hz": "fast"})
    with pytest.raises(ConfigError, match="compensator.params.virtual_bandwidth_hz"):
        _make("idcs", 1 / 500, params={"virtual_bandwidth_hz": 200.0})  # above a quarter of 500 Hz
    with pytest.raises(ConfigError, match="compensator.params.order"):
        _make("polynomial", 1e-3, params={"order": 9})
    with pytest.raises(ConfigError, match="compensator.params.feedback_error"):
        _make("inverse_ff", 1e-3, params={"feedback_error": "both"})
    with pytest.raises(ConfigError, match="compensator.params"):
        _make("none", 1e-3, params={"x": 1})


def test_none_passes_the_reference_through():
    comp = _make("none", 1e-3)
    assert [comp.step(r, 123.0) for r in (0.0, 1.5, -2.0)] == [0.0, 1.5, -2.0]


def test_idcs_places_the_virtual_loop_on_butterworth_poles():
    dt, bw = 1e-3, 80.0
    comp = _make("idcs", dt, params={"virtual_bandwidth_hz": bw})
    _z, proto, _k = scipy.signal.buttap(4)
    expected = np.sort_complex(np.exp(proto * 2 * np.pi * bw * dt))
    np.testing.assert_allclose(np.sort_complex(comp.closed_loop_poles), expected, atol=1e-8)


def test_idcs_feedforward_makes_the_nominal_model_track_with_unit_dc_gain():
    """Drive an *independent* nominal model (scipy ZOH of G) with the IDCS feedforward."""
    dt = 1e-3
    comp = _make("idcs", dt, feedback_gain=0.0)
    table_ss = scipy.signal.tf2ss([2.611e8], [1, 913.6, 9.525e4, 1.245e7, 2.613e8])
    phi, gam, c, d, _ = scipy.signal.cont2discrete(table_ss, dt)
    x = np.zeros(4)
    ys = []
    n = 3000
    r = np.sin(2 * np.pi * 2.0 * np.arange(n) * dt)
    for k in range(n):
        u = comp.step(r[k], 0.0)
        x = phi @ x + gam[:, 0] * u
        ys.append(float(c[0] @ x))
    ys = np.array(ys)[1000:]
    ref = r[1000:]
    # 2 Hz: amplitude within 1 %, delay of a few ms only (the table alone lags ~45 ms)
    assert np.max(np.abs(ys)) == pytest.approx(1.0, abs=0.01)
    assert 0.0 < delay_ms(ref, ys, dt) < 8.0
    comp.reset()
    for _ in range(2000):  # constant reference: exact DC tracking
        u = comp.step(1.0, 0.0)
    assert u == pytest.approx(1.0 / TableModel.from_spec(TableSpec()).dc_gain, rel=1e-6)


def test_polynomial_extrapolation_is_exact_for_polynomials():
    dt, delay = 1e-3, 0.02
    for order in (1, 2, 3):
        comp = _make("polynomial", dt, params={"order": order, "delay": delay, "window": 0.03})
        t = np.arange(200) * dt
        ref = 0.3 + 2.0 * t - 5.0 * t**2 + (7.0 * t**3 if order == 3 else 0.0)
        if order == 1:
            ref = 0.3 + 2.0 * t
        out = [comp.step(float(r), 0.0) for r in ref]
        tt = t[-1] + delay
        expected = {1: 0.3 + 2.0 * tt, 2: 0.3 + 2.0 * tt - 5.0 * tt**2,
                    3: 0.3 + 2.0 * tt - 5.0 * tt**2 + 7.0 * tt**3}[order]
        assert out[-1] == pytest.approx(expected, rel=1e-9)
    # weights reproduce constants (sum to 1) and the linear case 1 + h, -h
    np.testing.assert_allclose(lagrange_extrapolation_weights(1, 2.0), [3.0, -2.0])
    assert lagrange_extrapolation_weights(3, 1.7).sum() == pytest.approx(1.0)


def test_adaptive_starts_from_the_inverse_taylor_series():
    # 1/G for the paper's G: (a4 + a3 s + a2 s^2 + ...)/b0 exactly
    model = TableModel.from_spec(TableSpec())
    a0, a1, a2 = inverse_taylor_coefficients(model)
    assert a0 == pytest.approx(2.613e8 / 2.611e8)
    assert a1 == pytest.approx(1.245e7 / 2.611e8)
    assert a2 == pytest.approx(9.525e4 / 2.611e8)
    comp = _make("adaptive", 1e-3)
    np.testing.assert_allclose(comp.coefficients, (a0, a1, a2), rtol=1e-12)


def test_adaptive_coefficients_stay_within_their_bounds():
    dt = 1e-3
    comp = _make("adaptive", dt, params={"low": 0.5, "high": 2.0, "memory": 0.1})
    table = EmulatedTable(TableSpec(), EmulatorSpec(gain_error=-0.6, delay=0.02), LimitsSpec(), dt, substeps=1)
    run_loop(comp, table, earthquake_like_reference(8.0, dt, seed=4))
    assert comp.n_updates > 0
    nominal = inverse_taylor_coefficients(TableModel.from_spec(TableSpec()))
    for c, c0 in zip(comp.coefficients, nominal):
        assert 0.5 * c0 - 1e-12 <= c <= 2.0 * c0 + 1e-12


def test_adaptation_learns_a_gain_error():
    """The true table has half the gain: adapting must beat the fixed (nominal) ATS clearly."""
    dt = 1e-3
    ref = earthquake_like_reference(10.0, dt, seed=5)
    table = EmulatedTable(TableSpec(), EmulatorSpec(gain_error=-0.5), LimitsSpec(), dt, substeps=1)
    fixed = _make("adaptive", dt, params={"adapt": False})
    adaptive = _make("adaptive", dt)
    j2_fixed = nrms_error(run_loop(fixed, table, ref)[1], ref)
    j2_adaptive = nrms_error(run_loop(adaptive, table, ref)[1], ref)
    assert j2_fixed > 40.0  # half the amplitude: ~50 % error without adaptation
    assert j2_adaptive < 0.6 * j2_fixed
    assert adaptive.coefficients[0] > 1.25  # a0 moved toward 1 / (0.5 G(0)) = 2


def test_non_finite_inputs_give_finite_commands():
    for method in METHODS:
        comp = _make(method, 1e-3)
        for r, m in ((1.0, 0.0), (float("nan"), 0.1), (0.2, float("inf")), (0.3, float("nan"))):
            assert math.isfinite(comp.step(r, m)), method


@pytest.mark.parametrize("method", METHODS)
def test_reset_makes_runs_repeatable(method):
    dt = 1e-3
    ref = earthquake_like_reference(2.0, dt, seed=1)
    table = EmulatedTable(TableSpec(), PERTURBED["delay+noise"], LimitsSpec(), dt, substeps=1)
    comp = _make(method, dt)
    first = run_loop(comp, table, ref)
    second = run_loop(comp, table, ref)
    np.testing.assert_array_equal(first[0], second[0])


# 5 kHz: the same loop five times as long (make test runs it)
@pytest.mark.parametrize("rate", [500.0, 1000.0, pytest.param(5000.0, marks=pytest.mark.slow)])
@pytest.mark.parametrize("method", METHODS)
def test_stable_on_nominal_and_perturbed_tables(method, rate):
    """Reference then silence: the response must die out (stable), commands stay bounded."""
    dt = 1.0 / rate
    quake = earthquake_like_reference(3.0, dt, seed=2)
    ref = np.concatenate([quake, np.zeros(int(1.5 * rate))])
    comp = _make(method, dt)
    for case, spec in PERTURBED.items():
        table = EmulatedTable(TableSpec(), spec, LimitsSpec(), dt, substeps=1)
        commands, achieved = run_loop(comp, table, ref)
        assert np.all(np.isfinite(commands)), case
        assert np.max(np.abs(achieved[-int(0.3 * rate):])) < 0.02 * np.max(np.abs(quake)), case
        assert np.max(np.abs(commands)) < 10.0 * np.max(np.abs(quake)), case
        assert table.governor.n_limited == 0, case
        assert nrms_error(achieved, ref) < 110.0, case
