"""The predictive FOH soil stepper runs on the C++ kernel and matches independent references."""

from __future__ import annotations

import numpy as np
import scipy.signal

from rtdsst.bridge.wire import measurement_row
from rtdsst.loop.soil_foh import FohSoil, continued, extrapolation_weights

#: Where each quantity sits in a measurement row of the paper's specimen.
ROW = measurement_row()


def _random_soil(rng, n_modes=4):
    """A small stable mass-spring-damper chain in state space with u = [ug, V, M], y (2)."""
    w = np.sort(rng.uniform(2 * np.pi * 1.0, 2 * np.pi * 20.0, n_modes))
    zeta = rng.uniform(0.02, 0.1, n_modes)
    A = np.zeros((2 * n_modes, 2 * n_modes))
    A[:n_modes, n_modes:] = np.eye(n_modes)
    A[n_modes:, :n_modes] = -np.diag(w**2)
    A[n_modes:, n_modes:] = -np.diag(2 * zeta * w)
    B = np.vstack([np.zeros((n_modes, 3)), rng.normal(size=(n_modes, 3))])
    C = rng.normal(size=(2, 2 * n_modes))
    D = rng.normal(size=(2, 3)) * 0.1
    return A, B, C, D


def test_kernel_path_equals_the_plain_numpy_step():
    rng = np.random.default_rng(3)
    A, B, C, D = _random_soil(rng)
    dt, n = 1e-3, 400
    ug = rng.normal(size=n)
    for lead in (0, 1, 2, 3):
        soil = FohSoil(A, B, C, D, dt, ug, lead=lead)
        z = np.zeros(soil.n_states)
        pad = continued(ug, soil.n_ahead + 1)
        for k in range(n - 1):
            w = rng.normal(size=2) * 100.0
            y_kernel = soil.step(k, w).copy()
            v = np.concatenate([pad[k : k + soil.n_ahead + 1], w])
            z, y_ref = soil._reference_step(z, v)
            np.testing.assert_allclose(y_kernel, y_ref, rtol=1e-10, atol=1e-10 * np.abs(y_ref).max())


def test_lead_zero_equals_lsim_with_linear_inputs():
    # With lead 0 the output at t_k uses the measured load of t_k and the state is corrected
    # exactly, so y(t_k) is the continuous response to inputs linear between samples,
    # which is what scipy.signal.lsim integrates.
    rng = np.random.default_rng(5)
    A, B, C, D = _random_soil(rng)
    dt, n = 1e-3, 1500
    t = np.arange(n) * dt
    u = np.column_stack([np.sin(2 * np.pi * 3 * t), 50 * np.cos(2 * np.pi * 5 * t), 20 * np.sin(2 * np.pi * 7 * t + 1)])
    u[0] = 0.0  # start at rest with zero input, as the loop does
    soil = FohSoil(A, B, C, D, dt, u[:, 0], lead=0)
    y = np.array([soil.step(k, u[k, 1:]).copy() for k in range(n - 1)])
    _, y_ref, _ = scipy.signal.lsim((A, B, C, D), u, t, interp=True)
    np.testing.assert_allclose(y, y_ref[: n - 1], atol=1e-8 * np.abs(y_ref).max())


def test_reset_returns_to_rest():
    rng = np.random.default_rng(7)
    A, B, C, D = _random_soil(rng)
    ug = rng.normal(size=50)
    soil = FohSoil(A, B, C, D, 1e-3, ug, lead=2)
    first = [soil.step(k, (1.0, 2.0)).copy() for k in range(20)]
    soil.reset()
    again = [soil.step(k, (1.0, 2.0)).copy() for k in range(20)]
    np.testing.assert_array_equal(first, again)


#: The paper's storey masses [kg] and heights [m] (the wire layout's five floors).
FLOOR_MASSES, FLOOR_HEIGHTS = [1700.0, 1700.0, 1700.0, 1540.0, 90.0], [0.55, 1.15, 1.75, 2.35, 2.95]


def random_loop_soil(rng, n_steps: int, n_states: int = 6):
    """A stable random soil (a, b, c, d) with inputs (ug, V, M) and a ground motion of ``n_steps``."""
    a = -np.diag(rng.uniform(5, 50, n_states)) + 0.3 * rng.standard_normal((n_states, n_states))
    b, c, d = rng.standard_normal((n_states, 3)), rng.standard_normal((2, n_states)), 1e-3 * rng.standard_normal((2, 3))
    return a, b, c, d, rng.standard_normal(n_steps)


def test_the_loop_step_from_the_measurement_equals_interface_load_and_stepper():
    """PredictiveSoilBlock.step_measured (one composed kernel) = interface_load + step + a_table."""
    from rtdsst.loop.blocks import I_REF_A_TABLE, N_REFERENCE, PredictiveSoilBlock

    rng = np.random.default_rng(4)
    n = 400
    a, b, c, d, ug = random_loop_soil(rng, n)
    masses, heights = FLOOR_MASSES, FLOOR_HEIGHTS
    blocks = [PredictiveSoilBlock(FohSoil(a, b, c, d, 1e-3, ug, lead=lead), ug, masses, heights)
              for lead in (0, 1, 2, 3) for _twice in range(2)]
    meas = rng.standard_normal((n, ROW.size))
    for composed, plain in zip(blocks[::2], blocks[1::2]):
        composed.reset()
        plain.reset()
        got, want = np.zeros(N_REFERENCE), np.zeros(N_REFERENCE)
        for k in range(n):
            previous = meas[k - 1] if k else None
            composed.step_measured(k, None if previous is None else tuple(previous), got)
            V, M = (0.0, 0.0) if previous is None else plain.interface_load(previous)
            plain.step(k, V, M, want)
            want[I_REF_A_TABLE] = 0.0 if previous is None else previous[0]
            np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12 * max(1.0, np.abs(want).max()))


def test_the_load_extrapolation_is_exact_for_a_parabola_and_quieter_than_the_old_line():
    k = np.arange(-7, 1, dtype=float)[::-1]  # w(k), w(k-1), ..., w(k-7) at k = 0
    parabola = 2.0 - 0.5 * k + 0.25 * k * k
    weights = extrapolation_weights(3)
    np.testing.assert_allclose(weights @ parabola, [2.0 - 0.5 * j + 0.25 * j * j for j in (1, 2, 3)], rtol=1e-12)
    line = extrapolation_weights(2, degree=1, window=2)
    np.testing.assert_allclose(line, [[2.0, -1.0], [3.0, -2.0]], atol=1e-12)  # the straight line through two
    # white-noise gain (norm of the weights): the shipped lead-3 parabola below the old lead-2 line
    assert np.linalg.norm(weights[2]) < np.linalg.norm(line[1])


def test_the_ground_motion_is_continued_smoothly_past_its_end():
    t = np.arange(100) * 1e-3
    ug = np.sin(2 * np.pi * 2.0 * t)
    more = continued(ug, 4)
    exact = np.sin(2 * np.pi * 2.0 * np.arange(104) * 1e-3)
    np.testing.assert_allclose(more[100:], exact[100:], atol=1e-4)
    assert np.max(np.abs(exact[100:] - ug[-1])) > 1e-2  # what holding the last value would miss
    np.testing.assert_array_equal(more[:100], ug)
