"""Hysteretic storey springs: linear, bilinear (kinematic hardening) and Bouc-Wen.

A :class:`HystereticSprings` object holds ``n`` springs (one per storey / the
equipment) and their committed state. Each Newton iteration calls
:meth:`HystereticSprings.trial` with the trial spring deformations (storey drifts,
[m]) and gets the spring forces [N] and tangent stiffnesses [N/m]; once a time step
has converged :meth:`HystereticSprings.commit` makes the trial state the new
committed one. Everything works on preallocated arrays, so a step allocates nothing
beyond numpy's small temporaries.

Yield displacements
-------------------
When ``NonlinearSpec.yield_displacements`` is empty they are derived from the
steel's yield strain by :func:`yield_drifts_from_strain`: a storey's columns are
taken as fixed-fixed (double curvature), end moment ``M = 6 E I d / h^2``, so the
extreme-fibre strain is ``eps = M c / (E I) = 6 c d / h^2`` and the yield drift is
``d_y = eps_y h^2 / (6 c)``; the equipment is a cantilever pipe, ``M = 3 E I d / h^2``
and ``d_y = eps_y h^2 / (3 c)``. ``c`` is the section's half depth, which the paper
does not give: assumed :data:`ASSUMED_STOREY_HALF_DEPTH` (an H100-class column of the
1/5-scale frame) and :data:`ASSUMED_EQUIPMENT_HALF_DEPTH` (a 60 mm pipe). For the
paper's frame this gives about 2.2 mm per storey and 6 mm for the equipment.
"""

from __future__ import annotations

import numpy as np

from rtdsst.errors import ModelError

#: Assumed half depth of the frame's H-section columns [m] (not given by the paper).
ASSUMED_STOREY_HALF_DEPTH = 0.05
#: Assumed half diameter of the equipment's steel pipe [m] (not given by the paper).
ASSUMED_EQUIPMENT_HALF_DEPTH = 0.03

MODELS = ("linear", "bilinear", "bouc-wen")


def yield_drifts_from_strain(
    yield_strains,
    storey_heights,
    *,
    cantilever_last: bool = True,
    cantilevers=None,
    storey_half_depth: float = ASSUMED_STOREY_HALF_DEPTH,
    equipment_half_depth: float = ASSUMED_EQUIPMENT_HALF_DEPTH,
) -> np.ndarray:
    """Yield drift [m] of each spring from the steel's yield strain (see module doc).

    Parameters
    ----------
    yield_strains : array_like (n,)
        fy / E of each DOF's member [-].
    storey_heights : array_like (n,)
        Clear height of each spring (storey height, equipment height) [m].
    cantilever_last : bool
        The last spring is the equipment, a cantilever (``d_y = eps h^2 / 3c``).
    cantilevers : array_like of int, optional
        Instead of ``cantilever_last``: the 0-based springs that are equipment cantilevers
        (:attr:`rtdsst.models.es.ESModel.equipment_dofs`).
    """
    eps = np.asarray(yield_strains, dtype=float)
    h = np.asarray(storey_heights, dtype=float)
    if eps.shape != h.shape or np.any(eps <= 0) or np.any(h <= 0):
        raise ModelError("yield strains and storey heights must be positive and one per spring")
    d_y = eps * h**2 / (6.0 * storey_half_depth)
    if cantilevers is None:
        cantilevers = [h.size - 1] if cantilever_last else []
    for i in cantilevers:
        d_y[i] = eps[i] * h[i] ** 2 / (3.0 * equipment_half_depth)
    return d_y


class HystereticSprings:
    """``n`` independent springs with a shared hysteresis law.

    Parameters
    ----------
    stiffness : array_like (n,)
        Initial (elastic) stiffness k0 of each spring [N/m].
    yield_displacement : array_like (n,)
        Yield deformation d_y [m] (ignored by ``"linear"``).
    model : {"linear", "bilinear", "bouc-wen"}
    post_yield_ratio : float
        alpha: post-yield stiffness / k0.
    bw_n, bw_beta, bw_gamma : float
        Bouc-Wen shape parameters (A = 1): ``dz/dd = (1 - |z|^n (beta sgn(dd z) + gamma)) / d_y``.

    Notes
    -----
    Bilinear: kinematic hardening, force bounded by ``alpha k0 d +- (1 - alpha) k0 d_y``
    (exact return mapping). Bouc-Wen: ``f = alpha k0 d + (1 - alpha) k0 d_y z``, z updated
    by backward Euler over the step's deformation increment (scalar Newton per spring),
    with the consistent tangent.
    """

    def __init__(
        self,
        stiffness,
        yield_displacement=None,
        *,
        model: str = "linear",
        post_yield_ratio: float = 0.05,
        bw_n: float = 2.0,
        bw_beta: float = 0.5,
        bw_gamma: float = 0.5,
    ) -> None:
        if model not in MODELS:
            raise ModelError(f"hysteresis model {model!r} unknown; expected one of {', '.join(MODELS)}")
        self.k0 = np.array(stiffness, dtype=float)
        n = self.k0.size
        if model != "linear":
            if yield_displacement is None:
                raise ModelError(f"hysteresis model {model!r} needs yield displacements")
            self.d_y = np.array(yield_displacement, dtype=float)
            if self.d_y.shape != (n,) or np.any(~(self.d_y > 0)):
                raise ModelError(f"yield displacements must be {n} positive values [m], got {yield_displacement!r}")
        else:
            self.d_y = np.full(n, np.inf)
        if not 0.0 <= post_yield_ratio < 1.0:
            raise ModelError(f"post-yield ratio must be in [0, 1), got {post_yield_ratio}")
        if model == "bouc-wen" and bw_beta + bw_gamma <= 0:
            raise ModelError("Bouc-Wen needs beta + gamma > 0 (a bounded hysteretic variable)")
        self.model = model
        self.alpha = float(post_yield_ratio)
        self.bw_n, self.bw_beta, self.bw_gamma = float(bw_n), float(bw_beta), float(bw_gamma)
        self.n = n
        # committed and trial state
        self.d = np.zeros(n)
        self.f = np.zeros(n)
        self.z = np.zeros(n)
        self.d_trial = np.zeros(n)
        self.f_trial = np.zeros(n)
        self.z_trial = np.zeros(n)
        self.k_trial = self.k0.copy()

    @property
    def is_linear(self) -> bool:
        return self.model == "linear"

    def reset(self) -> None:
        """Back to the virgin, unloaded state."""
        for a in (self.d, self.f, self.z, self.d_trial, self.f_trial, self.z_trial):
            a.fill(0.0)
        self.k_trial[:] = self.k0

    def trial(self, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Forces [N] and tangents [N/m] at trial deformations ``d`` [m] from the committed state.

        The returned arrays are internal buffers, valid until the next call.
        """
        self.d_trial[:] = d
        if self.model == "linear":
            np.multiply(self.k0, d, out=self.f_trial)
        elif self.model == "bilinear":
            self._bilinear(d)
        else:
            self._bouc_wen(d)
        return self.f_trial, self.k_trial

    def commit(self) -> None:
        """Accept the last trial state."""
        self.d[:] = self.d_trial
        self.f[:] = self.f_trial
        self.z[:] = self.z_trial

    # --- laws -------------------------------------------------------------------------
    def _bilinear(self, d: np.ndarray) -> None:
        k0, a = self.k0, self.alpha
        f_tr = self.f + k0 * (d - self.d)
        half_band = (1.0 - a) * k0 * self.d_y
        back = a * k0 * d
        upper, lower = back + half_band, back - half_band
        np.clip(f_tr, lower, upper, out=self.f_trial)
        yielding = (f_tr > upper) | (f_tr < lower)
        self.k_trial[:] = np.where(yielding, a * k0, k0)

    def _bouc_wen(self, d: np.ndarray) -> None:
        n, beta, gamma = self.bw_n, self.bw_beta, self.bw_gamma
        dd = (d - self.d) / self.d_y
        z = self.z.copy()
        # Backward Euler: g(z) = z - z0 - dd * (1 - |z|^n (beta s + gamma)) = 0, s = sgn(dd z).
        for _ in range(50):
            s = np.sign(dd * z)
            absz = np.abs(z)
            phi = 1.0 - absz**n * (beta * s + gamma)
            dphi = -n * absz ** (n - 1.0) * np.sign(z) * (beta * s + gamma)
            g = z - self.z - dd * phi
            dg = 1.0 - dd * dphi
            step = g / dg
            z -= step
            if np.all(np.abs(step) < 1e-13):
                break
        s = np.sign(dd * z)
        absz = np.abs(z)
        phi = 1.0 - absz**n * (beta * s + gamma)
        dphi = -n * absz ** (n - 1.0) * np.sign(z) * (beta * s + gamma)
        dz_dd = phi / (self.d_y * (1.0 - dd * dphi))
        self.z_trial[:] = z
        k0, a = self.k0, self.alpha
        self.f_trial[:] = a * k0 * d + (1.0 - a) * k0 * self.d_y * z
        self.k_trial[:] = a * k0 + (1.0 - a) * k0 * self.d_y * dz_dd
