"""Exact zero-order-hold discretisation of a SISO state-space model, as a stepping block."""

from __future__ import annotations

import numpy as np

from rtdsst.errors import ModelError
from rtdsst.lti import discretize


def zoh_matrices(a, b, c, d, dt: float):
    """ZOH-discretised (Phi, Gamma, C, D) (:func:`rtdsst.lti.discretize`)."""
    if not (np.isfinite(dt) and dt > 0.0):
        raise ModelError(f"sample time dt must be a positive number of seconds, got {dt!r}")
    return discretize(a, b, c, d, dt, "zoh")


class ZohBlock:
    """x[k+1] = Phi x[k] + Gamma u[k]; ``step(u)`` returns y[k+1] = C x[k+1] + D u[k].

    The input is held over the sample (ZOH) and the output is the one at the *end* of the
    sample: the value a sensor sampled at t[k+1] reads. Exact for held inputs.
    ``step`` allocates no arrays: it is one call of the C++ state-space kernel, whose
    outputs are folded so that they read the advanced state (C Phi, C Gamma + D).

    Parameters
    ----------
    a, b, c, d : array_like
        Continuous state-space matrices of a SISO system.
    dt : float
        Sample time [s].
    state_gains : array_like, optional
        Rows G (shape (m, n)) whose products G x[k+1] with the advanced state are
        wanted after every step (:attr:`state_outputs`), e.g. a state-feedback gain:
        computed in the same kernel call, no state read back to Python.
    """

    def __init__(self, a, b, c, d, dt: float, state_gains=None) -> None:
        from rtdsst.kernel import StateSpaceKernel

        phi, gamma, cd, dd = zoh_matrices(a, b, c, d, dt)
        self.dt = float(dt)
        self._phi = np.ascontiguousarray(phi)
        self._gamma = np.ascontiguousarray(gamma[:, 0])
        self._c = np.ascontiguousarray(cd[0])
        for m in (self._phi, self._gamma, self._c):
            m.setflags(write=False)
        n = self._phi.shape[0]
        gains = np.zeros((0, n)) if state_gains is None else np.atleast_2d(np.asarray(state_gains, dtype=np.float64))
        if gains.shape[1] != n or not np.all(np.isfinite(gains)):
            raise ModelError(f"ZohBlock state_gains: expected finite rows of {n} values, got shape {gains.shape}")
        rows = np.vstack([self._c[None, :], gains])
        out_c = rows @ self._phi
        out_d = (rows @ self._gamma)[:, None]
        out_d[0, 0] += dd[0, 0]  # the direct feedthrough D
        self._kernel = StateSpaceKernel.from_discrete(self._phi, self._gamma[:, None], out_c, out_d, self.dt,
                                                      on_unstable="warn")
        self._u = np.zeros(1)
        self._out = np.zeros(rows.shape[0])
        self._gain_view = self._out[1:].view()
        self._gain_view.setflags(write=False)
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
        """A read-only copy of the current state x[k] (not for the real-time step)."""
        x = self._kernel.state
        x.setflags(write=False)
        return x

    @property
    def state_outputs(self) -> np.ndarray:
        """Read-only view: G x[k] for the ``state_gains`` rows (zeros after reset)."""
        return self._gain_view

    @property
    def output(self) -> float:
        """The last output returned by :meth:`step` (0 after reset)."""
        return self._y

    def reset(self) -> None:
        self._kernel.reset()
        self._out.fill(0.0)
        self._y = 0.0

    def free_response(self) -> float:
        """C Phi x[k]: the next output if the input were zero (allocates; not for the real-time step)."""
        return float(self._c @ (self._phi @ self._kernel.state))

    def step(self, u: float) -> float:
        self._u[0] = u
        self._kernel.step_into(self._u, self._out)
        self._y = self._out.item(0)
        return self._y
