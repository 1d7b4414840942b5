"""The low-pass on the soil's interface load (loop.load_filter_hz): its response, the
composed soil step, and the loop with noisy accelerometers against the ess-eq solution."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal

from rtdsst.bridge.wire import measurement_row
from rtdsst.errors import ConfigError
from rtdsst.loop.load_filter import load_filter, load_filter_coefficients
from test_soil_foh import FLOOR_HEIGHTS, FLOOR_MASSES, random_loop_soil

#: Where each quantity sits in a measurement row of the paper's specimen.
ROW = measurement_row()

DT = 1e-3


def _response(system, f_hz):
    b, a = scipy.signal.ss2tf(*system)
    _, h = scipy.signal.freqz(b[0], a, worN=np.atleast_1d(f_hz), fs=1.0 / DT)
    return h


@pytest.mark.parametrize("cutoff, order", [(30.0, 3), (20.0, 4)])
def test_unit_gain_no_delay_at_low_frequency_and_the_noise_band_attenuated(cutoff, order):
    system = load_filter(cutoff, order, DT)
    f = np.array([0.2, 1.0, 5.0, 10.0, 200.0])
    h = _response(system, f)
    assert abs(h[0]) == pytest.approx(1.0, abs=1e-3)
    # no delay at low frequency: the phase at 1 Hz is a delay of 0.2 samples at most (the low-pass
    # alone: 10.6 and 20.8)
    assert abs(np.angle(h[1])) < 2 * np.pi * 1.0 * 0.2 * DT
    # in the band: the Butterworth's magnitude (analog formula) times the extrapolation's,
    # |1 + c (1 - exp(-j w dt))| with c the analog Butterworth's zero-frequency group delay
    # (sum over its poles p_k of -Re p_k / |p_k|^2 = sin(theta_k) / wc) in samples: the gain rises
    # with frequency
    wc = 2 * np.pi * cutoff
    theta = np.pi * (2 * np.arange(1, order + 1) - 1) / (2 * order)
    c = np.sum(np.sin(theta)) / wc / DT
    w = 2 * np.pi * f[2:4] * DT
    expected = np.abs(1 + c * (1 - np.exp(-1j * w))) / np.sqrt(1 + (f[2:4] / cutoff) ** (2 * order))
    np.testing.assert_allclose(np.abs(h[2:4]), expected, rtol=0.02)
    assert np.all(np.abs(h[2:4]) > 1.0)  # the price of the prediction (docs/fidelity.md)
    assert abs(h[4]) < 0.05  # the band the inverting compensators amplify ~1e4


def test_bad_cutoffs_and_orders_are_config_errors():
    with pytest.raises(ConfigError, match="loop.load_filter_hz: found 250 Hz"):
        load_filter_coefficients(250.0, 3, DT)
    with pytest.raises(ConfigError, match="loop.load_filter_order"):
        load_filter_coefficients(30.0, 7, DT)


def test_the_composed_soil_step_equals_the_load_filtered_apart_then_stepped():
    """step_measured with the filter in its kernel = the (V, M) series filtered by scipy, then the plain step."""
    from rtdsst.loop.blocks import I_REF_A_TABLE, N_REFERENCE, PredictiveSoilBlock
    from rtdsst.loop.soil_foh import FohSoil

    rng, n = np.random.default_rng(11), 500
    a, b, c, d, ug = random_loop_soil(rng, n)
    masses, heights = FLOOR_MASSES, FLOOR_HEIGHTS
    composed = PredictiveSoilBlock(FohSoil(a, b, c, d, DT, ug, lead=2), ug, masses, heights,
                                   load_filter=load_filter(30.0, 3, DT))
    plain = PredictiveSoilBlock(FohSoil(a, b, c, d, DT, ug, lead=2), ug, masses, heights)
    meas = rng.standard_normal((n, ROW.size))
    loads = np.array([(0.0, 0.0)] + [plain.interface_load(meas[k - 1]) for k in range(1, n)])
    fb, fa = load_filter_coefficients(30.0, 3, DT)
    filtered = scipy.signal.lfilter(fb, fa, loads, axis=0)
    got, want = np.zeros(N_REFERENCE), np.zeros(N_REFERENCE)
    for k in range(n):
        previous = meas[k - 1] if k else None
        composed.step_measured(k, previous, got)
        plain.step(k, filtered[k, 0], filtered[k, 1], want)
        want[I_REF_A_TABLE] = 0.0 if previous is None else previous[0]
        np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9 * max(1.0, np.abs(want).max()))


@pytest.mark.slow
def test_noisy_accelerometers_no_longer_saturate_idcs_and_the_response_stays_close_to_ess_eq():
    """Sensor noise 0.01 m/s^2 rms (white) on every accelerometer, IDCS, 12 s of the default test.

    Without the filter the drive saturates (docs/fidelity.md, section 4); with a 30 Hz
    3rd-order filter, its delay predicted (``loop.load_complement = "prediction"``), no sample is
    limited and the equipment-top and structure-top
    responses are within a few per cent (NRMS) of the integrated ess-eq solution
    (a perfect table, no noise): the same as without noise.
    """
    from rtdsst.analysis.compensator_study import StudyContext, run_case
    from rtdsst.config import TestConfig, replace_in
    from rtdsst.config.schema import EmulatorSpec

    noisy = EmulatorSpec(noise_rms=0.01, seed=1)
    runs = {}
    for cutoff in (0.0, 30.0):
        config = replace_in(replace_in(TestConfig(), "loop.load_complement", "prediction"), "loop.load_filter_order", 3)
        context = StudyContext(replace_in(config, "loop.load_filter_hz", cutoff), 12.0)
        runs[cutoff] = {case: run_case(context, "idcs", case, em)
                        for case, em in (("nominal", EmulatorSpec()), ("noise", noisy))}
    assert runs[0.0]["noise"].status == "saturated"  # the premise: the failure this option is for
    filtered = runs[30.0]
    assert filtered["noise"].status == "ok" and filtered["noise"].limited_samples == 0
    for case in ("nominal", "noise"):
        assert filtered[case].equipment_nrms_pct < 3.0 and abs(filtered[case].equipment_peak_pct) < 2.0
        assert filtered[case].structure_nrms_pct < 4.0
    # the filter, its delay predicted, costs the noise-free test little (0.3 points of 1.3 % here)
    assert filtered["nominal"].equipment_nrms_pct < runs[0.0]["nominal"].equipment_nrms_pct + 0.5
