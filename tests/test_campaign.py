"""``rtdsst campaign``: the paper's matrix on a small soil model and short records.

References: scipy.signal.lsim for the ES on a rigid base; linearity (every peak scales
with the PGA, so the medium/minor ratio is 2.00 / 0.70); the paper's numbers in the
side-by-side tables; for the settings: a soil that is a 1-D column (x-only, free tied
sides) reproduces a surface-defined record at its foundation, and the strain-compatible
soil softens with the level.
"""

import json
import re

import numpy as np
import pytest
import scipy.signal

from _shared import GROUNDMOTIONS
from _small_case import SMALL_LAYERS_TOML, SMALL_SOIL_TOML
from rtdsst.analysis.campaign import (
    CampaignMotion,
    artificial_motion,
    builtin_elcentro,
    record_motion,
    run_campaign,
)
from rtdsst.cli.main import main
from rtdsst.config import parse_config
from rtdsst.report import paper_tables as pt
from rtdsst.report.campaign_report import write_campaign_report

RSN6 = GROUNDMOTIONS / "RSN6_IMPVALL.I_I-ELC180.AT2"
DURATION = 3.0
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"

SMALL_TOML = """
[meta]
name = "small-campaign"
""" + SMALL_SOIL_TOML + """"""
ARTIFICIAL = "synth:site=III,group=1,intensity=8,level=frequent,seed=2,duration=4,max_iterations=10"


@pytest.fixture(scope="module")
def small_toml(tmp_path_factory):
    path = tmp_path_factory.mktemp("cfg") / "small.toml"
    path.write_text(SMALL_TOML)
    return path


@pytest.fixture(scope="module")
def motions():
    found = [builtin_elcentro()]
    if RSN6.is_file():
        found.append(record_motion(RSN6))
    found.append(artificial_motion(ARTIFICIAL))
    return found


@pytest.fixture(scope="module")
def campaign(motions, model_cache):
    config = parse_config(SMALL_TOML, source="small.toml")
    return run_campaign(config, motions, duration=DURATION, cache_dir=model_cache), config


@pytest.mark.slow  # the campaign fixture: the whole matrix (~16 s loaded)
def test_matrix_has_every_cell(campaign, motions):
    result, _ = campaign
    cells = {(c.motion, c.stage) for c in result.cells}
    assert cells == {(m.key, s) for m in motions for s in ("minor", "medium")}
    for c in result.cells:
        assert set(c.peaks) == {"ES", "ESS", "ES-surface", "ESS-eq"}
        assert c.pga == pytest.approx({"minor": 0.70, "medium": 2.00}[c.stage])
        assert c.duration == pytest.approx(DURATION, abs=1e-9)


def test_second_record_is_labelled_a_stand_in():
    if not RSN6.is_file():
        pytest.skip("../shared ground motions not available")
    rec = record_motion(RSN6)
    assert rec.key == "record2"
    assert rec.paper_motion == "TianJin"
    assert "stand-in" in rec.note and "same 1940" in rec.note


@pytest.mark.slow  # the campaign fixture (~16 s loaded)
def test_peaks_scale_linearly_with_the_level(campaign):
    result, _ = campaign
    for key in {c.motion for c in result.cells}:
        minor, medium = result.cell(key, "minor"), result.cell(key, "medium")
        for system in ("ES", "ESS"):
            ratio = (np.array(medium.peaks[system]["absolute_acceleration"])
                     / np.array(minor.peaks[system]["absolute_acceleration"]))
            np.testing.assert_allclose(ratio, 2.00 / 0.70, rtol=1e-9)
        assert medium.reductions_pct == pytest.approx(minor.reductions_pct)


@pytest.mark.slow  # the campaign fixture (~16 s loaded)
def test_es_peaks_match_scipy_lsim(campaign):
    result, config = campaign
    cell = result.cell("elcentro", "minor")
    elc = builtin_elcentro()
    acc = elc.scaled(0.70)
    t = np.arange(int(round(DURATION / result.dt)) + 1) * result.dt
    # the campaign resamples each record band-limited onto the integration step
    ug = scipy.signal.resample_poly(acc, int(round(elc.dt / result.dt)), 1)[: t.size]
    s = config.structure
    m, k, c = (np.array(v, dtype=float) for v in (s.masses, s.stiffnesses, s.dampings))
    n = m.size
    K = np.diag(k + np.r_[k[1:], 0.0]) - np.diag(k[1:], 1) - np.diag(k[1:], -1)
    C = np.diag(c + np.r_[c[1:], 0.0]) - np.diag(c[1:], 1) - np.diag(c[1:], -1)
    Minv = np.diag(1.0 / m)
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-Minv @ K, -Minv @ C]])
    B = np.r_[np.zeros(n), -np.ones(n)][:, None]
    Cabs = np.hstack([-Minv @ K, -Minv @ C])  # absolute acceleration
    _, y, x = scipy.signal.lsim((A, B, Cabs, np.zeros((n, 1))), ug, t)
    np.testing.assert_allclose(cell.peaks["ES"]["absolute_acceleration"], np.max(np.abs(y), axis=0), rtol=0.01)
    np.testing.assert_allclose(cell.peaks["ES"]["relative_displacement"], np.max(np.abs(x[:, :n]), axis=0), rtol=0.01)
    shear = np.max(np.abs(y @ m))
    assert cell.peaks["ES"]["base_shear"] == pytest.approx(shear, rel=0.01)


def _rows(text: str, heading: str) -> list[list[str]]:
    part = text.split(heading, 1)[1]
    rows, started = [], False
    for line in part.splitlines():
        if line.startswith("|"):
            started = True
            rows.append([c.strip() for c in line.strip("|").split("|")])
        elif started:
            break
    return rows[2:]


@pytest.mark.slow  # the campaign fixture (~16 s loaded)
def test_written_tables_sit_next_to_the_paper(campaign, tmp_path):
    result, _ = campaign
    files = write_campaign_report(result, tmp_path)
    text = files.markdown.read_text()
    rows = _rows(text, "## Table 3:")
    assert len(rows) == len(result.cells)
    elc_minor = [r for r in rows if r[0] == "minor" and r[7] == "El Centro"][0]
    published = pt.TABLE3_EQUIPMENT_TOP[("minor", "El Centro")]
    assert (float(elc_minor[8]), float(elc_minor[9])) == (published["ES"], published["ESS"])
    ours = result.cell("elcentro", "minor")
    es, ess = (ours.peaks[s]["absolute_acceleration"][-1] for s in ("ES", "ESS"))
    assert float(elc_minor[4]) == pytest.approx(100 * (es - ess) / es, abs=0.051)
    rows4 = _rows(text, "## Table 4:")
    assert len(rows4) == len(result.cells)
    assert "## What the settings show" in text and "## The soil effect under each setting" in text
    data = json.loads(files.json.read_text())
    assert len(data["runs"][data["primary"]]) == len(result.cells)
    assert data["paper"]["table3_equipment_top"]["minor/El Centro"] == {"ES": 6.19, "ESS": 5.62}
    links = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text)
    assert len(links) == len(files.figures) >= 6
    for link in links:
        assert (tmp_path / link).read_bytes()[:8] == PNG_SIGNATURE


OWN_SETTING = ["--soil", "config", "--properties", "config", "--defined-at", "config"]


def test_cli_campaign_writes_outputs_and_progress(small_toml, model_cache, tmp_path, capsys):
    out = tmp_path / "camp"
    code = main(["campaign", str(small_toml), "--out", str(out), "--duration", "1.5", "--no-artificial",
                 "--stages", "minor", "--cache-dir", str(model_cache), *OWN_SETTING, "--defined-at", "bedrock,surface"])
    captured = capsys.readouterr()
    assert code == 0
    assert "elcentro minor" in captured.err  # progress on stderr
    assert "best-supported:" in captured.out and "/ surface |" in captured.out
    assert (out / "campaign.md").is_file() and (out / "campaign.json").is_file()
    data = json.loads((out / "campaign.json").read_text())
    assert [k.rsplit(" / ", 1)[-1] for k in data["runs"]] == ["bedrock", "surface"]
    assert all(len(cells) == 1 for cells in data["runs"].values())
    scores = {s["key"]: s for s in data["scores"]}  # every setting under each reading (view)
    best = scores[data["best_setting"]]
    assert best["setting"] in data["runs"] and best["defensible"]
    found = lambda s: s["sign"] + s["magnitude"] + s["weakening"]  # noqa: E731
    assert found(best) == max(found(s) for s in scores.values() if s["defensible"])


@pytest.mark.parametrize("argv, needle", [
    (["--record2", "/nonexistent/record.at2"], "--record2"),
    (["--stages", "major"], "stage"),
    (["--duration", "-1"], "--duration"),
    (["--soil", "2d"], "--soil"),
    (["--defined-at", "foundation"], "--defined-at"),
])
def test_cli_campaign_bad_input_exit_2(small_toml, model_cache, tmp_path, capsys, argv, needle):
    code = main(["campaign", str(small_toml), "--out", str(tmp_path), "--no-artificial", "--quiet",
                 "--cache-dir", str(model_cache), *OWN_SETTING, *argv])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert needle in err[-1]


def test_scaling_an_all_zero_motion_is_a_config_error():
    from rtdsst.errors import ConfigError

    with pytest.raises(ConfigError):
        CampaignMotion("z", "zero", np.zeros(10), 0.01, "El Centro").scaled(0.7)


#: A soil that is a 1-D column: u_x only, free sides tied per depth, a small foundation.
COLUMN_TOML = """
[meta]
name = "column"
[soil]
length_x = 6.0
width_y = 4.0
kinematics = "x-only"
[soil.boundary]
kind = "free"
tie = "x-per-depth"
[soil.mesh]
max_element_size = 0.5
max_frequency = 20.0
""" + SMALL_LAYERS_TOML + """
[foundation]
length_x = 0.5
width_y = 0.5
height = 0.2
[reduction]
n_vectors = 30
"""


@pytest.mark.slow
def test_the_record_is_where_the_setting_defines_it(model_cache):
    from rtdsst.analysis.soil_effect import study_settings

    config = parse_config(COLUMN_TOML, source="column.toml")
    result = run_campaign(config, [builtin_elcentro()], settings=study_settings(("config",), ("linear",)),
                          stages=("minor",), duration=5.0, cache_dir=model_cache)
    cells = {key.rsplit(" / ", 1)[-1]: cells[0] for key, cells in result.runs.items()}
    record_peak = cells["bedrock"].peaks["ES"]["ground_acceleration"]
    # bedrock: the record itself at the base
    assert cells["bedrock"].base_pga == pytest.approx(record_peak, rel=1e-9)
    # surface: the model's own free field (the foundation without the structure's mass) is the record
    assert cells["surface"].surface_pga == pytest.approx(record_peak, rel=0.01)
    assert cells["surface"].base_pga < 0.8 * record_peak
    # outcrop: the within motion lies below the outcrop record, the surface well above
    assert cells["outcrop"].base_pga < record_peak < cells["outcrop"].surface_pga
    # the ES does not depend on the setting
    assert len({json.dumps(c.peaks["ES"]) for c in cells.values()}) == 1


@pytest.mark.slow
def test_equivalent_linear_soil_per_stage(model_cache, tmp_path):
    from rtdsst.analysis.soil_effect import Setting, site_problems

    config = parse_config(SMALL_TOML, source="small.toml")
    setting = Setting("config", "equivalent-linear", "surface")
    # all cells: the medium one is beyond the method's range (by default reported, not simulated)
    result = run_campaign(config, [builtin_elcentro()], settings=[setting], duration=2.0, cache_dir=model_cache,
                          all_cells=True)
    minor, medium = result.cell("elcentro", "minor"), result.cell("elcentro", "medium")
    problems = [site_problems(setting, "", c.equivalent_linear, c.base_pga, c.pga) for c in (minor, medium)]
    assert not problems[0] and any("beyond the equivalent-linear range" in p for p in problems[1])
    # a model per stage, softer at the stronger level
    assert minor.model["digest"] != medium.model["digest"]
    assert medium.model["first_ritz_frequency_hz"] < minor.model["first_ritz_frequency_hz"]
    for c in (minor, medium):
        ratios = [layer["modulus_ratio"] for layer in c.equivalent_linear["layers"]]
        assert all(0 < r < 1 for r in ratios)
    text = write_campaign_report(result, tmp_path).markdown.read_text()
    assert "## Strain-compatible soil" in text
    rows = _rows(text, "## Strain-compatible soil")
    assert len(rows) == len(minor.equivalent_linear["layers"]) + len(medium.equivalent_linear["layers"])


@pytest.mark.slow  # a small campaign, both stages (~10 s loaded)
def test_a_nonlinear_specimen_yields_in_every_run_of_the_campaign(model_cache, tmp_path):
    # storeys that yield at 0.5 mm of drift: the base shear saturates, so medium / minor is well below
    # the linear 2.00 / 0.70 (what a campaign that ignored emulator.specimen would give exactly)
    toml = SMALL_TOML + ('[emulator]\nspecimen = "nonlinear"\n[structure.nonlinear]\nmodel = "bilinear"\n'
                         "yield_displacements = [0.0005, 0.0005, 0.0005, 0.0005, 0.0005]\npost_yield_ratio = 0.05\n")
    config = parse_config(toml, source="nonlinear.toml")
    result = run_campaign(config, [builtin_elcentro()], duration=DURATION, cache_dir=model_cache)
    minor, medium = result.cell("elcentro", "minor"), result.cell("elcentro", "medium")
    for system in ("ES", "ESS", "ESS-eq"):
        assert medium.peaks[system]["base_shear"] / minor.peaks[system]["base_shear"] < 0.8 * 2.00 / 0.70, system
    assert result.settings["specimen"] == "nonlinear"
    files = write_campaign_report(result, tmp_path)
    text = files.markdown.read_text()
    weakened = sum(sc.weakening for sc in result.scores)
    assert "hysteretic" in text and f"weakens with intensity in {weakened} of {len(result.scores)}" in text
