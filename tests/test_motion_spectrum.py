"""Response spectra by the exact recurrence, against scipy.signal.lsim and closed forms."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from rtdsst.motion.record import GroundMotion
from rtdsst.motion.resolve import resolve_motion
from rtdsst.motion.spectrum import response_spectrum, sdof_history


def lsim_peak(acc, dt, period, damping):
    """Peak |u| of u'' + 2 z w u' + w^2 u = -a by scipy's lsim (linear input interpolation)."""
    w = 2 * np.pi / period
    system = signal.lti([-1.0], [1.0, 2 * damping * w, w * w])
    t = np.arange(acc.size) * dt
    _, u, _ = signal.lsim(system, acc, t, interp=True)
    return np.max(np.abs(u)), u


@pytest.mark.parametrize("damping", [0.0, 0.02, 0.05, 0.2])
def test_spectrum_matches_lsim_on_elcentro(damping):
    motion = resolve_motion("elcentro")
    periods = np.array([0.05, 0.1, 0.3, 0.55, 1.0, 2.0, 4.0])
    spectrum = response_spectrum(motion, periods, damping)
    for period, sd in zip(periods, spectrum.sd):
        ref, _ = lsim_peak(np.asarray(motion.acceleration), motion.dt, period, damping)
        assert sd == pytest.approx(ref, rel=1e-7)
    np.testing.assert_allclose(spectrum.psa, (2 * np.pi / periods) ** 2 * spectrum.sd)


def test_history_matches_lsim_on_random_record():
    rng = np.random.default_rng(7)
    acc = rng.standard_normal(800)
    u, _ = sdof_history(acc, 0.01, [0.15, 0.7], 0.05)
    for j, period in enumerate((0.15, 0.7)):
        _, ref = lsim_peak(acc, 0.01, period, 0.05)
        np.testing.assert_allclose(u[:, j], ref, rtol=1e-7, atol=1e-9 * np.max(np.abs(ref)))


def test_resonant_steady_state_amplitude():
    # Long harmonic at resonance: steady amplitude A / (2 z w^2).
    period, damping, amp = 0.5, 0.05, 1.0
    w = 2 * np.pi / period
    dt = 0.001
    t = np.arange(int(40 / dt)) * dt
    motion = GroundMotion(dt=dt, acceleration=amp * np.sin(w * t))
    sd = response_spectrum(motion, [period], damping).sd[0]
    assert sd == pytest.approx(amp / (2 * damping * w * w), rel=2e-3)


def test_short_period_tends_to_pga_and_long_period_to_peak_displacement():
    motion = resolve_motion("elcentro", dt=0.002)  # linear resampling
    spectrum = response_spectrum(motion, [0.01, 50.0], 0.05)
    assert spectrum.psa[0] == pytest.approx(motion.pga, rel=0.03)
    # Very flexible oscillator: relative displacement = minus ground displacement.
    from rtdsst.motion.processing import integrate

    _, disp = integrate(motion.acceleration, motion.dt)
    # Over the record the 50 s oscillator has not yet swung back: same order as the ground.
    assert 0.5 < spectrum.sd[1] / np.max(np.abs(disp)) < 1.5
