"""Accuracy of the loop per schedule and rate, in process, against the integrated ``ess-eq`` solution.

One run per (schedule, rate): the test's blocks at that rate (:func:`rtdsst.loop.build.build_blocks`),
run by :func:`rtdsst.loop.reference.run_blocks`, scored by :func:`rtdsst.loop.summary.compare`
(equipment and structure top, peak and NRMS errors), and the linearised loop's stability
(:mod:`rtdsst.loop.stability`: the FOH soil with the measured load, IDCS on the nominal
table, the schedule's forward delay).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ScheduleRun:
    """Scores of one in-process run (percent errors against ``ess-eq``)."""

    schedule: str
    rate: float
    lead: int
    equipment_peak_pct: float
    equipment_nrms_pct: float
    structure_peak_pct: float
    structure_nrms_pct: float
    spectral_radius: float
    gain_margin: float


def at(config, schedule: str, rate: float):
    """``config`` with ``loop.schedule`` and ``loop.rate`` set (validated as a file's would be)."""
    from rtdsst.config import replace_in

    config = replace_in(config, "loop.schedule", schedule, source="schedule")
    return replace_in(config, "loop.rate", float(rate), source="rate")


def linear_stability(config, state_space, es) -> tuple[float, float]:
    """(spectral radius, gain margin on the interface load) of the linearised loop of ``config``.

    The loop of :func:`rtdsst.loop.stability.loop_eigenvalues` with IDCS on the nominal
    table (``compensator.method = "idcs"``; NaNs otherwise), the measured absolute load
    and the schedule's forward hops as a pure delay before the table.
    """
    from rtdsst.compensation.base import make_compensator
    from rtdsst.loop import stability as st
    from rtdsst.loop.build import loop_dt, loop_hops, soil_lead
    from rtdsst.loop.soil_foh import FohSoil, absolute_interface
    from rtdsst.table.nominal import NominalTable

    if config.compensator.method != "idcs":
        return float("nan"), float("nan")
    dt = loop_dt(config)
    comp = make_compensator(config.compensator, config.table, dt)
    table = st.table_system(comp, NominalTable(config.table, dt).block)
    forward = loop_hops(config).forward
    if forward:
        table = st.series(st.delay_system(forward), table)
    stepper = FohSoil(*absolute_interface(state_space), dt, np.zeros(8), lead=soil_lead(config))
    soil = st.predictive_soil_system(stepper, state_space.h_bar)
    es_sys = st.es_system(es, dt, "absolute")
    radius = st.spectral_radius(st.loop_eigenvalues(soil, table, es_sys))
    return radius, st.gain_margin(soil, table, es_sys)


def run_schedule(config, schedule: str, rate: float, progress=None) -> ScheduleRun:
    """Run the test of ``config`` in process on ``schedule`` at ``rate`` [Hz] and score it."""
    from rtdsst.loop import build
    from rtdsst.loop.reference import run_blocks
    from rtdsst.loop.summary import compare

    cfg = at(config, schedule, rate)
    model = build.build_reduced_model_cached(cfg)
    blocks = build.build_blocks(cfg)
    trace = run_blocks(blocks)
    solution = build.integrated_solution("ess-eq", cfg, model, blocks.soil.ground_acceleration)
    err = compare(trace, {"ess-eq": solution}, model.es)["ess-eq"]
    radius, margin = linear_stability(cfg, model.state_space, model.es)
    if progress is not None:
        progress(schedule, rate)
    return ScheduleRun(schedule, float(rate), build.soil_lead(cfg),
                       err["equipment_top"]["peak_error_pct"], err["equipment_top"]["nrms_pct"],
                       err["structure_top"]["peak_error_pct"], err["structure_top"]["nrms_pct"], radius, margin)
