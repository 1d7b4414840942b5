"""Limits are never silent: every clip of the command limiter counted under one kind, the kinds
adding up; the trace's command_applied is the command after the table's governor."""

from __future__ import annotations

import json

import numpy as np
import pytest

from rtdsst.bridge.wire import measurement_row
from rtdsst.config import load_config, replace_in
from rtdsst.config.schema import LimitsSpec
from rtdsst.safety.kinematics import CommandLimiter
from rtdsst.table.limits import LIMIT_KINDS

#: Where each quantity sits in a measurement row of the paper's specimen.
ROW = measurement_row()

DT = 1e-3


def _run(limiter, drives, pre_clipped=()):
    for k, u in enumerate(drives):
        row = np.array([u, u, 0.0, 1.0 if k in pre_clipped else 0.0])
        limiter.apply(k, row)
    counts = limiter.counts()
    assert counts["limited"] == sum(counts[f"limited_{kind}"] for kind in LIMIT_KINDS)
    return counts


def test_a_stroke_end_counts_as_stroke():
    # 3 m/s^2 held: braking at 40 m/s^2 must start before 0.01 m; the velocity stays ~0.24 m/s, far below 10
    counts = _run(CommandLimiter(LimitsSpec(stroke=0.01, velocity=10.0), DT), [3.0] * 2000)
    assert counts["limited"] > 100 and counts["limited_stroke"] == counts["limited"]  # it brakes, then creeps


def test_a_velocity_limit_counts_as_velocity():
    # 3 m/s^2 held: 0.1 m/s after 33 ms, then the velocity limit holds; 2 s at 0.1 m/s stays far from 100 m
    counts = _run(CommandLimiter(LimitsSpec(stroke=100.0, velocity=0.1), DT), [3.0] * 2000)
    assert counts["limited"] == pytest.approx(2000 - 33, abs=2)
    assert counts["limited_velocity"] == counts["limited"]


def test_an_acceleration_beyond_the_limit_counts_as_acceleration_whoever_clipped_it():
    limiter = CommandLimiter(LimitsSpec(stroke=100.0, velocity=100.0, acceleration=40.0), DT)
    # 50 m/s^2 passed by the block unclipped (the governor clips it), then 20 samples the block clipped
    counts = _run(limiter, [50.0] * 10 + [-40.0] * 20, pre_clipped=range(10, 30))
    assert counts == {"limited": 30, "limited_invalid": 0, "limited_acceleration": 30, "limited_velocity": 0,
                      "limited_stroke": 0}


def test_a_non_finite_drive_counts_as_invalid_whoever_replaced_it():
    limiter = CommandLimiter(LimitsSpec(), DT)
    # a NaN the governor replaces by 0, then a NaN the block already replaced by 0 (flagged)
    counts = _run(limiter, [1.0, np.nan, 1.0, 0.0, 1.0], pre_clipped=(3,))
    assert counts["limited"] == counts["limited_invalid"] == 2


def test_the_limiter_and_the_table_guard_attribute_a_run_alike():
    """One rule: the same drives through the limiter and through a governor watched by the guard count alike."""
    from rtdsst.config import TestConfig
    from rtdsst.safety.guard import TableGuard
    from rtdsst.safety.ramp import MotionLimits
    from rtdsst.table.limits import CommandGovernor

    limits = LimitsSpec(stroke=0.05, velocity=0.2, acceleration=40.0)
    t = np.arange(3000) * DT
    drives = 8.0 * np.sin(2 * np.pi * t) + np.where(np.arange(3000) % 400 == 0, 90.0, 0.0)
    drives[[700, 1900]] = np.nan
    counts = _run(CommandLimiter(limits, DT), drives)
    governor = CommandGovernor(limits.stroke, limits.velocity, limits.acceleration, DT)
    guard = TableGuard(limits, TestConfig().safety, DT, MotionLimits.of_governor(governor))
    row = [0.0] * 16
    for k, u in enumerate(drives.tolist()):
        guard.check(k, u, governor.step(u), row)
    assert {key: n for key, n in guard.counts().items() if key != "force_exceeded"} == counts
    assert counts["limited_invalid"] == 2 and counts["limited_acceleration"] == 8  # 8 spikes of 90 m/s^2
    assert counts["limited_velocity"] > 0 and counts["limited_stroke"] > 0


def test_the_kinds_add_up_on_a_mixed_run_and_reset_clears_them():
    limiter = CommandLimiter(LimitsSpec(stroke=0.05, velocity=0.2, acceleration=40.0), DT)
    t = np.arange(3000) * DT
    drives = 5.0 * np.sin(2 * np.pi * t) + np.where(np.arange(3000) % 500 == 0, 80.0, 0.0)
    counts = _run(limiter, drives, pre_clipped=(250, 1250))
    assert counts["limited_acceleration"] == 6 + 2  # the 80 m/s^2 spikes and the two the block clipped
    assert counts["limited_stroke"] > 0 and counts["limited_velocity"] > 0
    limiter.reset()
    assert limiter.counts()["limited"] == 0 and limiter.state.state() == (0.0, 0.0, 0.0)


def test_the_trace_records_the_command_after_the_tables_governor():
    from rtdsst.loop.build import build_emulator_block

    config = replace_in(load_config(None), "limits.acceleration", 10.0)
    block = build_emulator_block(config)
    block.reset()
    out = np.zeros(ROW.size)
    block.step(0, 25.0, out)  # beyond the 10 m/s^2 limit: the table's governor clips it
    assert out[ROW.command_applied] < 10.0
    assert out[ROW.command_applied] == pytest.approx(10.0 * 0.999 / block.plant._table.impulse_l1_norm)
    block.step(1, 1.0, out)
    assert out[ROW.command_applied] == 1.0


def test_rtdsst_up_names_the_limits_that_acted_by_kind_after_a_fault_too(capsys, tmp_path):
    """The console clause from the nodes' counts (keys limited, limited_<kind>), quiet after a fault without any."""
    from types import SimpleNamespace

    from rtdsst.loop.summary import limit_counts, limits_text
    from rtdsst.nodes.launcher import Launcher

    limiter = CommandLimiter(LimitsSpec(stroke=0.01, velocity=0.1), DT)
    compensator = dict(late=0, lost=0, **_run(limiter, [3.0] * 2000))  # the velocity limit, then the stroke's
    velocity, stroke = compensator["limited_velocity"], compensator["limited_stroke"]
    assert velocity > 0 and stroke > 0
    nodes = {"soil": {"late": 0, "lost": 0}, "compensator": compensator,
             "link": {"limited": 0, "limited_stroke": 0, "force_exceeded": 1}}
    assert limits_text(limit_counts(nodes)) == \
        f"compensator changed {velocity + stroke} samples (velocity {velocity}, stroke {stroke})"
    fault = SimpleNamespace(record=lambda: {"cause": "limit"})
    me = SimpleNamespace(run_dir=tmp_path, names=tuple(nodes), loop_nodes=("soil", "compensator", "link"),
                         interrupted="", fault=fault, recorder_lost=None, table="link", procs={})
    for name, stats in nodes.items():
        (tmp_path / f"{name}.json").write_text(json.dumps(stats))
    Launcher._fault_summary(me, 2000, 1.0, 1)
    assert f"rtdsst-up: limits: compensator changed {velocity + stroke} samples" in capsys.readouterr().err
    assert json.loads((tmp_path / "summary.json").read_text())["limited"]["compensator"]["limited"] == velocity + stroke
    (tmp_path / "compensator.json").write_text(json.dumps({"late": 0, "lost": 0, "limited": 0}))
    Launcher._fault_summary(me, 2000, 1.0, 1)
    assert "limits:" not in capsys.readouterr().err
