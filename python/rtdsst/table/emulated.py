"""The emulated ("true") shaking table that stands in for the lab's hardware.

Per sample: the drive command is limited (:class:`CommandGovernor`), delayed (pure delay,
fractional, exact for the held command), held over the sample and applied to the true
table G_true = G with the emulator's coefficient and gain errors. The platen's true
acceleration, velocity and displacement are integrated exactly (ZOH of G augmented with
two integrators); the sensor reads the end-of-sample acceleration plus Gaussian noise,
quantised.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import scipy.linalg

from rtdsst.errors import ModelError
from rtdsst.table.limits import CommandGovernor
from rtdsst.table.model import TableModel

_NOISE_BLOCK = 4096


def _hold_response(a_aug: np.ndarray, b_aug: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
    """(Phi(t), Gamma(t)) = (e^{A t}, integral_0^t e^{A s} ds B) via one block exponential."""
    n = a_aug.shape[0]
    big = np.zeros((n + 1, n + 1))
    big[:n, :n], big[:n, n] = a_aug, b_aug
    e = scipy.linalg.expm(big * t)
    return e[:n, :n], e[:n, n]


class EmulatedTable:
    """The true table: ``step(command) -> measured acceleration`` [m/s^2].

    Parameters
    ----------
    table : TableSpec or TableModel
        Nominal :class:`rtdsst.config.schema.TableSpec` (or a :class:`TableModel`).
    emulator : EmulatorSpec
        :class:`rtdsst.config.schema.EmulatorSpec`: ``denominator_errors``, ``gain_error``,
        ``delay`` [s], ``noise_rms`` [m/s^2], ``quantization`` [m/s^2], ``seed``,
        ``substeps``.
    limits : LimitsSpec or None
        :class:`rtdsst.config.schema.LimitsSpec` (stroke, velocity, acceleration) or None
        for an unlimited table.
    dt : float
        Control sample time [s].
    substeps : int, optional
        Number of intervals per sample at which the true platen acceleration is also
        reported (``substep_accelerations``, S + 1 values from the sample start to its
        end); default ``emulator.substeps``.

    Notes
    -----
    *Delay*: fractional, not rounded. A delay of (n + f) samples means the held input of
    sample k is the command of k - n - 1 for the first fraction f of the sample and that of
    k - n after it; both pieces are integrated exactly.

    *Timing*: ``step(u_k)`` returns the measurement at the end of sample k, i.e. at
    t_(k+1); the loop feeds it to the compensator at sample k + 1.

    *Limits*: the command is clipped so that the commanded acceleration, velocity and
    displacement stay within limit / ||g_true||_1; since the true motion is g_true applied to
    them, the true platen never exceeds the limits (counters on ``governor``). This block
    always saturates; acting on ``limits.on_limit = "abort"`` (and ``ramp_down``) is the
    caller's job, from ``governor.last_limited`` / ``governor.n_limited``.
    """

    def __init__(self, table, emulator, limits, dt: float, substeps: int | None = None) -> None:
        nominal = table if isinstance(table, TableModel) else TableModel.from_spec(table)
        self.model = nominal.perturbed(tuple(emulator.denominator_errors), float(emulator.gain_error))
        if not (math.isfinite(dt) and dt > 0.0):
            raise ModelError(f"EmulatedTable: dt must be a positive number of seconds, got {dt!r}")
        self.dt = float(dt)
        self.delay = float(emulator.delay)
        if not (math.isfinite(self.delay) and self.delay >= 0.0):
            raise ModelError(f"emulator.delay must be >= 0 s, got {self.delay!r}")
        self.noise_rms = float(emulator.noise_rms)
        self.quantization = float(emulator.quantization)
        self.seed = int(emulator.seed)
        s = int(emulator.substeps if substeps is None else substeps)
        if s < 1:
            raise ModelError(f"EmulatedTable: substeps must be >= 1, got {s}")
        self.substeps = s

        # augmented continuous model: [x; platen velocity; platen displacement]
        a, b, c, d = self.model.state_space()
        n = a.shape[0]
        m = n + 2
        a_aug = np.zeros((m, m))
        a_aug[:n, :n] = a
        a_aug[n, :n] = c[0]
        a_aug[n + 1, n] = 1.0
        b_aug = np.zeros(m)
        b_aug[:n] = b[:, 0]
        b_aug[n] = d[0, 0]
        c_aug = np.zeros(m)
        c_aug[:n] = c[0]
        d_direct = float(d[0, 0])

        whole = int(math.floor(self.delay / self.dt + 1e-9))
        frac = self.delay / self.dt - whole
        if frac < 1e-9:
            frac = 0.0
        self.delay_samples = whole
        self.delay_fraction = frac

        # z = [x_aug (m); u_old; u_new]; x_aug(theta) = P(theta) z (exact for the split hold)
        def propagator(theta: float) -> np.ndarray:
            row = np.zeros((m, m + 2))
            if theta <= frac:
                phi, gam = _hold_response(a_aug, b_aug, theta * self.dt)
                row[:, :m], row[:, m] = phi, gam
            else:
                phi_f, gam_f = _hold_response(a_aug, b_aug, frac * self.dt)
                phi_r, gam_r = _hold_response(a_aug, b_aug, (theta - frac) * self.dt)
                row[:, :m] = phi_r @ phi_f
                row[:, m] = phi_r @ gam_f
                row[:, m + 1] = gam_r
            return row

        transition = propagator(1.0)
        acc_rows = np.zeros((s + 1, m + 2))
        for j in range(s + 1):
            theta = j / s
            p = propagator(theta)
            acc_rows[j] = c_aug @ p
            # direct feedthrough uses the input active just after theta
            acc_rows[j, m if theta < frac else m + 1] += d_direct

        l1 = self.model.impulse_l1_norm()
        self.impulse_l1_norm = l1
        self.limits = limits
        if limits is None:
            self.governor = None
        else:
            margin = 0.999 / l1
            self.governor = CommandGovernor(
                limits.stroke * margin, limits.velocity * margin, limits.acceleration * margin, self.dt
            )

        # One C++ kernel call per sample: state x_aug, inputs (u_old, u_new); outputs the
        # accelerations along the sample (from x_k) and the end velocity and displacement
        # (rows m-2, m-1 of the transition, so they read x_(k+1)).
        from rtdsst.kernel import StateSpaceKernel, UnstableSystemWarning

        rows = np.vstack([acc_rows, transition[m - 2 : m]])
        with warnings.catch_warnings():  # the platen's velocity and displacement integrate: radius 1 by design
            warnings.simplefilter("ignore", UnstableSystemWarning)
            self._kernel = StateSpaceKernel.from_discrete(
                transition[:, :m], transition[:, m:], rows[:, :m], rows[:, m:], self.dt, on_unstable="warn"
            )
        self._u = np.zeros(2)
        self._out = np.zeros(s + 3)
        self._acc = self._out[: s + 1]
        self._acc_view = self._acc.view()
        self._acc_view.setflags(write=False)
        self._history = np.zeros(whole + 2)
        self._noise = np.zeros(_NOISE_BLOCK)
        self.reset()

    def discrete_matrices(self):
        """(Ad, Bd, Cd, Dd) of the one-sample step, the kernel's (copies).

        State: the augmented table [x; platen velocity; platen displacement]; inputs:
        the held command before and after the fractional delay (u_old, u_new); outputs:
        the platen acceleration at theta = j / substeps, j = 0..substeps, then the
        velocity and the displacement at the end of the sample.
        """
        k = self._kernel
        return k.Ad, k.Bd, k.Cd, k.Dd

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Back to rest, noise generator re-seeded, counters cleared."""
        self._kernel.reset()
        self._out.fill(0.0)
        self._history.fill(0.0)
        self._head = 0
        self._rng = np.random.default_rng(self.seed)
        self._noise_index = _NOISE_BLOCK
        self._measured = 0.0
        self._command = 0.0
        if self.governor is not None:
            self.governor.reset()

    @property
    def measured(self) -> float:
        """Last sensor reading [m/s^2] (the value :meth:`step` returned)."""
        return self._measured

    @property
    def true_acceleration(self) -> float:
        """Noise-free platen acceleration at the end of the last sample [m/s^2]."""
        return self._out.item(self.substeps)

    @property
    def acceleration_start(self) -> float:
        """Platen acceleration at the start of the last sample [m/s^2]."""
        return float(self._acc[0])

    @property
    def substep_accelerations(self) -> np.ndarray:
        """Read-only view: the platen acceleration at theta = j / substeps, j = 0..substeps."""
        return self._acc_view

    @property
    def velocity(self) -> float:
        """True platen velocity at the end of the last sample [m/s]."""
        return self._out.item(self.substeps + 1)

    @property
    def displacement(self) -> float:
        """True platen displacement at the end of the last sample [m]."""
        return self._out.item(self.substeps + 2)

    @property
    def applied_command(self) -> float:
        """The last command after limiting (before the delay) [m/s^2]."""
        return self._command

    # ------------------------------------------------------------------ step
    def _next_noise(self) -> float:
        if self._noise_index >= _NOISE_BLOCK:
            self._rng.standard_normal(out=self._noise)
            self._noise_index = 0
        value = self._noise[self._noise_index]
        self._noise_index += 1
        return float(value)

    def sensor_noise(self) -> float:
        """The next sample of the sensor's noise [m/s^2] (``noise_rms`` times the table's own normal stream)."""
        return self.noise_rms * self._next_noise()

    def step(self, command: float) -> float:
        """Advance one sample under ``command`` [m/s^2]; return the measured acceleration."""
        if self.governor is not None:
            u = self.governor.step(command)
        elif math.isfinite(command):
            u = command
        else:
            u = 0.0
        self._command = u
        size = self._history.shape[0]
        self._head = (self._head + 1) % size
        self._history[self._head] = u
        inputs = self._u
        inputs[1] = self._history[(self._head - self.delay_samples) % size]
        inputs[0] = self._history[(self._head - self.delay_samples - 1) % size]
        self._kernel.step_into(inputs, self._out)
        reading = self._out.item(self.substeps)
        if self.noise_rms > 0.0:
            reading += self.sensor_noise()
        if self.quantization > 0.0:
            reading = self.quantization * math.floor(reading / self.quantization + 0.5)
        self._measured = reading
        return reading
