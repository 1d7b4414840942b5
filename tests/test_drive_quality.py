"""Drive figures (rtdsst.analysis.drive_quality) against hand-computed signals."""

from __future__ import annotations

import numpy as np
import pytest

from rtdsst.analysis.drive_quality import drive_quality, energy_fraction_above, inverse_peak_ratio
from rtdsst.analysis.metrics import MetricError

DT = 1e-3
T = np.arange(2000) * DT  # 2 s: every sine below has a whole number of cycles


def test_energy_fraction_of_two_sines_is_their_power_share():
    # 3 sin(2 pi 5 t) + 1 sin(2 pi 100 t): powers 9/2 and 1/2, so 10 % lies above 50 Hz
    x = 3.0 * np.sin(2 * np.pi * 5.0 * T) + np.sin(2 * np.pi * 100.0 * T)
    assert energy_fraction_above(x, DT, 50.0) == pytest.approx(0.1, abs=1e-12)
    assert energy_fraction_above(x, DT, 150.0) == pytest.approx(0.0, abs=1e-12)
    assert energy_fraction_above(x, DT, 1.0) == pytest.approx(1.0, abs=1e-12)


def test_energy_fraction_counts_the_nyquist_bin_once():
    # the alternating sequence is all at 500 Hz (Nyquist) and a constant all at 0 Hz
    alternating = np.where(np.arange(T.size) % 2 == 0, 1.0, -1.0)
    assert energy_fraction_above(alternating, DT, 400.0) == pytest.approx(1.0)
    assert energy_fraction_above(alternating + 1.0, DT, 400.0) == pytest.approx(0.5)  # equal energies
    assert energy_fraction_above(np.zeros(10), DT, 1.0) == 0.0


def test_peak_ratio_and_largest_step_by_hand():
    reference = 2.0 * np.sin(2 * np.pi * 1.0 * T)
    drive = 1.5 * reference
    drive[700] += 0.9  # one spike: steps of 0.9 into it and out of it (plus the sine's own ~0.019)
    q = drive_quality(drive, reference, DT, 40.0)
    assert q.peak_reference == pytest.approx(2.0, rel=1e-6)
    assert q.peak_drive == pytest.approx(max(3.0, abs(drive[700])), rel=1e-6)
    assert q.peak_ratio == pytest.approx(q.peak_drive / q.peak_reference)
    steps = np.abs(np.diff(drive))
    assert q.max_step == pytest.approx(steps.max()) and 0.85 < q.max_step < 0.95
    assert q.max_step_time == pytest.approx((int(np.argmax(steps)) + 1) * DT)
    assert q.bandwidth_hz == 40.0 and 0.0 < q.energy_above_band < 0.01
    assert set(q.as_dict()) >= {"peak_ratio", "energy_above_band", "max_step"}
    assert "x the reference" in q.summary()


def test_bad_signals_are_refused():
    with pytest.raises(MetricError, match="equal length"):
        drive_quality(np.ones(10), np.ones(11), DT, 40.0)
    with pytest.raises(MetricError, match="zero"):
        drive_quality(np.ones(10), np.zeros(10), DT, 40.0)
    with pytest.raises(MetricError, match="finite"):
        drive_quality(np.array([1.0, np.nan, 0.0]), np.ones(3), DT, 40.0)


def _tapered_sine(f_hz: float, dt: float, seconds: float) -> np.ndarray:
    """A sine under a Hann taper: one line in the spectrum, at rest at both ends."""
    t = np.arange(int(round(seconds / dt))) * dt
    return np.sin(2 * np.pi * f_hz * t) * np.sin(np.pi * t / t[-1]) ** 2


def test_the_floor_of_a_pure_gain_is_its_inverse():
    ref = _tapered_sine(3.0, 1e-3, 8.0)
    assert inverse_peak_ratio(ref, 1e-3, [0.5], [1.0], 40.0) == pytest.approx(2.0, rel=1e-9)


@pytest.mark.parametrize("f_hz", [1.0, 5.0, 10.0])
def test_the_floor_of_the_default_table_on_a_sine_is_one_over_its_gain_there(f_hz):
    from rtdsst.config.schema import TableSpec

    table = TableSpec()
    gain = abs(np.polyval(table.numerator, 2j * np.pi * f_hz) / np.polyval(table.denominator, 2j * np.pi * f_hz))
    ref = _tapered_sine(f_hz, 1e-3, 20.0)
    floor = inverse_peak_ratio(ref, 1e-3, table.numerator, table.denominator, 40.0)
    assert floor == pytest.approx(1.0 / gain, rel=0.01)  # 1.03, 1.53, 2.16


def test_drive_quality_reports_the_floor_when_given_the_table():
    from rtdsst.config.schema import TableSpec

    ref = _tapered_sine(5.0, 1e-3, 20.0)
    q = drive_quality(1.6 * ref, ref, 1e-3, 40.0, TableSpec())
    assert q.floor_ratio == pytest.approx(1.53, abs=0.02) and "exact inverse: 1.53 x" in q.summary()
    assert drive_quality(ref, ref, 1e-3, 40.0).floor_ratio is None
