"""The soil substructure stepped with a first-order hold and a predicted reference.

Why not the plain ZOH kernel in the loop: holding ug and (V, M) over a sample delays
them by half a sample, and forming the reference for t_k while the table realises it
over [t_k, t_(k+1)) delays the specimen by one more sample. Both are first-order
errors in dt (measured: 4.6 % NRMS on the equipment top at 1 kHz with an *ideal*
table, 1.2 % at 4 kHz). Here:

* the state is advanced with the exact first-order hold of the continuous model [10]
  (inputs linear over the sample, as the ground motion and the specimen's forces are);
* at step k the interface load of t_k is known (measurement k-1); that of t_(k+1) is
  extrapolated linearly, and the state is corrected exactly once it is measured
  (the hold is linear in the end-of-sample input);
* the reference is the equivalent acceleration predicted ``lead`` samples ahead
  (ug is known in advance), so that the table, which needs one sample plus the residual
  delay of its compensation, realises it at the right time.

Only the feedthrough of the extrapolated load into the predicted output is approximate
(second order in the lead time for a smooth load).
"""

from __future__ import annotations

import numpy as np
import scipy.linalg

from rtdsst.errors import ModelError


def foh_matrices(a, b, dt: float):
    """(Phi, Gamma0, Gamma1): x(k+1) = Phi x(k) + Gamma0 u(k) + Gamma1 u(k+1) for u linear over dt."""
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    n, m = b.shape
    big = np.zeros((n + 2 * m, n + 2 * m))
    big[:n, :n] = a
    big[:n, n : n + m] = b
    big[n : n + m, n + m :] = np.eye(m) / dt
    e = scipy.linalg.expm(big * dt)
    phi, g_a, g_b = e[:n, :n], e[:n, n : n + m], e[:n, n + m :]
    return phi, g_a - g_b, g_b


def absolute_interface(state_space):
    """The soil [10] re-written for the *absolute* inertia forces of the ES.

    Inputs ``[ug, V_abs, M_abs]`` with V_abs = sum m_i a_i, M_abs = sum m_i h_i a_i
    (absolute floor accelerations). The rigid-body part of the relative load,
    P (ug e1 + y) with P = [[m, S1], [S1, S1^2/m]] (the load of an ES that moves with
    the equivalent translation, [9]), is moved inside the model exactly, so for the
    test with a perfect table the two forms are the same system. Returns (A, B, C, D).
    """
    ss = state_space
    m, h = np.asarray(ss.masses, float), np.asarray(ss.heights, float)
    mt, s1 = float(m.sum()), float(m @ h)
    P = np.array([[mt, s1], [s1, s1 * s1 / mt]])
    A, B, C, D = (np.asarray(x, float) for x in (ss.A, ss.B, ss.C, ss.D))
    Bg, Bw, Dg, Dw = B[:, :1], B[:, 1:], D[:, :1], D[:, 1:]
    e1 = np.array([[1.0], [0.0]])
    N = np.linalg.inv(np.eye(2) + Dw @ P)
    C2, Dg2, Dw2 = N @ C, N @ (Dg - Dw @ P @ e1), N @ Dw
    A2 = A - Bw @ P @ C2
    Bg2 = Bg - Bw @ P @ e1 - Bw @ P @ Dg2
    Bw2 = Bw - Bw @ P @ Dw2
    return A2, np.hstack([Bg2, Bw2]), C2, np.hstack([Dg2, Dw2])


class FohSoil:
    """FOH soil stepper with exact state correction and an L-sample predicted output.

    Parameters
    ----------
    a, b, c, d : array_like
        Continuous soil model, u = [ug, V, M], y = [uh_ddot, uphi_ddot].
    dt : float
        Sample time [s].
    ground_acceleration : array_like
        ug(k dt) [m/s^2] for the whole test (the prediction reads ahead).
    lead : int
        Samples ahead of t_k at which :meth:`step` returns the output (>= 0; 0 returns
        y(t_k) with the measured load, no prediction).
    """

    def __init__(self, a, b, c, d, dt: float, ground_acceleration, lead: int = 1) -> None:
        if int(lead) != lead or lead < 0:
            raise ModelError(f"soil prediction: lead must be a whole number of samples >= 0, got {lead!r}")
        self.lead = int(lead)
        self.phi, self.g0, self.g1 = (np.ascontiguousarray(x) for x in foh_matrices(a, b, dt))
        self.c, self.d = np.asarray(c, float), np.asarray(d, float)
        ug = np.asarray(ground_acceleration, float)
        pad = np.full(self.lead + 1, ug[-1] if ug.size else 0.0)
        self._ug = np.concatenate([ug, pad])
        self.n = self.phi.shape[0]
        self.reset()

    def reset(self) -> None:
        self._x = np.zeros(self.n)  # state at t_k, computed with the predicted u(k)
        self._u_pred = np.zeros(3)  # the u(k) used for it
        self._w_prev = np.zeros(2)

    def step(self, k: int, w) -> np.ndarray:
        """Interface load w = [V, M] at t_k -> output y predicted at t_(k+lead)."""
        w = np.asarray(w, float)
        u_k = np.array([self._ug[k], w[0], w[1]])
        # exact correction of x(k): it was advanced with the predicted u(k)
        self._x += self.g1 @ (u_k - self._u_pred)
        slope = w - self._w_prev
        self._w_prev = w
        if self.lead == 0:
            y = self.c @ self._x + self.d @ u_k
            u_next = np.array([self._ug[k + 1], *(w + slope)])
            self._x = self.phi @ self._x + self.g0 @ u_k + self.g1 @ u_next
            self._u_pred = u_next
            return y
        x, u = self._x, u_k
        for j in range(1, self.lead + 1):
            u_next = np.array([self._ug[k + j], *(w + j * slope)])
            x = self.phi @ x + self.g0 @ u + self.g1 @ u_next
            if j == 1:
                self._x, self._u_pred = x, u_next
            u = u_next
        return self.c @ x + self.d @ u
