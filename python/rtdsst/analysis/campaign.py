"""The paper's test matrix: motions x intensity levels x {ES on a rigid base, ESS}, per model setting.

For each motion, scaled to the peak ground acceleration of each stage (GB 50011,
intensity VIII: minor = frequent 0.70 m/s^2, medium = design 2.00 m/s^2), the
integrated simulation (:mod:`rtdsst.sim.integrated`) of the ES on a rigid base and
of the coupled ESS gives the peaks the paper tabulates: floor accelerations
(Tables 3-4), floor displacements relative to the base (Figs. 14-15) and base shear
(Figs. 12-13), and the reductions ESS vs ES in % of ES. Optionally the in-process
RTDSST loop (table emulator + compensator, no transport) runs the ESS cell too.

The record drives the ES on the rigid table directly (the paper: "ground motions
were directly applied to the latter"); the ESS receives at the base of its soil the
motion the record stands for under the setting's ``motion.defined_at``
(:func:`rtdsst.models.site.resolve_site`: within, from a rock outcrop, or deconvolved
from the free-field surface), on the soil of the setting (small-strain, or
strain-compatible for that record and level). Every motion is band-limited at
``motion.transfer_cutoff_hz`` first, so that the ES and the ESS's free field hold the
same record under every definition. Per cell also:

* ``ES-surface``: the ES on a rigid base driven by the motion of the foundation with a
  (practically) massless structure on it - the surface motion without inertial
  interaction. ESS vs ES-surface is the interaction effect alone;
* ``ESS-eq``: the ESS with the table's one-axis idealisation (the ES driven by the
  equivalent translation [9] instead of translation + rocking); ESS-eq vs ESS is
  what that idealisation costs.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rtdsst.errors import ConfigError
from rtdsst.report.paper_tables import STAGE_LEVELS, reduction_pct  # noqa: F401 - part of this module's API

Progress = Callable[[str, float], None]

#: Default artificial motion: GB 50011 site III (the paper's site class), group 1, intensity VIII.
DEFAULT_ARTIFICIAL = "synth:site=III,group=1,intensity=8,level=frequent,seed=1,duration=20"
#: Quantities compared ES vs ESS (key -> (what, unit)).
QUANTITIES = {
    "equipment_top_acceleration": ("equipment-top peak absolute acceleration", "m/s^2"),
    "structure_top_acceleration": ("structure-top (storey 4) peak absolute acceleration", "m/s^2"),
    "base_shear": ("peak base shear", "N"),
    "equipment_top_displacement": ("equipment-top peak displacement relative to the base", "m"),
    "structure_top_displacement": ("structure-top peak displacement relative to the base", "m"),
}


@dataclass(frozen=True)
class CampaignMotion:
    """One motion of the matrix, unscaled (its shape; each stage rescales the PGA).

    Attributes
    ----------
    key : str
        Short name used in files and JSON (``elcentro``, ``record2``, ``artificial``).
    label : str
        Name in tables.
    acceleration : ndarray
        Bedrock acceleration [m/s^2] at ``dt`` [s].
    paper_motion : str
        The paper's motion this one stands for (``El Centro``, ``TianJin``, ``PerSon``).
    note : str
        How it relates to the paper's motion (e.g. a stand-in).
    """

    key: str
    label: str
    acceleration: np.ndarray
    dt: float
    paper_motion: str
    note: str = ""

    def scaled(self, pga: float) -> np.ndarray:
        """The record scaled to peak |a| = ``pga`` [m/s^2]."""
        peak = float(np.max(np.abs(self.acceleration)))
        if not peak > 0:
            raise ConfigError(f"motion {self.label!r}: all zero, cannot be scaled to a PGA")
        return np.asarray(self.acceleration, dtype=float) * (pga / peak)


def builtin_elcentro() -> CampaignMotion:
    from rtdsst.sim.motion_input import load_ground_motion

    acc, dt, _ = load_ground_motion("elcentro")
    return CampaignMotion("elcentro", "El Centro 1940 NS", acc, dt, "El Centro",
                          "the record the paper used (Chopra's digitisation)")


def record_motion(path: str | Path, key: str = "record2", stands_for: str = "TianJin") -> CampaignMotion:
    """A recorded motion from a file (AT2, CSV, ...) standing for one of the paper's."""
    from rtdsst.sim.motion_input import load_ground_motion

    path = Path(path)
    acc, dt, name = load_ground_motion(str(path))
    note = f"stand-in for the paper's {stands_for} record (not available), read from {path.name}"
    if "ELC" in path.name.upper() or "CENTRO" in path.name.upper():
        note += "; NOTE: another station of the same 1940 Imperial Valley event as El Centro, not an independent record"
    return CampaignMotion(key, name, acc, dt, stands_for, note)


def artificial_motion(spec: str = DEFAULT_ARTIFICIAL, progress: Progress | None = None) -> CampaignMotion:
    """A GB 50011 spectrum-compatible artificial motion (stands for the paper's PerSon wave)."""
    from rtdsst.motion.synth import parse_synth_spec, synthesize

    if progress:
        progress("synthesising the artificial motion", 0.0)
    motion, match = synthesize(parse_synth_spec(spec))
    if progress:
        progress("synthesising the artificial motion", 1.0)
    return CampaignMotion("artificial", "artificial GB 50011", np.asarray(motion.acceleration, dtype=float),
                          float(motion.dt), "PerSon",
                          f"stand-in for the paper's artificial PerSon wave: {spec} ({match.summary()})")


#: Scale on the ES masses, stiffnesses and dampings for the surface-motion run: same
#: frequencies, inertia too small to load the soil.
MASSLESS_SCALE = 1e-6


def massless_es(es):
    """``es`` with M, K and C scaled by :data:`MASSLESS_SCALE`."""
    return es.scaled(MASSLESS_SCALE)


def peaks_of(result) -> dict:
    """Peak |value| of the compared quantities of a :class:`~rtdsst.sim.integrated.SimulationResult`."""
    acc = np.max(np.abs(result.absolute_acceleration), axis=0)
    disp = np.max(np.abs(result.displacement), axis=0)
    return {
        "absolute_acceleration": acc.tolist(),
        "relative_displacement": disp.tolist(),
        "base_shear": float(np.max(np.abs(result.base_shear))),
        "foundation_abs_acc": float(np.max(np.abs(result.foundation_abs_acc))),
        "ground_acceleration": float(np.max(np.abs(result.ground_acceleration))),
    }


def quantities_of(peaks: dict, es) -> dict:
    """The five compared values (see :data:`QUANTITIES`) from :func:`peaks_of` output.

    The equipment top and the structure top are the highest equipment DOF and the highest
    storey DOF of ``es`` (an :class:`~rtdsst.models.es.ESModel`).
    """
    acc, disp = peaks["absolute_acceleration"], peaks["relative_displacement"]
    equipment, structure = es.top_equipment_dof, es.top_storey_dof
    return {
        "equipment_top_acceleration": acc[equipment],
        "structure_top_acceleration": acc[structure],
        "base_shear": peaks["base_shear"],
        "equipment_top_displacement": disp[equipment],
        "structure_top_displacement": disp[structure],
    }


def reductions(es_peaks: dict, ess_peaks: dict, es) -> dict:
    """Reduction ESS vs ES [%] of every compared quantity (``es``: the specimen, for its tops)."""
    es_q, ess_q = quantities_of(es_peaks, es), quantities_of(ess_peaks, es)
    return {k: reduction_pct(es_q[k], ess_q[k]) for k in QUANTITIES}


@dataclass
class CampaignCell:
    """One (motion, stage) under one setting: peaks of each system and the reductions ESS vs ES."""

    motion: str
    paper_motion: str
    stage: str
    level: str
    pga: float
    duration: float
    peaks: dict  # system ("ES", "ESS", "ES-surface", "ESS-eq", optionally "RTDSST") -> peaks_of(...)
    reductions_pct: dict
    surface_reductions_pct: dict = field(default_factory=dict)  # ESS vs ES-surface
    tested_reductions_pct: dict = field(default_factory=dict)  # ESS-eq (the one-axis table) vs ES
    tested_surface_reductions_pct: dict = field(default_factory=dict)  # ESS-eq vs ES-surface
    one_axis_pct: dict = field(default_factory=dict)  # ESS-eq vs ESS [%] (+ = the idealisation is higher)
    surface_pga: float = float("nan")  # peak free-field (massless-ES) foundation acceleration [m/s^2]
    base_pga: float = float("nan")  # peak acceleration applied at the soil's base [m/s^2]
    setting: str = ""
    model: dict = field(default_factory=dict)  # digest, first Ritz frequency, soil DOFs, claimed mesh frequency
    equivalent_linear: dict | None = None  # the iteration (EquivalentLinearResult.to_dict())
    loop_vs_integrated: dict = field(default_factory=dict)
    histories: dict = field(default_factory=dict, repr=False)  # not in JSON: for the figures

    def to_dict(self) -> dict:
        return {"motion": self.motion, "paper_motion": self.paper_motion, "stage": self.stage, "level": self.level,
                "pga": self.pga, "duration": self.duration, "setting": self.setting, "peaks": self.peaks,
                "reductions_pct": self.reductions_pct, "surface_reductions_pct": self.surface_reductions_pct,
                "tested_reductions_pct": self.tested_reductions_pct,
                "tested_surface_reductions_pct": self.tested_surface_reductions_pct, "one_axis_pct": self.one_axis_pct,
                "surface_pga": self.surface_pga, "base_pga": self.base_pga,
                "model": self.model, "equivalent_linear": self.equivalent_linear,
                "loop_vs_integrated": self.loop_vs_integrated}


@dataclass
class CampaignResult:
    """The whole matrix for every setting, and what it was run with.

    ``runs`` maps a setting key to its cells; ``cells`` are those of the first setting
    (``primary``). ``scores``: :func:`rtdsst.analysis.soil_effect.score` of each setting.
    """

    motions: list[CampaignMotion]
    runs: dict
    labels: tuple[str, ...]
    dt: float
    settings: dict
    scores: list = field(default_factory=list)

    @property
    def primary(self) -> str:
        return next(iter(self.runs))

    @property
    def cells(self) -> list[CampaignCell]:
        return self.runs[self.primary]

    def cell(self, motion_key: str, stage: str, setting: str | None = None) -> CampaignCell:
        for c in self.runs[setting or self.primary]:
            if c.motion == motion_key and c.stage == stage:
                return c
        raise KeyError(f"no campaign cell ({motion_key}, {stage})")

    def to_dict(self) -> dict:
        return {
            "settings": self.settings,
            "labels": list(self.labels),
            "dt": self.dt,
            "motions": [{"key": m.key, "label": m.label, "paper_motion": m.paper_motion, "dt": m.dt,
                         "points": int(m.acceleration.size), "note": m.note} for m in self.motions],
            "primary": self.primary,
            "runs": {k: [c.to_dict() for c in cells] for k, cells in self.runs.items()},
            "scores": [s.to_dict() for s in self.scores],
        }


def shear_wave_speed(layer) -> float:
    """Vs = sqrt(G / rho) [m/s] of a :class:`~rtdsst.config.schema.SoilLayer`, G = E / (2 (1 + nu))."""
    return float(np.sqrt(layer.youngs_modulus / (2.0 * (1.0 + layer.poisson_ratio)) / layer.density))


def run_campaign(config, motions: list[CampaignMotion], *, settings=None, stages=("minor", "medium"),
                 duration: float | None = None, with_loop: bool = False, model=None, all_cells: bool = False,
                 progress: Progress | None = None, cache_dir=None) -> CampaignResult:
    """Run every (motion, stage) on ES and ESS for each setting (and the in-process loop if ``with_loop``).

    Parameters
    ----------
    config : TestConfig
        The structure, soil and loop rate (the integration step is 1 / loop.rate); with
        ``emulator.specimen = "nonlinear"`` every ES and ESS run has the hysteretic storeys
        (``structure.nonlinear``), as the emulated table's specimen has.
    motions : list of CampaignMotion
    settings : list of Setting, optional
        The model settings (:mod:`rtdsst.analysis.soil_effect`); default: the config's own.
    stages : iterable of {"minor", "medium"}
    duration : float, optional
        Simulate only the first ``duration`` seconds of each motion [s].
    with_loop : bool
        Also run the RTDSST loop in process (emulated table + compensator) on the first
        setting's ESS.
    model : ReducedModel, optional
        A built reduced model for the config's own soil (else built, or read from the cache).
    all_cells : bool
        Also simulate the cells whose site input is indefensible
        (:func:`rtdsst.analysis.soil_effect.site_problems`: an equivalent-linear iteration out of
        its range, a diverging deconvolution); by default they are reported, not simulated
        (each strain-compatible record builds a model of its own).
    progress : callable(stage, fraction), optional
    """
    from rtdsst.analysis.soil_effect import VIEWS, score, setting_of, site_problems
    from rtdsst.models.es import ESModel
    from rtdsst.models.site import resolve_site
    from rtdsst.models.site_response import band_limit
    from rtdsst.motion.gb50011 import parse_level, preset_pga
    from rtdsst.motion.processing import resample
    from rtdsst.motion.record import GroundMotion
    from rtdsst.sim.integrated import on_grid, simulate

    for s in stages:
        if s not in STAGE_LEVELS:
            raise ConfigError(f"campaign stage {s!r}: expected one of {', '.join(STAGE_LEVELS)}")
    if duration is not None and not duration > 0:
        raise ConfigError(f"--duration {duration}: expected a positive number of seconds")
    if not motions:
        raise ConfigError("campaign: no motion to run")
    settings = list(settings) if settings else [setting_of(config)]
    report = progress or (lambda stage, fraction: None)
    dt = 1.0 / config.loop.rate
    cutoff = config.motion.transfer_cutoff_hz
    es_model = ESModel.from_spec(config.structure)
    nonlinear = config.emulator.specimen == "nonlinear"
    records, es_runs = {}, {}
    for motion in motions:               # the record each stage runs (common to all settings)
        # on the integration grid first (band-limited resampling): the soil's filtering and the
        # simulation's interpolation then commute, and ES and ESS see one record
        shape = resample(GroundMotion(motion.dt, motion.acceleration, motion.key), dt, "bandlimited").acceleration
        for stage in stages:
            level = STAGE_LEVELS[stage]
            pga = preset_pga(*parse_level(level))
            raw = shape * (pga / float(np.max(np.abs(motion.acceleration))))
            records[motion.key, stage] = (raw, band_limit(raw, dt, cutoff), level, pga)
    models: dict = {}
    if model is not None:
        models[model.digest] = model
    runs = {}
    n_total = len(settings) * len(motions) * len(stages)
    done = 0
    for setting in settings:
        cfg = setting.apply(config) if setting != setting_of(config) else config
        cells = []
        for motion in motions:
            for stage in stages:
                raw, record, level, pga = records[motion.key, stage]
                report(f"campaign {setting.key}: {motion.key} {stage}", done / n_total)
                done += 1
                site = resolve_site(cfg, raw, dt)
                base = record if cfg.motion.defined_at == "bedrock" else site.base_acc
                eql = site.equivalent_linear.to_dict() if site.equivalent_linear else None
                cell = CampaignCell(motion.key, motion.paper_motion, stage, level, pga, float("nan"), {}, {},
                                    base_pga=float(np.max(np.abs(base))), setting=setting.key, equivalent_linear=eql)
                if not all_cells and site_problems(setting, "", eql, cell.base_pga, pga):
                    cells.append(cell)   # its site input is indefensible: no model, no simulation
                    continue
                key = (motion.key, stage)
                if key not in es_runs:
                    es_runs[key] = simulate("es", es_model, record, dt, dt=dt, duration=duration, nonlinear=nonlinear)
                reduced = _reduced_model(site.config, models, cache_dir, progress)
                ess, ess_eq = _simulate_cell(cell, es_runs[key], base, reduced, dt, duration, nonlinear)
                cells.append(cell)
                if with_loop and setting == settings[0]:
                    report(f"campaign {setting.key}: {motion.key} {stage}: in-process RTDSST loop", done / n_total)
                    trace = _run_loop(cfg, reduced, on_grid(base, dt, dt, duration)[1])
                    cell.peaks["RTDSST"] = _loop_peaks(trace, reduced.es)
                    # the loop runs the one-axis table (ESS-eq); against the ESS it also carries the idealisation
                    cell.loop_vs_integrated = _loop_vs(trace, {"ess-eq": ess_eq, "ess": ess}, reduced.es)
                    cell.histories["RTDSST_equipment_acc"] = trace.column(
                        "measurement", f"a{reduced.es.top_equipment_dof + 1}")
        runs[setting.key] = cells
    report("campaign done", 1.0)
    simulated = [c for cells in runs.values() for c in cells if c.peaks]
    first = simulated[:1] or [CampaignCell("", "", "", "", 0.0, 0.0, {}, {}, model={"digest": "",
                                                                               "first_ritz_frequency_hz": None})]
    summary = {"stages": list(stages), "duration": duration, "with_loop": with_loop, "dt": dt,
               "specimen": config.emulator.specimen,
               "config_name": config.meta.name, "transfer_cutoff_hz": cutoff,
               "settings": [s.key for s in settings],
               "all_cells": all_cells, "model_digest": first[0].model["digest"],
               "soil_shear_wave_speeds": [shear_wave_speed(layer) for layer in config.soil.layers],
               "soil_layer_thicknesses": [layer.thickness for layer in config.soil.layers],
               "first_ritz_frequency_hz": first[0].model["first_ritz_frequency_hz"],
               "es_first_frequency_hz": float(es_model.frequencies_hz[0])}
    scores = [score(s, runs[s.key], view) for s in settings for view in VIEWS]
    return CampaignResult(list(motions), runs, tuple(es_model.labels), dt, summary, scores)


def _reduced_model(config, models: dict, cache_dir, progress):
    """The reduced model of ``config``'s soil (built or read from the cache once per run)."""
    from rtdsst.models.pipeline import build_reduced_model, reduction_digest

    key = reduction_digest(config)
    if key not in models:
        models[key] = build_reduced_model(config, cache_dir=cache_dir, progress=progress)
    return models[key]


def _simulate_cell(cell: CampaignCell, es, base, reduced, dt: float, duration, nonlinear: bool = False):
    """Fill ``cell`` with the ESS, ESS-eq and free-field runs of ``base`` on ``reduced`` against ``es``;
    returns the ESS and the ESS-eq runs (hysteretic storeys if ``nonlinear``; the free field is the soil's)."""
    from rtdsst.sim.integrated import simulate

    ess = simulate("ess", reduced.es, base, dt, soil=reduced.soil_block, dt=dt, duration=duration, nonlinear=nonlinear)
    ess_eq = simulate("ess-eq", reduced.es, base, dt, soil=reduced.soil_block, dt=dt, duration=duration,
                      nonlinear=nonlinear)
    surface = simulate("ess", massless_es(reduced.es), base, dt, soil=reduced.soil_block, dt=dt,
                       duration=duration).foundation_abs_acc
    es_surface = simulate("es", reduced.es, surface, dt, dt=dt, nonlinear=nonlinear)
    peaks = {"ES": peaks_of(es), "ESS": peaks_of(ess), "ES-surface": peaks_of(es_surface), "ESS-eq": peaks_of(ess_eq)}
    cell.duration = float(es.time[-1])
    cell.peaks = peaks
    specimen = reduced.es
    cell.reductions_pct = reductions(peaks["ES"], peaks["ESS"], specimen)
    cell.surface_reductions_pct = reductions(peaks["ES-surface"], peaks["ESS"], specimen)
    cell.tested_reductions_pct = reductions(peaks["ES"], peaks["ESS-eq"], specimen)
    cell.tested_surface_reductions_pct = reductions(peaks["ES-surface"], peaks["ESS-eq"], specimen)
    cell.one_axis_pct = {q: -reduction_pct(v, quantities_of(peaks["ESS-eq"], specimen)[q])
                         for q, v in quantities_of(peaks["ESS"], specimen).items()}
    cell.surface_pga = float(np.max(np.abs(surface)))
    cell.model = _model_summary(reduced)
    cell.histories = {"time": es.time, "ES_base_shear": es.base_shear, "ESS_base_shear": ess.base_shear,
                      "ES_equipment_acc": es.absolute_acceleration[:, specimen.top_equipment_dof],
                      "ESS_equipment_acc": ess.absolute_acceleration[:, specimen.top_equipment_dof]}
    return ess, ess_eq


def _model_summary(reduced) -> dict:
    meta = reduced.metadata.get("soil_metadata", {}) if reduced.metadata else {}
    return {"digest": reduced.digest, "first_ritz_frequency_hz": float(np.min(reduced.ritz_frequencies_hz)),
            "soil_dofs": reduced.soil_dofs, "claimed_frequency_hz": meta.get("claimed_frequency_hz")}


def _run_loop(config, model, ug):
    from rtdsst.loop.blocks import LoopBlocks
    from rtdsst.loop.build import build_compensator_block, build_emulator_block, build_soil_block, loop_dt
    from rtdsst.loop.reference import run_blocks
    from rtdsst.safety.kinematics import CommandLimiter

    blocks = LoopBlocks(build_soil_block(config, state_space=model.state_space, ground=ug),
                        build_compensator_block(config), build_emulator_block(config), loop_dt(config),
                        config.loop.schedule)
    # the table's limits on the command path, as the split loop applies them (counted in the trace)
    return run_blocks(blocks, limiter=CommandLimiter(config.limits, loop_dt(config)))


def _loop_peaks(trace, es) -> dict:
    n = len(es.labels)
    acc = [float(np.max(np.abs(trace.column("measurement", f"a{i}")))) for i in range(1, n + 1)]
    disp = [float(np.max(np.abs(trace.column("measurement", f"d{i}")))) for i in range(1, n + 1)]
    return {"absolute_acceleration": acc, "relative_displacement": disp,
            "base_shear": float(np.max(np.abs(trace.column("measurement", "base_shear")))),
            "foundation_abs_acc": float(np.max(np.abs(trace.column("reference", "ug")
                                                        + trace.column("reference", "uh_ddot")))),
            "ground_acceleration": float(np.max(np.abs(trace.column("reference", "ug"))))}


def _loop_vs(trace, solutions: dict, es) -> dict:
    """Equipment/structure-top peak and NRMS errors of the loop against integrated solutions (``es``'s tops).

    Measurement row k is the response at the end of sample k, i.e. sample k + 1 of the
    integrated solution on the grid k dt.
    """
    from rtdsst.analysis.metrics import nrms_error, peak_difference

    out = {}
    for system, sim in solutions.items():
        n = min(trace.n_steps, sim.absolute_acceleration.shape[0] - 1)
        row = {}
        for label, dof in (("equipment_top", es.top_equipment_dof), ("structure_top", es.top_storey_dof)):
            loop = trace.column("measurement", f"a{dof + 1}")[:n]
            ref = sim.absolute_acceleration[1:n + 1, dof]
            row[label] = {"peak_error_pct": peak_difference(loop, ref), "nrms_pct": nrms_error(loop, ref)}
        out[system] = row
    out["limited"] = int(np.count_nonzero(trace.column("command", "limited")))  # commands the limits changed
    return out
