"""Helpers shared by the loop nodes: block factories, pacing, end-of-run files."""

from __future__ import annotations

import importlib
import json
from pathlib import Path

import numpy as np

from rtdsst.errors import ConfigError


def blocks_module(spec: str):
    """The module building the loop blocks (default :mod:`rtdsst.loop.build`).

    It provides ``build_soil_block(config)``, ``build_compensator_block(config)``,
    ``build_emulator_block(config)``, ``loop_steps(config)`` and ``loop_dt(config)``.
    """
    try:
        return importlib.import_module(spec)
    except ImportError as exc:
        raise ConfigError(f"--blocks {spec!r}: cannot import the block factory module ({exc})") from None


def dt_ns(config) -> int:
    """Sample time of the loop [ns] (integer: every process computes the same grid)."""
    return int(round(1e9 / config.loop.rate))


def write_node_files(out_dir, name: str, stats: dict, **arrays) -> None:
    """``RUN_DIR/<name>.json`` (counters) and ``RUN_DIR/<name>.npz`` (its time histories)."""
    if out_dir is None:
        return
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / f"{name}.json").write_text(json.dumps(stats, indent=2, default=float) + "\n")
    np.savez(out / f"{name}.npz", **arrays)
