"""The discrete loop, defined once as three blocks with step functions.

Timing of the loop (k = 0, 1, ..., dt = 1 / loop.rate; "measurement k" is the table
and specimen response over the sample [k dt, (k+1) dt)):

=============  ==================================================  =====================
block          uses at step k                                      produces
=============  ==================================================  =====================
soil           ug(k..k+L); (V, M) from measurement k-1 (0 at 0)    reference k: u_eq(k+L)
compensator    reference k; a_table of measurement k-1 (0 at 0)    command k: drive(k)
emulator       command k, applied (held) over the sample           measurement k
=============  ==================================================  =====================

So the loop has one sample of delay in the force path (the soil sees the specimen's
load one step late, paper §2) and one in the compensator's feedback path; the
reference reaches the table in the same step. The real-time soil
(:class:`PredictiveSoilBlock`) predicts the reference L samples ahead (L = 0 for the
plain :class:`SoilBlock`) to make up for the table's lag; docs/realtime.md and
docs/fidelity.md give the reasons. The split processes and the
in-process reference loop (:mod:`rtdsst.loop.reference`) call these same step
functions with the same inputs, which is why they agree bit for bit.

Every step function writes into a preallocated float64 row laid out as the wire
message of its output (:mod:`rtdsst.bridge.wire`), so a process packs it as is.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rtdsst.bridge import wire
from rtdsst.config.schema import LimitsSpec
from rtdsst.errors import ConfigError, ModelError

N_REFERENCE = len(wire.REFERENCE.fields)
N_COMMAND = len(wire.COMMAND.fields)
#: In a reference row: the measured table acceleration of measurement k-1 (the soil forwards it).
I_REF_A_TABLE = wire.REFERENCE.field_names.index("a_table")


class LimitExceeded(RuntimeError):
    """A table limit was reached with ``limits.on_limit = "abort"``: the test stops."""


def _check_floors(masses, heights) -> tuple[np.ndarray, np.ndarray]:
    m = np.asarray(masses, dtype=np.float64)
    h = np.asarray(heights, dtype=np.float64)
    if m.ndim != 1 or m.size < 1 or h.shape != m.shape:
        raise ConfigError(f"structure: one mass and one height per DOF, got {m.size} masses and {h.size} heights")
    return m, h


class SoilBlock:
    """The numerical substructure: reduced soil state space driven by ug and (V, M).

    Parameters
    ----------
    kernel : object
        Discrete state space with ``step_into(u, y_out)`` (u = [ug, V, M] in
        m/s^2, N, N m; y = [uh_ddot, uphi_ddot] in m/s^2, rad/s^2) and ``reset()``.
    ground_acceleration : array_like
        ug at the loop's samples, ug[k] = ug(k dt) [m/s^2].
    masses, heights : array_like
        ES masses [kg] and heights above the rocking pivot [m], bottom DOF first.
    hbar : float, optional
        Height of the equivalent translation [m]; default sum(m h) / sum(m) [9].
    """

    def __init__(self, kernel, ground_acceleration, masses, heights, hbar: float | None = None):
        self.kernel = kernel
        ug = np.array(ground_acceleration, dtype=np.float64)
        ug.setflags(write=False)
        self.ground_acceleration = ug
        self.masses, self.heights = _check_floors(masses, heights)
        self.row = wire.measurement_row(self.masses.size)  # the measurement's layout: a1..aN at row.a
        self._mh = self.masses * self.heights
        self.hbar = float(self._mh.sum() / self.masses.sum()) if hbar is None else float(hbar)
        self._u = np.zeros(3)
        self._y = np.zeros(2)

    @property
    def n_steps(self) -> int:
        return int(self.ground_acceleration.size)

    def reset(self) -> None:
        self.kernel.reset()

    def interface_load(self, measurement) -> tuple[float, float]:
        """(V [N], M [N m]) from a measurement row: relative accelerations a_i - a_table (docs/model.md §2)."""
        rel = np.asarray(measurement[self.row.a]) - measurement[0]
        return float(self.masses @ rel), float(self._mh @ rel)

    def step_measured(self, k: int, measurement, out) -> None:
        """Advance one sample from measurement k-1 (``None`` at step 0: at rest); write the whole reference row.

        The loop's step (the soil node and :func:`rtdsst.loop.reference.run_blocks`):
        the interface load of ``measurement`` (a measurement row or its wire values),
        :meth:`step`, and the measured table acceleration forwarded in ``a_table``.
        """
        if measurement is None:
            V = M = a_table = 0.0
        else:
            V, M = self.interface_load(measurement)
            a_table = float(measurement[0])
        self.step(k, V, M, out)
        out[I_REF_A_TABLE] = a_table

    def step(self, k: int, V: float, M: float, out) -> None:
        """Advance one sample; write the reference row (u_eq, ug, uh_ddot, uphi_ddot, V, M)."""
        ug = self.ground_acceleration[k]
        u = self._u
        u[0], u[1], u[2] = ug, V, M
        self.kernel.step_into(u, self._y)
        uh, uphi = self._y[0], self._y[1]
        out[0] = ug + uh + self.hbar * uphi
        out[1], out[2], out[3], out[4], out[5] = ug, uh, uphi, V, M


class PredictiveSoilBlock(SoilBlock):
    """The soil block of the real-time test: FOH soil, absolute interface, predicted reference.

    Same step protocol as :class:`SoilBlock`, but (see :mod:`rtdsst.loop.soil_foh` and
    docs/fidelity.md):

    * ``interface_load`` returns the *absolute* inertia forces of the ES,
      V = sum m_i a_i and M = sum m_i h_i a_i (measured floor accelerations), and the
      soil model is the exact rewrite of [10] for them. The relative load of the paper
      contains -m a_table, which closes a fast loop (gain 0.63 above the ES's modes)
      through the table's lag: with IDCS on the nominal table that loop amplifies the
      reference to ~21 m/s^2 for a 0.7 m/s^2 test. The absolute load is the specimen's
      restoring force, small above its modes, and the loop is well behaved.
    * reference k is the equivalent acceleration [9] predicted at t_(k + lead) (ug is
      known ahead, the load extrapolated: :mod:`rtdsst.loop.soil_foh`), so that the table, one sample plus
      its residual compensation delay behind, realises it on time.

    Parameters
    ----------
    stepper : rtdsst.loop.soil_foh.FohSoil
        Built on the absolute-interface soil model with the test's ground motion.
    ground_acceleration, masses, heights, hbar
        As for :class:`SoilBlock`.
    load_filter : tuple of arrays, optional
        (A, B, C, D) of a discrete SISO filter applied to V and to M before the soil
        (:func:`rtdsst.loop.load_filter.load_filter`); None: the load as measured.
    load_estimator : rtdsst.loop.stability.DiscreteSystem, optional
        The load the soil uses, as a discrete system from (a_table, a_1..a_N) of a
        measurement to (V, M) (:mod:`rtdsst.loop.load_estimate`, e.g. the complementary
        pair with the specimen's model); replaces ``load_filter``. The reference row's V
        and M are the load as the soil used it.
    """

    def __init__(self, stepper, ground_acceleration, masses, heights, hbar: float | None = None,
                 load_filter=None, load_estimator=None):
        super().__init__(stepper, ground_acceleration, masses, heights, hbar)
        if load_filter is not None and load_estimator is not None:
            raise ConfigError("soil block: a load filter or a load estimator, not both")
        self.load_filter = load_filter
        self.load_estimator = load_estimator
        self.lead = int(stepper.lead)
        self._ug_ahead = stepper.ground_padded
        self._init_row_kernel(stepper)

    def _init_row_kernel(self, stepper) -> None:
        """The whole reference row from measurement k-1 as one C++ kernel call (:meth:`step_measured`).

        The FOH step (:meth:`rtdsst.loop.soil_foh.FohSoil.discrete_matrices`, inputs
        [ug(k..k+L'), V, M]) is linear, and so are the interface load (V, M) = L a of the
        measured floor accelerations and every field of the reference row. Composed
        once here, the loop's step is one matrix-vector product with inputs
        v = [ug(k..k+L'), a_table, a_1..a_N] (the first N + 1 fields of a measurement,
        taken as they arrive) and outputs the REFERENCE row in wire order. In the loop
        this replaced about ten numpy and Python calls (interface load, stepper, row):
        the soil process's compute p50 went from 35.5 to 27.7 us at 2 kHz.

        With a load filter its state joins the soil's: the stepper's input is
        S_x x_f + S_v v, and the filter's x_f' = A_f x_f + B_f (V, M).
        """
        from rtdsst.kernel import StateSpaceKernel
        from rtdsst.loop.load_estimate import i_expected_input, n_inputs, uses_expected

        Ad, Bd, Cd, Dd = stepper.discrete_matrices()
        n1 = stepper.n_ahead + 1  # ug(k..k+L')
        n_acc = 1 + self.masses.size  # a_table, a_1..a_N: a measurement's first fields
        n_in = n1 + n_acc
        est = self._estimator()  # (V, M) from (a_table, a_1..a_N, the reference of lead samples before)
        # the references of the last ``lead`` steps, when the estimator reads the one for t_k (row k - lead)
        nd = self.lead if uses_expected(est) else 0
        if uses_expected(est) and nd == 0:
            raise ConfigError("soil block: the load estimator needs the table acceleration the soil asked for "
                              "at t_k, and a lead of 0 has none")
        n_est, i_expected = n_inputs(self.masses.size), i_expected_input(self.masses.size)
        E_v = np.zeros((n_est, n_in))  # estimator input = E_v v + E_d d
        E_v[:i_expected, n1:] = np.eye(n_acc)
        E_d = np.zeros((n_est, nd))
        if nd:
            E_d[i_expected, nd - 1] = 1.0
        into = np.zeros((n1 + 2, 2))  # where the estimated load enters the stepper's input
        into[n1:] = np.eye(2)
        S_v = into @ est.D @ E_v  # stepper input = S_x x_e + S_d d + S_v v
        S_v[:n1, :n1] = np.eye(n1)
        S_x = into @ est.C
        S_d = into @ est.D @ E_d
        n, ne = Ad.shape[0], est.A.shape[0]
        unit = np.eye(n_in)
        eq = np.array([1.0, self.hbar])  # u_eq = ug + uh + hbar uphi

        def soil_row(c, d):  # an output c z + d (stepper input), as (state row, input row)
            return np.concatenate([c, d @ S_x, d @ S_d]), d @ S_v

        c_eq, d_eq = soil_row(eq @ Cd, eq @ Dd)
        d_eq = unit[self.lead] + d_eq
        shift = np.eye(nd, k=-1)  # d_0' = u_eq, d_j' = d_(j-1)
        A = np.block([[Ad, Bd @ S_x, Bd @ S_d],
                      [np.zeros((ne, n)), est.A, est.B @ E_d],
                      [np.zeros((nd, n + ne)), shift]])
        B = np.vstack([Bd @ S_v, est.B @ E_v, np.zeros((nd, n_in))])
        if nd:
            A[n + ne] += c_eq
            B[n + ne] += d_eq
        zero_c = np.zeros(n + ne + nd)
        rows = {
            "u_eq": (c_eq, d_eq),
            "ug": (zero_c, unit[self.lead]),
            "uh_ddot": soil_row(Cd[0], Dd[0]),
            "uphi_ddot": soil_row(Cd[1], Dd[1]),
            "V": (np.concatenate([np.zeros(n), S_x[n1], S_d[n1]]), S_v[n1]),  # the stepper's V and M inputs, as used
            "M": (np.concatenate([np.zeros(n), S_x[n1 + 1], S_d[n1 + 1]]), S_v[n1 + 1]),
            "a_table": (zero_c, unit[n1]),
        }
        names = wire.REFERENCE.field_names
        C = np.vstack([rows[name][0] for name in names])
        D_row = np.vstack([rows[name][1] for name in names])
        A, B, C = _balanced(A, B, C)
        try:
            self._row_kernel = StateSpaceKernel.from_discrete(A, B, C, D_row, stepper.kernel.dt,
                                                              on_unstable="raise")
        except ModelError as error:
            if not nd:
                raise
            raise ModelError(f"soil block: the soil with the load estimator, fed the reference it issued, is "
                             f"unstable ({error}); lower loop.load_filter_hz or use "
                             f'loop.load_complement = "prediction"') from None
        self._n_ug = n1
        self._n_acc = n_acc
        self._ug_window = stepper.ground_padded
        self._v = np.zeros(n_in)

    def _estimator(self):
        """The load estimator as a discrete system (a_table, a_1..a_N) -> (V, M)."""
        from rtdsst.loop import load_estimate
        from rtdsst.loop.stability import DiscreteSystem

        if self.load_estimator is not None:
            return self.load_estimator
        measured = load_estimate.measured_load(self.masses, self.heights)
        if self.load_filter is None:
            return measured
        return load_estimate.filtered(measured, DiscreteSystem(*self.load_filter))

    def reset(self) -> None:
        super().reset()
        self._row_kernel.reset()

    def step_measured(self, k: int, measurement, out) -> None:
        """Advance to t_(k+1) from measurement k-1 (``None`` at step 0); write the whole reference row.

        One kernel call (see :meth:`_init_row_kernel`); equal to :meth:`interface_load`,
        :meth:`step` and the forwarded ``a_table`` up to round-off, on a state of its own:
        a run uses this or :meth:`step`, not both.
        """
        v = self._v
        n1 = self._n_ug
        v[:n1] = self._ug_window[k : k + n1]
        if measurement is None:
            v[n1:] = 0.0
        else:
            v[n1:] = measurement[: self._n_acc]
        self._row_kernel.step_into(v, out)

    def interface_load(self, measurement) -> tuple[float, float]:
        """(V [N], M [N m]) = absolute inertia forces sum m_i a_i, sum m_i h_i a_i of a measurement row."""
        acc = np.asarray(measurement[self.row.a])
        return float(self.masses @ acc), float(self._mh @ acc)

    def step(self, k: int, V: float, M: float, out) -> None:
        """Advance to t_(k+1); write the reference row predicted at t_(k + lead).

        (V, M) as the soil uses them: with a load filter, already filtered (the loop
        itself calls :meth:`step_measured`, which filters).
        """
        y = self.kernel.step(k, (V, M))
        ug = self._ug_ahead[k + self.lead]
        uh, uphi = float(y[0]), float(y[1])
        out[0] = ug + uh + self.hbar * uphi
        out[1], out[2], out[3], out[4], out[5] = ug, uh, uphi, V, M


def _balanced(A, B, C):
    """(T^-1 A T, T^-1 B, C T), T diagonal powers of 2 (exact in floating point): the same system.

    The specimen model's states (metres) drive forces of ~1e7 N/m; without balancing the
    composed A is so ill-scaled that an unbalanced eigen-solver (the kernel's stability
    check) misreads its spectral radius.
    """
    import scipy.linalg

    if A.shape[0] == 0:
        return A, B, C
    _, (scale, _perm) = scipy.linalg.matrix_balance(A, permute=False, separate=True)
    return A * (1.0 / scale)[:, None] * scale[None, :], B * (1.0 / scale)[:, None], C * scale[None, :]


class CompensatorBlock:
    """Table compensation plus the acceleration limit on the command path.

    Parameters
    ----------
    compensator : object
        ``step(reference, measured) -> drive`` [m/s^2] and ``reset()``.
    limits : LimitsSpec
        ``acceleration`` bounds |drive|; ``on_limit`` saturates or raises LimitExceeded.
    feedback_delay : int, optional
        Steps from a command to the compensator step that reads the table's response to
        it (:attr:`rtdsst.loop.schedule.HopDelays.feedback`). A model-based compensator
        (one with an ``expected`` table acceleration) assumes 1; beyond it the block
        aligns its feedback as a Smith predictor does: the compensator is given
        ``measured + expected(k-1) - expected(k-feedback_delay)``, so that its error
        (expected minus measured) compares the measurement with the expectation of the
        command that caused it. A compensator without ``expected`` gets the measurement
        as it is.
    """

    def __init__(self, compensator, limits: LimitsSpec | None = None, feedback_delay: int = 1):
        self.compensator = compensator
        self.limits = limits if limits is not None else LimitsSpec()
        if int(feedback_delay) < 1:
            raise ConfigError(f"compensator block: feedback delay {feedback_delay} steps, expected >= 1")
        self.feedback_delay = int(feedback_delay)
        self.aligned = self.feedback_delay > 1 and hasattr(compensator, "expected")
        # expected(k-1) ... expected(k-feedback_delay) of the compensator, newest at _head
        self._expected = [0.0] * self.feedback_delay
        self._head = 0

    def reset(self) -> None:
        self.compensator.reset()
        for i in range(self.feedback_delay):
            self._expected[i] = 0.0
        self._head = 0

    def step(self, k: int, reference: float, measured: float, out) -> None:
        """Write the command row (drive, reference, measured, limited); ``measured`` as received."""
        if self.aligned:
            n = self.feedback_delay
            history = self._expected
            oldest = (self._head + 1) % n  # expected(k - n)
            drive = float(self.compensator.step(reference, measured + history[self._head] - history[oldest]))
            history[oldest] = float(self.compensator.expected)  # becomes expected(k), the newest
            self._head = oldest
        else:
            drive = float(self.compensator.step(reference, measured))
        a_max = self.limits.acceleration
        limited = 0.0
        if drive != drive:  # NaN: never drive the table with it (the node reports the divergence)
            drive, limited = 0.0, 1.0
        elif not -a_max <= drive <= a_max:
            if self.limits.on_limit == "abort":
                raise LimitExceeded(f"step {k}: drive {drive:.4g} m/s^2 beyond the table limit of {a_max:g} m/s^2")
            drive = a_max if drive > 0 else -a_max
            limited = 1.0
        out[0], out[1], out[2], out[3] = drive, reference, measured, limited


class EmulatorBlock:
    """The 'true' table and specimen: command in, measurement row out.

    Parameters
    ----------
    table : object
        ``step(command) -> (measured_acc, true_acc, velocity, displacement)`` of the
        platen over one sample [m/s^2, m/s^2, m/s, m], and ``reset()``; its
        ``applied_command`` (if it has one: the command after its own limiter) is what
        the measurement row's ``command_applied`` records.
    specimen : object
        ``step(table_acc) -> (absolute_acc[N], relative_disp[N])`` of the ES driven by
        the true platen acceleration over the sample, and ``reset()``.
    masses : array_like
        ES masses [kg] (for the base shear).
    limits : LimitsSpec
        ``stroke`` and ``velocity`` of the true platen: saturate is not possible on the
        platen, so a breach raises LimitExceeded with ``on_limit = "abort"`` and is
        only flagged otherwise.
    sensor : callable, optional
        ``sensor(values) -> values`` noise/quantisation on the floor accelerations.
    plant : rtdsst.loop.plant.LinearPlant, optional
        The same table and specimen (linear) as one kernel call per sample: when given,
        :meth:`step` uses it (and ``sensor`` on its floor accelerations) and never
        steps ``table`` and ``specimen``.
    """

    def __init__(self, table, specimen, masses, limits: LimitsSpec | None = None, sensor=None, plant=None):
        self.table = table
        self.specimen = specimen
        self.plant = plant
        self.masses = np.asarray(masses, dtype=np.float64)
        if self.masses.ndim != 1 or self.masses.size < 1:
            raise ConfigError(f"structure: one mass per DOF expected, got an array of shape {self.masses.shape}")
        #: the measurement row of this specimen (:func:`rtdsst.bridge.wire.measurement_row`)
        self.row = wire.measurement_row(self.masses.size)
        self.limits = limits if limits is not None else LimitsSpec()
        self.sensor = sensor
        self.breaches = 0

    def reset(self) -> None:
        self.table.reset()
        self.specimen.reset()
        if self.plant is not None:
            self.plant.reset()
        self.breaches = 0

    def step(self, k: int, command: float, out, command_step: int | None = None) -> None:
        """Apply ``command`` over sample k; write the measurement row."""
        plant, row = self.plant, self.row
        if plant is not None:
            plant.step(command, out)
            if self.sensor is not None:  # the floors' sensors read the true accelerations (base shear: true)
                out[row.a] = self.sensor(out[row.a])
            out[row.command_applied] = plant.applied_command  # after the table's governor
            out[row.command_step] = float(k if command_step is None else command_step)
            disp, vel = out.item(row.x_table), out.item(row.v_table)
            if abs(disp) > self.limits.stroke or abs(vel) > self.limits.velocity:
                self._breach(k, disp, vel)
            return
        measured, true_acc, vel, disp = self.table.step(command)
        acc, rel = self.specimen.step(true_acc)
        if abs(disp) > self.limits.stroke or abs(vel) > self.limits.velocity:
            self._breach(k, disp, vel)
        acc = np.asarray(acc, dtype=np.float64)
        out[0] = measured
        out[row.a] = acc if self.sensor is None else self.sensor(acc)
        out[row.d] = rel
        out[row.x_table] = disp
        out[row.v_table] = vel
        out[row.base_shear] = float(self.masses @ acc)
        out[row.command_applied] = getattr(self.table, "applied_command", command)  # after the table's governor
        out[row.command_step] = float(k if command_step is None else command_step)

    def _breach(self, k: int, disp: float, vel: float) -> None:
        self.breaches += 1
        if self.limits.on_limit == "abort":
            raise LimitExceeded(
                f"step {k}: table at {disp:.4g} m, {vel:.4g} m/s beyond stroke {self.limits.stroke:g} m "
                f"or velocity {self.limits.velocity:g} m/s"
            )


@dataclass
class LoopBlocks:
    """The three blocks of one test, its sampling and its schedule.

    Parameters
    ----------
    soil : SoilBlock
        The numerical substructure's block.
    compensator : CompensatorBlock
        The table compensation's block.
    emulator : EmulatorBlock
        The block of the emulated table and specimen.
    dt : float
        Control sample time [s].
    schedule : str
        ``loop.schedule``: which steps' messages each block uses (:mod:`rtdsst.loop.schedule`).
    """

    soil: SoilBlock
    compensator: CompensatorBlock
    emulator: EmulatorBlock
    dt: float
    schedule: str = "ring"

    @property
    def n_steps(self) -> int:
        return self.soil.n_steps

    def reset(self) -> None:
        self.soil.reset()
        self.compensator.reset()
        self.emulator.reset()
