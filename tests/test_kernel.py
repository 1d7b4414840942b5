"""StateSpaceKernel against independent references: scipy (cont2discrete + dlsim) and closed forms."""

from __future__ import annotations

import threading

import numpy as np
import pytest
from scipy import signal

from rtdsst.kernel import StateSpaceKernel

RTOL = 1e-10  # required relative error (max-norm over the whole record)


def random_stable_system(n_states, n_inputs, n_outputs, seed, dt=1e-3):
    """Random stable continuous system: damped modes (0.5-80 Hz, 1-20 %) in a random orthogonal basis."""
    rng = np.random.default_rng(seed)
    blocks = np.zeros((n_states, n_states))
    for i in range(0, n_states - 1, 2):
        omega = 2 * np.pi * rng.uniform(0.5, 80.0)
        sigma = -rng.uniform(0.01, 0.2) * omega
        blocks[i : i + 2, i : i + 2] = [[sigma, omega], [-omega, sigma]]
    if n_states % 2:
        blocks[-1, -1] = -rng.uniform(1.0, 100.0)
    basis, _ = np.linalg.qr(rng.standard_normal((n_states, n_states)))
    A = basis @ blocks @ basis.T
    B = rng.standard_normal((n_states, n_inputs))
    C = rng.standard_normal((n_outputs, n_states))
    D = rng.standard_normal((n_outputs, n_inputs))
    return A, B, C, D, dt


def modal_soil_like(n_modes, n_inputs=3, n_outputs=2, seed=0, interleaved=False):
    """Soil-like modal model x = [q; qdot] (or interleaved): 1.8-60 Hz, 5 % damping, dense B, C, D."""
    rng = np.random.default_rng(seed)
    omega = 2 * np.pi * np.linspace(1.83, 60.0, n_modes)
    n = 2 * n_modes
    A = np.zeros((n, n))
    A[:n_modes, n_modes:] = np.eye(n_modes)
    A[n_modes:, :n_modes] = -np.diag(omega**2)
    A[n_modes:, n_modes:] = -np.diag(2 * 0.05 * omega)
    B = rng.standard_normal((n, n_inputs))
    C = rng.standard_normal((n_outputs, n))
    D = rng.standard_normal((n_outputs, n_inputs))
    if interleaved:
        order = np.ravel(np.column_stack([np.arange(n_modes), n_modes + np.arange(n_modes)]))
        A, B, C = A[np.ix_(order, order)], B[order], C[:, order]
    return A, B, C, D


def rel_err(actual, reference):
    return np.max(np.abs(actual - reference)) / np.max(np.abs(reference))


def scipy_reference(A, B, C, D, dt, method, U, x0=None):
    """Outputs and final state x_N from scipy: cont2discrete + dlsim (+ one more state update)."""
    Ad, Bd, Cd, Dd, _ = signal.cont2discrete((A, B, C, D), dt, method=method)
    _, Y, X = signal.dlsim((Ad, Bd, Cd, Dd, dt), U, x0=x0)
    x_final = Ad @ X[-1] + Bd @ U[-1]
    return Y, x_final, (Ad, Bd, Cd, Dd)


CASES = [  # (n_states, n_inputs, n_outputs)
    (2, 1, 1),
    (3, 4, 2),
    (7, 2, 3),
    (20, 3, 2),
    (61, 1, 4),
    (120, 3, 2),
    (240, 4, 1),
]


@pytest.mark.parametrize("method", ["zoh", "foh"])
@pytest.mark.parametrize(("n", "m", "p"), CASES)
def test_matches_cont2discrete_and_dlsim(n, m, p, method):
    A, B, C, D, dt = random_stable_system(n, m, p, seed=n * 10 + m)
    n_steps = 2000 if n <= 120 else 1000  # thousands of steps, still fast
    U = np.random.default_rng(n).standard_normal((n_steps, m))
    Y_ref, x_ref, discrete_ref = scipy_reference(A, B, C, D, dt, method, U)

    kernel = StateSpaceKernel(A, B, C, D, dt, method)

    for name, ref in zip(("Ad", "Bd", "Cd", "Dd"), discrete_ref):
        got = getattr(kernel, name)
        assert got.shape == ref.shape
        assert np.linalg.norm(got - ref) <= 1e-12 * max(np.linalg.norm(ref), 1.0), name
    Y = kernel.run(U)
    assert Y.shape == (n_steps, p)
    assert rel_err(Y, Y_ref) <= RTOL
    assert rel_err(kernel.state, x_ref) <= RTOL
    assert kernel.spectral_radius == pytest.approx(max(abs(np.linalg.eigvals(discrete_ref[0]))), rel=1e-12)
    assert kernel.spectral_radius < 1.0


@pytest.mark.parametrize("method", ["zoh", "foh"])
def test_from_discrete_matches_dlsim_with_initial_state(method):
    A, B, C, D, dt = random_stable_system(9, 2, 3, seed=5, dt=0.002)
    U = np.random.default_rng(1).standard_normal((2000, 2))
    x0 = np.random.default_rng(2).standard_normal(9)
    Y_ref, x_ref, (Ad, Bd, Cd, Dd) = scipy_reference(A, B, C, D, dt, method, U, x0=x0)
    kernel = StateSpaceKernel.from_discrete(Ad, Bd, Cd, Dd, dt)
    kernel.reset(x0)
    assert kernel.method == "discrete"
    assert kernel.dt == dt
    np.testing.assert_array_equal(kernel.Ad, Ad)  # used as given
    assert rel_err(kernel.run(U), Y_ref) <= RTOL
    assert rel_err(kernel.state, x_ref) <= RTOL


def test_zoh_step_response_of_first_order_system_is_exact():
    # x' = a x + b u, y = c x + d u, unit step held: y(t) = c b (e^{at} - 1)/a + d.
    a, b, c, d, dt = -4.0, 2.0, 0.7, 0.2, 0.005
    kernel = StateSpaceKernel([[a]], [[b]], [[c]], [[d]], dt, "zoh")
    t = dt * np.arange(400)
    y = kernel.run(np.ones(400))[:, 0]
    np.testing.assert_allclose(y, c * b * np.expm1(a * t) / a + d, rtol=1e-12, atol=1e-14)


def test_foh_is_exact_for_a_ramp():
    # FOH interpolates linearly, so for u(t) = t the samples of the continuous response are exact:
    # x(t) = (b/alpha) (t - (1 - e^{-alpha t})/alpha), y = c x + d u.
    alpha, b, c, d, dt = 3.0, 2.0, 1.5, -0.4, 0.02
    kernel = StateSpaceKernel([[-alpha]], [[b]], [[c]], [[d]], dt, "foh")
    t = dt * np.arange(300)
    x = b / alpha * (t + np.expm1(-alpha * t) / alpha)
    np.testing.assert_allclose(kernel.run(t[:, None])[:, 0], c * x + d * t, rtol=1e-11, atol=1e-13)


@pytest.mark.parametrize("method", ["zoh", "foh"])
def test_run_equals_repeated_step_and_step_into(method):
    A, B, C, D, dt = random_stable_system(12, 3, 2, seed=3)
    U = np.random.default_rng(4).standard_normal((500, 3))
    by_run = StateSpaceKernel(A, B, C, D, dt, method)
    by_step = StateSpaceKernel(A, B, C, D, dt, method)
    by_step_into = StateSpaceKernel(A, B, C, D, dt, method)
    Y_run = np.vstack([by_run.run(U[:200]), by_run.run(U[200:])])  # split runs continue the state
    Y_step = np.array([by_step.step(u) for u in U])
    y = np.empty(2)
    Y_into = np.empty_like(Y_step)
    for k, u in enumerate(U):
        assert by_step_into.step_into(u, y) is None
        Y_into[k] = y
    np.testing.assert_array_equal(Y_run, Y_step)
    np.testing.assert_array_equal(Y_into, Y_step)
    np.testing.assert_array_equal(by_run.state, by_step.state)


@pytest.mark.parametrize("interleaved", [False, True])
@pytest.mark.parametrize("method", ["zoh", "foh"])
def test_modal_path_matches_dense_path_and_scipy(method, interleaved):
    A, B, C, D = modal_soil_like(30, seed=1, interleaved=interleaved)
    dt = 1e-3
    U = np.random.default_rng(6).standard_normal((3000, 3)) * [1.0, 1e4, 1e4]
    modal = StateSpaceKernel(A, B, C, D, dt, method)
    dense = StateSpaceKernel(A, B, C, D, dt, method, modal=False)
    forced = StateSpaceKernel(A, B, C, D, dt, method, modal=True)
    assert modal.modal and forced.modal and not dense.modal
    Y_modal, Y_dense = modal.run(U), dense.run(U)
    Y_ref, x_ref, _ = scipy_reference(A, B, C, D, dt, method, U)
    assert rel_err(Y_modal, Y_dense) <= 1e-12
    assert rel_err(Y_modal, Y_ref) <= RTOL
    assert rel_err(modal.state, x_ref) <= RTOL
    assert modal.spectral_radius == pytest.approx(dense.spectral_radius, rel=1e-12)
    # The block path keeps the exact zeros of exp(A dt) outside the 2x2 blocks.
    assert np.count_nonzero(modal.Ad) <= 4 * 30


@pytest.mark.parametrize(
    ("n", "m", "p", "method"),
    [(5, 2, 2, "zoh"), (5, 2, 2, "foh"), (20, 3, 2, "foh"), (120, 3, 2, "zoh"), (120, 3, 2, "foh"),
     (240, 1, 4, "zoh")],
)
def test_diagonalized_dense_model_matches_scipy(n, m, p, method):
    A, B, C, D, dt = random_stable_system(n, m, p, seed=n + 100)
    U = np.random.default_rng(n + 1).standard_normal((1500, m))
    x0 = np.random.default_rng(n + 2).standard_normal(n)
    Y_ref, x_ref, (Ad, *_) = scipy_reference(A, B, C, D, dt, method, U, x0=x0)
    kernel = StateSpaceKernel(A, B, C, D, dt, method, diagonalize=True)
    assert kernel.modal and kernel.diagonalized
    assert 1.0 <= kernel.modal_condition < 1e6
    np.testing.assert_allclose(kernel.Ad, Ad, rtol=0, atol=1e-12 * np.abs(Ad).max())  # original coordinates
    kernel.reset(x0)
    np.testing.assert_allclose(kernel.state, x0, rtol=0, atol=1e-13 * np.abs(x0).max())
    assert rel_err(kernel.run(U), Y_ref) <= RTOL
    assert rel_err(kernel.state, x_ref) <= RTOL


def test_diagonalize_leaves_block_diagonal_models_alone():
    A, B, C, D = modal_soil_like(5)
    kernel = StateSpaceKernel(A, B, C, D, 1e-3, diagonalize=True)
    assert kernel.modal and not kernel.diagonalized and kernel.modal_condition == 1.0


def test_dense_model_is_not_modal():
    A, B, C, D, dt = random_stable_system(10, 2, 2, seed=8)
    assert not StateSpaceKernel(A, B, C, D, dt).modal


def test_state_get_set_reset_round_trip():
    A, B, C, D, dt = random_stable_system(6, 2, 2, seed=9)
    kernel = StateSpaceKernel(A, B, C, D, dt)
    assert kernel.n_states == 6 and kernel.n_inputs == 2 and kernel.n_outputs == 2
    np.testing.assert_array_equal(kernel.state, np.zeros(6))
    x = np.arange(6.0)
    kernel.state = x
    np.testing.assert_array_equal(kernel.state, x)
    x[0] = 99.0  # the kernel copied the values in
    assert kernel.state[0] == 0.0
    copy = kernel.state
    copy[1] = 42.0  # and hands out copies
    assert kernel.state[1] == 1.0
    # The output follows the set state: y = Cd x + Dd u.
    u = np.array([0.5, -1.0])
    np.testing.assert_allclose(kernel.step(u), C @ np.arange(6.0) + D @ u, rtol=1e-14)
    kernel.reset([1, 2, 3, 4, 5, 6])  # ints are converted
    np.testing.assert_array_equal(kernel.state, np.arange(1.0, 7.0))
    kernel.reset()
    np.testing.assert_array_equal(kernel.state, np.zeros(6))


def test_matrices_are_read_only_copies():
    A, B, C, D, dt = random_stable_system(4, 1, 1, seed=10)
    kernel = StateSpaceKernel(A, B, C, D, dt)
    for name in ("Ad", "Bd", "Cd", "Dd"):
        matrix = getattr(kernel, name)
        assert matrix.dtype == np.float64 and not matrix.flags.writeable
        with pytest.raises(ValueError):
            matrix[0, 0] = 1.0
    assert kernel.Ad is not kernel.Ad


def test_accepted_input_forms_give_the_same_result():
    A, B, C, D, dt = random_stable_system(5, 3, 2, seed=11)
    U = np.random.default_rng(12).standard_normal((50, 3))
    reference = StateSpaceKernel(A, B, C, D, dt).run(U)
    fortran = np.asfortranarray(U)
    strided = np.repeat(U, 2, axis=1)[:, ::2]  # non-contiguous view
    for variant in (fortran, strided, U.tolist()):
        np.testing.assert_array_equal(StateSpaceKernel(A, B, C, D, dt).run(variant), reference)
    kernel = StateSpaceKernel(A.tolist(), np.asfortranarray(B), C.astype(np.float64), D, dt)
    rows = [kernel.step(list(U[0])), kernel.step(strided[1]), kernel.step(U[2].astype(np.float32))]
    np.testing.assert_array_equal(rows[:2], reference[:2])
    np.testing.assert_allclose(rows[2], StateSpaceKernel(A, B, C, D, dt).run(
        np.vstack([U[:2], U[2].astype(np.float32)]))[2], rtol=0)


def test_single_input_accepts_scalars_and_1d_series():
    kernel = StateSpaceKernel([[-1.0]], [[1.0]], [[1.0]], None, 0.1)
    np.testing.assert_array_equal(kernel.Dd, [[0.0]])  # D=None: no feedthrough
    assert kernel.run(np.ones(5)).shape == (5, 1)
    assert kernel.step(1.0).shape == (1,)


def test_two_instances_in_two_threads_match_serial():
    systems = [random_stable_system(60, 3, 2, seed=s) for s in (21, 22)]
    inputs = [np.random.default_rng(s).standard_normal((20000, 3)) for s in (31, 32)]
    serial = [StateSpaceKernel(*sys_).run(U) for sys_, U in zip(systems, inputs)]

    kernels = [StateSpaceKernel(*sys_) for sys_ in systems]
    results = [None, None]
    stepped = [None, None]
    barrier = threading.Barrier(2)

    def work(i):
        barrier.wait()
        results[i] = kernels[i].run(inputs[i][:15000])  # GIL released here...
        stepped[i] = np.array([kernels[i].step(u) for u in inputs[i][15000:]])  # ...held here

    threads = [threading.Thread(target=work, args=(i,)) for i in range(2)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    for i in range(2):
        np.testing.assert_array_equal(np.vstack([results[i], stepped[i]]), serial[i])


def test_type_stub_matches_the_compiled_module():
    import ast
    from pathlib import Path

    import rtdsst._soil_kernel as compiled

    stub = Path(__file__).resolve().parents[1] / "python" / "rtdsst" / "_soil_kernel.pyi"
    tree = ast.parse(stub.read_text())
    classes = {node.name: node for node in tree.body if isinstance(node, ast.ClassDef)}
    compiled_classes = {name for name, obj in vars(compiled).items() if isinstance(obj, type)}
    assert set(classes) == compiled_classes == {"StateSpaceKernel", "UnstableSystemWarning", "CommandGovernor",
                                                "PlantStep", "HystereticStepper"}
    for name in compiled_classes - {"UnstableSystemWarning"}:
        stub_members = {node.name for node in classes[name].body if isinstance(node, ast.FunctionDef)}
        runtime_members = {m for m in dir(getattr(compiled, name)) if not m.startswith("_")}
        assert stub_members - {"__init__"} == runtime_members, name
