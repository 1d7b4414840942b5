"""StateSpaceKernel refuses bad input with a clear error, and never runs an unstable model silently."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from rtdsst.errors import ModelError
from rtdsst.kernel import StateSpaceKernel, UnstableSystemWarning

# A small stable system: 3 states, 2 inputs, 2 outputs.
A = np.array([[-1.0, 2.0, 0.0], [-2.0, -1.0, 0.5], [0.0, 0.0, -3.0]])
B = np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]])
C = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 1.0]])
D = np.array([[0.1, 0.0], [0.0, 0.2]])
DT = 0.01


def kernel():
    return StateSpaceKernel(A, B, C, D, DT)


@pytest.mark.parametrize(
    ("kwargs", "words"),
    [
        ({"A": np.ones((3, 2))}, ["A", "(n_states, n_states)", "(3, 2)"]),
        ({"A": np.ones(3)}, ["A", "2-D", "(n_states, n_states)", "(3,)"]),
        ({"A": np.zeros((0, 0)), "B": np.zeros((0, 2)), "C": np.zeros((2, 0))}, ["A", "non-empty"]),
        ({"B": np.ones((2, 2))}, ["B", "(n_states, n_inputs)", "(2, 2)"]),
        ({"B": np.ones((3, 0)), "D": np.ones((2, 0))}, ["B", "n_inputs >= 1"]),
        ({"C": np.ones((2, 4))}, ["C", "(n_outputs, n_states)", "(2, 4)"]),
        ({"D": np.ones((2, 3))}, ["D", "(n_outputs, n_inputs) = (2, 2)", "(2, 3)"]),
        ({"D": np.ones((1, 2))}, ["D", "(2, 2)", "(1, 2)"]),
        ({"A": np.where(A == 2.0, np.nan, A)}, ["A", "finite", "nan", "[0, 1]"]),
        ({"B": np.where(B == 1.0, np.inf, B)}, ["B", "finite", "inf"]),
        ({"D": np.full((2, 2), -np.inf)}, ["D", "finite"]),
        ({"A": A.astype(complex)}, ["A", "real numbers", "complex"]),
        ({"C": [["a", "b", "c"], ["d", "e", "f"]]}, ["C", "real numbers"]),
        ({"A": None}, ["A", "None"]),
        ({"dt": 0.0}, ["dt", "> 0", "0"]),
        ({"dt": -0.01}, ["dt", "> 0"]),
        ({"dt": float("nan")}, ["dt", "finite"]),
        ({"dt": float("inf")}, ["dt", "finite"]),
        ({"dt": "0.01"}, ["dt", "number"]),
        ({"method": "tustin"}, ["method", "'zoh'", "'foh'", "tustin"]),
        ({"A": 1e6 * np.eye(3), "dt": 10.0}, ["overflow"]),
    ],
)
def test_bad_model_raises_model_error_naming_the_argument(kwargs, words):
    arguments = {"A": A, "B": B, "C": C, "D": D, "dt": DT} | kwargs
    with pytest.raises(ModelError) as caught:
        StateSpaceKernel(**arguments)
    assert isinstance(caught.value, ValueError)
    for word in words:
        assert word in str(caught.value)


def test_bad_discrete_model_names_the_discrete_argument():
    with pytest.raises(ModelError, match=r"Bd must have shape \(n_states, n_inputs\)"):
        StateSpaceKernel.from_discrete(0.5 * np.eye(3), np.ones((2, 1)), np.ones((1, 3)), None, DT)
    with pytest.raises(ModelError, match="dt"):
        StateSpaceKernel.from_discrete(0.5 * np.eye(3), np.ones((3, 1)), np.ones((1, 3)), None, 0.0)


@pytest.mark.parametrize(
    ("kwargs", "words"),
    [
        ({"on_unstable": "ignore"}, ["on_unstable", "'warn'", "'raise'"]),
        ({"modal": "yes"}, ["modal", "None", "True", "False"]),
    ],
)
def test_bad_options_raise_value_error(kwargs, words):
    with pytest.raises(ValueError) as caught:
        StateSpaceKernel(A, B, C, D, DT, **kwargs)
    for word in words:
        assert word in str(caught.value)


def test_modal_true_on_a_coupled_model_is_refused():
    with pytest.raises(ModelError, match="modal=True"):
        StateSpaceKernel(A, B, C, D, DT, modal=True)


def test_diagonalize_refuses_dense_path_and_defective_models():
    with pytest.raises(ModelError, match="modal=False"):
        StateSpaceKernel(A, B, C, D, DT, modal=False, diagonalize=True)
    jordan = np.array([[0.5, 1.0, 0.0], [0.0, 0.5, 1.0], [0.0, 0.0, 0.5]])  # no eigenvector basis
    with pytest.raises(ModelError, match="condition number"):
        StateSpaceKernel.from_discrete(jordan, np.ones((3, 1)), np.ones((1, 3)), None, DT, diagonalize=True)


UNSTABLE_A = np.array([[0.0, 1.0], [-4.0, 0.3]])  # negative damping: eigenvalues 0.15 +- 2j


def test_unstable_model_warns_by_default_and_reports_the_radius():
    with pytest.warns(UnstableSystemWarning, match="spectral radius") as record:
        k = StateSpaceKernel(UNSTABLE_A, [[0.0], [1.0]], [[1.0, 0.0]], None, DT)
    assert issubclass(UnstableSystemWarning, RuntimeWarning)
    assert record[0].filename == __file__  # points at the caller
    expected = max(abs(np.exp(np.linalg.eigvals(UNSTABLE_A) * DT)))
    assert k.spectral_radius == pytest.approx(expected, rel=1e-12)
    assert k.spectral_radius > 1.0


@pytest.mark.parametrize("build", ["continuous", "discrete"])
def test_unstable_model_is_refused_with_raise(build):
    with pytest.raises(ModelError, match="unstable.*spectral radius"):
        if build == "continuous":
            StateSpaceKernel(UNSTABLE_A, [[0.0], [1.0]], [[1.0, 0.0]], None, DT, on_unstable="raise")
        else:
            StateSpaceKernel.from_discrete(np.diag([0.5, 1.0]), np.ones((2, 1)), np.ones((1, 2)), None,
                                           DT, on_unstable="raise")


def test_stable_model_does_not_warn():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        StateSpaceKernel(A, B, C, D, DT, on_unstable="warn")


@pytest.mark.parametrize(
    ("u", "words"),
    [
        (np.ones(3), ["u", "(n_inputs,) = (2,)", "(3,)"]),
        (np.ones((2, 1)), ["u", "(2,)", "(2, 1)"]),
        (np.ones((1, 2)), ["u", "(2,)", "(1, 2)"]),
        (1.0, ["u", "(2,)", "()"]),
        ([1.0, np.nan], ["u", "finite", "nan", "[1]"]),
        ([np.inf, 0.0], ["u", "finite", "inf"]),
        (["a", "b"], ["u", "real numbers"]),
        (np.array([1 + 1j, 0]), ["u", "real numbers", "complex"]),
        (None, ["u", "None"]),
    ],
)
def test_bad_u_in_step_and_step_into_leaves_the_state_unchanged(u, words):
    k = kernel()
    k.reset([1.0, 2.0, 3.0])
    for call in (lambda: k.step(u), lambda: k.step_into(u, np.empty(2))):
        with pytest.raises(ValueError) as caught:
            call()
        for word in words:
            assert word in str(caught.value)
    np.testing.assert_array_equal(k.state, [1.0, 2.0, 3.0])


@pytest.mark.parametrize(
    ("y_out", "words"),
    [
        (np.empty(3), ["y_out", "(n_outputs,) = (2,)", "(3,)"]),
        (np.empty((2, 1)), ["y_out", "(2, 1)"]),
        (np.empty(2, dtype=np.float32), ["y_out", "float64", "float32"]),
        (np.empty(2, dtype=np.int64), ["y_out", "float64", "int64"]),
        (np.empty(4)[::2], ["y_out", "non-contiguous"]),
        ([0.0, 0.0], ["y_out", "float64", "list"]),
    ],
)
def test_bad_y_out_is_refused(y_out, words):
    k = kernel()
    with pytest.raises(ValueError) as caught:
        k.step_into(np.ones(2), y_out)
    for word in words:
        assert word in str(caught.value)
    np.testing.assert_array_equal(k.state, np.zeros(3))


def test_read_only_y_out_is_refused():
    y = np.empty(2)
    y.setflags(write=False)
    with pytest.raises(ValueError, match="read-only"):
        kernel().step_into(np.ones(2), y)


@pytest.mark.parametrize(
    ("U", "words"),
    [
        (np.ones((10, 3)), ["U", "(n_steps, n_inputs) = (n_steps, 2)", "(10, 3)"]),
        (np.ones(10), ["U", "(n_steps, 2)", "(10,)"]),
        (np.ones((2, 5, 2)), ["U", "(2, 5, 2)"]),
        (np.where(np.arange(20).reshape(10, 2) == 13, np.nan, 1.0), ["U", "finite", "row 6, column 1"]),
        ([["x", "y"]], ["U", "real numbers"]),
    ],
)
def test_bad_U_in_run_is_refused_before_any_step(U, words):
    k = kernel()
    with pytest.raises(ValueError) as caught:
        k.run(U)
    for word in words:
        assert word in str(caught.value)
    np.testing.assert_array_equal(k.state, np.zeros(3))


@pytest.mark.parametrize(
    ("x0", "words"),
    [
        (np.ones(2), ["(n_states,) = (3,)", "(2,)"]),
        (np.ones((3, 1)), ["(3,)", "(3, 1)"]),
        ([0.0, np.nan, 0.0], ["finite", "nan"]),
    ],
)
def test_bad_state_is_refused(x0, words):
    k = kernel()
    with pytest.raises(ValueError) as caught:
        k.reset(x0)
    assert "x0" in str(caught.value)
    with pytest.raises(ValueError) as caught_state:
        k.state = x0
    assert "state" in str(caught_state.value)
    for word in words:
        assert word in str(caught.value) and word in str(caught_state.value)
    np.testing.assert_array_equal(k.state, np.zeros(3))


def test_properties_are_read_only():
    k = kernel()
    for name in ("Ad", "n_states", "dt", "method", "spectral_radius", "modal"):
        with pytest.raises(AttributeError):
            setattr(k, name, 1)
