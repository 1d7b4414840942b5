"""Foundation transfer functions: full sparse model vs a reduced basis (frequency domain).

With u relative to the bedrock, ``(K + i w C - w^2 M) U = -M iota A_g``; the absolute
acceleration of DOF d per unit ground acceleration is ``1 - w^2 U_d / A_g`` (d an x
translation DOF, e.g. dof_h). The reduced model uses ``u = Phi q`` with the projected
matrices. Used to show what a reduction is worth.

The soil meets the ES only through the foundation's translation and rocking, so the
2 x 3 *interface transfer matrix* ``G(w) = S Z(w)^-1 [-M iota, e_h, e_phi]`` (rows
u_h, phi; S picks dof_h and dof_phi) holds everything the coupled ESS response needs:
:func:`coupled_foundation_transfer` closes the loop with the 5-DOF ES analytically.
"""

from __future__ import annotations

import numpy as np

from rtdsst.models.soil_model import Progress, SoilModel

#: Frequency bands [Hz] the reduction is judged in (the foundation's response lies mostly below 15 Hz).
BANDS_HZ = ((0.0, 5.0), (5.0, 10.0), (10.0, 15.0))


def _loads(model: SoilModel, n: int) -> np.ndarray:
    L = np.zeros((n, 3))
    L[:, 0] = -(model.M @ model.iota)
    L[model.dof_h, 1] = 1.0
    L[model.dof_phi, 2] = 1.0
    return L


def full_interface_transfer(model: SoilModel, frequencies_hz, *, progress: Progress | None = None) -> np.ndarray:
    """G(w) of the full sparse model, complex (n_freq, 2, 3): rows (u_h, phi), columns the loads
    (-M iota per unit ground acceleration, unit force at dof_h, unit moment at dof_phi).

    One sparse factorisation per frequency (:func:`rtdsst.models.ritz.factorize_dynamic`).
    """
    from rtdsst.models.ritz import factorize_dynamic

    report = progress or (lambda stage, fraction: None)
    L = _loads(model, model.n_dofs)
    out = np.empty((len(frequencies_hz), 2, 3), dtype=complex)
    for k, f in enumerate(frequencies_hz):
        X = factorize_dynamic(model, f)(L)
        out[k] = X[[model.dof_h, model.dof_phi]]
        report("full transfer function", (k + 1) / len(frequencies_hz))
    return out


def reduced_interface_transfer(model: SoilModel, Phi: np.ndarray, frequencies_hz) -> np.ndarray:
    """G(w) of the model reduced on ``Phi`` (any basis: Ritz vectors or exact modes)."""
    Kr = Phi.T @ (model.K @ Phi)
    Mr = Phi.T @ (model.M @ Phi)
    Cr = Phi.T @ (model.C @ Phi)
    Lr = Phi.T @ _loads(model, model.n_dofs)
    S = Phi[[model.dof_h, model.dof_phi]]
    out = np.empty((len(frequencies_hz), 2, 3), dtype=complex)
    for k, f in enumerate(frequencies_hz):
        w = 2.0 * np.pi * f
        out[k] = S @ np.linalg.solve(Kr - w * w * Mr + 1j * w * Cr, Lr)
    return out


def foundation_transfer(G: np.ndarray, frequencies_hz) -> np.ndarray:
    """Soil alone: absolute foundation acceleration per unit ground acceleration, ``1 - w^2 G[0, 0]``."""
    w2 = (2.0 * np.pi * np.asarray(frequencies_hz, dtype=float)) ** 2
    return 1.0 - w2 * G[:, 0, 0]


def coupled_foundation_transfer(G: np.ndarray, frequencies_hz, es) -> np.ndarray:
    """Soil + ES (eq. [5], rocking base): absolute foundation acceleration per unit ground acceleration.

    Unknowns ``u = (u_h, phi)`` and the ES DOFs ``q`` (relative to its base); with
    ``R = [1, h]`` (ES DOFs x 2) the ES's absolute inertia forces ``f = m (1 - w^2 (R u + q))``
    load the foundation with ``F = -R^T f``, ``u = G_g + G_F F`` and
    ``(K_s + i w C_s - w^2 M_s) q = -m (1 - w^2 R u)``.
    """
    ms, h = np.asarray(es.masses, dtype=float), np.asarray(es.heights, dtype=float)
    ns = ms.size
    R = np.column_stack([np.ones(ns), h])
    D = R.T * ms
    out = np.empty(len(frequencies_hz), dtype=complex)
    for k, f in enumerate(frequencies_hz):
        w = 2.0 * np.pi * f
        gg, GF = G[k][:, 0], G[k][:, 1:]
        A = np.zeros((2 + ns, 2 + ns), dtype=complex)
        b = np.zeros(2 + ns, dtype=complex)
        A[:2, :2] = np.eye(2) - w * w * GF @ D @ R
        A[:2, 2:] = -w * w * GF @ D
        b[:2] = gg - GF @ D @ np.ones(ns)
        A[2:, :2] = -w * w * (ms[:, None] * R)
        A[2:, 2:] = np.asarray(es.K) + 1j * w * np.asarray(es.C) - w * w * np.asarray(es.M)
        b[2:] = -ms
        out[k] = 1.0 - w * w * np.linalg.solve(A, b)[0]
    return out


def full_transfer(model: SoilModel, frequencies_hz: np.ndarray, dof: int | None = None, *,
                  progress: Progress | None = None) -> np.ndarray:
    """Absolute acceleration at ``dof`` (default dof_h) per unit x ground acceleration, full model.

    One sparse factorisation per frequency (:func:`rtdsst.models.ritz.factorize_dynamic`:
    the real equivalent of the complex system, in the model's fill-reducing order).
    """
    from rtdsst.models.ritz import factorize_dynamic

    dof = model.dof_h if dof is None else dof
    report = progress or (lambda stage, fraction: None)
    rhs = -(model.M @ model.iota)
    out = np.empty(len(frequencies_hz), dtype=complex)
    for k, f in enumerate(frequencies_hz):
        w = 2.0 * np.pi * f
        out[k] = 1.0 - w * w * factorize_dynamic(model, f)(rhs)[dof]
        report("full transfer function", (k + 1) / len(frequencies_hz))
    return out


def reduced_transfer(model: SoilModel, Phi: np.ndarray, frequencies_hz: np.ndarray,
                     dof: int | None = None) -> np.ndarray:
    """The same transfer function with ``u = Phi q`` (any basis: Ritz vectors or exact modes)."""
    dof = model.dof_h if dof is None else dof
    Kr = Phi.T @ (model.K @ Phi)
    Mr = Phi.T @ (model.M @ Phi)
    Cr = Phi.T @ (model.C @ Phi)
    load = -(Phi.T @ (model.M @ model.iota))
    out = np.empty(len(frequencies_hz), dtype=complex)
    for k, f in enumerate(frequencies_hz):
        w = 2.0 * np.pi * f
        q = np.linalg.solve(Kr - w * w * Mr + 1j * w * Cr, load)
        out[k] = 1.0 - w * w * (Phi[dof] @ q)
    return out


def transfer_error(reference: np.ndarray, approximation: np.ndarray) -> dict[str, float]:
    """Errors of a transfer function: largest |difference| relative to the largest |reference|,
    and the largest relative error of the magnitude at any frequency."""
    diff = np.abs(approximation - reference)
    return {
        "max_abs_rel_to_peak": float(diff.max() / np.abs(reference).max()),
        "max_rel_magnitude": float(np.max(np.abs(np.abs(approximation) - np.abs(reference)) / np.abs(reference))),
    }


def band_errors(frequencies_hz, reference: np.ndarray, approximation: np.ndarray,
                bands=BANDS_HZ) -> dict[str, float]:
    """Per band ``(lo, hi]``: the largest complex relative error ``|H_r - H| / |H|`` [-]."""
    f = np.asarray(frequencies_hz, dtype=float)
    rel = np.abs(approximation - reference) / np.abs(reference)
    out = {}
    for lo, hi in bands:
        sel = (f > lo) & (f <= hi)
        out[f"{lo:g}-{hi:g} Hz"] = float(rel[sel].max()) if np.any(sel) else float("nan")
    return out
