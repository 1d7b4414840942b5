"""Damped frequency-shifted Ritz blocks (reduction.shifts_hz) against independent references.

References: a dense complex solve (LAPACK) of ``K - w^2 M + i w C`` (not the sparse
real-equivalent factorisation the code uses), scipy.linalg.eigh of the full small model, and the dense
coupled ESS matrices of eq. [5] (coupling.coupled_matrices).
"""

import numpy as np
import pytest
import scipy.linalg as la

from _eigen import lowest_modes
from _small_case import SMALL_SOIL_TOML
from rtdsst.config import load_config, parse_config, replace_in
from rtdsst.config.schema import ReductionSpec, StructureSpec
from rtdsst.errors import ModelError
from rtdsst.models import ritz
from rtdsst.models.coupling import SoilBlock, coupled_matrices
from rtdsst.models.es import ESModel
from rtdsst.models.frequency_response import (
    band_errors,
    coupled_foundation_transfer,
    foundation_transfer,
    full_interface_transfer,
    full_transfer,
    reduced_interface_transfer,
)
from rtdsst.models.pipeline import cached_soil_model, reduction_digest
from rtdsst.models.ritz import load_dependent_ritz, ritz_basis_from_spec
from rtdsst.models.soil_fe import build_soil_model
from rtdsst.models.sparse_direct import default_backend

SHIFTS = (8.0, 12.0, 16.0)   # the small box's first x mode is at 6.9 Hz


@pytest.fixture(scope="module")
def model():
    """The small box of the pipeline tests (2430 DOFs): scipy's complex LU takes < 1 s."""
    config = parse_config(SMALL_SOIL_TOML)
    return build_soil_model(config.soil, config.foundation)


@pytest.fixture(scope="module")
def basis(model):
    return load_dependent_ritz(model, 30, shifts_hz=SHIFTS)


def _scipy_interface_transfer(model, f):
    """G(w) (2 x 3) by LAPACK's dense complex solve (no SuperLU): the independent reference."""
    w = 2 * np.pi * f
    Z = (model.K - w * w * model.M + 1j * w * model.C).toarray()
    n = model.n_dofs
    L = np.zeros((n, 3), dtype=complex)
    L[:, 0] = -(model.M @ model.iota)
    L[model.dof_h, 1] = 1.0
    L[model.dof_phi, 2] = 1.0
    X = np.linalg.solve(Z, L)
    return X[[model.dof_h, model.dof_phi]]


def test_shifted_vectors_are_m_orthonormal_and_k_diagonal(model, basis):
    Phi = basis.Phi
    assert basis.n_vectors == 30
    assert np.abs(Phi.T @ (model.M @ Phi) - np.eye(30)).max() < 1e-10
    w2 = (2 * np.pi * basis.frequencies_hz) ** 2
    assert np.abs(Phi.T @ (model.K @ Phi) - np.diag(w2)).max() < 1e-8 * w2.max()
    assert basis.info["shifts_hz"] == list(SHIFTS) and basis.info["vectors_per_shift"] == [6, 6, 6]
    assert basis.info["static_recursion_vectors"] == 12 and basis.info["omitted_shifts_hz"] == []


@pytest.mark.slow  # full complex solves on the mesh (~17 s loaded)
def test_reduced_transfer_equals_full_at_the_shifts_damping_included(model, basis):
    """Moment matching: Z(w_s)^-1 L lies in span(Phi), so the Galerkin-reduced G equals the full G."""
    G_r = reduced_interface_transfer(model, basis.Phi, SHIFTS)
    for k, f in enumerate(SHIFTS):
        G = _scipy_interface_transfer(model, f)
        assert np.abs(G_r[k] - G).max() < 1e-8 * np.abs(G).max()
    # between the shifts it is not exact, but close; the classic 30 vectors are not
    off = np.array([10.0, 14.0])
    G_off = np.array([_scipy_interface_transfer(model, f) for f in off])
    H = foundation_transfer(G_off, off)
    err_new = np.abs(foundation_transfer(reduced_interface_transfer(model, basis.Phi, off), off) - H) / np.abs(H)
    classic = load_dependent_ritz(model, 30)
    err_old = np.abs(foundation_transfer(reduced_interface_transfer(model, classic.Phi, off), off) - H) / np.abs(H)
    assert err_new.max() < 0.02
    assert err_new.max() < err_old.max()


@pytest.mark.slow  # a dense complex solve of the whole soil per frequency
def test_code_full_transfer_matches_dense_complex_solve(model):
    f = np.array([5.0, 11.0])
    G = full_interface_transfer(model, f)
    ref = np.array([_scipy_interface_transfer(model, x) for x in f])
    assert np.abs(G - ref).max() < 1e-9 * np.abs(ref).max()
    np.testing.assert_allclose(full_transfer(model, f), foundation_transfer(ref, f), rtol=1e-9)


def test_ritz_frequencies_bound_and_converge_to_exact_modes(model, basis):
    """Rayleigh-Ritz: the k-th Ritz frequency is never below the k-th exact one (scipy's own
    shift-invert Lanczos on the full model), and the first x mode is reproduced."""
    w2, v = lowest_modes(model.K, model.M, 30)
    order = np.argsort(w2)
    w2, v = w2[order], v[:, order]
    exact = np.sqrt(w2) / (2 * np.pi)
    assert np.all(basis.frequencies_hz >= exact * (1 - 1e-9))
    Miota = model.M @ model.iota
    part = (v.T @ Miota) ** 2 / np.einsum("ij,ij->j", v, model.M @ v) / (model.iota @ Miota)
    first_x = int(np.flatnonzero(part > 1e-3)[0])
    # 12 vectors of the 0 Hz recursion: within 0.2 %; 30 of them: converged
    assert basis.frequencies_hz[0] == pytest.approx(exact[first_x], rel=2e-3)
    more = load_dependent_ritz(model, 48, shifts_hz=SHIFTS)
    assert more.frequencies_hz[0] == pytest.approx(exact[first_x], rel=1e-6)
    assert np.all(more.frequencies_hz[:30] <= basis.frequencies_hz * (1 + 1e-9))   # a larger space: lower bounds


def test_complete_shifted_basis_reproduces_the_dense_eigenproblem():
    # a small dense SoilModel: with n vectors the basis spans everything
    from rtdsst.models.soil_model import SoilModel

    rng = np.random.default_rng(3)
    n = 30
    A = rng.normal(size=(n, n))
    K = A @ A.T + n * np.eye(n)
    M = np.diag(rng.uniform(1, 2, n))
    iota = np.zeros(n)
    iota[0::2] = 1.0
    C = np.diag(rng.uniform(0, 0.5, n)) + 0.01 * K     # non-proportional
    m = SoilModel(K=K, M=M, C=C, iota=iota, dof_h=0, dof_phi=1)
    w2 = la.eigh(K, M, eigvals_only=True)
    b = load_dependent_ritz(m, n, shifts_hz=(0.2, 0.5))
    assert b.n_vectors == n and b.info["vectors_per_shift"] == [6, 6]
    assert (2 * np.pi * b.frequencies_hz) ** 2 == pytest.approx(w2, rel=1e-8)
    assert b.participation_sum == pytest.approx(1.0, abs=1e-9)


def test_coupled_foundation_transfer_matches_the_dense_ess_matrices(model, basis):
    es = ESModel.from_spec(StructureSpec())
    f = np.array([1.0, 2.4, 5.1, 9.0])
    H = coupled_foundation_transfer(reduced_interface_transfer(model, basis.Phi, f), f, es)
    block = SoilBlock.reduced(model, basis.Phi)
    M, C, K, load = coupled_matrices(block, es)
    for k, x in enumerate(f):
        w = 2 * np.pi * x
        q = np.linalg.solve(K - w * w * M + 1j * w * C, load)
        assert H[k] == pytest.approx(1 - w * w * (block.L_h @ q[:block.n]), rel=1e-9)
    errs = band_errors(f, H, H * 1.01)
    assert set(errs) == {"0-5 Hz", "5-10 Hz", "10-15 Hz"}
    assert errs["0-5 Hz"] == pytest.approx(0.01)


def test_shifts_that_do_not_fit_are_left_out_and_bad_shifts_refused(model):
    b = load_dependent_ritz(model, 14, shifts_hz=SHIFTS)   # (14 - 6) // 6 = 1 shift fits
    assert b.n_vectors == 14 and b.info["shifts_hz"] == [8.0] and b.info["omitted_shifts_hz"] == [12.0, 16.0]
    assert load_dependent_ritz(model, 12, shifts_hz=(0.0,)).info["shifts_hz"] == []
    for bad in ((5.0, 5.0), (-1.0,), (float("nan"),)):
        with pytest.raises(ModelError, match="shifts_hz"):
            load_dependent_ritz(model, 20, shifts_hz=bad)
    spec = ritz_basis_from_spec(model, ReductionSpec(n_vectors=20, shifts_hz=(6.0,), damping_vectors=False))
    assert spec.info["shifts_hz"] == [6.0] and spec.info["damping_vectors"] is False


def test_reduction_digest_includes_the_method(tmp_path):
    base = load_config()
    keys = {reduction_digest(base), reduction_digest(replace_in(base, "reduction.shifts_hz", [5.0])),
            reduction_digest(replace_in(base, "reduction.shifts_hz", [])),
            reduction_digest(replace_in(base, "reduction.damping_vectors", False))}
    assert len(keys) == 4


def test_reduction_digest_follows_the_algorithm_version(monkeypatch):
    base = load_config()
    before = reduction_digest(base)
    monkeypatch.setattr(ritz, "RITZ_METHOD_VERSION", ritz.RITZ_METHOD_VERSION + 1)
    assert reduction_digest(base) != before


@pytest.mark.skipif(default_backend() != "pardiso", reason="MKL PARDISO not installed")
def test_pardiso_and_superlu_span_the_same_space(model, basis):
    """Two independent sparse solvers (MKL PARDISO's LDL^T, SciPy's SuperLU on the real equivalent):
    the same vectors up to rounding."""
    assert basis.info["backend"] == "pardiso"
    other = load_dependent_ritz(model, 30, shifts_hz=SHIFTS, backend="superlu")
    assert other.info["backend"] == "superlu" and other.info["vectors_per_shift"] == [6, 6, 6]
    P, Q = basis.Phi, other.Phi
    R = P - Q @ (Q.T @ (model.M @ P))                     # what of span(P) lies outside span(Q)
    assert np.sqrt(np.einsum("ij,ij->j", R, model.M @ R)).max() < 1e-7
    np.testing.assert_allclose(basis.frequencies_hz, other.frequencies_hz, rtol=1e-9)


def test_progress_names_each_factorisation_and_never_goes_back(model):
    seen = []
    load_dependent_ritz(model, 30, shifts_hz=SHIFTS, progress=lambda stage, f: seen.append((stage, f)))
    stages = [s for s, _ in seen]
    assert stages[0] == "factorising K" and stages[-1] == "done"
    for k, f in enumerate(SHIFTS):
        assert any(s.startswith(f"Ritz vectors: factorising K - w^2 M + i w C at {f:g} Hz ({k + 1}/3)") for s in stages)
    fractions = [f for _, f in seen]
    assert fractions == sorted(fractions) and 0.0 <= fractions[0] and fractions[-1] == 1.0


def test_the_estimate_scales_the_k_factorisation_by_the_flop_counts():
    seen = []
    outlook = ritz._Outlook(lambda stage, f: seen.append(stage), n_shifts=3)
    outlook.factorised_K(2.0, mflop_K=100.0, mflop_Z=400.0)      # a shift: 4 x 2 s
    outlook("next")
    outlook.factorised_shift(5.0)                                # measured: 5 s a shift
    outlook("later")
    assert seen == ["next (about 26 s left)", "later (about 12 s left)"]


def test_the_estimate_divides_by_the_faster_rate_of_mixed_precision():
    seen = []
    outlook = ritz._Outlook(lambda stage, f: seen.append(stage), n_shifts=3)
    outlook.factorised_K(2.0, mflop_K=100.0, mflop_Z=400.0, rate_Z=4.0)   # a shift: 4 / 4 x 2 s
    outlook("next")
    assert seen == ["next (about 8 s left)"]      # 3 shifts of 2 s and the rest (one K: 2 s)


def test_soil_cache_keeps_the_fill_order(tmp_path):
    config = parse_config(SMALL_SOIL_TOML)
    built = cached_soil_model(config, cache_dir=tmp_path)
    loaded = cached_soil_model(config, cache_dir=tmp_path)
    assert built.fill_order is not None
    np.testing.assert_array_equal(loaded.fill_order, built.fill_order)
    assert (loaded.K != built.K).nnz == 0
