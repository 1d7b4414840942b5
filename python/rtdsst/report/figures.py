"""PNG figures of the reports (matplotlib, Agg backend: no display needed).

Every figure has a title naming the run, axis labels with units and a legend.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rtdsst.errors import OutputError

DPI = 110
WIDTH_IN = 9.0


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=True)  # reports are written on servers and in CI
    import matplotlib.pyplot as plt

    return plt


@dataclass(frozen=True)
class Curve:
    """One line of a panel: values over ``time`` [s]."""

    label: str
    time: np.ndarray
    values: np.ndarray
    style: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Panel:
    """One axes of a stacked time-history figure."""

    ylabel: str
    curves: tuple[Curve, ...]
    subtitle: str = ""


def _save(fig, path: Path) -> Path:
    plt = _pyplot()
    try:
        fig.savefig(path, dpi=DPI)
    except OSError as exc:
        raise OutputError(f"{path}: cannot write the figure ({exc.strerror or exc})") from None
    finally:
        plt.close(fig)
    return path


def time_histories(path: Path, title: str, panels: list[Panel], xlabel: str = "time [s]") -> Path:
    """Stacked panels sharing the time axis."""
    plt = _pyplot()
    fig, axes = plt.subplots(len(panels), 1, figsize=(WIDTH_IN, 2.6 * len(panels) + 0.8), sharex=True,
                             squeeze=False, constrained_layout=True)
    for ax, panel in zip(axes[:, 0], panels):
        for curve in panel.curves:
            ax.plot(curve.time, curve.values, label=curve.label, linewidth=0.9, **curve.style)
        ax.set_ylabel(panel.ylabel)
        if panel.subtitle:
            ax.set_title(panel.subtitle, fontsize=9, loc="left")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
    axes[-1, 0].set_xlabel(xlabel)
    fig.suptitle(title, fontsize=11)
    return _save(fig, path)


def storey_profiles(path: Path, title: str, storey_labels: list[str], profiles: dict[str, np.ndarray],
                    xlabel: str, panels: dict[str, dict[str, np.ndarray]] | None = None) -> Path:
    """Peak value of every storey (y: storey) as one line per system; several panels optional.

    ``panels`` maps a panel title to ``{system: values}``; without it ``profiles`` is one panel.
    """
    plt = _pyplot()
    groups = panels or {"": profiles}
    fig, axes = plt.subplots(1, len(groups), figsize=(min(WIDTH_IN, max(7.0, 3.2 * len(groups) + 1.0)), 4.4),
                             squeeze=False, constrained_layout=True, sharey=True)
    y = np.arange(1, len(storey_labels) + 1)
    markers = ("o", "s", "^", "D")
    for ax, (sub, series) in zip(axes[0], groups.items()):
        for i, (name, values) in enumerate(series.items()):
            ax.plot(values, y, marker=markers[i % len(markers)], label=name)
        ax.set_xlabel(xlabel)
        ax.set_title(sub, fontsize=9)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8, loc="lower right")
        ax.set_xlim(left=0.0)
    axes[0, 0].set_yticks(y, storey_labels)
    axes[0, 0].set_ylabel("storey / DOF")
    fig.suptitle(title, fontsize=11)
    return _save(fig, path)


def latency_histogram(path: Path, title: str, latency_us: np.ndarray, deadline_us: float) -> Path:
    """Histogram of the cycle latency [us] with the sample time marked."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(WIDTH_IN, 3.8), constrained_layout=True)
    values = latency_us[np.isfinite(latency_us)]
    if values.size:
        hi = max(float(np.max(values)), deadline_us) * 1.05
        bins = np.linspace(min(0.0, float(np.min(values))), hi, 80)
        ax.hist(values, bins=bins, color="tab:blue", alpha=0.8, label=f"cycle latency ({values.size} steps)")
        ax.set_yscale("log")
        for q, style in ((50, ":"), (99, "--")):
            v = float(np.percentile(values, q))
            ax.axvline(v, color="k", linestyle=style, linewidth=0.9, label=f"p{q} = {v:.0f} us")
    ax.axvline(deadline_us, color="tab:red", linewidth=1.2, label=f"sample time {deadline_us:.0f} us")
    ax.set_xlabel("cycle latency: reference k sent -> measurement k sent [us]")
    ax.set_ylabel("steps")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title, fontsize=11)
    return _save(fig, path)


def grouped_bars(path: Path, title: str, categories: list[str], series: dict[str, list[float]], ylabel: str) -> Path:
    """Bars per category, one colour per series (e.g. reductions ours vs the paper's)."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(WIDTH_IN, 4.2), constrained_layout=True)
    x = np.arange(len(categories))
    width = 0.8 / max(1, len(series))
    for i, (name, values) in enumerate(series.items()):
        vals = np.array([np.nan if v is None else v for v in values], dtype=float)
        ax.bar(x + (i - (len(series) - 1) / 2) * width, vals, width, label=name)
    ax.axhline(0.0, color="k", linewidth=0.8)
    ax.set_xticks(x, categories, rotation=20, ha="right", fontsize=8)
    ax.set_ylabel(ylabel)
    ax.grid(True, axis="y", alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title, fontsize=11)
    return _save(fig, path)
