"""``campaign.md`` + ``campaign.json`` + PNGs of the paper's matrix, next to Tables 3-4.

The paper's numbers (:mod:`rtdsst.report.paper_tables`) come from a physical test;
ours from the linear integrated models. The tables put them side by side and the
text says where the trends agree and why they differ.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rtdsst.analysis.campaign import QUANTITIES, CampaignResult
from rtdsst.report import figures as fig
from rtdsst.report import paper_tables as paper
from rtdsst.report.markdown import fmt, image, make_dir, table, write_text
from rtdsst.json_io import json_default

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
              + ". The paper's numbers are from its PHYSICAL shaking-table test: compare trends, not values.", ""]
    motion_rows = [[m.key, m.label, m.paper_motion, fmt(m.dt, 3), m.acceleration.size, m.note] for m in result.motions]
    lines += [table(["key", "motion", "stands for (paper)", "dt [s]", "points", "note"], motion_rows), ""]

    # Tables 3 and 4 side by side.
    for number, quantity, ptable in ((3, "equipment_top_acceleration", paper.TABLE3_EQUIPMENT_TOP),
                                     (4, "structure_top_acceleration", paper.TABLE4_STRUCTURE_TOP)):
        dof = -1 if quantity.startswith("equipment") else -2
        rows = []
        for c in result.cells:
            es_v = c.peaks["ES"]["absolute_acceleration"][dof]
            ess_v = c.peaks["ESS"]["absolute_acceleration"][dof]
            sf_v = c.peaks["ES-surface"]["absolute_acceleration"][dof]
            p_es, p_ess = (_paper_value(ptable, c.stage, c.paper_motion, s) for s in ("ES", "ESS"))
            p_red = paper.reduction_pct(p_es, p_ess) if p_es is not None else None
            rows.append([c.stage, labels[c.motion], fmt(es_v, 2), fmt(ess_v, 2), fmt(c.reductions_pct[quantity], 1, True),
                         fmt(sf_v, 2), fmt(c.surface_reductions_pct[quantity], 1, True),
                         c.paper_motion, fmt(p_es, 2), fmt(p_ess, 2), fmt(p_red, 1, True)])
        tables[f"table{number}"] = rows
        what = QUANTITIES[quantity][0]
        lines += [f"## Table {number}: {what} [m/s^2]", "",
                  table(["stage", "motion", "ES (ours)", "ESS (ours)", "reduction [%] (ours)",
                         "ES-surface (ours)", "reduction vs ES-surface [%]",
                         "paper motion", "ES (paper)", "ESS (paper)", "reduction [%] (paper)"], rows), ""]

    # Other reductions stated in the paper's text.
    rows = []
    for c in result.cells:
        for q in ("base_shear", "equipment_top_displacement", "structure_top_displacement"):
            rows.append([c.stage, labels[c.motion], QUANTITIES[q][0], fmt(c.reductions_pct[q], 1, True),
                         fmt(c.surface_reductions_pct[q], 1, True), fmt(_paper_stated(q, c.stage, c.paper_motion), 1, True)])
    tables["other_reductions"] = rows
    lines += ["## Base shear (Figs. 12-13) and peak displacements (Figs. 14-15): reductions ESS vs ES [%]", "",
              "Positive = lower with the soil. Displacements are relative to the structure's base.", "",
              table(["stage", "motion", "quantity", "ours vs ES", "ours vs ES-surface", "paper"], rows), ""]

    # Site amplification: why the bedrock-driven ESS is higher.
    rows = [[c.stage, labels[c.motion], fmt(c.pga, 2), fmt(c.surface_pga, 2), fmt(c.surface_pga / c.pga, 2),
             fmt(c.peaks["ESS"]["foundation_abs_acc"], 2)] for c in result.cells]
    tables["site_amplification"] = rows
    lines += ["## Site amplification of the soil model", "",
              table(["stage", "motion", "bedrock PGA [m/s^2]", "surface peak, massless ES [m/s^2]",
                     "amplification", "foundation peak, ESS [m/s^2]"], rows), ""]

    if result.settings.get("with_loop"):
        rows = []
        for c in result.cells:
            e = c.loop_vs_integrated.get("ess", {})
            rows.append([c.stage, labels[c.motion],
                         fmt(e.get("equipment_top", {}).get("peak_error_pct"), 2, True),
                         fmt(e.get("equipment_top", {}).get("nrms_pct"), 2),
                         fmt(e.get("structure_top", {}).get("peak_error_pct"), 2, True),
                         fmt(e.get("structure_top", {}).get("nrms_pct"), 2)])
        tables["loop_vs_integrated"] = rows
        lines += ["## In-process RTDSST loop against the integrated ESS (Fig. 10)", "",
                  "The paper's test peaks were lower than its numerical ones by 6.0 / 4.5 / 3.8 % (minor).", "",
                  table(["stage", "motion", "equipment top peak error [%]", "equipment top NRMS [%]",
                         "structure top peak error [%]", "structure top NRMS [%]"], rows), ""]

    lines += ["## Figures", ""]
    for stage in result.settings["stages"]:
        cells = [c for c in result.cells if c.stage == stage]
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
    cats = [f"{c.stage} {labels[c.motion]}" for c in result.cells]
    for quantity in ("equipment_top_acceleration", "structure_top_acceleration"):
        series = {"ours (ESS vs ES)": [c.reductions_pct[quantity] for c in result.cells],
                  "ours (ESS vs ES-surface)": [c.surface_reductions_pct[quantity] for c in result.cells],
                  "paper (physical test)": [_paper_stated(quantity, c.stage, c.paper_motion) for c in result.cells]}
        path = fig.grouped_bars(fig_dir / f"reductions_{quantity}.png",
                                f"Reduction of the {QUANTITIES[quantity][0]} by the soil - {title}", cats, series,
                                "reduction ESS vs ES [%]")
        figures.append(path)
        lines += [image(f"reductions {quantity}", path, out), ""]

    lines += ["## Where and why ours differ from the paper", ""] + _discussion(result)
    md = write_text(out / "campaign.md", "\n".join(lines) + "\n")
    data = result.to_dict()
    data["paper"] = {"table3_equipment_top": {f"{k[0]}/{k[1]}": dict(v) for k, v in paper.TABLE3_EQUIPMENT_TOP.items()},
                     "table4_structure_top": {f"{k[0]}/{k[1]}": dict(v) for k, v in paper.TABLE4_STRUCTURE_TOP.items()},
                     "stated_reductions_pct": {f"{k[0]}/{k[1]}": list(v) for k, v in paper.STATED_REDUCTIONS_PCT.items()}}
    js = write_text(out / "campaign.json", json.dumps(data, indent=2, default=json_default) + "\n")
    return CampaignFiles(md, js, tuple(figures), tables)


def _discussion(result: CampaignResult) -> list[str]:
    """Bullet points comparing the trends, computed from the numbers."""
    out = []
    q_eq, q_st = "equipment_top_acceleration", "structure_top_acceleration"
    n = len(result.cells)
    lower = sum(1 for c in result.cells if c.reductions_pct[q_eq] > 0)
    lower_sf = sum(1 for c in result.cells if c.surface_reductions_pct[q_eq] > 0)
    amp = [c.surface_pga / c.pga for c in result.cells]
    st = result.settings
    vs = ", ".join(f"{v:.0f}" for v in st.get("soil_shear_wave_speeds", []))
    hs = ", ".join(f"{h:g}" for h in st.get("soil_layer_thicknesses", []))
    out.append(f"* Sign of the soil effect: the paper's ESS is lower than its ES in every cell. Ours (ESS vs ES "
               f"on the same bedrock motion) is lower in {lower} of {n} cells for the equipment top. Our soil "
               f"model amplifies the bedrock motion by {min(amp):.2f}-{max(amp):.2f} at the surface (table above): "
               f"the layers (Vs {vs} m/s, thicknesses {hs} m, top down) give a first soil frequency of "
               f"{st.get('first_ritz_frequency_hz', float('nan')):.2f} Hz (first Ritz vector), near the ES's first "
               f"mode ({st.get('es_first_frequency_hz', float('nan')):.2f} Hz), so a bedrock-driven ESS meets a "
               "stronger motion, concentrated near its own first mode, than the ES on the rigid table.")
    sf = [c.surface_reductions_pct[q_eq] for c in result.cells]
    sf_st = [c.surface_reductions_pct[q_st] for c in result.cells]
    out.append(f"* Interaction alone: against the ES driven by the surface motion (ES-surface), the ESS is lower in "
               f"{lower_sf} of {n} cells for the equipment top; the interaction changes the equipment-top peak by "
               f"{-max(sf):+.1f} to {-min(sf):+.1f} % and the structure-top peak by {-max(sf_st):+.1f} to "
               f"{-min(sf_st):+.1f} % (negative = lower), where the paper found reductions of 3.7-18.3 % and "
               "10.9-23.6 %. The paper does not say where its input motion was applied nor how its soil model "
               "was scaled to the specimen, so which ES reference its Tables 3-4 correspond to cannot be told "
               "from its text; neither of ours reproduces its consistent reductions with the published soil "
               "parameters and our assumed Poisson's ratio, 5 % Rayleigh damping and viscoelastic boundaries.")
    by_stage = {}
    for c in result.cells:
        by_stage.setdefault(c.stage, []).append(c.surface_reductions_pct[q_eq])
    if {"minor", "medium"} <= set(by_stage):
        mi, me = np.mean(by_stage["minor"]), np.mean(by_stage["medium"])
        out.append(f"* Intensity: the paper's soil effect weakens from minor to medium (nonlinearity of the "
                   f"specimen at the medium stage, TianJin). Our models are linear, so every reduction is the same "
                   f"at both stages up to the motion's own shape: mean equipment-top reduction vs ES-surface "
                   f"{mi:+.1f} % (minor) and {me:+.1f} % (medium). A difference between stages in ours can come only "
                   "from a motion whose shape changes with the level (none here: each record is scaled).")
    out.append("* Magnitudes: the paper's values include its table's tracking error (its test peaks were 4-6 % "
               "below its numerical ones), a nonlinear specimen at the medium TianJin stage, and soil parameters "
               "it did not publish (Poisson's ratio, damping, mesh: assumed here, see the config). Our second "
               "record and artificial wave are stand-ins for TianJin 1976 and PerSon, so per-motion numbers "
               "are not comparable; only trends are.")
    out.append("* Structure vs equipment: in the paper the structure-top reduction is larger than the "
               "equipment-top one in most cells; compare the two tables above for ours "
               f"(mean vs ES-surface: equipment {np.mean([c.surface_reductions_pct[q_eq] for c in result.cells]):+.1f} %, "
               f"structure {np.mean([c.surface_reductions_pct[q_st] for c in result.cells]):+.1f} %).")
    return out + [""]
