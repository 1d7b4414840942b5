"""``campaign.md`` + ``campaign.json`` + PNGs of the paper's matrix, next to Tables 3-4.

The paper's numbers (:mod:`rtdsst.report.paper_tables`) come from a physical test;
ours from the integrated models, one run of the matrix per model setting
(:mod:`rtdsst.analysis.soil_effect`). The first table says which settings reproduce
the paper's findings (sign, magnitude, weakening with intensity); the others give
every cell, the strain-compatible soil properties, the free field, the one-axis
idealisation, and what the settings' differences show.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rtdsst.analysis.campaign import QUANTITIES, CampaignResult
from rtdsst.analysis.soil_effect import (
    MAGNITUDE_TOL_PP,
    WEAKENING_MIN_PP,
    best_setting,
    paper_means,
    paper_weakening_by_motion,
)
from rtdsst.json_io import json_default
from rtdsst.report import figures as fig
from rtdsst.report import paper_tables as paper
from rtdsst.report.markdown import fmt, image, make_dir, table, write_text

FIGURE_DIR = "campaign-figures"


@dataclass(frozen=True)
class CampaignFiles:
    markdown: Path
    json: Path
    figures: tuple[Path, ...]
    tables: dict


def _paper_value(table3or4, stage: str, motion: str, system: str):
    row = table3or4.get((stage, motion))
    return None if row is None else row[system]


def _paper_stated(quantity: str, stage: str, motion: str):
    values = paper.STATED_REDUCTIONS_PCT.get((quantity, stage))
    if values is None or motion not in paper.MOTIONS:
        return None
    return values[paper.MOTIONS.index(motion)]


def write_campaign_report(result: CampaignResult, out_dir) -> CampaignFiles:
    """Write the campaign's Markdown, JSON and figures into ``out_dir``."""
    out = make_dir(Path(out_dir))
    fig_dir = make_dir(out / FIGURE_DIR)
    lines: list[str] = []
    figures: list[Path] = []
    tables: dict = {}
    title = f"campaign {result.settings.get('config_name', '')}".strip()
    labels = {m.key: m.label for m in result.motions}

    lines += [f"# The paper's campaign: {title}", "",
              "Integrated numerical simulations (Newmark average acceleration, step "
              f"{result.dt * 1e3:g} ms) of the ES on a rigid base and of the coupled ESS (reduced soil), for "
              "each motion at the minor (GB 50011 8-frequent, PGA 0.70 m/s^2) and medium (8-design, "
              "2.00 m/s^2) levels of intensity VIII"
              + (f", first {result.settings['duration']:g} s of each motion" if result.settings.get("duration") else "")
              + (", the specimen's storeys hysteretic (emulator.specimen = nonlinear)"
                 if result.settings.get("specimen") == "nonlinear" else "")
              + f", under {len(result.runs)} model setting(s). Every motion is band-limited at "
              f"{result.settings.get('transfer_cutoff_hz', float('nan')):g} Hz (the conversions' band). The paper's "
              "numbers are from its PHYSICAL shaking-table test: compare trends, not values.", ""]
    motion_rows = [[m.key, m.label, m.paper_motion, fmt(m.dt, 3), m.acceleration.size, m.note] for m in result.motions]
    lines += [table(["key", "motion", "stands for (paper)", "dt [s]", "points", "note"], motion_rows), ""]

    lines += _settings_table(result, tables)
    lines += _default_section(result)
    lines += _cells_table(result, labels, tables)
    lines += _primary_tables(result, labels, tables)
    lines += _equivalent_linear_table(result, labels, tables)
    lines += _free_field_table(result, labels, tables)
    lines += _one_axis_table(result, labels, tables)
    lines += _loop_table(result, labels, tables)
    lines += _figures(result, labels, title, out, fig_dir, figures)
    lines += ["## What the settings show", ""] + discussion(result)
    md = write_text(out / "campaign.md", "\n".join(lines) + "\n")
    data = result.to_dict()
    data["paper"] = {
        "table3_equipment_top": {f"{k[0]}/{k[1]}": dict(v) for k, v in paper.TABLE3_EQUIPMENT_TOP.items()},
        "table4_structure_top": {f"{k[0]}/{k[1]}": dict(v) for k, v in paper.TABLE4_STRUCTURE_TOP.items()},
        "stated_reductions_pct": {f"{k[0]}/{k[1]}": list(v) for k, v in paper.STATED_REDUCTIONS_PCT.items()},
        "means_pct": paper_means(),
    }
    best = best_setting(result.scores)
    data["best_setting"] = best.key if best else None
    js = write_text(out / "campaign.json", json.dumps(data, indent=2, default=json_default) + "\n")
    return CampaignFiles(md, js, tuple(figures), tables)


def _simulated(cells):
    """The cells that were simulated (a cell with an indefensible site input has no peaks)."""
    return [c for c in cells if c.peaks]


def _mark(ok: bool) -> str:
    return "yes" if ok else "no"


def _settings_table(result: CampaignResult, tables: dict) -> list[str]:
    ref = paper_means()
    q_eq, q_st = "equipment_top_acceleration", "structure_top_acceleration"
    columns = [(q, s) for q in (q_eq, q_st) for s in paper.STAGES]
    rows = [["paper (Tables 3-4)"] + [fmt(float(np.mean(paper.STATED_REDUCTIONS_PCT[(q, s)])), 1, True)
                                      for q, s in columns] + ["12 / 12", "yes", "yes", "yes", "-", ""]]
    for sc in result.scores:
        rows.append([sc.key] + [fmt(sc.mean_pct.get(f"{q}/{s}"), 1, True) for q, s in columns]
                    + [f"{sc.lower_cells} / {sc.n_cells}", _mark(sc.sign),
                       f"{_mark(sc.magnitude)} ({sc.magnitude_error_pp:.1f} pp)", _mark(sc.weakening),
                       _mark(sc.defensible), "; ".join(sc.problems[:2])
                       + (f" (+{len(sc.problems) - 2} more)" if len(sc.problems) > 2 else "")])
    tables["settings"] = rows
    return ["## The soil effect under each setting, beside the paper's Tables 3-4", "",
            "Mean reduction of the peak acceleration by the soil, 100 (ES - ESS) / ES over the motions "
            "(positive = lower with the soil). Each setting four ways: the coupled ESS (translation + rocking of "
            "the foundation) or '(one-axis table)', the ESS as the paper's test applied it (the structure on the "
            "equivalent translation [9]); each against the ES on the rigid table driven by the record (the paper's "
            "comparison) or '(ES on the model's free field)', driven by the model's foundation motion without the "
            "structure's mass (the interaction alone). "
            "Sign: every cell lower at the equipment and at the structure top. "
            f"Magnitude: both means within {MAGNITUDE_TOL_PP:g} pp of the paper's ({ref[q_eq]:.1f} % and "
            f"{ref[q_st]:.1f} %; the largest difference in brackets). Weakening: the mean over both quantities "
            f"lower at medium than at minor by >= {WEAKENING_MIN_PP:g} pp (paper {ref['minor']:.1f} -> "
            f"{ref['medium']:.1f} %). Defensible: the setting's own inputs hold (see the notes).", "",
            table(["setting (soil / properties / record defined at)", "equipment, minor [%]", "equipment, medium [%]",
                   "structure top, minor [%]", "structure top, medium [%]", "cells lower", "sign", "magnitude",
                   "weakening", "defensible", "notes"], rows), ""]


def _default_section(result: CampaignResult) -> list[str]:
    best = best_setting(result.scores)
    out = ["## The best-supported setting", ""]
    if best is None:
        out += ["No setting run here is defensible (see the notes above).", ""]
        return out
    found = [name for name, ok in (("the sign", best.sign), ("the magnitude", best.magnitude),
                                   ("the weakening with intensity", best.weakening)) if ok]
    missed = [name for name, ok in (("the sign", best.sign), ("the magnitude", best.magnitude),
                                    ("the weakening with intensity", best.weakening)) if not ok]
    text = (f"Of the defensible settings run, **{best.key}** reproduces the most of the paper's findings "
            f"({', '.join(found) if found else 'none of them'}"
            + (f"; not {', '.join(missed)}" if missed else "") + "), with mean reductions of "
            f"{best.mean_pct['equipment_top_acceleration']:+.1f} % (equipment top) and "
            f"{best.mean_pct['structure_top_acceleration']:+.1f} % (structure top).")
    out += [text, ""]
    primary = result.scores[0] if result.scores else None
    if primary is not None:
        out += [f"The config's own setting (the first one run) is {primary.setting.key}.", ""]
    return out


def _cells_table(result: CampaignResult, labels: dict, tables: dict) -> list[str]:
    rows = []
    for key, cells in result.runs.items():
        for c in cells:
            if not c.peaks:
                rows.append([key, c.stage, labels[c.motion], "not simulated: the site input is indefensible"]
                            + ["-"] * 8 + [fmt(c.base_pga, 2), "-"])
                continue
            red, sf = c.reductions_pct, c.surface_reductions_pct
            rows.append([key, c.stage, labels[c.motion],
                         fmt(red["equipment_top_acceleration"], 1, True),
                         fmt(_paper_stated("equipment_top_acceleration", c.stage, c.paper_motion), 1, True),
                         fmt(red["structure_top_acceleration"], 1, True),
                         fmt(_paper_stated("structure_top_acceleration", c.stage, c.paper_motion), 1, True),
                         fmt(red["base_shear"], 1, True),
                         fmt(_paper_stated("base_shear", c.stage, c.paper_motion), 1, True),
                         fmt(sf["equipment_top_acceleration"], 1, True), fmt(sf["structure_top_acceleration"], 1, True),
                         fmt(c.base_pga, 2), fmt(c.model.get("first_ritz_frequency_hz"), 2)])
    tables["cells"] = rows
    return ["## Every cell", "",
            "Reductions ESS vs ES [%] (positive = lower with the soil) and the paper's for the motion each of "
            "ours stands for; 'interaction alone': ESS vs the ES driven by the foundation motion of the soil "
            "with a massless structure (no site effect); bedrock PGA: the peak acceleration applied at the "
            "soil's base; f1: the soil's first Ritz frequency.", "",
            table(["setting", "stage", "motion", "equipment (ours)", "equipment (paper)", "structure top (ours)",
                   "structure top (paper)", "base shear (ours)", "base shear (paper)",
                   "equipment, interaction alone", "structure top, interaction alone", "bedrock PGA [m/s^2]",
                   "f1 [Hz]"], rows), ""]


def _primary_tables(result: CampaignResult, labels: dict, tables: dict) -> list[str]:
    lines = []
    for number, quantity, ptable in ((3, "equipment_top_acceleration", paper.TABLE3_EQUIPMENT_TOP),
                                     (4, "structure_top_acceleration", paper.TABLE4_STRUCTURE_TOP)):
        dof = -1 if quantity.startswith("equipment") else -2
        rows = []
        for c in _simulated(result.cells):
            es_v = c.peaks["ES"]["absolute_acceleration"][dof]
            ess_v = c.peaks["ESS"]["absolute_acceleration"][dof]
            sf_v = c.peaks["ES-surface"]["absolute_acceleration"][dof]
            p_es, p_ess = (_paper_value(ptable, c.stage, c.paper_motion, s) for s in ("ES", "ESS"))
            p_red = paper.reduction_pct(p_es, p_ess) if p_es is not None else None
            rows.append([c.stage, labels[c.motion], fmt(es_v, 2), fmt(ess_v, 2),
                         fmt(c.reductions_pct[quantity], 1, True),
                         fmt(sf_v, 2), fmt(c.surface_reductions_pct[quantity], 1, True),
                         c.paper_motion, fmt(p_es, 2), fmt(p_ess, 2), fmt(p_red, 1, True)])
        tables[f"table{number}"] = rows
        what = QUANTITIES[quantity][0]
        lines += [f"## Table {number}: {what} [m/s^2], setting {result.primary}", "",
                  table(["stage", "motion", "ES (ours)", "ESS (ours)", "reduction [%] (ours)",
                         "ES-surface (ours)", "reduction vs ES-surface [%]",
                         "paper motion", "ES (paper)", "ESS (paper)", "reduction [%] (paper)"], rows), ""]
    rows = []
    for c in _simulated(result.cells):
        for q in ("base_shear", "equipment_top_displacement", "structure_top_displacement"):
            rows.append([c.stage, labels[c.motion], QUANTITIES[q][0], fmt(c.reductions_pct[q], 1, True),
                         fmt(c.surface_reductions_pct[q], 1, True),
                         fmt(_paper_stated(q, c.stage, c.paper_motion), 1, True)])
    tables["other_reductions"] = rows
    lines += [f"## Base shear (Figs. 12-13) and peak displacements (Figs. 14-15), setting {result.primary}", "",
              "Reductions ESS vs ES [%], positive = lower with the soil. Displacements are relative to the "
              "structure's base.", "",
              table(["stage", "motion", "quantity", "ours vs ES", "ours vs ES-surface", "paper"], rows), ""]
    return lines


def _equivalent_linear_table(result: CampaignResult, labels: dict, tables: dict) -> list[str]:
    rows, seen = [], set()
    for key, cells in result.runs.items():
        for c in cells:
            eql = c.equivalent_linear
            if not eql:
                continue
            defined_at = key.rsplit(" / ", 1)[-1]
            tag = (defined_at, c.motion, c.stage)
            if tag in seen:            # the iteration is the free field's: the same for every soil variant
                continue
            seen.add(tag)
            for layer in eql["layers"]:
                rows.append([defined_at, c.stage, labels[c.motion], layer["name"], fmt(layer["mid_depth"], 2),
                             fmt(layer["max_strain_pct"], 4), fmt(layer["effective_strain_pct"], 4),
                             fmt(layer["modulus_ratio"], 3), fmt(100 * layer["damping_ratio"], 1),
                             fmt(layer["shear_wave_speed"], 0),
                             f"{eql['iterations']}{'' if eql['converged'] else ' (not converged)'}",
                             fmt(eql["column_frequency_hz"], 2)])
    tables["equivalent_linear"] = rows
    if not rows:
        return []
    return ["## Strain-compatible soil (equivalent-linear iteration)", "",
            "Per record definition, level and motion: each sublayer's peak and effective shear strain, "
            "G / G_max and damping from the curves (site.equivalent_linear), its shear-wave speed, the "
            "iterations and the free-field column's first frequency. The soil models of these cells are built "
            "from these properties.", "",
            table(["record at", "stage", "motion", "sublayer", "depth [m]", "peak strain [%]",
                   "effective strain [%]", "G/G_max", "damping [%]", "V_s [m/s]", "iterations", "column f1 [Hz]"],
                  rows), ""]


def _free_field_table(result: CampaignResult, labels: dict, tables: dict) -> list[str]:
    rows = []
    for key, cells in result.runs.items():
        for c in _simulated(cells):
            rows.append([key, c.stage, labels[c.motion], fmt(c.pga, 2), fmt(c.base_pga, 2), fmt(c.surface_pga, 2),
                         fmt(c.surface_pga / c.pga, 2), fmt(c.peaks["ESS"]["foundation_abs_acc"], 2)])
    tables["free_field"] = rows
    return ["## The soil model's free field", "",
            "The record's PGA, the peak acceleration applied at the soil's base, and the peak foundation "
            "acceleration with a massless structure (the model's own surface motion, embedded foundation "
            "included). With the record defined at the surface, 'free field / record' near 1 means the box "
            "reproduces the 1-D free field the deconvolution assumed.", "",
            table(["setting", "stage", "motion", "record PGA [m/s^2]", "bedrock PGA [m/s^2]",
                   "free field at the foundation [m/s^2]", "free field / record", "foundation, ESS [m/s^2]"], rows), ""]


def _one_axis_table(result: CampaignResult, labels: dict, tables: dict) -> list[str]:
    rows = []
    for key, cells in result.runs.items():
        for c in _simulated(cells):
            rows.append([key, c.stage, labels[c.motion],
                         fmt(c.one_axis_pct["equipment_top_acceleration"], 1, True),
                         fmt(c.one_axis_pct["structure_top_acceleration"], 1, True),
                         fmt(c.one_axis_pct["base_shear"], 1, True)])
    tables["one_axis"] = rows
    return ["## The one-axis idealisation", "",
            "A one-axis table cannot rock: the ES is driven by the equivalent translation u_g + u_h + h-bar phi "
            "(eq. [9]) instead of the translation plus rocking of its base. Change of the peak, ESS with the "
            "equivalent translation against the true ESS [%] (positive = the idealisation is higher).", "",
            table(["setting", "stage", "motion", "equipment top", "structure top", "base shear"], rows), ""]


def _loop_table(result: CampaignResult, labels: dict, tables: dict) -> list[str]:
    if not result.settings.get("with_loop"):
        return []
    rows = []
    for c in _simulated(result.cells):
        row = [c.stage, labels[c.motion]]
        for system in ("ess-eq", "ess"):  # what the loop runs (the one-axis table), then the coupled ESS
            e = c.loop_vs_integrated.get(system, {})
            row += [fmt(e.get("equipment_top", {}).get("peak_error_pct"), 2, True),
                    fmt(e.get("equipment_top", {}).get("nrms_pct"), 2),
                    fmt(e.get("structure_top", {}).get("nrms_pct"), 2)]
        rows.append(row + [str(c.loop_vs_integrated.get("limited", "-"))])
    tables["loop_vs_integrated"] = rows
    return [f"## In-process RTDSST loop against the integrated solutions (Fig. 10), setting {result.primary}", "",
            "The loop runs the one-axis table: the structure on the equivalent translation (eq. [9]), so its "
            "error against the integrated ESS-eq is the loop's own (compensation, table, delay), and against "
            "the coupled ESS it adds the one-axis idealisation. The paper's test peaks were lower than its "
            "numerical ones by 6.0 / 4.5 / 3.8 % (minor). A cell whose commands met the table's limits "
            "(stroke, velocity, acceleration: the last column) is not a test the table can run.", "",
            table(["stage", "motion", "vs ESS-eq: equipment top peak error [%]", "equipment top NRMS [%]",
                   "structure top NRMS [%]", "vs ESS: equipment top peak error [%]", "equipment top NRMS [%]",
                   "structure top NRMS [%]", "samples limited"], rows), ""]


def _figures(result: CampaignResult, labels: dict, title: str, out: Path, fig_dir: Path, figures: list) -> list[str]:
    lines = ["## Figures", ""]
    for stage in result.settings["stages"]:
        cells = [c for c in _simulated(result.cells) if c.stage == stage]
        if not cells:
            continue
        panels = []
        for c in cells:
            h = c.histories
            panels.append(fig.Panel("base shear [kN]", (
                fig.Curve("ES (rigid base)", h["time"], h["ES_base_shear"] / 1e3),
                fig.Curve("ESS", h["time"], h["ESS_base_shear"] / 1e3, {"linestyle": "--"}),
            ), f"{labels[c.motion]}, {stage} (PGA {c.pga:.2f} m/s^2)"))
        number = "12" if stage == "minor" else "13"
        path = fig.time_histories(fig_dir / f"fig{number}_base_shear_{stage}.png",
                                  f"Base shear, ES vs ESS, {stage} stage (cf. Fig. {number}) - {title}", panels)
        figures.append(path)
        lines += [image(f"base shear {stage}", path, out), ""]
        groups = {labels[c.motion]: {
            "ES": 1e3 * np.array(c.peaks["ES"]["relative_displacement"]),
            "ESS": 1e3 * np.array(c.peaks["ESS"]["relative_displacement"]),
            "ES-surface": 1e3 * np.array(c.peaks["ES-surface"]["relative_displacement"])} for c in cells}
        number = "14" if stage == "minor" else "15"
        path = fig.storey_profiles(fig_dir / f"fig{number}_peak_displacement_{stage}.png",
                                   f"Peak displacement per storey, {stage} stage (cf. Fig. {number}) - {title}",
                                   list(result.labels), {}, "peak displacement [mm]", panels=groups)
        figures.append(path)
        lines += [image(f"peak displacement {stage}", path, out), ""]
    ref = paper_means()
    for quantity in ("equipment_top_acceleration", "structure_top_acceleration"):
        cats = [sc.key for sc in result.scores]
        series = {"ours, mean over the cells": [sc.mean_pct[quantity] for sc in result.scores],
                  "paper, mean": [ref[quantity]] * len(cats)}
        path = fig.grouped_bars(fig_dir / f"reductions_{quantity}.png",
                                f"Reduction of the {QUANTITIES[quantity][0]} by the soil, per setting - {title}",
                                cats, series, "reduction ESS vs ES [%]")
        figures.append(path)
        lines += [image(f"reductions {quantity}", path, out), ""]
    return lines


def discussion(result: CampaignResult) -> list[str]:
    """Bullet points on what the settings' differences show, computed from the numbers."""
    out = []
    q_eq, q_st = "equipment_top_acceleration", "structure_top_acceleration"
    st = result.settings
    vs = ", ".join(f"{v:.0f}" for v in st.get("soil_shear_wave_speeds", []))
    hs = ", ".join(f"{h:g}" for h in st.get("soil_layer_thicknesses", []))
    by_at: dict = {}
    for sc in result.scores:
        if sc.view == "paper":
            by_at.setdefault(sc.setting.defined_at, []).append(sc)
    for at, scores in by_at.items():
        eq = [sc.mean_pct[q_eq] for sc in scores]
        stt = [sc.mean_pct[q_st] for sc in scores]
        lower = sum(sc.lower_cells for sc in scores)
        total = sum(sc.n_cells for sc in scores)
        amp = ([c.surface_pga / c.pga for sc in scores for c in _simulated(result.runs[sc.setting.key])]
               or [float("nan")])
        out.append(f"* Record defined at the {at}: mean equipment-top reduction {min(eq):+.1f} to {max(eq):+.1f} %, "
                   f"structure top {min(stt):+.1f} to {max(stt):+.1f} % over {len(scores)} setting(s); "
                   f"{lower} of {total} cells lower at both; the soil's free field at the foundation is "
                   f"{min(amp):.2f}-{max(amp):.2f} times the record's PGA.")
    inter = [c.surface_reductions_pct[q_eq] for cells in result.runs.values() for c in _simulated(cells)]
    inter_st = [c.surface_reductions_pct[q_st] for cells in result.runs.values() for c in _simulated(cells)]
    out.append(f"* Interaction alone (ESS against the ES driven by the model's own foundation motion without the "
               f"structure's inertia): equipment top {min(inter):+.1f} to {max(inter):+.1f} %, structure top "
               f"{min(inter_st):+.1f} to {max(inter_st):+.1f} % over every cell: what is left of the soil effect "
               "once the site's filtering of the record is taken out.")
    one = [c.one_axis_pct[q_eq] for cells in result.runs.values() for c in _simulated(cells)]
    out.append(f"* The one-axis idealisation changes the equipment-top peak by {min(one):+.1f} to {max(one):+.1f} % "
               "against translation plus rocking.")
    out.append(f"* The soil's layers (V_s {vs} m/s, thicknesses {hs} m, top down) have a first free-field "
               f"frequency near the ES's first mode ({st.get('es_first_frequency_hz', float('nan')):.2f} Hz): a "
               "bedrock or outcrop record reaches the ES amplified; a surface record reaches the ES on the rigid "
               "table unamplified, and the ESS through the soil's interaction.")
    weak = paper_weakening_by_motion()
    linear_motions = [m for m in weak if m != "TianJin"]
    out.append("* The paper's weakening with intensity is carried by one motion: minor minus medium reduction "
               + ", ".join(f"{m} {v:+.1f} pp" for m, v in weak.items())
               + f" (mean of equipment and structure top); without TianJin, the motion whose medium stage "
               "yielded the specimen (the paper's strain gauges), it is "
               f"{np.mean([weak[m] for m in linear_motions]):+.1f} pp. "
               "A linear model gives the same reduction at both levels (every peak scales with the PGA); only the "
               "strain-compatible soil, or a yielding specimen, can change it"
               + (": here the storeys are hysteretic, and the reduction weakens with intensity in "
                  f"{sum(sc.weakening for sc in result.scores)} of {len(result.scores)} setting-views."
                  if st.get("specimen") == "nonlinear" else
                  " (a campaign with emulator.specimen = \"nonlinear\" measures the second)."))
    out.append("* Magnitudes: the paper's values include its table's tracking error (its test peaks were 4-6 % "
               "below its numerical ones), a nonlinear specimen at the medium TianJin stage, and soil parameters "
               "it did not publish (Poisson's ratio, damping, mesh, the curves: assumed here, see the config). Our "
               "second record and artificial wave stand in for TianJin 1976 and PerSon, so per-motion numbers "
               "are not comparable; only trends are.")
    return out + [""]
