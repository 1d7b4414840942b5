"""The tracking study: qualitative facts (idcs tracks with a small delay, none lags like the table)."""

from __future__ import annotations

import numpy as np
import pytest

from rtdsst.compensation.study import default_cases, earthquake_like_reference, run_study
from rtdsst.table import TableModel
from rtdsst.config.schema import TableSpec


@pytest.fixture(scope="module")
def study():
    cases = {k: v for k, v in default_cases().items() if k in ("nominal", "den -+20%", "delay +5ms", "combined")}
    return run_study(rate=1000.0, duration=8.0, seed=3, methods=("none", "idcs"), cases=cases)


def _row(study, method, case):
    return next(r for r in study.rows if r.method == method and r.case == case)


def test_uncompensated_table_lags_like_its_model(study):
    # the table's phase delay over the reference's band (~1-7 Hz) is 35-47 ms (G's low-frequency delay 47.6 ms)
    lf = 1000.0 * TableModel.from_spec(TableSpec()).low_frequency_delay
    nominal = _row(study, "none", "nominal")
    assert 25.0 < nominal.j1_ms < lf
    assert _row(study, "none", "delay +5ms").j1_ms == pytest.approx(nominal.j1_ms + 5.0, abs=1.0)


def test_idcs_removes_most_of_the_lag_and_the_error(study):
    for case in study.cases:
        idcs, none = _row(study, "idcs", case), _row(study, "none", case)
        assert abs(idcs.j1_ms) < 0.35 * none.j1_ms, case
        assert idcs.j2_percent < 0.6 * none.j2_percent, case
        assert idcs.j3_percent < 0.7 * none.j3_percent, case
    nominal = _row(study, "idcs", "nominal")
    assert abs(nominal.j1_ms) < 6.0
    assert nominal.j2_percent < 0.25 * _row(study, "none", "nominal").j2_percent


def test_summary_and_table(study):
    summary = study.summary()
    assert set(summary) == {"none", "idcs"}
    j2 = [r.j2_percent for r in study.rows if r.method == "idcs"]
    assert summary["idcs"]["j2_worst"] == max(j2)
    assert summary["idcs"]["j2_mean"] == pytest.approx(np.mean(j2))
    text = study.format_table()
    assert "idcs" in text and "combined" in text


def test_reference_is_baseline_corrected():
    dt = 1e-3
    ref = earthquake_like_reference(10.0, dt, seed=1, peak=3.0)
    velocity = np.cumsum(ref) * dt
    displacement = np.cumsum(velocity) * dt
    assert np.max(np.abs(ref)) == pytest.approx(3.0)
    assert abs(velocity[-1]) < 1e-3 * np.max(np.abs(velocity))
    assert abs(displacement[-1]) < 1e-2 * np.max(np.abs(displacement))
