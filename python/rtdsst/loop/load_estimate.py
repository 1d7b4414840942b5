"""The interface load the soil receives, estimated from the measured accelerations.

The soil needs the specimen's absolute inertia forces V = sum m_i a_i and
M = sum m_i h_i a_i (docs/fidelity.md §2). Summed from the floor accelerometers, they
carry the sensors' noise, white up to the Nyquist frequency, while the true load is the
specimen's restoring force and has almost nothing above its modes. The soil feeds the
load through to the reference, and a compensator that inverts the table amplifies the
reference ~1e4 above 100 Hz: 0.01 m/s^2 of noise alone saturates the drive
(docs/fidelity.md §4).

A low-pass on the measured load removes that band but delays the load in the band the
test is about, and no causal filter is both flat in phase there and strong enough above
it. So the load is estimated as a **complementary pair**:

    w_hat = w_model + L (w_measured - w_model)

* ``w_model``: (V, M) of the specimen's model (``[structure]``, linear) driven by the
  *measured table acceleration*, stepped with the same first-order hold as the
  emulator's specimen. It has no sensor noise above the specimen's modes (the absolute
  accelerations of a base-excited chain are a state output, with no feedthrough of the
  table acceleration, and roll off above its modes);
* ``L``: a Butterworth low-pass of the *difference* (``loop.load_filter_hz``,
  ``loop.load_filter_order``). Below its cut-off the estimate is the measured load
  (L = 1), above it the model's; the pair always adds up to 1, so a model equal to the
  specimen gives the measured load exactly, with no delay, and a model error enters
  only through 1 - L (its weight: |1 - L| ~ 2 pi f tau at low frequency, tau the
  low-pass's group delay).

Driven open loop, a model that is a little off rings at its own frequencies, and at the
lightly damped modes |1 - L| is large (0.4 at the structure's first mode for 15 Hz): so
the model is **corrected** (``loop.load_correction``, :func:`corrected_specimen_load`) by a
base-velocity input from its low-passed V residual, which makes it follow the measured
specimen at its modes while the noise stays out (docs/fidelity.md §4).

All pieces are linear and time-invariant, so the estimator is one discrete state space
with inputs [a_table, a_1..a_N] (the first N + 1 fields of a measurement), the expected table
acceleration, and outputs
(V, M); :class:`rtdsst.loop.blocks.PredictiveSoilBlock` composes it into its one kernel
call.
"""

from __future__ import annotations

import numpy as np

from rtdsst.loop.stability import DiscreteSystem, parallel
from rtdsst.lti import butterworth_lowpass, tf2ss


def n_inputs(n_dofs: int) -> int:
    """Inputs of an estimator for ``n_dofs`` DOFs: a_table, a_1..a_N (a measurement's first N + 1
    fields), then the table acceleration the soil asked for at that time (its reference of
    ``lead`` samples before)."""
    return int(n_dofs) + 2


def i_expected_input(n_dofs: int) -> int:
    """Index of that expected table acceleration among the inputs (the last)."""
    return int(n_dofs) + 1

#: Low-pass of the model's correction (:func:`corrected_specimen_load`): Butterworth, cut-off [Hz] and order.
#: Above the structure's and the equipment's modes (2.35, 5.12 Hz for the paper's), so the
#: correction follows them; 4th order, so the sensors' noise it lets into the model falls
#: as fast as through L (2nd order: 4 times the drive noise at the loop gain 1;
#: bench/noise_path.py).
CORRECTION_FILTER_HZ = 20.0
CORRECTION_FILTER_ORDER = 4


def load_weights(masses, heights) -> np.ndarray:
    """W (2, n): (V, M) = W a of the absolute floor accelerations a."""
    m = np.asarray(masses, dtype=float)
    return np.vstack([m, m * np.asarray(heights, dtype=float)])


def interpolation(heights, instrumented) -> np.ndarray:
    """P (N, N + 1): every DOF's absolute acceleration from [a_table, a_1..a_N], the instrumented ones only.

    An instrumented DOF is its own reading; another one is interpolated linearly in height
    between the nearest instrumented DOFs below and above it, the table's reading standing
    at height 0 (the ES base), and above the highest one takes its reading. The columns of
    the uninstrumented DOFs are zero: their readings are never used.
    """
    h = np.asarray(heights, dtype=float)
    n = h.size
    inst = sorted(int(i) for i in instrumented)
    knots = sorted([(0.0, 0)] + [(float(h[i]), 1 + i) for i in inst])  # (height, column), the table first
    knot_h = np.array([k[0] for k in knots])
    P = np.zeros((n, n + 1))
    for j in range(n):
        if j in inst:
            P[j, 1 + j] = 1.0
            continue
        above = int(np.searchsorted(knot_h, h[j]))
        if above >= len(knots):  # above the highest accelerometer: its reading
            P[j, knots[-1][1]] = 1.0
            continue
        (h0, c0), (h1, c1) = knots[above - 1], knots[above]
        w = (h[j] - h0) / (h1 - h0)
        P[j, c0] += 1.0 - w
        P[j, c1] += w
    return P


def table_measured(n_dofs: int) -> DiscreteSystem:
    """The measured table acceleration (input 0) as a system of the estimator's inputs."""
    n_in = n_inputs(n_dofs)
    D = np.zeros((1, n_in))
    D[0, 0] = 1.0
    return DiscreteSystem(np.zeros((0, 0)), np.zeros((0, n_in)), np.zeros((1, 0)), D)


def uses_expected(system: DiscreteSystem) -> bool:
    """Whether ``system`` reads the expected table acceleration (its last input, :func:`i_expected_input`)."""
    return bool(np.any(system.B[:, -1]) or np.any(system.D[:, -1]))


def measured_load(masses, heights, instrumented=None, uninstrumented: str = "interpolate",
                  stepper=None) -> DiscreteSystem:
    """The load as measured: (V, M) = W a of the floors' accelerometers.

    ``instrumented``: the 0-based DOFs with an accelerometer (default every DOF: no state).
    The others (``[sensors]``): ``interpolate`` in height (:func:`interpolation`: still no
    state), or ``model``, the absolute accelerations of the linear specimen model
    ``stepper`` (:class:`rtdsst.models.es.ESStepper`) driven by the measured table
    acceleration.
    """
    W = load_weights(masses, heights)
    n = W.shape[1]
    n_in = n_inputs(n)
    inst = tuple(range(n)) if instrumented is None else tuple(int(i) for i in instrumented)
    D = np.zeros((2, n_in))
    if uninstrumented == "interpolate" or len(inst) == n:
        D[:, :n + 1] = W @ interpolation(heights, inst)
        return DiscreteSystem(np.zeros((0, 0)), np.zeros((0, n_in)), np.zeros((2, 0)), D)
    if uninstrumented != "model" or stepper is None:
        raise ValueError(f"uninstrumented DOFs: 'interpolate', or 'model' with the specimen's stepper; "
                         f"got {uninstrumented!r}")
    sensed = np.zeros(n)
    sensed[list(inst)] = 1.0
    D[:, 1:1 + n] = W * sensed
    static = DiscreteSystem(np.zeros((0, 0)), np.zeros((0, n_in)), np.zeros((2, 0)), D)
    modelled = specimen_load(stepper, np.asarray(masses, dtype=float) * (1.0 - sensed), heights, table_measured(n))
    return parallel(static, modelled)


def table_acceleration(filt: DiscreteSystem, n_dofs: int) -> DiscreteSystem:
    """a_hat = a_expected + L (a_measured - a_expected): the table acceleration without its sensor's noise.

    Below the cut-off of ``filt`` (L) the measured table acceleration, above it the one
    the soil asked for (the table realises it on time: the soil's lead is the delay the
    compensator leaves), so that what the table does differently in the band (its
    model error) is kept and the sensor's noise above it is not. ``n_dofs``: the
    specimen's (the estimator's inputs, :func:`n_inputs`).
    """
    Af, Bf, Cf, Df = (np.atleast_2d(m) for m in (filt.A, filt.B, filt.C, filt.D))
    n_in, i_exp = n_inputs(n_dofs), i_expected_input(n_dofs)
    diff = np.zeros((1, n_in))
    diff[0, 0], diff[0, i_exp] = 1.0, -1.0
    expected = np.zeros((1, n_in))
    expected[0, i_exp] = 1.0
    return DiscreteSystem(Af, Bf @ diff, Cf, expected + Df @ diff)


def specimen_load(stepper, masses, heights, table: DiscreteSystem, disturbed: bool = False) -> DiscreteSystem:
    """(V, M) of a linear specimen model driven by the table acceleration ``table`` estimates.

    ``stepper``: a linear :class:`rtdsst.models.es.ESStepper` (its discrete step: inputs
    the table acceleration at the start and at the end of the sample, outputs at the
    end). ``table``: a system from the estimator's inputs to the table acceleration at
    t_k (:func:`table_acceleration`). State [x_table; x_es; a of the previous sample];
    output the model's (V, M) at t_k. ``disturbed``: one more input after the
    estimator's, added to the model's table acceleration (:func:`corrected_specimen_load`).
    """
    Ad, Bd, Cd, Dd = (np.asarray(x, dtype=float) for x in stepper.discrete_matrices())
    n = stepper.model.n_dofs
    W = load_weights(masses, heights)
    c_abs, d_abs = Cd[2 * n : 3 * n], Dd[2 * n : 3 * n]  # absolute accelerations at the end of the sample
    n_est = n_inputs(n)
    n_in = n_est + int(disturbed)
    At, Ct = table.A, table.C
    Bt, Dt = np.zeros((At.shape[0], n_in)), np.zeros((1, n_in))
    Bt[:, :n_est], Dt[:, :n_est] = table.B, table.D
    if disturbed:
        Dt[0, n_est] = 1.0
    nt, ns = At.shape[0], Ad.shape[0]
    # a(t_k) = Ct x_t + Dt v; state [x_t; x_es; a_prev]
    A = np.zeros((nt + ns + 1, nt + ns + 1))
    B = np.zeros((nt + ns + 1, n_in))
    A[:nt, :nt], B[:nt] = At, Bt
    A[nt:nt + ns, :nt] = np.outer(Bd[:, 1], Ct[0])
    A[nt:nt + ns, nt:nt + ns] = Ad
    A[nt:nt + ns, -1] = Bd[:, 0]
    B[nt:nt + ns] = np.outer(Bd[:, 1], Dt[0])
    A[-1, :nt], B[-1] = Ct[0], Dt[0]
    w_end = W @ d_abs[:, 1]  # (V, M) per unit end-of-sample acceleration (the FOH's feedthrough)
    C = np.hstack([np.outer(w_end, Ct[0]), W @ c_abs, (W @ d_abs[:, :1])])
    D = np.outer(w_end, Dt[0])
    return DiscreteSystem(A, B, C, D)


def corrected_specimen_load(stepper, masses, heights, table: DiscreteSystem, gain: float,
                            first_mode_hz: float, filter_hz: float = None, filter_order: int = None) -> DiscreteSystem:
    """The specimen model's (V, M), its table acceleration corrected until its V follows the measured one.

    The model's table acceleration gets d = g (1 - z^-1) F(z) z^-1 (V_measured - V_model):
    the derivative makes the correction a base *velocity*, and the base shear of a passive
    specimen per base velocity is positive real, so the loop stays stable through the
    specimen's lightly damped modes (a correction in acceleration is not: its loop gain
    peaks at each resonance with the phase past -180 degrees). g = ``gain`` /
    (sum m 2 pi ``first_mode_hz`` dt): the loop gain of the rigid specimen is ``gain`` at
    its first mode. F, a Butterworth low-pass (default :data:`CORRECTION_FILTER_HZ`,
    :data:`CORRECTION_FILTER_ORDER`), keeps the sensors' noise out of the correction; z^-1
    keeps the loop free of an algebraic loop. Inputs as the estimator's; output the
    model's (V, M).
    """
    model = specimen_load(stepper, masses, heights, table, disturbed=True)
    W = load_weights(masses, heights)
    dt = float(stepper.dt)
    g = float(gain) / (float(np.sum(masses)) * 2.0 * np.pi * first_mode_hz * dt)
    b, a = butterworth_lowpass(int(filter_order or CORRECTION_FILTER_ORDER), filter_hz or CORRECTION_FILTER_HZ,
                               1.0 / dt)
    b, a = np.convolve(b, [1.0, -1.0]), np.append(a, 0.0)  # the derivative
    Af, Bf, Cf, Df = tf2ss(b, a)
    # F applied to the error of the previous sample: state [x_f; e(k-1)], d = Cc x_c (no feedthrough)
    nf = Af.shape[0]
    Ac = np.block([[Af, Bf], [np.zeros((1, nf + 1))]])
    Bc = np.zeros((nf + 1, 1))
    Bc[-1, 0] = 1.0
    Cc = g * np.hstack([Cf, Df])
    n_est = n_inputs(W.shape[1])
    Bm, Bd_ = model.B[:, :n_est], model.B[:, n_est:]
    Dm, Dd_ = model.D[:, :n_est], model.D[:, n_est:]
    measured_v = np.zeros((1, n_est))
    measured_v[0, 1:1 + W.shape[1]] = W[0]
    # e = V_measured - V_model = measured_v v - (C_m x_m + Dm v + Dd d), d = Cc x_c
    A = np.block([[model.A, Bd_ @ Cc], [-Bc @ model.C[:1], Ac - Bc @ (Dd_[:1] @ Cc)]])
    B = np.vstack([Bm, Bc @ (measured_v - Dm[:1])])
    C = np.hstack([model.C, Dd_ @ Cc])
    return DiscreteSystem(A, B, C, Dm)


def low_pass(cutoff_hz: float, order: int, dt: float) -> DiscreteSystem:
    """The Butterworth low-pass L of the complementary pairs (SISO; the bilinear design)."""
    from rtdsst.loop.load_filter import butterworth

    b, a = butterworth(cutoff_hz, order, dt)
    return DiscreteSystem(*(np.atleast_2d(m) for m in tf2ss(b, a)))


def complementary(model: DiscreteSystem, measured: DiscreteSystem, filt: DiscreteSystem) -> DiscreteSystem:
    """w_hat = w_model + L (w_measured - w_model), L ``filt`` on V and on M (see the module docstring).

    State [x_model; x_measured; x_filter] (``measured`` has a state of its own when the
    uninstrumented DOFs come from the specimen's model, :func:`measured_load`).
    """
    pair = np.eye(2)
    Af, Bf, Cf, Df = (np.kron(pair, np.atleast_2d(m)) for m in (filt.A, filt.B, filt.C, filt.D))
    nm, ns, nf = model.A.shape[0], measured.A.shape[0], Af.shape[0]
    # the filter's input: w_measured - w_model = (Cs x_s + Ds v) - (Cm x_m + Dm v)
    diff_c = np.hstack([-model.C, measured.C])
    diff_d = measured.D - model.D
    A = np.block([[model.A, np.zeros((nm, ns + nf))],
                  [np.zeros((ns, nm)), measured.A, np.zeros((ns, nf))],
                  [Bf @ diff_c, Af]])
    B = np.vstack([model.B, measured.B, Bf @ diff_d])
    C = np.hstack([np.hstack([model.C, np.zeros((2, ns))]) + Df @ diff_c, Cf])
    D = model.D + Df @ diff_d
    return DiscreteSystem(A, B, C, D)


def filtered(measured: DiscreteSystem, filt: DiscreteSystem) -> DiscreteSystem:
    """L w_measured: the measured load through ``filt`` on V and on M (no model)."""
    pair = np.eye(2)
    Af, Bf, Cf, Df = (np.kron(pair, np.atleast_2d(m)) for m in (filt.A, filt.B, filt.C, filt.D))
    ns, nf = measured.A.shape[0], Af.shape[0]
    A = np.block([[measured.A, np.zeros((ns, nf))], [Bf @ measured.C, Af]])
    B = np.vstack([measured.B, Bf @ measured.D])
    return DiscreteSystem(A, B, np.hstack([Df @ measured.C, Cf]), Df @ measured.D)
