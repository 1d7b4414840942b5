"""bench/pipelined_realtime.py: its cases and the pids it reads CPU from (the runs themselves are the bench's)."""

from __future__ import annotations

import argparse

import pytest

from _bench import load_bench


def test_a_case_names_its_schedule_rate_and_followers():
    bench = load_bench("pipelined_realtime")
    assert bench.parse_case("ring:1000") == ("ring", 1000.0, "one-process")
    assert bench.parse_case("pipelined:4096:separate") == ("pipelined", 4096.0, "separate")
    for bad in ("pipelined", "lockstep:1000", "pipelined:2048:shared"):
        with pytest.raises(argparse.ArgumentTypeError, match="expected ring:RATE or pipelined:RATE"):
            bench.parse_case(bad)
    # the stored run compares both ways of the followers at 2048 and 4096 Hz
    compared = {"pipelined:2048", "pipelined:4096", "pipelined:2048:separate", "pipelined:4096:separate"}
    assert compared <= set(bench.CASES)


def test_the_nodes_of_one_process_share_its_pid(tmp_path, monkeypatch):
    up_runs = load_bench("up_runs")
    out = str(tmp_path / "run").encode()
    procs = {"11": [b"python", b"-m", b"rtdsst.cli.node_cmd", b"soil", b"--out", out],
             "12": [b"python", b"-m", b"rtdsst.cli.node_cmd", b"emulator", b"--out", out, b"--and",
                    b"compensator", b"--out", out],
             "13": [b"python", b"-m", b"rtdsst.cli.node_cmd", b"soil", b"--out", b"/elsewhere"]}
    monkeypatch.setattr(up_runs.os, "listdir", lambda path: list(procs) + ["self"])

    class Cmdline:
        def __init__(self, path):
            self.pid = str(path).split("/")[2]

        def read_bytes(self):
            return b"\0".join(procs[self.pid])

    monkeypatch.setattr(up_runs, "Path", Cmdline)
    assert up_runs.node_pids(tmp_path / "run") == {"soil": 11, "emulator": 12, "compensator": 12}


@pytest.mark.parametrize("schedule, delays", [("pipelined", (1, 1, 1)), ("ring", (0, 0, 1))])
def test_a_hop_is_timed_from_its_put_to_the_reader_s_step_that_takes_it(tmp_path, schedule, delays):
    import numpy as np

    bench = load_bench("pipelined_realtime")
    n, period = 100, 1_000_000  # ns
    grid = np.arange(n, dtype=np.int64) * period + 10_000_000
    put = {"soil": 20_000, "compensator": 300_000, "emulator": 600_000}  # each node's put in its period [ns]
    take = {"compensator": 50_000, "emulator": 350_000, "soil": 5_000}  # each reader's take of its input [ns]
    for name in ("soil", "compensator", "emulator"):
        np.savez(tmp_path / f"{name}.npz", send_ns=grid + put[name], input_ns=grid + take[name])
    hops = bench.hop_latency(tmp_path, schedule)
    for (channel, writer, reader), d in zip(bench.HOPS, delays):
        expected = (d * period + take[reader] - put[writer]) * 1e-3  # [us]
        assert hops[channel] == {"p50": pytest.approx(expected), "p99": pytest.approx(expected)}, channel
