"""The emulator's linear plant, the true table and a linear ES, as one C++ kernel call per sample.

The emulated table (:class:`rtdsst.table.EmulatedTable`) and the linear ES
(:class:`rtdsst.models.es.ESStepper`) are each one discrete state space, and the ES is
driven by the platen acceleration at the start and at the end of the sample (first-
order hold): the start value is the previous end value, the end value a
feedthrough of the table. So the pair is one linear system with the state
[table; ES; previous end acceleration] and the two held commands (the delayed
drive before and after its fractional delay) as inputs. Its outputs are laid out as
the measurement row, so one kernel call writes a1..aN, d1..dN, x, v and the base
shear where the node packs them. The command governor (clipping), the delay line
and the table sensor's noise and quantisation, which are not linear, run in the same
C++ call (:class:`rtdsst._soil_kernel.PlantStep`).

The same physics as :class:`rtdsst.loop.blocks.EmulatorBlock` with its table and
specimen adapters, to round-off (tested); used by that block whenever the specimen
is linear (:func:`linear_plant`). The floors' sensors (noise, quantisation) are then
applied to the plant's accelerations by the block. In the loop at 2 kHz the
emulator's compute p50 went from 35.6 to 17.7 us with this and the C++ step, the
cycle p50 by about 30 us (interleaved pairs of 6 s runs; docs/timing.md).
"""

from __future__ import annotations

import warnings

import numpy as np

from rtdsst.bridge import wire


class LinearPlant:
    """True table + linear ES: ``step(command, out)`` writes the measurement row's physics.

    Parameters
    ----------
    table : rtdsst.table.EmulatedTable
        Its governor, delay, sensor noise (its own random stream) and quantisation are
        used as they are; its kernel's matrices are composed here (the table's own
        kernel is not stepped).
    stepper : rtdsst.models.es.ESStepper
        A linear ES stepper (its matrices are composed; it is not stepped).

    Attributes
    ----------
    governor : CommandGovernor or None
        The table's own (shared: its counters and commanded state are the table's).
    applied_command : float
        The last command after the governor (before the delay) [m/s^2].
    true_acceleration : float
        Noise-free platen acceleration at the end of the last sample [m/s^2].
    """

    def __init__(self, table, stepper) -> None:
        if stepper.nonlinear:
            raise ValueError("LinearPlant: the ES must be linear")
        from rtdsst._soil_kernel import PlantStep

        self.governor = table.governor
        noisy = table.noise_rms > 0.0
        # governor, delay line, kernel, sensor noise and quantisation: one C++ call
        # (rtdsst._soil_kernel.PlantStep); the noise is drawn from the table's own stream
        self._plant = PlantStep(_compose(table, stepper), self.governor, table.delay_samples, table.quantization,
                                noisy)
        self._table = table
        if not noisy:
            self.step = self._plant.step  # step(command, out): no Python frame at all

    def reset(self) -> None:
        """At rest (the governor and the noise stream are reset with their table)."""
        self._plant.reset()

    def step(self, command: float, out) -> None:  # without sensor noise: the C++ step itself (see __init__)
        """Apply ``command`` [m/s^2] over one sample; write fields 0..13 of the measurement row ``out``.

        The last two fields (the command applied and its step) are the caller's.
        """
        self._plant.step(command, out, self._table.sensor_noise())

    @property
    def applied_command(self) -> float:
        return self._plant.applied_command

    @property
    def true_acceleration(self) -> float:
        return self._plant.true_acceleration


def linear_plant(table, stepper) -> LinearPlant | None:
    """The one-call plant for this table and ES, or None for a nonlinear ES (stepped on its own)."""
    return None if stepper.nonlinear else LinearPlant(table, stepper)


def _compose(table, stepper):
    """One kernel: state [x_table; x_es; a_prev], inputs (u_old, u_new), outputs the measurement row."""
    from rtdsst.kernel import StateSpaceKernel, UnstableSystemWarning

    At, Bt, Ct, Dt = table.discrete_matrices()
    As, Bs, Cs, Ds = stepper.discrete_matrices()
    s = table.substeps
    n = stepper.model.n_dofs
    mt, ms = At.shape[0], As.shape[0]
    c_end, d_end = Ct[s], Dt[s]  # platen acceleration at the end of the sample
    nz = mt + ms + 1
    A = np.zeros((nz, nz))
    B = np.zeros((nz, 2))
    A[:mt, :mt], B[:mt] = At, Bt
    # ES: x' = As x + Bs[:, 0] a_prev + Bs[:, 1] a_end
    A[mt:mt + ms, :mt] = np.outer(Bs[:, 1], c_end)
    A[mt:mt + ms, mt:mt + ms] = As
    A[mt:mt + ms, nz - 1] = Bs[:, 0]
    B[mt:mt + ms] = np.outer(Bs[:, 1], d_end)
    A[nz - 1, :mt], B[nz - 1] = c_end, d_end  # a_prev' = a_end

    def es_output(row):  # an ES output as a function of (z, u)
        c = np.zeros(nz)
        c[:mt] = Ds[row, 1] * c_end
        c[mt:mt + ms] = Cs[row]
        c[nz - 1] = Ds[row, 0]
        return c, Ds[row, 1] * d_end

    def table_output(row):
        c = np.zeros(nz)
        c[:mt] = Ct[row]
        return c, Dt[row]

    # ESStepper outputs: [q (n); q_dot (n); absolute acc (n); relative acc (n); base shear]
    rows = {"a_table": table_output(s), "x_table": table_output(s + 2), "v_table": table_output(s + 1),
            "base_shear": es_output(4 * n)}
    for i in range(n):
        rows[f"a{i + 1}"] = es_output(2 * n + i)
        rows[f"d{i + 1}"] = es_output(i)
    names = wire.measurement_layout(n).field_names
    zero = (np.zeros(nz), np.zeros(2))  # command_applied, command_step: written by the block
    C = np.vstack([rows.get(name, zero)[0] for name in names])
    D = np.vstack([rows.get(name, zero)[1] for name in names])
    with warnings.catch_warnings():  # the platen's velocity and displacement integrate: radius 1 by design
        warnings.simplefilter("ignore", UnstableSystemWarning)
        return StateSpaceKernel.from_discrete(A, B, C, D, table.dt, on_unstable="warn")
