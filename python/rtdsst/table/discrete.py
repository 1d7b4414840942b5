"""Exact zero-order-hold discretisation of a SISO state-space model, as a stepping block."""

from __future__ import annotations

import numpy as np
import scipy.signal

from rtdsst.errors import ModelError


def zoh_matrices(a, b, c, d, dt: float):
    """ZOH-discretised (Phi, Gamma, C, D) via :func:`scipy.signal.cont2discrete`."""
    if not (np.isfinite(dt) and dt > 0.0):
        raise ModelError(f"sample time dt must be a positive number of seconds, got {dt!r}")
    phi, gamma, cd, dd, _ = scipy.signal.cont2discrete((a, b, c, d), dt, method="zoh")
    return phi, gamma, cd, dd


class ZohBlock:
    """x[k+1] = Phi x[k] + Gamma u[k]; ``step(u)`` returns y[k+1] = C x[k+1] + D u[k].

    The input is held over the sample (ZOH) and the output is the one at the *end* of the
    sample: the value a sensor sampled at t[k+1] reads. Exact for held inputs.
    ``step`` allocates no arrays.

    Parameters
    ----------
    a, b, c, d
        Continuous state-space matrices of a SISO system.
    dt
        Sample time [s].
    """

    def __init__(self, a, b, c, d, dt: float) -> None:
        phi, gamma, cd, dd = zoh_matrices(a, b, c, d, dt)
        self.dt = float(dt)
        self._phi = np.ascontiguousarray(phi)
        self._gamma = np.ascontiguousarray(gamma[:, 0])
        self._c = np.ascontiguousarray(cd[0])
        self._d = float(dd[0, 0])
        for m in (self._phi, self._gamma, self._c):
            m.setflags(write=False)
        n = self._phi.shape[0]
        # z = [x; u] so that one matrix-vector product [Phi | Gamma] z advances the state
        self._transition = np.ascontiguousarray(np.hstack([self._phi, self._gamma[:, None]]))
        self._transition.setflags(write=False)
        self._z = np.zeros(n + 1)
        self._x = self._z[:n]
        self._next = np.zeros(n)
        self._n = n
        self._y = 0.0

    @property
    def phi(self) -> np.ndarray:
        return self._phi

    @property
    def gamma(self) -> np.ndarray:
        return self._gamma

    @property
    def c(self) -> np.ndarray:
        return self._c

    @property
    def state(self) -> np.ndarray:
        """Read-only view of the current state."""
        view = self._x.view()
        view.setflags(write=False)
        return view

    @property
    def output(self) -> float:
        """The last output returned by :meth:`step` (0 after reset)."""
        return self._y

    def reset(self) -> None:
        self._z.fill(0.0)
        self._y = 0.0

    def free_response(self) -> float:
        """C Phi x[k]: the next output if the input were zero (allocation-free)."""
        np.dot(self._phi, self._x, out=self._next)
        return float(np.dot(self._c, self._next))

    def step(self, u: float) -> float:
        self._z[self._n] = u
        np.dot(self._transition, self._z, out=self._next)
        np.copyto(self._x, self._next)
        self._y = float(np.dot(self._c, self._x)) + self._d * u
        return self._y
