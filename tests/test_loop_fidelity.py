"""Fidelity of the real-time loop against the integrated numerical solution (docs/fidelity.md).

Reference: the Newmark solution of ``ess-eq`` (the ESS with the equivalent translation
[9] and a perfect table, :mod:`rtdsst.sim.integrated`), i.e. the system the loop
approximates; an independent integrator (monolithic Newmark on [q_d; q_s]), not the
loop's blocks. Window: the first 15 s of the default case (El Centro, 8-frequent
0.7 m/s^2, 1 kHz, nominal table), which holds the strong motion and the peaks.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from rtdsst.config import load_config, replace_in
from rtdsst.loop import build
from rtdsst.loop.blocks import CompensatorBlock, EmulatorBlock, LoopBlocks
from rtdsst.loop.reference import run_blocks, run_reference_loop
from rtdsst.loop.soil_foh import foh_matrices
from rtdsst.loop.summary import compare

WINDOW = 15.0  # s


def test_first_order_hold_is_exact_for_a_ramp_input():
    # x' = -a x + b u, u = t from rest: x(t) = b (t/a - (1 - e^{-a t}) / a^2)
    a, b, dt = 3.0, 2.0, 0.05
    phi, g0, g1 = foh_matrices([[-a]], [[b]], dt)
    x = 0.0
    for k in range(40):
        x = phi[0, 0] * x + g0[0, 0] * (k * dt) + g1[0, 0] * ((k + 1) * dt)
    t = 40 * dt
    assert x == pytest.approx(b * (t / a - (1 - math.exp(-a * t)) / a**2), rel=1e-12)


class _PerfectTable:
    """Platen acceleration = command, at once (the table of ess-eq)."""

    def reset(self):
        pass

    def step(self, command):
        return command, command, 0.0, 0.0


class _PassThrough:
    def reset(self):
        pass

    def step(self, reference, measured):
        return reference


@pytest.fixture(scope="module")
def window():
    config = replace_in(load_config(None), "motion.duration", WINDOW)
    model = build.build_reduced_model_cached(config)
    return config, build.integrated_solutions(config, model)


def _errors(trace, solutions, system="ess-eq"):
    from rtdsst.models.es import ESModel

    res = compare(trace, solutions, ESModel.from_spec(load_config(None).structure))[system]
    return {k: (res[k]["peak_error_pct"], res[k]["nrms_pct"]) for k in ("equipment_top", "structure_top")}


@pytest.mark.slow
def test_loop_with_a_perfect_table_reproduces_the_integrated_solution(window):
    config, solutions = window
    config = replace_in(config, "compensator.method", "none")  # lead of one sample: the loop's own
    full = build.build_blocks(config)
    emu = full.emulator
    blocks = LoopBlocks(full.soil, CompensatorBlock(_PassThrough(), config.limits),
                        EmulatorBlock(_PerfectTable(), emu.specimen, emu.masses, config.limits), full.dt)
    err = _errors(run_blocks(blocks), solutions)
    # what is left is Newmark's own step error (0.66 % NRMS at 1 ms vs 0.25 ms on the equipment)
    for label, (peak, nrms) in err.items():
        assert abs(peak) < 0.5 and nrms < 1.5, (label, peak, nrms)


@pytest.mark.slow
def test_idcs_on_the_nominal_table_is_within_3_percent_peak_and_5_percent_nrms(window):
    config, solutions = window
    idcs = _errors(run_reference_loop(replace_in(config, "compensator.method", "idcs")), solutions)
    none = _errors(run_reference_loop(replace_in(config, "compensator.method", "none")), solutions)
    peak, nrms = idcs["equipment_top"]
    assert abs(peak) <= 3.0 and nrms <= 5.0, idcs
    assert abs(idcs["structure_top"][0]) <= 3.0 and idcs["structure_top"][1] <= 5.0, idcs
    # no compensation: the table's ~45 ms lag and its amplitude loss; markedly worse
    assert none["equipment_top"][1] > 5 * nrms and abs(none["equipment_top"][0]) > 5 * max(abs(peak), 1.0), none
    assert none["structure_top"][1] > 5 * idcs["structure_top"][1], none


def _least_damped(z, dt, f_max=16.0):
    from rtdsst.loop.stability import modes

    return min(modes(z, dt, f_max), key=lambda m: m[1])


def test_linearised_loop_explains_the_amplification_and_the_fix():
    """Closed-loop eigenvalues: the paper's relative load with a ZOH soil is unstable with
    IDCS (100 Hz) on the nominal table; the shipped loop keeps the modes of ess-eq."""
    import scipy.linalg  # noqa: F401  (used by the stability module)

    from rtdsst.compensation.idcs import IdcsCompensator, IdcsParams
    from rtdsst.loop import stability as st
    from rtdsst.loop.soil_foh import FohSoil, absolute_interface
    from rtdsst.table.model import TableModel
    from rtdsst.table.nominal import NominalTable

    config = load_config(None)
    dt = 1.0 / config.loop.rate
    reduced = build.build_reduced_model_cached(config)
    ss = reduced.state_space
    table_model = TableModel.from_spec(config.table)
    block = NominalTable(config.table, dt).block
    idcs100 = st.table_system(IdcsCompensator(table_model, dt, 0.5, IdcsParams(virtual_bandwidth_hz=100.0)), block)
    idcs200 = st.table_system(IdcsCompensator(table_model, dt, 0.5, IdcsParams(virtual_bandwidth_hz=200.0)), block)

    old = st.loop_eigenvalues(st.zoh_soil_system(ss, dt), idcs100, st.es_system(reduced.es, dt, "relative"))
    assert np.max(np.abs(old)) > 1.0  # unstable: the growth to the drive limit is an instability
    f_old, zeta_old = _least_damped(old, dt)
    assert zeta_old < 0.0 and 10.0 < f_old < 16.0

    soil = st.predictive_soil_system(FohSoil(*absolute_interface(ss), dt, np.zeros(8), lead=build.soil_lead(config)),
                                     ss.h_bar)
    new = st.loop_eigenvalues(soil, idcs200, st.es_system(reduced.es, dt, "absolute"))
    assert np.max(np.abs(new)) < 1.0
    # the equipment mode (5.12 Hz) and the structure's first mode keep the damping of the
    # continuous ess-eq system (independent: eigenvalues of the monolithic M, C, K)
    cont = st.continuous_ess_eq_poles(reduced)
    cont_modes = sorted((p.imag / (2 * np.pi), -p.real / abs(p)) for p in cont if 0 < p.imag / (2 * np.pi) < 16)
    loop_modes = st.modes(new, dt, 16.0)
    for f_ref, zeta_ref in cont_modes:
        if zeta_ref < 0.05:  # the lightly damped modes, where a delay does harm
            f, zeta = min(loop_modes, key=lambda m: abs(m[0] - f_ref))
            assert abs(f - f_ref) < 0.02 and abs(zeta - zeta_ref) < 0.001, (f_ref, zeta_ref, f, zeta)
