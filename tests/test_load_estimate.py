"""The soil's interface load from noisy accelerometers (rtdsst.loop.load_estimate) and the loop with them.

The estimate is checked against independent computations: the specimen stepped apart
and its load summed by hand, scipy's Butterworth filtering, the integrated ess-eq
solution (Newmark, perfect table) and the drive's spectrum by numpy's FFT.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal

from rtdsst.bridge.wire import measurement_row
from rtdsst.config import TestConfig
from rtdsst.loop import load_estimate as le
from rtdsst.models.es import ESModel, ESStepper

#: Where each quantity sits in a measurement row of the paper's specimen.
ROW = measurement_row()

DT = 1e-3
STRUCTURE = TestConfig().structure


def _step(system, inputs):
    """Outputs of a discrete system for the input rows ``inputs`` (from rest), stepped plainly."""
    x = np.zeros(system.A.shape[0])
    out = []
    for u in inputs:
        out.append(system.C @ x + system.D @ u)
        x = system.A @ x + system.B @ u
    return np.array(out)


def _specimen_response(table_acc, structure=STRUCTURE):
    """Absolute floor accelerations of the specimen stepped on its own (the emulator's ES stepper)."""
    stepper = ESStepper(ESModel.from_spec(structure), DT, 10, nonlinear=False)
    floors, previous = [], 0.0
    for a in table_acc:
        stepper.step(previous, a)
        previous = a
        floors.append(np.array(stepper.absolute_acceleration))
    return np.array(floors)


def _estimator(cutoff=15.0, order=4, correction=0.0):
    es = ESModel.from_spec(STRUCTURE)
    stepper = ESStepper(es, DT, 10, nonlinear=False)
    low = le.low_pass(cutoff, order, DT)
    measured = le.measured_load(STRUCTURE.masses, STRUCTURE.heights)
    table = le.table_acceleration(low, 5)
    if correction:
        specimen = le.corrected_specimen_load(stepper, STRUCTURE.masses, STRUCTURE.heights, table, correction,
                                              float(es.frequencies_hz[0]))
    else:
        specimen = le.specimen_load(stepper, STRUCTURE.masses, STRUCTURE.heights, table)
    return le.complementary(specimen, measured, low)


def _table_motion(n, seed=3):
    """A smooth random table acceleration (white noise through a 10 Hz low-pass)."""
    b, a = scipy.signal.butter(4, 10.0, fs=1.0 / DT)
    return scipy.signal.lfilter(b, a, np.random.default_rng(seed).standard_normal(n))


@pytest.mark.parametrize("correction", [0.0, 1.0])
def test_with_the_specimen_as_modelled_the_estimate_is_the_measured_load_without_delay(correction):
    n = 3000
    table = _table_motion(n)
    floors = _specimen_response(table)
    m, h = np.asarray(STRUCTURE.masses), np.asarray(STRUCTURE.heights)
    want = np.column_stack([floors @ m, floors @ (m * h)])  # sum m a, sum m h a, by hand
    # the table realises what the soil asked for (expected = measured): the model sees the true table
    got = _step(_estimator(correction=correction), np.column_stack([table, floors, table]))
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-7 * np.abs(want).max())


def test_the_corrected_model_follows_a_specimen_stiffer_than_modelled():
    """The true specimen 10 % stiffer than [structure]: the estimate's error in V, against the load
    of the true specimen stepped apart, is several times smaller with the model corrected."""
    from dataclasses import replace

    n = 6000
    table = _table_motion(n, seed=11)
    stiffer = replace(STRUCTURE, stiffnesses=tuple(1.1 * k for k in STRUCTURE.stiffnesses))
    floors = _specimen_response(table, stiffer)
    true_v = floors @ np.asarray(STRUCTURE.masses)
    inputs = np.column_stack([table, floors, table])
    errors = {}
    for correction in (0.0, 1.0):
        got = _step(_estimator(correction=correction), inputs)[:, 0]
        errors[correction] = np.sqrt(np.mean((got - true_v) ** 2) / np.mean(true_v ** 2))
    assert errors[1.0] < 0.3 * errors[0.0]
    assert np.max(np.abs(np.linalg.eigvals(_estimator(correction=1.0).A))) < 1.0


def test_the_floors_noise_reaches_the_estimate_through_the_butterworth_low_pass():
    n = 4000
    noise = np.random.default_rng(8).standard_normal((n, 5))
    inputs = np.column_stack([np.zeros(n), noise, np.zeros(n)])  # the table at rest, noisy floors
    got = _step(_estimator(15.0, 4, correction=0.0), inputs)
    b, a = scipy.signal.butter(4, 15.0, fs=1.0 / DT)
    m, h = np.asarray(STRUCTURE.masses), np.asarray(STRUCTURE.heights)
    want = scipy.signal.lfilter(b, a, np.column_stack([noise @ m, noise @ (m * h)]), axis=0)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-9 * np.abs(want).max())


def test_the_table_acceleration_is_measured_below_the_cut_off_and_the_expected_one_above():
    n = 2000
    rng = np.random.default_rng(5)
    measured, expected = rng.standard_normal(n), rng.standard_normal(n)
    inputs = np.zeros((n, le.n_inputs(5)))
    inputs[:, 0], inputs[:, le.i_expected_input(5)] = measured, expected
    got = _step(le.table_acceleration(le.low_pass(20.0, 3, DT), 5), inputs)[:, 0]
    b, a = scipy.signal.butter(3, 20.0, fs=1.0 / DT)
    np.testing.assert_allclose(got, expected + scipy.signal.lfilter(b, a, measured - expected), atol=1e-9)


def test_the_soil_block_feeds_the_estimator_the_reference_it_issued_lead_samples_before():
    """step_measured (one composed kernel, the delay line inside) = the estimator stepped by hand
    on the measurement and on row k - lead of the block's own output, then the plain soil step."""
    from rtdsst.loop.blocks import I_REF_A_TABLE, N_REFERENCE, PredictiveSoilBlock
    from rtdsst.loop.soil_foh import FohSoil
    from test_soil_foh import FLOOR_HEIGHTS, FLOOR_MASSES, random_loop_soil

    rng, n, lead = np.random.default_rng(2), 300, 3
    a, b, c, d, ug = random_loop_soil(rng, n)
    b[:, 1:] *= 1e-4  # a soil that answers a load of the ES's size (kN) with accelerations of m/s^2
    d[:, 1:] *= 1e-4
    est = _estimator(20.0, 3)
    composed = PredictiveSoilBlock(FohSoil(a, b, c, d, DT, ug, lead=lead), ug, FLOOR_MASSES, FLOOR_HEIGHTS,
                                   load_estimator=est)
    plain = PredictiveSoilBlock(FohSoil(a, b, c, d, DT, ug, lead=lead), ug, FLOOR_MASSES, FLOOR_HEIGHTS)
    meas = rng.standard_normal((n, ROW.size))
    x = np.zeros(est.A.shape[0])
    rows = np.zeros((n, N_REFERENCE))
    want = np.zeros(N_REFERENCE)
    for k in range(n):
        previous = meas[k - 1] if k else None
        composed.step_measured(k, previous, rows[k])
        u = np.zeros(le.n_inputs(5))
        if previous is not None:
            u[:6] = previous[:6]
        u[le.i_expected_input(5)] = rows[k - lead, 0] if k >= lead else 0.0
        V, M = est.C @ x + est.D @ u
        x = est.A @ x + est.B @ u
        plain.step(k, V, M, want)
        want[I_REF_A_TABLE] = 0.0 if previous is None else previous[0]
        np.testing.assert_allclose(rows[k], want, rtol=1e-9, atol=1e-9 * max(1.0, np.abs(want).max()))


def _small_noisy_config(noise, **loop):
    from _small_case import SMALL_SOIL_TOML
    from rtdsst.config import parse_config, replace_in

    config = parse_config(SMALL_SOIL_TOML + '[motion]\nsource = "elcentro"\nlevel = "8-frequent"\nduration = 4.0\n',
                          source="small-noisy.toml")
    config = replace_in(config, "emulator.noise_rms", noise)
    for key, value in loop.items():
        config = replace_in(config, f"loop.{key}", value)
    return config


def _run_against_ess_eq(config):
    from rtdsst.analysis.metrics import align_with_integrated
    from rtdsst.loop import build
    from rtdsst.loop.reference import run_reference_loop
    from rtdsst.sim.integrated import simulate

    model = build.build_reduced_model_cached(config)
    trace = run_reference_loop(config)
    ug = build.loop_ground_motion(config)
    sol = simulate("ess-eq", model.es, ug, trace.dt, soil=model.soil_block, dt=trace.dt)
    loop, ref = align_with_integrated(trace.column("measurement", "a5"), sol.absolute_acceleration[:, 4])
    return trace, loop, ref


@pytest.fixture(scope="module")
def clean_drive_peak():
    """The drive's peak of the noise-free test (both noise levels compare with it)."""
    clean, _loop, _ref = _run_against_ess_eq(_small_noisy_config(0.0))
    return np.max(np.abs(clean.column("command", "drive")))


@pytest.mark.parametrize("noise", [0.01, 0.03])
def test_the_default_loop_with_noisy_accelerometers_stays_within_the_targets(noise, clean_drive_peak):
    """White noise on every accelerometer (table and floors), the default loop, 4 s of El Centro on a small soil.

    Targets: no drive sample limited; at most 1 % of the drive's energy above 50 Hz and a
    drive peak within 10 % of the noise-free test's (the inverse of the table sets it);
    the equipment top within 3 % peak and 5 % NRMS of ess-eq (a perfect, noise-free table).
    With the load as measured the same test limits the drive (the premise, below).
    """
    trace, loop, ref = _run_against_ess_eq(_small_noisy_config(noise))
    drive = trace.column("command", "drive")
    assert np.all(np.isfinite(drive))
    assert trace.column("command", "limited").sum() == 0
    spectrum = np.abs(np.fft.rfft(drive)) ** 2
    above = np.fft.rfftfreq(drive.size, trace.dt) > 50.0
    assert spectrum[above].sum() <= 0.01 * spectrum.sum()
    assert np.max(np.abs(drive)) <= 1.1 * clean_drive_peak
    peak_error = 100 * (np.max(np.abs(loop)) - np.max(np.abs(ref))) / np.max(np.abs(ref))
    nrms = 100 * np.sqrt(np.sum((loop - ref) ** 2) / np.sum(ref ** 2))
    assert abs(peak_error) <= 3.0 and nrms <= 5.0


def test_with_the_load_as_measured_the_same_noise_limits_the_drive():
    trace, _loop, _ref = _run_against_ess_eq(_small_noisy_config(0.01, load_filter_hz=0.0))
    assert trace.column("command", "limited").sum() > 100
