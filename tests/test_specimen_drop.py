"""Specimen identification on the table: sine sweep of the (hysteretic) ES, first two
frequencies before and after yielding (rtdsst.identify.specimen_drop).

Independent reference: the fixed-base eigenfrequencies of the shear chain assembled here
from the config's masses and stiffnesses (scipy.linalg.eigh), not from ESModel.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

from rtdsst.config import load_config, replace_in
from rtdsst.identify.specimen_drop import sweep_specimen
from rtdsst.models.es import ESModel, ESStepper

DT = 0.005


def _eigenfrequencies(spec):
    m, k = np.array(spec.masses), np.array(spec.stiffnesses)
    n = m.size
    K = np.zeros((n, n))
    for i in range(n):  # spring i joins DOF i-1 (or the base) and DOF i
        K[i, i] += k[i]
        if i:
            K[i - 1, i - 1] += k[i]
            K[i, i - 1] = K[i - 1, i] = -k[i]
    w2 = scipy.linalg.eigh(K, np.diag(m), eigvals_only=True)
    return np.sqrt(w2) / (2 * np.pi)


@pytest.fixture(scope="module")
def es():
    config = replace_in(load_config(None), "structure.nonlinear.model", "bilinear")
    return config.structure, ESModel.from_spec(config.structure)


def test_low_amplitude_sweep_finds_the_eigenfrequencies_within_1_percent(es):
    spec, model = es
    f_ref = _eigenfrequencies(spec)[:2]  # 2.353, 5.123 Hz
    stepper = ESStepper(model, DT, 1, nonlinear=True)
    r = sweep_specimen(stepper, DT, 0.02, f_band=(0.5, 8.0), duration=30.0, yield_drifts=model.yield_displacements())
    assert r.max_drift_ratio < 1.0  # elastic: the sweep measures the initial stiffness
    for picked in (r.fft, r.h1):
        assert np.allclose(picked, f_ref, rtol=0.01), (picked, f_ref)


def test_bilinear_storeys_show_no_drop_after_yielding(es):
    """Kinematic hardening unloads with k0: a yielded bilinear ES swept at low amplitude has
    its initial frequencies again (the paper's drop needs damage the model lacks)."""
    spec, model = es
    f_ref = _eigenfrequencies(spec)[:2]
    stepper = ESStepper(model, DT, 1, nonlinear=True)
    dy = model.yield_displacements()
    # yield the storeys: 4 s of a 2.35 Hz sine at 3 m/s^2 on the table, then 10 s at rest
    t = np.arange(int(14.0 / DT)) * DT
    drive = np.where(t < 4.0, 3.0 * np.sin(2 * np.pi * 2.35 * t), 0.0)
    previous, peak = 0.0, 0.0
    for a in drive:
        stepper.step(previous, a)
        previous = a
        peak = max(peak, float(np.max(np.abs(model.drifts(stepper.displacement)) / dy)))
    assert peak > 2.0  # the storeys yielded
    assert np.max(np.abs(model.drifts(stepper.displacement))) > 0.05 * dy.min()  # with a residual drift
    r = sweep_specimen(stepper, DT, 0.02, f_band=(0.5, 8.0), duration=30.0, yield_drifts=dy)
    assert r.max_drift_ratio < 1.0
    assert np.allclose(r.h1, f_ref, rtol=0.01), (r.h1, f_ref)


@pytest.mark.slow
def test_frequency_drop_study_on_a_yielding_el_centro_window(es):
    from rtdsst.identify.specimen_drop import specimen_frequency_drop

    spec, _model = es
    f_ref = _eigenfrequencies(spec)[:2]
    config = replace_in(load_config(None), "structure.nonlinear.model", "bilinear")
    r = specimen_frequency_drop(config, level="8-design", amplitudes=(0.02,), duration=8.0, rest=5.0)
    assert max(r.peak_drift_ratios) > 1.0  # the 8-design window yields the storeys
    assert np.allclose(r.before[0].h1, f_ref, rtol=0.01)
    # bilinear kinematic hardening: no drop at low amplitude (docs/compensation.md §3)
    assert np.allclose(r.after[0].h1, r.before[0].h1, rtol=0.005)
