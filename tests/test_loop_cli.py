"""``rtdsst loop``: the in-process reference loop on the command line."""

from __future__ import annotations

import json

import numpy as np

import test_loop_standin as standin
from rtdsst.cli.main import main
from rtdsst.config import TestConfig, replace_in
from rtdsst.loop import LoopTrace, run_blocks


def test_rtdsst_loop_writes_the_reference_trace_and_reports(tmp_path, capsys):
    out = tmp_path / "loop.npz"
    code = main(["loop", "--blocks", "test_loop_standin", "--duration", "0.5", "--out", str(out)])
    assert code == 0
    report = json.loads(capsys.readouterr().out)
    assert report["steps"] == 501
    trace = LoopTrace.load(out)
    expected = run_blocks(standin.build_blocks(replace_in(TestConfig(), "motion.duration", 0.5)))
    assert np.array_equal(trace.measurement, expected.measurement)
    assert report["peaks"]["measurement.a5"] == np.max(np.abs(expected.column("measurement", "a5")))
    assert set(report["comparison"]) == {"ess-eq", "ess"}
