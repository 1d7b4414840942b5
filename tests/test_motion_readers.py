"""Readers of ground-motion files: the shared records, round trips, refused files."""

from __future__ import annotations

import math
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from _shared import GROUNDMOTIONS
from rtdsst.constants import GAL, STANDARD_GRAVITY
from rtdsst.errors import MotionFileError
from rtdsst.motion.readers import read_motion
from rtdsst.motion.resolve import builtin_path, resolve_motion
from rtdsst.motion.writers import write_motion

SHARED = GROUNDMOTIONS
needs_shared = pytest.mark.skipif(not SHARED.is_dir(), reason="../shared/groundmotions not present")

# Expected values: the README of ../shared/groundmotions (dt, points, PGA in g to 4 digits).
SHARED_RECORDS = [
    ("elCentro_1940_NS_Peknold_dt0.02.AT2", 0.02, 1559, 0.3188),
    ("elcentro_1940_NS_chopra_dt0.02.csv", 0.02, 1560, 0.3188),
    ("RSN6_IMPVALL.I_I-ELC180.AT2", 0.01, 5372, 0.2808),
]

UNIT_FACTORS = {"g": STANDARD_GRAVITY, "m/s^2": 1.0, "cm/s^2": GAL, "gal": GAL}


@needs_shared
@pytest.mark.parametrize(("name", "dt", "npts", "pga_g"), SHARED_RECORDS)
def test_shared_records_match_readme(name, dt, npts, pga_g):
    motion = read_motion(SHARED / name)
    assert motion.dt == pytest.approx(dt, rel=1e-9)
    assert motion.npts == npts
    assert round(motion.pga / STANDARD_GRAVITY, 4) == pga_g
    assert motion.metadata["units"] == "g"


@needs_shared
def test_peknold_peak_is_negative_at_2_02_s():
    # README: 3.127 m/s^2, negative peak at 2.02 s.
    motion = read_motion(SHARED / "elCentro_1940_NS_Peknold_dt0.02.AT2")
    assert round(motion.pga, 3) == 3.127
    assert motion.pga_time == pytest.approx(2.02)
    assert motion.acceleration[int(round(motion.pga_time / motion.dt))] < 0


@needs_shared
def test_builtin_is_the_shared_chopra_file():
    builtin = resolve_motion("elcentro")
    shared = read_motion(SHARED / "elcentro_1940_NS_chopra_dt0.02.csv")
    np.testing.assert_array_equal(builtin.acceleration, shared.acceleration)
    assert builtin.dt == shared.dt


def test_builtin_runs_offline():
    motion = resolve_motion("elcentro")
    assert builtin_path("elcentro").is_file()
    # Chopra, Dynamics of Structures, Appendix 6: El Centro N-S, PGA 0.319 g.
    assert motion.pga / STANDARD_GRAVITY == pytest.approx(0.319, abs=5e-4)
    assert motion.acceleration.flags.writeable is False


# --- independent writers of each format (not the package's writer) -----------------
def _at2(values, dt, unit):
    lines = ["PEER NGA STRONG MOTION DATABASE RECORD", "Test record",
             f"ACCELERATION TIME SERIES IN UNITS OF {unit.upper()}", f"NPTS= {len(values):6d}, DT= {dt:.6f} SEC"]
    for i in range(0, len(values), 5):
        lines.append("".join(f"{v:15.7E}" for v in values[i:i + 5]))
    return "\n".join(lines) + "\n"


def _two_column(values, dt, unit):
    return f"# units = {unit}\n" + "".join(f"{i * dt!r} {v!r}\n" for i, v in enumerate(values))


def _single(values, dt, unit):
    return f"# dt = {dt!r}\n# units: {unit}\n" + "".join(f"{v!r}\n" for v in values)


def _csv(values, dt, unit):
    return f"time (s),acc ({unit})\r\n" + "".join(f"{i * dt!r},{v!r}\r\n" for i, v in enumerate(values))


WRITERS = {"at2": _at2, "two-column": _two_column, "single-column": _single, "csv": _csv}

values_st = st.lists(st.floats(-20.0, 20.0, allow_nan=False, allow_infinity=False), min_size=3, max_size=120)
dt_st = st.sampled_from([0.001, 0.002, 0.005, 0.01, 0.02, 0.025])


# Hypothesis examples cannot use the function-scoped tmp_path; one folder for the module,
# removed at exit, with a new file name per example.
_TMP = tempfile.TemporaryDirectory(prefix="rtdsst-motion-")
_COUNTER = iter(range(10**9))


def _write(text: str, suffix: str = ".txt") -> Path:
    path = Path(_TMP.name) / f"record{next(_COUNTER)}{suffix}"
    path.write_text(text, encoding="utf-8", newline="")
    return path


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(values=values_st, dt=dt_st, fmt=st.sampled_from(sorted(WRITERS)), unit=st.sampled_from(sorted(UNIT_FACTORS)))
def test_round_trip_each_format(values, dt, fmt, unit):
    path = _write(WRITERS[fmt](values, dt, unit))
    motion = read_motion(path)
    assert motion.metadata["format"] == fmt
    assert motion.npts == len(values)
    assert motion.dt == pytest.approx(dt, rel=1e-6)
    expected = np.asarray(values) * UNIT_FACTORS[unit]
    # AT2 values carry 8 significant digits; the others are written exactly.
    rel = 1e-7 if fmt == "at2" else 1e-12
    np.testing.assert_allclose(motion.acceleration, expected, rtol=rel, atol=rel * 20 * UNIT_FACTORS[unit])


@settings(max_examples=30, deadline=None)
@given(values=values_st, dt=dt_st, fmt=st.sampled_from(["csv", "two-column", "single-column"]))
def test_package_writer_reads_back(values, dt, fmt):
    path = _write(_single(values, dt, "m/s^2"))
    motion = read_motion(path)
    out = Path(_TMP.name) / f"out{next(_COUNTER)}.txt"
    back = read_motion(write_motion(motion, out, fmt))
    assert back.npts == motion.npts
    assert back.dt == pytest.approx(motion.dt, rel=1e-9)
    np.testing.assert_allclose(back.acceleration, motion.acceleration, rtol=1e-11, atol=1e-11)


# --- corrupted files ----------------------------------------------------------------
def _corrupt(kind, fmt, values, dt, index):
    """Text of a record of format ``fmt`` with one defect of ``kind``."""
    unit = "g"
    if kind == "empty":
        return "" if index % 2 else "   \n\n"
    if kind == "nan":
        bad = list(values)
        bad[index % len(bad)] = float("nan") if index % 2 else float("inf")
        text = WRITERS[fmt](bad, dt, unit)
        return text.replace("inf", "Infinity") if index % 3 == 0 else text
    if kind == "npts":
        if fmt == "at2":
            text = _at2(values, dt, unit)
            return text.replace(f"NPTS= {len(values):6d}", f"NPTS= {len(values) + 1 + index % 3:6d}")
        return f"# npts = {len(values) + 1 + index % 3}\n" + WRITERS[fmt](values, dt, unit)
    if kind in ("nonuniform", "nonincreasing"):
        times = [i * dt for i in range(len(values))]
        k = 1 + index % (len(values) - 2)
        if kind == "nonuniform":
            times[k] += 0.4 * dt  # still increasing, 40 % off the grid
        else:
            times[k] = times[k - 1] - (index % 2) * dt  # repeated or going back
        if fmt == "csv":
            return "time,acc (g)\n" + "".join(f"{t!r},{v!r}\n" for t, v in zip(times, values))
        return "# units = g\n" + "".join(f"{t!r} {v!r}\n" for t, v in zip(times, values))
    if kind == "units":
        weird = ["furlong/fortnight^2", "kN", "ft/s^2", "mg"][index % 4]
        if fmt == "at2":
            return _at2(values, dt, "g").replace("UNITS OF G", f"UNITS OF {weird}")
        if fmt == "csv":
            return _csv(values, dt, weird)
        return WRITERS[fmt](values, dt, weird)
    raise AssertionError(kind)


CORRUPTIONS = {
    "empty": ["at2", "csv", "two-column", "single-column"],
    "nan": ["at2", "csv", "two-column", "single-column"],
    "npts": ["at2", "two-column", "single-column", "csv"],
    "nonuniform": ["csv", "two-column"],
    "nonincreasing": ["csv", "two-column"],
    "units": ["at2", "csv", "two-column", "single-column"],
}
cases = st.sampled_from([(k, f) for k, fs in CORRUPTIONS.items() for f in fs])


@settings(max_examples=120, deadline=None)
@given(case=cases, values=values_st, dt=dt_st, index=st.integers(0, 1000))
def test_corrupted_files_are_refused_with_motion_file_error(case, values, dt, index):
    kind, fmt = case
    path = _write(_corrupt(kind, fmt, values, dt, index), ".at2" if fmt == "at2" else ".txt")
    with pytest.raises(MotionFileError) as info:
        read_motion(path)
    message = str(info.value)
    assert str(path) in message  # names the file
    expected_words = {
        "empty": "empty",
        "nan": "not finite",
        "npts": "NPTS",
        "nonuniform": "uniformly spaced",
        "nonincreasing": "increasing",
        "units": "unit",
    }[kind]
    assert expected_words in message


def test_messages_name_the_line(tmp_path):
    path = tmp_path / "bad.txt"
    path.write_text("# units = g\n0.0 0.1\n0.01 0.2\n0.02 nan\n0.03 0.1\n")
    with pytest.raises(MotionFileError, match=r"bad\.txt, line 4: .*not finite"):
        read_motion(path)
    path.write_text("# units = g\n0.0 0.1\n0.01 0.2\n0.01 0.3\n")
    with pytest.raises(MotionFileError, match=r"line 4: time 0\.01 s does not increase"):
        read_motion(path)


def test_units_missing_or_conflicting(tmp_path):
    path = tmp_path / "plain.txt"
    path.write_text("0.0 0.1\n0.01 0.2\n0.02 0.3\n")
    with pytest.raises(MotionFileError, match="units not declared"):
        read_motion(path)
    assert read_motion(path, units="gal").acceleration[1] == pytest.approx(0.2 * GAL)
    declared = tmp_path / "declared.txt"
    declared.write_text("# units = g\n0.0 0.1\n0.01 0.2\n")
    with pytest.raises(MotionFileError, match="declares units"):
        read_motion(declared, units="m/s^2")


def test_single_column_needs_dt(tmp_path):
    path = tmp_path / "single.txt"
    path.write_text("# units = m/s^2\n0.1\n0.2\n0.3\n")
    with pytest.raises(MotionFileError, match="no time step"):
        read_motion(path)
    motion = read_motion(path, dt=0.005)
    assert motion.dt == 0.005 and motion.duration == pytest.approx(0.01)


def test_missing_file_and_directory(tmp_path):
    with pytest.raises(MotionFileError, match="no such"):
        read_motion(tmp_path / "absent.at2")
    with pytest.raises(MotionFileError, match="directory"):
        read_motion(tmp_path)


def test_run_together_fortran_fields(tmp_path):
    # 8F10.5 with values of 10 characters touching: "-0.12345-0.23456".
    path = tmp_path / "fortran.at2"
    path.write_text("head\nhead\nunits are (g)\nNPTS=  3, DT= .01000 SEC\n  -1.12345-10.23456   0.50000\n")
    motion = read_motion(path)
    np.testing.assert_allclose(motion.acceleration / STANDARD_GRAVITY, [-1.12345, -10.23456, 0.5])
    assert math.isclose(motion.dt, 0.01)


@settings(max_examples=150, deadline=None)
@given(
    text=st.one_of(
        st.text(alphabet=st.sampled_from(list("0123456789.,-+eE \n\t#=:;()NPTSDTunitsgacl/^")), max_size=300),
        st.binary(max_size=200).map(lambda b: b.decode("latin-1")),
    )
)
def test_arbitrary_text_reads_or_raises_motion_file_error(text):
    # Whatever the content: a motion, or MotionFileError - never another exception.
    path = _write(text)
    try:
        motion = read_motion(path, units="g", dt=0.01)
    except MotionFileError as exc:
        assert str(path) in str(exc)
    else:
        assert motion.npts >= 2 and np.all(np.isfinite(motion.acceleration))


# --- FEMA P695 text exports and one-column files ------------------------------------------
def _fema(path, values_g, dt, commented=True, units_line=None):
    head = ["FEMA P695 far-field set, record 1, component 1"]
    if units_line:
        head.append(units_line)
    head.append(f"NPTS={len(values_g)} DT={dt}")
    prefix = "# " if commented else ""
    rows = [f"{k * dt:.4f} {v:.6e}" for k, v in enumerate(values_g)]
    path.write_text("\n".join(prefix + h for h in head) + "\n" + "\n".join(rows) + "\n")
    return path


@pytest.mark.parametrize("commented", [True, False])
def test_fema_p695_export_reads_in_g(tmp_path, commented):
    values = np.sin(np.linspace(0, 6, 401)) * 0.3
    path = _fema(tmp_path / "fema.txt", values, 0.005, commented)
    motion = read_motion(path)
    assert motion.metadata["format"] == "fema-p695"
    assert motion.dt == pytest.approx(0.005) and motion.npts == 401
    np.testing.assert_allclose(motion.acceleration, values * STANDARD_GRAVITY, rtol=1e-6)
    assert "FEMA P695" in motion.metadata["unit_source"]


def test_fema_p695_declared_unit_wins_over_the_convention(tmp_path):
    values = np.linspace(-1.0, 1.0, 50)
    path = _fema(tmp_path / "fema.txt", values, 0.01, units_line="Acceleration in cm/s^2")
    np.testing.assert_allclose(read_motion(path).acceleration, values * GAL, rtol=1e-6)


def test_fema_p695_errors_name_the_line(tmp_path):
    values = np.linspace(-0.1, 0.1, 20)
    path = _fema(tmp_path / "short.txt", values, 0.01)
    text = path.read_text().replace("NPTS=20", "NPTS=25")
    path.write_text(text)
    with pytest.raises(MotionFileError, match=r"short\.txt, line 2: the FEMA P695 header says NPTS = 25 but the "
                                              r"file holds 20 rows of time and acceleration; expected 25"):
        read_motion(path)
    path.write_text(text.replace("NPTS=25 DT=0.01", "NPTS=20 DT=0.01").replace("0.0500 ", "0.0510 "))
    with pytest.raises(MotionFileError, match=r"line [89]: time step .* expected uniformly spaced times"):
        read_motion(path)
    path.write_text("# NPTS=3 DT=0.01\n0.00 0.1\n0.01 0.2 0.5\n0.02 0.3\n")
    with pytest.raises(MotionFileError, match=r"line 3: found 3 values; expected 2 \(time \[s\], acceleration\)"):
        read_motion(path, fmt="fema-p695")


def test_an_at2_with_pairs_says_what_it_looks_like(tmp_path):
    path = tmp_path / "pairs.at2"
    path.write_text("head\nNPTS=  3, DT= .01000 SEC\n0.00 0.1\n0.05 0.2\n0.10 0.3\n")
    with pytest.raises(MotionFileError, match=r"line 2: .*NPTS = 3 but the file holds 6 values.*fema-p695"):
        read_motion(path)


def test_declared_dt_must_match_the_time_column(tmp_path):
    path = tmp_path / "two.txt"
    path.write_text("# units = g\n# dt = 0.02\n0.00 0.1\n0.01 0.2\n0.02 0.3\n")
    with pytest.raises(MotionFileError, match=r"two\.txt, line 2: the header declares dt = 0.02 s but the time "
                                              r"column is spaced by 0.01 s"):
        read_motion(path)


def test_one_column_file_with_the_time_step_on_the_command_line(tmp_path, capsys):
    import json

    from rtdsst.cli.main import main

    path = tmp_path / "acc.txt"
    path.write_text("\n".join(f"{v:.6f}" for v in np.sin(np.linspace(0, 3, 300)) * 0.2) + "\n")
    assert main(["motion", "info", str(path), "--record-dt", "0.01", "--units", "g", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["dt_s"] == 0.01 and info["npts"] == 300
    assert info["pga_g"] == pytest.approx(0.2 * np.max(np.abs(np.sin(np.linspace(0, 3, 300)))), rel=1e-5)
    assert main(["motion", "info", str(path), "--units", "g"]) == 2
    err = capsys.readouterr().err
    assert "no time step" in err and "--record-dt" in err and len(err.strip().splitlines()) == 1
