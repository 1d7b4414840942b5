"""Identification: sweep, H1, transfer-function fit, table identification, specimen frequencies."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
import scipy.signal

from rtdsst.config.schema import EmulatorSpec, LimitsSpec, TableSpec
from rtdsst.errors import ConfigError, ModelError
from rtdsst.identify import (
    FrequencyResponse,
    compare_models,
    drive_table,
    fit_transfer_function,
    h1_estimate,
    identify_table,
    natural_frequencies,
    sine_sweep,
)
from rtdsst.table import EmulatedTable, TableModel

DT = 1e-3
G = TableModel.from_spec(TableSpec())


def test_sweep_covers_0_to_40_hz_with_bounded_stroke():
    sweep = sine_sweep(30.0, DT)
    assert sweep.frequency[0] == pytest.approx(0.0, abs=0.01)
    assert sweep.frequency[-1] == pytest.approx(40.0, abs=0.01)
    # cycles = integral of f dt = 20 Hz * 30 s = 600 -> about 1200 zero crossings
    crossings = np.count_nonzero(np.diff(np.signbit(sweep.displacement)))
    assert crossings == pytest.approx(1200, abs=6)
    middle = (sweep.frequency > 5) & (sweep.frequency < 35)
    assert np.max(np.abs(sweep.acceleration[middle])) == pytest.approx(1.0, abs=0.02)
    assert np.max(np.abs(sweep.displacement)) < 1.0 / (2 * np.pi * 1.0) ** 2
    with pytest.raises(ConfigError, match="Nyquist"):
        sine_sweep(10.0, DT, f_end=600.0)


def test_h1_matches_a_known_filter_despite_output_noise():
    rng = np.random.default_rng(0)
    b, a = scipy.signal.butter(2, 30.0, fs=1 / DT)
    x = rng.standard_normal(60000)
    y = scipy.signal.lfilter(b, a, x) + 0.1 * rng.standard_normal(x.size)
    frf = h1_estimate(x, y, DT, segment=2.0).band(1.0, 40.0)
    _, h = scipy.signal.freqz(b, a, worN=frf.frequency, fs=1 / DT)
    assert np.max(np.abs(frf.response / h - 1.0)) < 0.05
    assert np.min(frf.coherence) > 0.7


def test_fit_recovers_g_from_its_exact_response():
    f = np.linspace(0.25, 40.0, 160)
    frf = FrequencyResponse(f, G.frequency_response(f), np.ones_like(f))
    for method in ("least-squares", "nelder-mead"):
        fit = fit_transfer_function(frf, band=(0.25, 40.0), method=method)
        cmp = compare_models(fit, G)
        assert np.max(cmp.pole_errors_percent) < 0.5, method
        assert abs(cmp.dc_gain_error_percent) < 0.1, method


def test_fit_takes_a_known_delay_out():
    f = np.linspace(0.5, 40.0, 120)
    delay = 0.004
    frf = FrequencyResponse(f, G.frequency_response(f) * np.exp(-2j * np.pi * f * delay), np.ones_like(f))
    fit = fit_transfer_function(frf, delay=delay)
    assert np.max(compare_models(fit, G).pole_errors_percent) < 0.5


def test_fit_rejects_too_few_points():
    f = np.array([1.0, 2.0, 3.0])
    with pytest.raises(ModelError, match="usable frequency points"):
        fit_transfer_function(FrequencyResponse(f, G.frequency_response(f), np.ones(3)))


def test_table_identification_through_the_emulator_recovers_g():
    """The paper's procedure on the emulated nominal table with sensor noise: poles within 5 %."""
    sweep = sine_sweep(60.0, DT)
    table = EmulatedTable(TableSpec(), EmulatorSpec(noise_rms=0.01, seed=11), LimitsSpec(), DT, substeps=1)
    measured = drive_table(table, sweep.acceleration)
    assert table.governor.n_limited == 0
    fit, frf = identify_table(sweep.acceleration, measured, DT)
    cmp = compare_models(fit, G)
    assert np.all(cmp.pole_errors_percent < 5.0), cmp.pole_errors_percent
    assert abs(cmp.dc_gain_error_percent) < 3.0
    assert cmp.max_phase_error_deg < 2.0
    fit.model()  # a stable, valid table model


def _two_dof(m1, m2, k1, k2, zeta):
    """Base-excited 2-DOF shear model: input ground acceleration, output top absolute acceleration."""
    mass = np.diag([m1, m2])
    stiffness = np.array([[k1 + k2, -k2], [-k2, k2]])
    w2, modes = scipy.linalg.eigh(stiffness, mass)
    w = np.sqrt(w2)
    # mass-orthonormal modes: C = M Phi diag(2 zeta w) Phi^T M
    damping = mass @ modes @ np.diag(2 * zeta * w) @ modes.T @ mass
    minv = np.linalg.inv(mass)
    a = np.block([[np.zeros((2, 2)), np.eye(2)], [-minv @ stiffness, -minv @ damping]])
    b = np.concatenate([np.zeros(2), -np.ones(2)])[:, None]
    c = np.concatenate([-minv @ stiffness, -minv @ damping], axis=1)[1:2]  # top absolute acc
    return (a, b, c, np.zeros((1, 1))), w / (2 * np.pi)


@pytest.mark.parametrize("with_base", [False, True])
def test_specimen_first_two_frequencies_from_a_sweep(with_base):
    system, expected = _two_dof(1700.0, 90.0, 4.0e5, 9.3e4, 0.02)
    dt = 2e-3
    sweep = sine_sweep(80.0, dt, f_end=20.0)
    _, top, _ = scipy.signal.lsim(system, sweep.acceleration, sweep.time)
    got = natural_frequencies(top, dt, base_acceleration=sweep.acceleration if with_base else None)
    np.testing.assert_allclose(got.frequencies, expected, rtol=0.02)


def test_specimen_identification_needs_enough_peaks():
    t = np.arange(4000) * DT
    with pytest.raises(ConfigError, match="peaks"):
        natural_frequencies(np.sin(2 * np.pi * 3.0 * t), DT, n_modes=2, band=(2.0, 4.0))
