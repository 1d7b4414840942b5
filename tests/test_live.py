"""The live view: a Foxglove WebSocket client connected to it receives every channel of a run.

The viewer (``bench/foxglove_viewer.py``) speaks the Foxglove WebSocket protocol itself
(``websockets``): it reads the server's ``advertise``, subscribes to every channel and
decodes the binary message frames (opcode 1, subscription id, log time, payload). What
it receives is checked against what was put on the bus, byte for byte.
"""

from __future__ import annotations

import json
import os
import re
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

zenoh = pytest.importorskip("zenoh")
pytest.importorskip("foxglove")
pytest.importorskip("websockets")

from rtdsst.bridge import wire  # noqa: E402
from rtdsst.bridge.zenoh_config import free_loopback_endpoint, load_zenoh_config  # noqa: E402
from rtdsst.config import load_config, replace_in  # noqa: E402
from rtdsst.live import follow, serve  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))
from foxglove_viewer import Viewer  # noqa: E402

CDR = b"\x00\x01\x00\x00"
STEP_NS = 1_000_000  # the default config's 1 kHz
WAIT_S = 30.0


class Bus:
    """Stands in for a run: the rendezvous, the loop nodes' taps, heartbeats, control, events."""

    def __init__(self, run: str, endpoint: str):
        self.keys = wire.Keys(run)
        self.session = zenoh.open(load_zenoh_config("local", listen=[endpoint], connect=[]))
        block = dict(congestion_control=zenoh.CongestionControl.BLOCK)
        self.taps = {node: self.session.declare_publisher(self.keys.tap(node), **block)
                     for node in ("soil", "compensator", "emulator")}
        self.pub = {key: self.session.declare_publisher(key, **block)
                    for key in (self.keys.control, self.keys.abort, self.keys.ramp, self.keys.status("soil"),
                                self.keys.status("emulator"), self.keys.event("emulator"))}

    def put(self, key: str, data: bytes) -> None:
        self.pub[key].put(data)

    def close(self) -> None:
        self.session.close()


def _status(step: int) -> bytes:
    return wire.STATUS.pack(step, 0, time.time_ns(), (float(wire.NodeState.RUNNING), step, 0, 0, 0, 0, 1e-4, 2e-4))


def test_a_client_receives_every_channel_of_a_run_byte_for_byte(tmp_path):
    run, n = "livefake", 120
    endpoint = free_loopback_endpoint()
    bus = Bus(run, endpoint)
    config = replace_in(load_config(), "zenoh.run_id", run)
    stop = threading.Event()
    ready: dict = {}
    result: dict = {}

    def live() -> None:
        result["report"] = serve(config, run_id=run, connect=[endpoint], port=0, linger=0.5, stop_event=stop,
                                 off_critical=False, on_ready=lambda port: ready.setdefault("port", port))

    thread = threading.Thread(target=live, daemon=True)
    thread.start()
    client = None
    try:
        end = time.monotonic() + WAIT_S
        while "port" not in ready:
            assert thread.is_alive() and time.monotonic() < end, "the live view did not start"
            time.sleep(0.05)
        client = Viewer(ready["port"])
        assert client.subscribed.wait(WAIT_S), "no advertise from the live view"
        while client.count("/node/soil/status") == 0:  # routes exist end to end once a heartbeat got through
            assert time.monotonic() < end, "no heartbeat reached the client"
            bus.put(bus.keys.status("soil"), _status(0))
            time.sleep(0.05)
        rng = np.random.default_rng(7)
        sent = {ch: [] for ch in ("reference", "command", "measurement", "ramp")}
        bus.put(bus.keys.control, wire.CONTROL.pack(0, time.time_ns(), time.time_ns(), (wire.ControlCode.START, n)))
        batches = {"soil": b"", "compensator": b"", "emulator": b""}
        for k in range(n):
            for ch, sender, receiver in (("reference", "soil", "compensator"), ("command", "compensator", "emulator"),
                                         ("measurement", "emulator", "soil")):
                layout = wire.CHANNELS[ch].layout
                raw = layout.pack(k, k * STEP_NS, time.time_ns() + 10**9, rng.standard_normal(len(layout.fields)))
                sent[ch].append(raw)
                batches[sender] += raw  # every message is in its sender's tap and its receiver's
                batches[receiver] += raw
            if k % 10 == 9:
                for node, data in batches.items():
                    bus.taps[node].put(data)
                batches = {node: b"" for node in batches}
                bus.put(bus.keys.status("emulator"), _status(k + 1))
                time.sleep(0.01)
        bus.put(bus.keys.event("emulator"), json.dumps({"message": "ramp-down from x = 0.1 m", "level": "warning",
                                                         "step": n}).encode())
        abort = wire.ABORT.pack(n, 0, time.time_ns(), (int(wire.AbortCause.LIMIT), wire.node_index("emulator"), n))
        bus.put(bus.keys.abort, abort)
        for j in range(20):
            raw = wire.MEASUREMENT.pack(n + j, (n + j) * STEP_NS, time.time_ns(), rng.standard_normal(16))
            sent["ramp"].append(raw)
            bus.put(bus.keys.ramp, raw)
        bus.put(bus.keys.control, wire.CONTROL.pack(0, 0, time.time_ns(), (wire.ControlCode.STOP, 0)))
        thread.join(WAIT_S)  # the live view stops after the STOP's linger
        assert not thread.is_alive(), "the live view did not stop after control STOP"
    finally:
        stop.set()
        thread.join(WAIT_S)
        if client is not None:
            client.close()
        bus.close()
    got = client.received
    for ch, topic in (("reference", "/soil/reference"), ("command", "/table/command"),
                      ("measurement", "/table/measurement"), ("ramp", "/table/ramp")):
        frames = got.get(topic, [])
        assert [p for _t, p in frames] == [CDR + raw for raw in sent[ch]], f"{topic}: not every message, once, in order"
        steps = [struct.unpack_from("<Q", raw, 8)[0] for raw in sent[ch]]
        assert [t for t, _p in frames] == [k * STEP_NS for k in steps], f"{topic}: log time is not the sample time"
    assert [p for _t, p in got["/abort"]] == [CDR + abort]
    assert got["/abort"][0][0] == n * STEP_NS
    controls = [wire.CONTROL.unpack(p[4:]).values[0] for _t, p in got["/control"]]
    assert controls == [wire.ControlCode.START, wire.ControlCode.STOP]
    assert [t for t, _p in got["/node/emulator/status"]] == [10 * (i + 1) * STEP_NS for i in range(n // 10)]
    (event_time, event), = got["/events"]
    record = json.loads(event)
    assert (record["message"], record["level"], record["name"], record["step"]) == \
        ("ramp-down from x = 0.1 m", 3, "emulator", n)
    assert event_time == n * STEP_NS
    schemas_seen = {ch["topic"]: ch for ch in client.channels.values()}
    assert schemas_seen["/table/measurement"]["encoding"] == "cdr"
    assert schemas_seen["/table/measurement"]["schemaEncoding"] == "ros2msg"
    assert schemas_seen["/events"]["schemaName"] == "foxglove.Log"
    report = result["report"]
    assert report.reason == "the run ended" and report.counts["/table/measurement"] == n


def test_the_live_view_never_publishes_on_the_bus(tmp_path):
    """A watcher on every key of the run hears nothing from the live view, whatever it is fed."""
    run = "livequiet"
    endpoint = free_loopback_endpoint()
    bus = Bus(run, endpoint)
    heard: list[tuple[str, bytes]] = []
    watcher = bus.session.declare_subscriber(bus.keys.all(),
                                             lambda s: heard.append((str(s.key_expr), s.payload.to_bytes())))
    sent = []
    stop = threading.Event()
    config = replace_in(load_config(), "zenoh.run_id", run)
    thread = threading.Thread(target=serve, daemon=True, args=(config,),
                              kwargs=dict(run_id=run, connect=[endpoint], port=0, stop_event=stop,
                                          off_critical=False))
    thread.start()
    try:
        time.sleep(1.0)
        for k in range(20):
            sent.append((bus.keys.status("soil"), _status(k)))
            bus.put(*sent[-1])
            time.sleep(0.02)
        time.sleep(0.5)
    finally:
        stop.set()
        thread.join(WAIT_S)
        watcher.undeclare()
        bus.close()
    # the watcher shares the stand-in's session: it hears the stand-in's own puts, and nothing else
    assert heard == sent, f"the live view put on {sorted({k for k, _p in heard} - {k for k, _p in sent})}"


# silence: waits the silence out (make test runs it)
@pytest.mark.parametrize("ending", ["up-failed", pytest.param("silence", marks=pytest.mark.slow)])
def test_the_live_view_stops_when_the_run_is_over_without_a_stop(ending):
    """After a fault rtdsst-up may stop every process without a STOP: its final heartbeat, or the
    bus falling silent once the run was heard, ends the live view."""
    run = f"liveend{ending.replace('-', '')}"
    endpoint = free_loopback_endpoint()
    bus = Bus(run, endpoint)
    up = bus.session.declare_publisher(bus.keys.status("up"))
    config = replace_in(load_config(), "zenoh.run_id", run)
    result: dict = {}
    stop = threading.Event()
    thread = threading.Thread(target=lambda: result.update(report=serve(
        config, run_id=run, connect=[endpoint], port=0, linger=0.2, idle_timeout=1.0, stop_event=stop,
        off_critical=False)), daemon=True)
    thread.start()
    try:
        time.sleep(2.0)  # silent before the run: no idle timeout yet
        assert thread.is_alive()
        state = wire.NodeState.FAILED if ending == "up-failed" else wire.NodeState.RUNNING
        end = time.monotonic() + WAIT_S
        beats = 0
        while thread.is_alive() and time.monotonic() < end:
            if ending == "up-failed" or beats < 10:  # a second of heartbeats (the first may be dropped), then none
                up.put(wire.STATUS.pack(5, 0, time.time_ns(), (float(state), 5, 0, 0, 0, 0, 0.0, 0.0)))
                beats += 1
            time.sleep(0.1)
    finally:
        stop.set()
        thread.join(WAIT_S)
        bus.close()
    assert result["report"].reason == ("the run ended" if ending == "up-failed" else "nothing heard for 1 s")


def test_follow_serves_a_run_file_as_its_recorder_writes_it(tmp_path):
    """--follow: no bus at all; every message the recorder flushes reaches the client, unchanged,
    and the view ends once the recorder closes the file."""
    from rtdsst.recording import RunWriter

    path = tmp_path / "run.mcap"
    stop = threading.Event()
    ready: dict = {}
    result: dict = {}
    thread = threading.Thread(target=lambda: result.update(report=follow(
        load_config(), path=path, port=0, linger=0.3, poll_s=0.02, stop_event=stop, off_critical=False,
        on_ready=lambda port: ready.setdefault("port", port))), daemon=True)
    thread.start()
    client = None
    sent = []
    try:
        end = time.monotonic() + WAIT_S
        while "port" not in ready:
            assert time.monotonic() < end
            time.sleep(0.02)
        client = Viewer(ready["port"])
        assert client.subscribed.wait(WAIT_S)  # a run's topics are advertised before the file exists
        time.sleep(0.3)  # the subscription is in
        writer = RunWriter(path, chunk_size=2000, events_topic="rtdsst/follow/events")
        keys = wire.Keys("follow")
        writer.write_wire(keys.status("soil"), _status(0), 1)
        for k in range(300):
            raw = wire.MEASUREMENT.pack(k, k * STEP_NS, time.time_ns(), [k / 7] * 16)
            writer.write_wire(keys.measurement, raw, time.time_ns())
            sent.append(CDR + raw)
            if k % 40 == 39:
                writer.flush()
                time.sleep(0.05)
        writer.log_event("ramp-down", step=300)
        writer.close()
        thread.join(WAIT_S)
        assert not thread.is_alive(), "the view did not end with the file"
    finally:
        stop.set()
        thread.join(WAIT_S)
        if client is not None:
            client.close()
    got = client.received
    assert [p for _t, p in got["/table/measurement"]] == sent  # every message, once, unchanged
    assert [t for t, _p in got["/table/measurement"]] == [k * STEP_NS for k in range(300)]
    assert len(got["/node/soil/status"]) == 1
    (_t, event), = got["/events"]
    assert json.loads(event)["message"] == "ramp-down"
    assert result["report"].reason == "the run file was closed"


def test_bad_input_is_one_line_and_exit_2():
    for argv, expected in ((["--run-id", "x/*"], "run id"), (["--run-id", "ok", "--port", "70000"], "--port"),
                           (["--run-id", "ok", "--config", "/nonexistent.toml"], "no such config file"),
                           ([], "--run-id ID"), (["--run-id", "a", "--follow", "b.mcap"], "one of them")):
        done = subprocess.run([sys.executable, "-m", "rtdsst.live", *argv], capture_output=True, text=True,
                              timeout=120, cwd=ROOT)
        lines = done.stderr.strip().splitlines()
        assert done.returncode == 2 and len(lines) == 1 and expected in lines[0], done.stderr
        assert "Traceback" not in done.stderr


@pytest.mark.slow
@pytest.mark.realtime
def test_a_client_connected_during_a_lockstep_run_receives_every_channel(tmp_path):
    """rtdsst-up (lockstep, 2 s) with the live view beside it: every topic of the run file reached the client,
    and what it received of the loop is the recording's bytes."""
    from rtdsst.recording import read_run

    run, out = "livereal", tmp_path / "run"
    endpoint = free_loopback_endpoint()
    env = dict(os.environ, RTDSST_CACHE_DIR=os.environ.get("RTDSST_CACHE_DIR", str(ROOT / "build" / "model-cache")))
    up = subprocess.Popen([sys.executable, "-m", "rtdsst.cli.up", "--mode", "lockstep", "--duration", "2",
                           "--endpoint", endpoint, "--run-id", run, "--out", str(out), "--quiet"],
                          cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    live = client = None
    try:
        _wait_listening(endpoint, up)
        live = subprocess.Popen([sys.executable, "-m", "rtdsst.live", "--run-id", run, "--connect", endpoint,
                                 "--port", "0"], cwd=ROOT, env=env, stderr=subprocess.PIPE, text=True)
        port = _served_port(live)
        client = Viewer(port)
        assert client.subscribed.wait(WAIT_S)
        up_err = up.communicate(timeout=600)[1]
        assert up.returncode == 0, up_err[-2000:]
        live_err = live.communicate(timeout=60)[1]
        assert live.returncode == 0, live_err
    finally:
        for proc in (up, live):
            if proc is not None and proc.poll() is None:
                proc.kill()
                proc.wait()
        if client is not None:
            client.close()
    recording = read_run(out / "run.mcap")
    got = client.received
    wire_topics = {t for t in recording}  # every wire topic of the run file came over the bus
    assert wire_topics <= {t for t, frames in got.items() if frames}, sorted(wire_topics - set(got))
    for channel in ("reference", "command", "measurement"):
        recorded = recording.channel(channel)
        layout = wire.CHANNELS[channel].layout
        by_step = {int(k): i for i, k in enumerate(recorded.steps)}
        frames = got[recorded.topic]
        assert len(frames) > 0.5 * len(recorded), f"{channel}: {len(frames)} of {len(recorded)} steps"
        for log_time, payload in frames:
            message = layout.unpack(payload[4:])
            row = by_step[message.step]
            assert log_time == message.step * STEP_NS == recorded.sample_time_ns[row]
            assert message.send_time_ns == recorded.send_time_ns[row]
            assert message.values == tuple(recorded.fields[f.name][row] for f in layout.fields)


def _wait_listening(endpoint: str, proc) -> None:
    import socket

    host, port = endpoint.split("/")[1].rsplit(":", 1)
    end = time.monotonic() + 300
    while time.monotonic() < end:
        assert proc.poll() is None, proc.stderr.read()[-2000:]
        try:
            with socket.create_connection((host, int(port)), timeout=0.5):
                return
        except OSError:
            time.sleep(0.1)
    pytest.fail(f"rtdsst-up never listened on {endpoint}")


def _served_port(proc) -> int:
    line = proc.stderr.readline()
    match = re.search(r"ws://127\.0\.0\.1:(\d+)", line)
    assert match, f"the live view said {line!r}"
    return int(match.group(1))


@pytest.mark.realtime
@pytest.mark.slow  # a live rtdsst-up run with a viewer (120 s on a loaded 2-core machine)
def test_rtdsst_up_live_serves_the_run_while_it_runs(tmp_path):
    """``rtdsst-up --live PORT``: a client connected while the test runs receives every loop channel."""
    import socket

    sys.path.insert(0, str(ROOT / "tests"))
    import test_loop_standin as standin
    from rtdsst.recording import read_run

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    out = tmp_path / "run"
    up = subprocess.Popen(standin.up_command(out, "--mode", "realtime", "--duration", "6", "--live", str(port)),
                          env=standin.subprocess_env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    client = Viewer(port, connect_within=120)  # rtdsst-up starts its view after the nodes
    try:
        assert client.subscribed.wait(120), "no advertise from the live view"
        err = up.communicate(timeout=300)[1]
    finally:
        if up.poll() is None:
            up.kill()
            up.wait()
        client.close()
    assert up.returncode == 0, err[-2000:]
    assert f"live view on ws://127.0.0.1:{port}" in err
    recording = read_run(out / "run.mcap")
    for channel in ("reference", "command", "measurement"):
        topic = recording.channel(channel).topic
        assert client.count(topic) > 0.5 * len(recording.channel(channel)), (channel, client.count(topic))
