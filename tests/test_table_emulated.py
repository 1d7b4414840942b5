"""The emulated true table: errors, delay, noise, quantisation, limits, platen kinematics."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.signal

from rtdsst.config.schema import EmulatorSpec, LimitsSpec, TableSpec
from rtdsst.table import EmulatedTable, NominalTable

DT = 1e-3
DEN = np.array((1.0, 913.6, 9.525e4, 1.245e7, 2.613e8))
NUM = np.array((2.611e8,))
BIG = LimitsSpec(stroke=100.0, velocity=100.0, acceleration=1e4)


def _command(n, seed=0, scale=1.0):
    rng = np.random.default_rng(seed)
    sos = scipy.signal.butter(2, [0.5, 20.0], btype="bandpass", fs=1 / DT, output="sos")
    u = scipy.signal.sosfilt(sos, rng.standard_normal(n))
    return scale * u / np.max(np.abs(u))


def _run(table, u):
    table.reset()
    out = np.empty((len(u), 4))
    for k, c in enumerate(u):
        m = table.step(float(c))
        out[k] = (m, table.true_acceleration, table.velocity, table.displacement)
    return out


def _lsim_held(num, den, u, dt, delay, fine=40):
    """Continuous reference: piecewise-constant u delayed by `delay`, on a fine grid (scipy.lsim)."""
    n = len(u)
    t = np.arange(n * fine + 1) * (dt / fine)
    idx = np.floor((t - delay) / dt + 1e-9).astype(int)
    held = np.where(idx >= 0, u[np.clip(idx, 0, n - 1)], 0.0)
    _, y, _ = scipy.signal.lsim((num, den), held, t, interp=False)
    return y[fine::fine]  # values at t_1 .. t_n


def test_nominal_emulator_equals_nominal_table():
    u = _command(2000)
    emu = _run(EmulatedTable(TableSpec(), EmulatorSpec(), BIG, DT, substeps=1), u)
    nominal = NominalTable(TableSpec(), DT)
    ref = np.array([nominal.step(c) for c in u])
    np.testing.assert_allclose(emu[:, 1], ref, atol=1e-10)
    np.testing.assert_array_equal(emu[:, 0], emu[:, 1])  # no noise, no quantisation


@pytest.mark.parametrize("delay", [0.005, 0.0053, 0.0004])
def test_delay_matches_a_continuous_simulation(delay):
    u = _command(600, seed=1)
    got = _run(EmulatedTable(TableSpec(), EmulatorSpec(delay=delay), BIG, DT, substeps=1), u)[:, 1]
    ref = _lsim_held(NUM, DEN, u, DT, delay)
    assert np.max(np.abs(got - ref)) < 2e-3 * np.max(np.abs(ref))


def test_coefficient_and_gain_errors_change_the_true_table():
    spec = EmulatorSpec(denominator_errors=(0.0, 0.2, -0.2, 0.2, -0.2), gain_error=0.1)
    emu = EmulatedTable(TableSpec(), spec, BIG, DT, substeps=1)
    den = DEN * np.array([1.0, 1.2, 0.8, 1.2, 0.8])
    u = _command(800, seed=2)
    got = _run(emu, u)[:, 1]
    ref = _lsim_held(NUM * 1.1, den, u, DT, 0.0)
    assert np.max(np.abs(got - ref)) < 2e-3 * np.max(np.abs(ref))


def test_sensor_noise_is_gaussian_seeded_and_reproducible():
    spec = EmulatorSpec(noise_rms=0.05, seed=7)
    emu = EmulatedTable(TableSpec(), spec, BIG, DT, substeps=1)
    u = _command(10000, seed=3)
    first = _run(emu, u)
    noise = first[:, 0] - first[:, 1]
    assert np.std(noise) == pytest.approx(0.05, rel=0.05)
    assert abs(np.mean(noise)) < 4 * 0.05 / math.sqrt(noise.size)
    second = _run(emu, u)  # reset re-seeds
    np.testing.assert_array_equal(first, second)
    other = _run(EmulatedTable(TableSpec(), EmulatorSpec(noise_rms=0.05, seed=8), BIG, DT, substeps=1), u)
    assert not np.array_equal(first[:, 0], other[:, 0])


def test_quantisation_rounds_to_the_lsb():
    q = 0.01
    emu = EmulatedTable(TableSpec(), EmulatorSpec(quantization=q), BIG, DT, substeps=1)
    out = _run(emu, _command(500, seed=4))
    steps = out[:, 0] / q
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-9)
    assert np.max(np.abs(out[:, 0] - out[:, 1])) <= 0.5 * q + 1e-12


def test_velocity_and_displacement_are_the_integrals_of_the_acceleration():
    emu = EmulatedTable(TableSpec(), EmulatorSpec(), BIG, DT, substeps=20)
    u = _command(1500, seed=5)
    emu.reset()
    v = d = 0.0
    h = DT / 20
    for c in u:
        emu.step(float(c))
        a = emu.substep_accelerations
        for j in range(20):  # trapezoid on the substeps
            v_new = v + 0.5 * (a[j] + a[j + 1]) * h
            d += 0.5 * (v + v_new) * h
            v = v_new
    assert emu.velocity == pytest.approx(v, abs=1e-6)
    assert emu.displacement == pytest.approx(d, abs=1e-7)


def test_substep_accelerations_span_the_sample():
    emu = EmulatedTable(TableSpec(), EmulatorSpec(delay=0.0025), BIG, DT, substeps=4)
    u = _command(300, seed=6)
    ref = _lsim_held(NUM, DEN, np.repeat(u, 4), DT / 4, 0.0025)  # the same held input, sampled at substeps
    emu.reset()
    previous_end = 0.0
    for k, c in enumerate(u):
        emu.step(float(c))
        a = emu.substep_accelerations
        assert a[0] == pytest.approx(previous_end, abs=1e-12)
        assert emu.acceleration_start == a[0]
        assert a[-1] == emu.true_acceleration
        np.testing.assert_allclose(a[1:], ref[4 * k : 4 * k + 4], atol=2e-3 * np.max(np.abs(ref)))
        previous_end = a[-1]
    with pytest.raises(ValueError):
        a[0] = 1.0  # read-only


@pytest.mark.parametrize("kind", ["constant", "random", "square", "huge"])
def test_limits_are_never_exceeded(kind):
    limits = LimitsSpec(stroke=0.05, velocity=0.3, acceleration=5.0)
    spec = EmulatorSpec(denominator_errors=(0.0, 0.2, -0.2, 0.2, -0.2), delay=0.003)
    emu = EmulatedTable(TableSpec(), spec, limits, DT, substeps=5)
    n = 6000
    t = np.arange(n) * DT
    command = {
        "constant": np.full(n, 3.0),
        "random": 20.0 * np.random.default_rng(9).standard_normal(n),
        "square": 8.0 * np.sign(np.sin(2 * np.pi * 1.3 * t)),
        "huge": 1e6 * np.sin(2 * np.pi * 7.0 * t),
    }[kind]
    emu.reset()
    worst = np.zeros(3)
    for c in command:
        emu.step(float(c))
        worst = np.maximum(worst, [np.max(np.abs(emu.substep_accelerations)), abs(emu.velocity), abs(emu.displacement)])
    assert worst[0] <= limits.acceleration
    assert worst[1] <= limits.velocity
    assert worst[2] <= limits.stroke
    assert emu.governor.n_limited > 0


def test_small_commands_are_not_limited():
    u = _command(3000, seed=10, scale=0.5)
    limited = EmulatedTable(TableSpec(), EmulatorSpec(), LimitsSpec(), DT, substeps=1)
    free = EmulatedTable(TableSpec(), EmulatorSpec(), None, DT, substeps=1)
    np.testing.assert_array_equal(_run(limited, u), _run(free, u))
    assert limited.governor.n_limited == 0


def test_non_finite_commands_are_replaced_not_raised():
    emu = EmulatedTable(TableSpec(), EmulatorSpec(), LimitsSpec(), DT, substeps=1)
    for c in (1.0, float("nan"), float("inf"), -float("inf"), 0.5):
        assert math.isfinite(emu.step(c))
    assert emu.governor.n_invalid == 3
