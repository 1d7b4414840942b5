"""The soil box's two mirror symmetries, and the Ritz vectors generated on the fields they keep."""

import dataclasses

import numpy as np
import pytest
import scipy.linalg as la
import scipy.sparse as sp

from rtdsst.config.schema import FoundationSpec, MeshSpec, SoilLayer, SoilSpec
from rtdsst.errors import ModelError
from rtdsst.models.ritz import load_dependent_ritz
from rtdsst.models.soil_fe import build_soil_model
from rtdsst.models.soil_model import MirrorSymmetry, symmetric_part

LAYERS = (SoilLayer("a", 2.0, 2.0e7, 1800.0, 0.3), SoilLayer("b", 4.0, 8.0e7, 1900.0, 0.35))


@pytest.fixture(scope="module")
def model():
    soil = SoilSpec(length_x=12.0, width_y=8.0, layers=LAYERS, rayleigh_frequencies=(3.0, 15.0),
                    mesh=MeshSpec(max_frequency=8.0, max_element_size=2.0))
    return build_soil_model(soil, FoundationSpec(length_x=2.0, width_y=2.0, height=0.5))


def test_the_box_is_its_own_mirror_image_twice_and_each_reflection_commutes_with_k_m_c(model):
    assert len(model.mirrors) == 2 and model.metadata["mirrors"] == [
        "the y-z plane through the foundation centre", "the x-z plane through the foundation centre"]
    rng = np.random.default_rng(0)
    x = rng.standard_normal((model.n_dofs, 4))
    masters = model.metadata["master_dofs"]
    # reversed by each reflection: the normal translation and the rotations about the in-plane axes
    reversed_by = ({"ux", "ry", "rz"}, {"uy", "rx", "rz"})
    for mirror, parity, reversed_masters in zip(model.mirrors, (-1.0, 1.0), reversed_by):
        for A in (model.K, model.M, model.C):
            np.testing.assert_allclose(mirror.reflect(A @ x), A @ mirror.reflect(x), rtol=0,
                                       atol=1e-10 * np.abs(A @ x).max())
        # the x ground motion, the x force and the moment about y: reversed by the y-z plane, kept by the x-z
        assert mirror.parity == parity and mirror.keeps(model.iota)
        np.testing.assert_array_equal(mirror.reflect(model.iota), parity * model.iota)
        for name, d in masters.items():
            assert mirror.perm[d] == d and mirror.sign[d] == (-1.0 if name in reversed_masters else 1.0), name
    # the basis of the kept fields is orthonormal, its fields are kept by both, and about a quarter of all
    P = symmetric_part(model.mirrors, model.symmetric_order)
    assert np.abs((P.T @ P).toarray() - np.eye(P.shape[1])).max() < 1e-14
    field = P @ rng.standard_normal(P.shape[1])
    assert all(m.keeps(field) for m in model.mirrors)
    assert 0.2 * model.n_dofs < P.shape[1] < 0.3 * model.n_dofs


@pytest.mark.parametrize("shifts_hz", [(), (3.0, 6.0)])
def test_the_vectors_from_the_kept_fields_span_those_of_the_whole_model(model, shifts_hz):
    half = load_dependent_ritz(model, 30, shifts_hz=shifts_hz)
    whole = load_dependent_ritz(dataclasses.replace(model, mirrors=()), 30, shifts_hz=shifts_hz)
    assert half.info["symmetric_dofs"] < model.n_dofs and "symmetric_dofs" not in whole.info
    np.testing.assert_allclose(half.frequencies_hz, whole.frequencies_hz, rtol=1e-10)
    cosines = la.svdvals(whole.Phi.T @ (model.M @ half.Phi))  # principal angles in the M metric
    assert cosines.min() > 1.0 - 1e-10
    assert np.abs(half.Phi.T @ (model.M @ half.Phi) - np.eye(30)).max() < 1e-10
    assert half.participation_sum == pytest.approx(whole.participation_sum, rel=1e-12)


def test_an_unsymmetric_extra_load_is_generated_on_the_whole_model(model):
    load = np.zeros(model.n_dofs)
    load[model.metadata["master_dofs"]["uy"]] = 1.0  # a y force on the foundation: reversed by the x-z plane
    basis = load_dependent_ritz(model, 12, extra_loads=load)
    assert "symmetric_dofs" not in basis.info
    assert np.abs(basis.Phi.T @ (model.M @ basis.Phi) - np.eye(12)).max() < 1e-10


def test_a_mirror_that_does_not_leave_the_model_unchanged_is_refused(model):
    K = model.K.tolil()
    d = int(np.flatnonzero(model.mirrors[1].perm != np.arange(model.n_dofs))[0])
    K[d, d] *= 1.01  # one DOF stiffer than its mirror image
    with pytest.raises(ModelError, match="does not leave K, M, C and iota unchanged"):
        dataclasses.replace(model, K=sp.csr_matrix(K))
    with pytest.raises(ModelError, match="own inverse"):
        MirrorSymmetry(perm=np.roll(np.arange(6), 1), sign=np.ones(6))
