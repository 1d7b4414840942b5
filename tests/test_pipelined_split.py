"""The split processes (rtdsst-up) run ``loop.schedule = "pipelined"``: lockstep reproduces the in-process loop.

The reference is :func:`rtdsst.loop.run_blocks` on blocks built from the same config
(its pipelined schedule: the compensator's step k takes reference k-1, the table's
command k-1, rest at step 0), which calls the same step functions on the same floats:
equal bit for bit. The ring's own bit-for-bit test is ``test_nodes_split.py``.
"""

from __future__ import annotations

import json
import os
import subprocess

import numpy as np
import pytest

import test_loop_standin as standin
from rtdsst.config import load_config as read_config
from rtdsst.config import replace_in
from rtdsst.errors import ConfigError
from rtdsst.loop import LoopBlocks, LoopTrace, run_blocks
from rtdsst.nodes.runner import check_split_schedule

N_STEPS = 2001  # 2 s at 1000 Hz, the stand-in's motion


def _run(out, *extra):
    proc = subprocess.run(standin.up_command(out, "--duration", "2", *extra), env=standin.subprocess_env(),
                          capture_output=True, text=True, timeout=180)
    return proc, out


def _reference(config) -> LoopTrace:
    """The in-process loop on the stand-in's blocks, on the config's schedule."""
    blocks = LoopBlocks(standin.build_soil_block(config), standin.build_compensator_block(config),
                        standin.build_emulator_block(config), standin.loop_dt(config), config.loop.schedule)
    return run_blocks(blocks)


@pytest.fixture(scope="module")
def pipelined(tmp_path_factory):
    out = tmp_path_factory.mktemp("pipelined")
    toml = out / "pipelined.toml"
    toml.write_text('[loop]\nschedule = "pipelined"\n')
    proc, _ = _run(out / "run", "--config", str(toml), "--mode", "lockstep")
    assert proc.returncode == 0, proc.stderr[-2000:]
    run = out / "run"
    return run, json.loads((run / "summary.json").read_text()), LoopTrace.load(run / "trace.npz")


@pytest.mark.slow
@pytest.mark.realtime  # starts 4 processes; never beside another process test
def test_pipelined_lockstep_equals_the_in_process_loop_bit_for_bit(pipelined):
    out, summary, trace = pipelined
    config = read_config(out / "config.json")
    assert config.loop.schedule == "pipelined" and config.loop.mode == "lockstep"
    ref = _reference(config)
    assert summary["steps"] == summary["n_steps"] == ref.n_steps == N_STEPS
    for channel in ("reference", "command", "measurement"):
        assert np.array_equal(getattr(trace, channel), getattr(ref, channel)), channel
    # the schedule itself, read from the rows: the table's sample k applied command k-1 (none at k = 0)
    steps = trace.column("measurement", "command_step")
    np.testing.assert_array_equal(steps, np.arange(N_STEPS) - 1)
    # and it is not the ring's loop: the same blocks run as a ring give other numbers
    assert not np.array_equal(_reference(replace_in(config, "loop.schedule", "ring")).command, trace.command)
    assert summary["lost_total"] == 0
    assert all(p["exit_code"] == 0 for p in summary["processes"].values())


@pytest.mark.slow
@pytest.mark.realtime
def test_recorder_summary_and_report_of_a_pipelined_run(pipelined, tmp_path):
    from rtdsst.report import write_run_report

    out, summary, trace = pipelined
    if (out / "recorder.json").exists():
        rec = json.loads((out / "recorder.json").read_text())
        key = f"rtdsst/{summary['run_id']}/table"
        assert rec["messages"][f"{key}/measurement"] == rec["messages"][f"{key}/command"] == N_STEPS
    assert summary["peaks"]["measurement.a5"]["value"] == pytest.approx(
        np.max(np.abs(trace.column("measurement", "a5"))))
    assert np.isfinite(summary["comparison"]["ess-eq"]["equipment_top"]["nrms_pct"])
    text = write_run_report(out, tmp_path).path.read_text()
    # every sample applied the command its schedule says (k-1): none of them held an older one
    row = next(line for line in text.splitlines() if "applied an older (held) command" in line)
    assert row.split("|")[2].strip() == "0", row
    assert all(summary["nodes"][n]["held"] == 0 for n in ("soil", "compensator", "emulator"))


def test_the_link_node_and_a_lab_table_refuse_the_pipelined_schedule():
    from rtdsst.config import TestConfig

    config = replace_in(replace_in(TestConfig(), "loop.schedule", "pipelined"), "loop.mode", "lockstep")
    check_split_schedule(config)  # rtdsst's own table: accepted
    check_split_schedule(config, "emulator")
    with pytest.raises(ConfigError, match='expected "ring" with a lab\'s table'):
        check_split_schedule(config, "link")
    with pytest.raises(ConfigError, match='table.link.kind = "udp"'):
        check_split_schedule(replace_in(config, "table.link.kind", "udp"))
    check_split_schedule(replace_in(config, "loop.schedule", "ring"), "link")  # the ring: always


@pytest.mark.slow
@pytest.mark.realtime
@pytest.mark.parametrize("followers", ["one-process", "separate"])
def test_pipelined_in_real_time_equals_the_in_process_loop_bit_for_bit_through_the_mailboxes(tmp_path, followers):
    from rtdsst.bridge.mailbox import mailbox_path

    toml = tmp_path / "pipelined.toml"
    toml.write_text(f'[loop]\nschedule = "pipelined"\n[realtime]\nfollowers = "{followers}"\n')
    run_id = f"test-pipelined-{os.getpid()}"
    stale = mailbox_path(run_id, "reference")  # a killed run of the same id left its file: removed first
    stale.write_bytes(b"old")
    try:
        proc, _ = _run(tmp_path / "run", "--config", str(toml), "--mode", "realtime", "--rate", "2048",
                       "--run-id", run_id)
    finally:
        stale.unlink(missing_ok=True)
    assert proc.returncode == 0, proc.stderr[-2000:]
    run = tmp_path / "run"
    summary = json.loads((run / "summary.json").read_text())
    config = read_config(run / "config.json")
    assert config.loop.mode == "realtime" and config.loop.rate == 2048
    trace, ref = LoopTrace.load(run / "trace.npz"), _reference(config)
    assert summary["steps"] == summary["n_steps"] == ref.n_steps
    # each node on its own clock, late or not, and never an older input: the in-process loop's numbers
    for channel in ("reference", "command", "measurement"):
        assert np.array_equal(getattr(trace, channel), getattr(ref, channel)), channel
    np.testing.assert_array_equal(trace.column("measurement", "command_step"), np.arange(ref.n_steps) - 1)
    assert all(summary["nodes"][n]["held"] == 0 for n in ("soil", "compensator", "emulator"))
    # the loop's data went through the mailboxes, not the bus: the recorder had them from the taps (on a noisy
    # host the followers' catch-up at FIFO can starve it: rtdsst-up then completes its file from the nodes'
    # files, once seen with two processes of followers), and the run file has every step
    key = f"rtdsst/{summary['run_id']}"
    if not summary.get("recorder_lost"):
        rec = json.loads((run / "recorder.json").read_text())
        assert rec["messages"][f"{key}/table/measurement"] == rec["messages"][f"{key}/soil/reference"] == ref.n_steps
    from rtdsst.recording import read_run

    recording = read_run(run / "run.mcap")
    assert len(recording[f"{key}/table/measurement"]) == len(recording[f"{key}/soil/reference"]) == ref.n_steps
    assert not any(mailbox_path(summary["run_id"], ch).exists() for ch in ("reference", "command", "measurement"))
    # the soil keeps the critical core; its followers run on the others (where permitted)
    cpus = {n: json.loads((run / f"{n}.json").read_text())["realtime"]["cpus"] for n in ("soil", "compensator",
                                                                                       "emulator")}
    if len(cpus["soil"]) == 1 and (os.cpu_count() or 1) > 1:
        assert cpus["soil"][0] not in cpus["compensator"] + cpus["emulator"], cpus
    # the followers in one process (its one wake-up a step) or a process each; the soil in its own
    pid = {n: p["pid"] for n, p in summary["processes"].items()}
    assert pid["soil"] not in (pid["compensator"], pid["emulator"])
    assert (pid["compensator"] == pid["emulator"]) == (followers == "one-process"), pid
    logs = {p.name for p in (run / "logs").iterdir()}
    assert ("emulator+compensator.log" in logs) == (followers == "one-process"), logs


def test_pipelined_real_time_is_refused_across_hosts():
    from rtdsst.config import TestConfig

    config = replace_in(replace_in(TestConfig(), "loop.schedule", "pipelined"), "loop.mode", "realtime")
    check_split_schedule(config)  # one host: accepted
    with pytest.raises(ConfigError, match='zenoh.profile: found "multihost".*shared memory'):
        check_split_schedule(replace_in(config, "zenoh.profile", "multihost"))
    check_split_schedule(replace_in(replace_in(config, "zenoh.profile", "multihost"), "loop.mode", "lockstep"))
