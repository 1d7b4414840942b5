"""``rtdsst motion ...`` run in-process through rtdsst.cli.main.main."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from _shared import GROUNDMOTIONS
from rtdsst.cli.main import main
from rtdsst.motion.readers import read_motion

SHARED = GROUNDMOTIONS


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_info_builtin_text(capsys):
    code, out, _ = run(capsys, "motion", "info", "elcentro")
    assert code == 0
    assert "0.02 s" in out and "1560" in out
    assert "0.3188 g" in out and "2.040 s" in out  # Chopra's table: peak at 2.04 s with the leading zero


@pytest.mark.skipif(not SHARED.is_dir(), reason="../shared/groundmotions not present")
def test_info_json_peer_file(capsys):
    code, out, _ = run(capsys, "motion", "info", str(SHARED / "RSN6_IMPVALL.I_I-ELC180.AT2"), "--json")
    assert code == 0
    info = json.loads(out)
    assert info["dt_s"] == pytest.approx(0.01) and info["npts"] == 5372
    assert round(info["pga_g"], 4) == 0.2808
    assert info["file_units"] == "g"
    for key in ("duration_s", "pga_time_s", "arias_intensity_m_s", "significant_duration_5_95_s"):
        assert info[key] > 0


def test_info_scaled_and_resampled(capsys):
    code, out, _ = run(capsys, "motion", "info", "elcentro", "--level", "8-frequent", "--resample", "0.001", "--json")
    assert code == 0
    info = json.loads(out)
    assert info["pga_m_s2"] == pytest.approx(0.70)
    assert info["dt_s"] == 0.001 and info["npts"] == 31181
    assert [s["step"] for s in info["history"]] == ["scale", "resample"]


@pytest.mark.parametrize(
    "argv",
    [
        ("motion", "info", "no-such-file.at2"),
        ("motion", "info", "elcentro", "--pga", "fast"),
        ("motion", "info", "elcentro", "--level", "8-enormous"),
        ("motion", "info", "elcentro", "--pga", "0.3g", "--level", "minor"),
        ("motion", "info", "synth:site=VII"),
        ("motion", "spectrum", "elcentro", "--periods", "1,0.1,10"),
        ("motion", "spectrum", "elcentro", "--damping", "1.5"),
    ],
)
def test_user_errors_exit_2_with_one_line(capsys, argv):
    code, out, err = run(capsys, *argv)
    assert code == 2
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("rtdsst: error:")
    assert "Traceback" not in err


def test_bad_file_names_file_and_line(capsys, tmp_path):
    bad = tmp_path / "broken.txt"
    bad.write_text("# units = g\n0.00 0.1\n0.01 0.2\n0.03 0.1\n0.04 0.0\n")
    code, _, err = run(capsys, "motion", "info", str(bad))
    assert code == 2
    assert "broken.txt, line 4" in err and "uniformly spaced" in err


def test_spectrum_against_code_with_png(capsys, tmp_path):
    png = tmp_path / "spec.png"
    code, out, _ = run(
        capsys, "motion", "spectrum", "elcentro", "--site", "III", "--group", "1", "--intensity", "8",
        "--level", "frequent", "--scale-to-preset", "--png", str(png), "--json",
    )
    assert code == 0
    result = json.loads(out)
    assert result["pga_m_s2"] == pytest.approx(0.70)
    assert "site III" in result["target"]
    # Target values follow the code: plateau alpha_max g = 0.16 x 9.80665 on 0.1-0.45 s.
    periods = np.array(result["periods_s"])
    target = np.array(result["target_psa_m_s2"])
    plateau = (periods >= 0.1) & (periods <= 0.45)
    np.testing.assert_allclose(target[plateau], 0.16 * 9.80665)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000


def test_spectrum_text_table(capsys):
    code, out, _ = run(capsys, "motion", "spectrum", "elcentro", "--damping", "0.02")
    assert code == 0
    assert "2.0% damping" in out and "peak Sa" in out


def test_synth_writes_a_file_the_readers_read(capsys, tmp_path):
    out_file = tmp_path / "wave.csv"
    code, out, err = run(
        capsys, "motion", "synth", "--site", "II", "--group", "2", "--intensity", "7", "--level", "frequent",
        "--seed", "3", "--duration", "10", "--out", str(out_file), "--tolerance", "0.5",
    )
    assert code == 0
    assert "iteration" in err  # progress on stderr
    assert "mean ratio" in out and "worst" in out
    wave = read_motion(out_file)
    assert wave.npts == 1001 and wave.dt == pytest.approx(0.01)
    assert wave.pga == pytest.approx(0.35, rel=1e-9)  # intensity 7 frequent, 35 gal
    code, out, _ = run(capsys, "motion", "info", str(out_file), "--json")
    assert code == 0 and json.loads(out)["npts"] == 1001


def test_motion_without_action_prints_usage(capsys):
    code, _, err = run(capsys, "motion")
    assert code == 2 and "info" in err


def test_info_prints_peak_velocity_and_displacement(capsys):
    code, out, _ = run(capsys, "motion", "info", "elcentro", "--json")
    assert code == 0
    info = json.loads(out)
    record = read_motion(Path(__file__).resolve().parents[1] / "python" / "rtdsst" / "data" /
                         "elcentro_1940_NS_chopra_dt0.02.csv")
    vel = np.concatenate([[0.0], np.cumsum(0.5 * (record.acceleration[1:] + record.acceleration[:-1]) * record.dt)])
    assert info["pgv_m_s"] == pytest.approx(np.max(np.abs(vel)), rel=1e-9)
    assert 0.30 < info["pgv_m_s"] < 0.40  # Chopra, Appendix 6: 13.04 in/s = 0.331 m/s
    assert info["pgd_m"] > 0 and "final_velocity_m_s" in info and "final_displacement_m" in info
    code, text, _ = run(capsys, "motion", "info", "elcentro")
    assert "peak velocity" in text and "peak displacement" in text and "at the end" in text
