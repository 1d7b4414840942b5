"""The paper's system (default soil mesh, 60 Ritz vectors) under El Centro: slow checks.

Takes the default soil model and its reduction from the suite's model cache
(``RTDSST_CACHE_DIR``: ``make test`` points it at ``build/model-cache``, so the first test
that needs the default model builds it, in seconds, and the others load it), then
runs the integrated simulation of the reduced and the unreduced (sparse, ~23k DOFs) systems.
"""


import numpy as np
import pytest

from _shared import GROUNDMOTIONS
from rtdsst.config import load_config
from rtdsst.constants import STANDARD_GRAVITY
from rtdsst.models.coupling import SoilBlock
from rtdsst.models.pipeline import build_reduced_model, cached_soil_model
from rtdsst.sim.integrated import simulate

pytestmark = pytest.mark.slow

ELCENTRO = GROUNDMOTIONS / "elcentro_1940_NS_chopra_dt0.02.csv"
MINOR, MEDIUM = 0.70, 2.00  # m/s^2, GB 50011 intensity VIII frequent / design


@pytest.fixture(scope="module")
def model():
    return build_reduced_model(load_config())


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


@pytest.fixture(scope="module")
def full_minor(model, elcentro):
    """The unreduced soil + ES under El Centro at the minor level, first 8 s (the strong part)."""
    acc, dt_rec = elcentro
    soil = SoilBlock.full(cached_soil_model(load_config()))
    return simulate("full", model.es, MINOR * acc, dt_rec, soil=soil, dt=0.01, duration=8.0)


@pytest.mark.parametrize("level", [MINOR, MEDIUM], ids=["minor", "medium"])
def test_reduced_vs_full_foundation_peak_within_5_percent(model, full_minor, elcentro, level):
    """Paper §3.3: 60 Ritz vectors vs the complete soil model, foundation-centre peak acceleration
    within 5 % (the paper: 2.4 % minor, 3.7 % medium). The default reduction (damped shifts at
    3-15 Hz plus the 0 Hz recursion) gives about 0.2 %; the classic 0 Hz recursion alone was
    off by 11 % and 60 exact eigenmodes by 30 % (bench/results/model_build_reduction.json)."""
    acc, dt_rec = elcentro
    red = simulate("ess", model.es, level * acc, dt_rec, soil=model.soil_block, dt=0.01, duration=8.0)
    # the systems are linear: the full response at the medium level is the minor one x 2.00 / 0.70
    # (test_soil_changes_el_centro_peaks_linearly_with_intensity checks the reduced model's linearity)
    full = full_minor.foundation_abs_acc * (level / MINOR)
    y = red.foundation_abs_acc
    assert np.abs(y).max() == pytest.approx(np.abs(full).max(), rel=0.05)
    nrms = np.sqrt(np.mean((y - full) ** 2)) / np.sqrt(np.mean(full ** 2))
    assert nrms < 0.05


def test_soil_changes_el_centro_peaks_linearly_with_intensity(model, elcentro):
    acc, dt_rec = elcentro
    out = {}
    for level in (MINOR, MEDIUM):
        es = simulate("es", model.es, level * acc, dt_rec).peaks()
        ess = simulate("ess", model.es, level * acc, dt_rec, soil=model.soil_block).peaks()
        out[level] = np.array(ess["absolute_acceleration"]) / np.array(es["absolute_acceleration"])
    np.testing.assert_allclose(out[MINOR], out[MEDIUM], rtol=1e-9)  # linear model: same % at both levels
    assert np.all(np.abs(out[MINOR] - 1.0) > 0.01)  # the soil does change the ES response
