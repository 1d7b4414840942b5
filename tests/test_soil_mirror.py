"""The soil box's mirror symmetry, and the Ritz vectors generated on its symmetric half."""

import dataclasses

import numpy as np
import pytest
import scipy.linalg as la
import scipy.sparse as sp

from rtdsst.config.schema import FoundationSpec, MeshSpec, SoilLayer, SoilSpec
from rtdsst.errors import ModelError
from rtdsst.models.ritz import load_dependent_ritz
from rtdsst.models.soil_fe import build_soil_model
from rtdsst.models.soil_model import MirrorSymmetry

LAYERS = (SoilLayer("a", 2.0, 2.0e7, 1800.0, 0.3), SoilLayer("b", 4.0, 8.0e7, 1900.0, 0.35))


@pytest.fixture(scope="module")
def model():
    soil = SoilSpec(length_x=12.0, width_y=8.0, layers=LAYERS, rayleigh_frequencies=(3.0, 15.0),
                    mesh=MeshSpec(max_frequency=8.0, max_element_size=2.0))
    return build_soil_model(soil, FoundationSpec(length_x=2.0, width_y=2.0, height=0.5))


def test_the_box_is_its_own_mirror_image_and_the_reflection_commutes_with_k_m_c(model):
    mirror = model.mirror
    assert mirror is not None and model.metadata["mirror"].startswith("the x-z plane")
    rng = np.random.default_rng(0)
    x = rng.standard_normal((model.n_dofs, 4))
    for A in (model.K, model.M, model.C):
        np.testing.assert_allclose(mirror.reflect(A @ x), A @ mirror.reflect(x), rtol=0,
                                   atol=1e-10 * np.abs(A @ x).max())
    # the x ground motion and both interface DOFs are symmetric; a y translation is not
    assert mirror.is_symmetric(model.iota)
    for d in (model.dof_h, model.dof_phi):
        assert mirror.perm[d] == d and mirror.sign[d] == 1.0
    uy = model.metadata["master_dofs"]["uy"]
    assert mirror.perm[uy] == uy and mirror.sign[uy] == -1.0
    # the symmetric basis is orthonormal, spans symmetric fields only, and about half of them
    P = mirror.symmetric_basis(mirror.order)
    assert np.abs((P.T @ P).toarray() - np.eye(P.shape[1])).max() < 1e-14
    assert mirror.is_symmetric(P @ rng.standard_normal(P.shape[1]))
    assert 0.45 * model.n_dofs < P.shape[1] < 0.55 * model.n_dofs


@pytest.mark.parametrize("shifts_hz", [(), (3.0, 6.0)])
def test_the_vectors_from_the_symmetric_half_span_those_of_the_whole_model(model, shifts_hz):
    half = load_dependent_ritz(model, 30, shifts_hz=shifts_hz)
    whole = load_dependent_ritz(dataclasses.replace(model, mirror=None), 30, shifts_hz=shifts_hz)
    assert half.info["symmetric_dofs"] < model.n_dofs and "symmetric_dofs" not in whole.info
    np.testing.assert_allclose(half.frequencies_hz, whole.frequencies_hz, rtol=1e-10)
    cosines = la.svdvals(whole.Phi.T @ (model.M @ half.Phi))  # principal angles in the M metric
    assert cosines.min() > 1.0 - 1e-10
    assert np.abs(half.Phi.T @ (model.M @ half.Phi) - np.eye(30)).max() < 1e-10
    assert half.participation_sum == pytest.approx(whole.participation_sum, rel=1e-12)


def test_an_unsymmetric_extra_load_is_generated_on_the_whole_model(model):
    load = np.zeros(model.n_dofs)
    load[model.metadata["master_dofs"]["uy"]] = 1.0  # a y force on the foundation: reversed by the mirror
    basis = load_dependent_ritz(model, 12, extra_loads=load)
    assert "symmetric_dofs" not in basis.info
    assert np.abs(basis.Phi.T @ (model.M @ basis.Phi) - np.eye(12)).max() < 1e-10


def test_a_mirror_that_does_not_leave_the_model_unchanged_is_refused(model):
    K = model.K.tolil()
    d = int(np.flatnonzero(model.mirror.perm != np.arange(model.n_dofs))[0])
    K[d, d] *= 1.01  # one DOF stiffer than its mirror image
    with pytest.raises(ModelError, match="does not leave K, M, C and iota unchanged"):
        dataclasses.replace(model, K=sp.csr_matrix(K))
    with pytest.raises(ModelError, match="own inverse"):
        MirrorSymmetry(perm=np.roll(np.arange(6), 1), sign=np.ones(6))
