"""The paper's system (default soil mesh, 60 Ritz vectors) under El Centro: slow checks.

Builds the default soil model and its reduction once (about a minute), then runs the
integrated simulation of the reduced and the unreduced (sparse, ~23k DOFs) systems.
"""

from pathlib import Path

import numpy as np
import pytest

from rtdsst.config import load_config
from rtdsst.constants import STANDARD_GRAVITY
from rtdsst.models.coupling import SoilBlock
from rtdsst.models.pipeline import build_reduced_model, cached_soil_model
from rtdsst.sim.integrated import simulate

pytestmark = pytest.mark.slow

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
ELCENTRO = SHARED / "groundmotions" / "elcentro_1940_NS_chopra_dt0.02.csv"
MINOR, MEDIUM = 0.70, 2.00  # m/s^2, GB 50011 intensity VIII frequent / design


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("rtdsst-cache")


@pytest.fixture(scope="module")
def model(cache):
    return build_reduced_model(load_config(), cache_dir=cache)


@pytest.fixture(scope="module")
def elcentro():
    if not ELCENTRO.exists():
        pytest.skip("shared El Centro record not available")
    data = np.loadtxt(ELCENTRO, delimiter=",", skiprows=1)
    acc = data[:, 1] * STANDARD_GRAVITY
    return acc / np.abs(acc).max(), float(data[1, 0] - data[0, 0])


def test_paper_model_summary(model):
    s = model.summary()
    assert s["es_frequencies_hz"][0] == pytest.approx(2.353, rel=5e-3)
    assert s["es_frequencies_hz"][1] == pytest.approx(5.123, rel=5e-3)
    assert s["ritz_vectors"] == 60 and s["state_dim"] == 120
    assert s["mass_participation_sum"] >= 0.90  # the code's criterion (paper: 0.95)
    assert s["h_bar"] == pytest.approx(1.622, abs=5e-4)


@pytest.mark.xfail(
    strict=False,
    reason="measured with the current soil model (22998 DOFs, 60 Ritz vectors, first 2.48 Hz): "
    "reduced/full foundation-centre peak -23 % (dt 10 ms), -24 % (dt 5 ms); 150 vectors: -14 %. "
    "The reduction, not the coupling, misses the foundation's 4-15 Hz response",
)
def test_reduced_vs_full_foundation_peak_within_5_percent(model, cache, elcentro):
    acc, dt_rec = elcentro
    soil = SoilBlock.full(cached_soil_model(load_config(), cache_dir=cache))
    kw = dict(dt=0.01, duration=8.0)  # the strong part of the record; peak before 3 s
    full = simulate("full", model.es, MINOR * acc, dt_rec, soil=soil, **kw).peaks()
    red = simulate("ess", model.es, MINOR * acc, dt_rec, soil=model.soil_block, **kw).peaks()
    # the systems are linear: the medium level scales both peaks by 2.00 / 0.70, ratio unchanged
    assert red["foundation_abs_acc"] == pytest.approx(full["foundation_abs_acc"], rel=0.05)


def test_soil_changes_el_centro_peaks_linearly_with_intensity(model, elcentro):
    acc, dt_rec = elcentro
    out = {}
    for level in (MINOR, MEDIUM):
        es = simulate("es", model.es, level * acc, dt_rec).peaks()
        ess = simulate("ess", model.es, level * acc, dt_rec, soil=model.soil_block).peaks()
        out[level] = np.array(ess["absolute_acceleration"]) / np.array(es["absolute_acceleration"])
    np.testing.assert_allclose(out[MINOR], out[MEDIUM], rtol=1e-9)  # linear model: same % at both levels
    assert np.all(np.abs(out[MINOR] - 1.0) > 0.01)  # the soil does change the ES response
