"""The paper's default soil (built-in config): mesh claim, Ritz participation, first frequency."""

import numpy as np
import pytest
from scipy.optimize import brentq

from rtdsst.config import load_config
from rtdsst.models.ritz import load_dependent_ritz
from rtdsst.models.soil_fe import build_soil_model


def _layered_column_f1(layers):
    """First frequency of the 1-D layered shear column (free top, fixed base) [Hz]."""
    def base_u(f):
        w = 2 * np.pi * f
        u, tau = 1.0, 0.0
        for layer in layers:
            G = layer.youngs_modulus / (2 * (1 + layer.poisson_ratio))
            k = w / np.sqrt(G / layer.density)
            c, s = np.cos(k * layer.thickness), np.sin(k * layer.thickness)
            u, tau = c * u + s / (G * k) * tau, -G * k * s * u + c * tau
        return u
    fs = np.linspace(0.1, 10.0, 2000)
    v = [base_u(f) for f in fs]
    i = next(i for i in range(len(fs) - 1) if v[i] * v[i + 1] < 0)
    return brentq(base_u, fs[i], fs[i + 1])


@pytest.mark.slow
def test_default_model_60_ritz_vectors():
    config = load_config()
    model = build_soil_model(config.soil, config.foundation)
    assert model.metadata["claimed_frequency_hz"] >= config.soil.mesh.max_frequency
    basis = load_dependent_ritz(model, config.reduction.n_vectors)
    assert basis.n_vectors == 60
    assert basis.participation_sum >= 0.90                     # the code criterion (paper: 0.95)
    assert np.abs(basis.Phi.T @ (model.M @ basis.Phi) - np.eye(60)).max() < 1e-9
    f1_column = _layered_column_f1(config.soil.layers)          # 2.08 Hz for Table 1 + assumed nu
    # the 3-D box with springs tied to the bedrock is stiffer than the free 1-D column, but
    # of the same order: the springs (alpha G / R) add stiffness, the free sides none
    assert f1_column < basis.frequencies_hz[0] < 1.5 * f1_column
    assert basis.participation[0] > 0.5                         # paper: 0.59 in the first vector
