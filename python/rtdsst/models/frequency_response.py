"""Foundation transfer functions: full sparse model vs a reduced basis (frequency domain).

With u relative to the bedrock, ``(K + i w C - w^2 M) U = -M iota A_g``; the absolute
acceleration of DOF d per unit ground acceleration is ``1 - w^2 U_d / A_g`` (d an x
translation DOF, e.g. dof_h). The reduced model uses ``u = Phi q`` with the projected
matrices. Used to show what a reduction is worth.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as sla

from rtdsst.models.soil_model import Progress, SoilModel


def full_transfer(model: SoilModel, frequencies_hz: np.ndarray, dof: int | None = None, *,
                  progress: Progress | None = None) -> np.ndarray:
    """Absolute acceleration at ``dof`` (default dof_h) per unit x ground acceleration, full model.

    One sparse factorisation per frequency of the real equivalent of the complex system,
    ``[[K - w^2 M, -w C], [w C, K - w^2 M]] [Re U; Im U] = [-M iota; 0]`` (SuperLU is far
    slower on complex matrices), in the model's fill-reducing order with real and
    imaginary parts of each DOF side by side.
    """
    dof = model.dof_h if dof is None else dof
    report = progress or (lambda stage, fraction: None)
    n = model.n_dofs
    p = model.fill_order if model.fill_order is not None else np.arange(n)
    p2 = np.column_stack([p, p + n]).ravel()
    rhs = np.concatenate([-(model.M @ model.iota), np.zeros(n)])[p2]
    out = np.empty(len(frequencies_hz), dtype=complex)
    for k, f in enumerate(frequencies_hz):
        w = 2.0 * np.pi * f
        Ar = model.K - (w * w) * model.M
        Ai = w * model.C
        B = sp.bmat([[Ar, -Ai], [Ai, Ar]], format="csc")[p2][:, p2].tocsc()
        lu = sla.splu(B, permc_spec="NATURAL", diag_pivot_thresh=0.1, options={"SymmetricMode": True})
        x = np.empty(2 * n)
        x[p2] = lu.solve(rhs)
        out[k] = 1.0 - w * w * complex(x[dof], x[n + dof])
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
