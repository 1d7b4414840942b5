"""The [table.link] section and the datagram codec, without a controller.

References are independent of the codec: byte strings built with ``struct`` by hand,
the worked example of bridge/datagram.md, closed forms of the command's kinematics.
"""

from __future__ import annotations

import math
import re
import struct
from pathlib import Path

import numpy as np
import pytest

from _link_layouts import LOOP_FEEDS, SENSOR_HEAD, channels, layout_toml
from rtdsst.config import load_config, parse_config
from rtdsst.config.schema import LINK_COMMAND_MAGIC, LINK_SENSOR_MAGIC, LimitsSpec
from rtdsst.errors import ConfigError, RtdsstError
from rtdsst.link import Check, CommandEncoder, CommandShaper, DatagramLayout, SensorDecoder, check_channels
from rtdsst.link.codec import channel_bounds
from rtdsst.link.errors import LinkError, SensorCheckError
from rtdsst.link.udp import UdpLink

ROOT = Path(__file__).resolve().parents[1]
DATAGRAM_DOC = ROOT / "bridge" / "datagram.md"

#: A full sensor layout in TOML (the loop's six channels), to which a test adds or changes fields.
SENSOR_TOML = layout_toml("sensors", *SENSOR_HEAD, *channels(*LOOP_FEEDS))


def link_config(extra: str = "", sensors: str = SENSOR_TOML):
    return parse_config('[table.link]\nkind = "udp"\n' + extra + sensors, source="link.toml")


# ---------------------------------------------------------------------------- the schema


def test_default_is_the_emulator_and_the_default_layouts_have_their_documented_sizes():
    link = load_config().table.link
    assert link.kind == "emulator" and not link.armed and link.clock == "rtdsst"
    assert DatagramLayout(link.command).size == 48
    assert DatagramLayout(link.sensors).size == 88
    assert link.command[0].value == LINK_COMMAND_MAGIC and struct.pack("<I", LINK_COMMAND_MAGIC) == b"RTDC"
    assert link.sensors[0].value == LINK_SENSOR_MAGIC and struct.pack("<I", LINK_SENSOR_MAGIC) == b"RTDS"


@pytest.mark.parametrize("toml, key, words", [
    ('[table.link]\nport = 70000\n', "table.link.port", "<= 65535"),
    ('[table.link]\nclock = "gps"\n', "table.link.clock", "'rtdsst', 'controller'"),
    ('[table.link]\nkind = "daq"\n', "table.link.kind", "'emulator', 'udp', 'outside'"),
    ('[table.link]\narmed = 1\n', "table.link.armed", "true or false"),
    ('[table.link]\nspeed = 3\n', "table.link.speed", "unknown key"),
    ('[[table.link.sensors]]\nname = "temperature"\n', "table.link.sensors[0].name", "expected one of"),
    ('[[table.link.sensors]]\nname = "channel"\nfeeds = "a1"\ngain = 0.0\n', "table.link.sensors[0].gain",
     "non-zero"),
    ('[[table.link.sensors]]\nname = "channel"\nfeeds = "a_0"\n', "table.link.sensors[0].feeds", "'a_table'"),
    ('[[table.link.sensors]]\nname = "step"\ntype = "u32"\n[[table.link.sensors]]\nname = "channel"\nfeeds = "a9"\n',
     "table.link.sensors[1].feeds", "measurement of this 5-DOF specimen"),
    ('[[table.link.sensors]]\nname = "step"\ntype = "f32"\n', "table.link.sensors[0].type", "integer type"),
    ('[[table.link.sensors]]\nname = "magic"\ntype = "u16"\nvalue = 70000\n', "table.link.sensors[0].value",
     "fits in u16"),
    ('[[table.link.sensors]]\nname = "step"\ntype = "u32"\nfeeds = "a1"\n', "table.link.sensors[0].feeds",
     "only a channel"),
])
def test_a_bad_link_setting_gets_one_message_naming_the_key(toml, key, words):
    with pytest.raises(ConfigError) as err:
        parse_config(toml, source="lab.toml")
    text = str(err.value)
    assert "\n" not in text and text.startswith("lab.toml: ") and key in text and words in text


def test_a_duplicated_field_or_channel_names_both_places():
    with pytest.raises(ConfigError, match=r"\[table.link.sensors\[2\].name\] = .*step.*already sensors\[1\]"):
        link_config(sensors=SENSOR_TOML.replace('name = "step"\ntype = "u32"\n',
                                                'name = "step"\ntype = "u32"\n[[table.link.sensors]]\n'
                                                'name = "step"\ntype = "u16"\n'))
    twice = SENSOR_TOML + '[[table.link.sensors]]\nname = "channel"\nfeeds = "a3"\n'
    with pytest.raises(ConfigError, match=r"sensors\[8\].feeds.*channel feeding 'a3' is already sensors\[5\]"):
        link_config(sensors=twice)


def test_a_layout_without_the_loop_channels_or_a_step_is_refused():
    without_a4 = SENSOR_TOML.replace('feeds = "a4"', 'feeds = "d4"')
    with pytest.raises(ConfigError, match=r"sensors\[\*\].feeds.*missing: a4"):
        link_config(sensors=without_a4)
    no_step = SENSOR_TOML.replace('name = "step"', 'name = "command_step"')
    with pytest.raises(ConfigError, match=r"sensors\[\*\].name.*step field"):
        link_config(sensors=no_step)
    with pytest.raises(ConfigError, match=r"command\[\*\].name.*acceleration or a displacement"):
        link_config('[[table.link.command]]\nname = "step"\ntype = "u32"\n')
    with pytest.raises(ConfigError, match=r"command\[0\].name.*field of this direction"):
        link_config('[[table.link.command]]\nname = "channel"\nfeeds = "a1"\n')


def test_the_default_test_description_lists_the_link_keys_with_the_schema_defaults():
    from rtdsst.config.loader import config_to_dict, default_config_path
    from rtdsst.config.schema import LinkSpec

    text = default_config_path().read_text()
    assert "[table.link]" in text
    assert config_to_dict(load_config().table.link) == config_to_dict(LinkSpec())


# ---------------------------------------------------------------------------- the codec

MIXED = layout_toml(
    "sensors", dict(name="magic", type="u32", order="big", value=3735928559), dict(name="version", type="u16", value=7),
    dict(name="step", type="u16", order="big"), dict(name="status", type="u16"),
    dict(name="channel", feeds="a_table", type="i16", order="big", gain=0.001, offset=-0.5),
    dict(name="spare", type="u16"), *channels("a1", "a2", "a3", "a4", "a5", type="f32"),
    dict(name="channel", feeds="x_table", type="f64", order="big", full_scale=0.3))


def mixed_bytes(step=70000, raw_a=1234, floors=(0.25, -0.5, 1.0, 2.0, -4.0), x=0.125, magic=0xDEADBEEF,
                version=7) -> bytes:
    """The MIXED layout's datagram, written field by field with struct (the reference)."""
    return (struct.pack(">I", magic) + struct.pack("<H", version) + struct.pack(">H", step & 0xFFFF)
            + struct.pack("<H", 0) + struct.pack(">h", raw_a) + struct.pack("<H", 0)
            + struct.pack("<5f", *floors) + struct.pack(">d", x))


def test_a_mixed_layout_decodes_bytes_written_by_hand_with_gains_offsets_and_a_wrapping_step():
    spec = link_config(sensors=MIXED).table.link
    dec = SensorDecoder(spec.sensors, channel_bounds(load_config().safety))
    assert dec.size == 4 + 2 + 2 + 2 + 2 + 2 + 5 * 4 + 8
    assert len(dec.layout.segments) > 1  # one Struct per run of fields sharing a byte order
    assert dec.decode(mixed_bytes()) is Check.OK
    assert dec.unwrap_step(dec.step, 69990) == 70000  # a u16 counter wrapped past 65535
    row = np.zeros(16)
    dec.write_row(row, dec.shear_plan((0.0, 1.0, 2.0, 3.0, 4.0, 5.0)))
    assert row[0] == pytest.approx(0.001 * 1234 - 0.5, rel=1e-15)
    assert list(row[1:6]) == [0.25, -0.5, 1.0, 2.0, -4.0]
    assert row[11] == 0.125
    assert row[13] == pytest.approx(0.25 - 1.0 + 3.0 + 8.0 - 20.0)  # base shear sum m_i a_i
    # floors 1, 2 and 4 interpolated from the table, storey 3 and the equipment (weights m P)
    from rtdsst.loop.load_estimate import interpolation

    heights = (0.68, 1.31, 1.94, 2.57, 3.07)
    weights = np.array((1.0, 2.0, 3.0, 4.0, 5.0)) @ interpolation(heights, (2, 4))
    assert weights[[2, 4]].tolist() == [0.0, 0.0]
    row[13] = 0.0
    dec.write_row(row, dec.shear_plan(weights))
    a_all = interpolation(heights, (2, 4)) @ row[:6]  # every floor's acceleration, independently interpolated
    assert row[13] == pytest.approx(np.dot((1.0, 2.0, 3.0, 4.0, 5.0), a_all), rel=1e-12)
    # a layout without the equipment's channel (the default's but a5, x_table, v_table) cannot sum it
    from rtdsst.config.schema import default_sensor_layout

    assert SensorDecoder(default_sensor_layout()[:-3]).shear_plan(weights) is None


@pytest.mark.parametrize("data, check", [
    (mixed_bytes()[:-1], Check.LENGTH),
    (mixed_bytes() + b"\0", Check.LENGTH),
    (mixed_bytes(magic=0xDEADBEEE), Check.MAGIC),
    (mixed_bytes(version=8), Check.VERSION),
    (mixed_bytes(floors=(0.0, math.nan, 0.0, 0.0, 0.0)), Check.NOT_FINITE),
    (mixed_bytes(floors=(0.0, 0.0, 2e3, 0.0, 0.0)), Check.OUT_OF_RANGE),  # beyond safety.max_acceleration
    (mixed_bytes(raw_a=32767), Check.SATURATED),  # the i16 channel at its top code
    (mixed_bytes(x=-0.3), Check.SATURATED),  # at full_scale
])
def test_each_malformed_datagram_is_told_apart(data, check):
    dec = SensorDecoder(link_config(sensors=MIXED).table.link.sensors, channel_bounds(load_config().safety))
    assert dec.decode(data) is check


def test_commands_pack_as_hand_written_bytes_with_integer_scaling_and_clipping():
    toml = layout_toml("command", dict(name="step", type="i16"), dict(name="sample_time", type="u64", order="big"),
                       dict(name="acceleration", type="i16", gain=0.01),
                       dict(name="displacement", type="f32", order="big"))
    spec = link_config(toml).table.link
    enc = CommandEncoder(spec.command, 0.0005)
    got = bytes(enc.pack(40000, 0, 1.234, 0.0, -0.0625))
    want = struct.pack("<h", 40000 - 65536) + struct.pack(">Q", 40000 * 500_000) + struct.pack("<h", 123) \
        + struct.pack(">f", -0.0625)
    assert got == want
    assert bytes(enc.pack(1, 0, 1e9, 0.0, 0.0))[10:12] == struct.pack("<h", 32767)  # clipped, not wrapped


def doc_hex(title: str) -> bytes:
    """The hex dump under the heading ``title`` in bridge/datagram.md."""
    text = DATAGRAM_DOC.read_text(encoding="utf-8")
    block = re.search(re.escape(title) + r".*?```text\n(.*?)```", text, re.S)
    assert block, f"no hex block after {title!r} in {DATAGRAM_DOC}"
    return bytes.fromhex("".join(line[6:] for line in block.group(1).splitlines() if line.strip()))


def test_the_worked_example_of_the_specification_is_what_the_codec_packs_and_reads():
    link = load_config().table.link
    enc = CommandEncoder(link.command, 0.001)
    assert bytes(enc.pack(1234, 1, 0.5, 0.01, 0.002)) == doc_hex("Example: the command of step 1234")
    dec = SensorDecoder(link.sensors)
    data = doc_hex("Example: the sample of step 1234")
    assert dec.decode(data) is Check.OK and dec.step == dec.command_step == 1234 and dec.status == 1
    assert dec.physical == [0.4875, 0.49, 0.5, 0.51, 0.52, 0.6, 0.002, 0.01]


def test_the_default_layouts_in_the_specification_match_the_schema():
    text = DATAGRAM_DOC.read_text(encoding="utf-8")
    link = load_config().table.link
    for layout in (DatagramLayout(link.command), DatagramLayout(link.sensors)):
        for row in layout.describe():
            name = row["feeds"] if row["name"] == "channel" else row["name"]
            assert re.search(rf"\|\s*{row['offset']}\s*\|\s*{row['type']}\s*\|\s*`{name}`", text), (row, name)


# ---------------------------------------------------------------------------- the command


def test_the_command_sent_is_one_consistent_motion_and_zero_in_a_dry_run():
    dt = 0.001
    limits = LimitsSpec(stroke=10.0, velocity=10.0, acceleration=100.0)
    shaper = CommandShaper(limits, dt, armed=True)
    rng = np.random.default_rng(3)
    x = v = 0.0
    for u in rng.normal(0.0, 1.0, 500):
        a, v1, x1 = shaper.step(float(u))
        assert a == u  # inside the limits: unchanged
        x, v = x + v * dt + 0.5 * a * dt * dt, v + a * dt  # held acceleration, integrated exactly
        assert x1 == pytest.approx(x, abs=1e-15) and v1 == pytest.approx(v, abs=1e-15)
    dry = CommandShaper(limits, dt, armed=False)
    assert all(dry.step(5.0) == (0.0, 0.0, 0.0) for _ in range(10))


def test_recentring_bounds_the_drift_of_a_biased_command_as_its_high_pass_predicts():
    dt, a0, fc = 0.001, 0.01, 0.5
    limits = LimitsSpec(stroke=100.0, velocity=100.0, acceleration=100.0)
    plain, recentred = CommandShaper(limits, dt), CommandShaper(limits, dt, drift_corner_hz=fc)
    n = 60_000
    for _ in range(n):
        plain.step(a0)
        recentred.step(a0)
    assert plain.displacement == pytest.approx(0.5 * a0 * (n * dt) ** 2, rel=1e-3)  # the drift: 18 m
    assert recentred.displacement == pytest.approx(a0 / (2 * math.pi * fc) ** 2, rel=1e-3)  # X = A / w^2 at DC
    assert abs(recentred.velocity) < 1e-9


# ---------------------------------------------------------------------------- the sensor check


def test_the_sensor_check_states_bias_noise_and_range_and_refuses_dead_nan_and_saturated_channels():
    spec = link_config(sensors=MIXED).table.link
    dec = SensorDecoder(spec.sensors)
    rng = np.random.default_rng(7)
    n = 2000
    raw = np.zeros((n, len(dec.channels)))
    raw[:, 0] = np.round(rng.normal(600.0, 3.0, n))  # i16 a_table: bias 0.1 m/s^2 after the offset
    raw[:, 1] = rng.normal(0.0, 0.01, n)
    raw[:, 2] = 0.02  # dead
    raw[:, 3] = rng.normal(0.0, 0.01, n)
    raw[5, 3] = math.nan
    raw[:, 4] = rng.normal(0.0, 0.01, n)
    raw[:, 5] = rng.normal(0.0, 0.01, n)
    raw[:, 6] = rng.normal(0.0, 1e-4, n)
    raw[9, 6] = 0.31  # beyond full scale once
    physical = raw * np.array([cf.spec.gain for cf in dec.channels]) + np.array([cf.spec.offset for cf in dec.channels])
    check = check_channels(dec, raw, physical)
    verdicts = {c.feeds: c.verdict for c in check.channels}
    assert verdicts == {"a_table": "ok", "a1": "ok", "a2": "dead", "a3": "not a number", "a4": "ok", "a5": "ok",
                        "x_table": "saturated"}
    a_table = check.channels[0]
    assert a_table.bias == pytest.approx(np.mean(0.001 * raw[:, 0] - 0.5), rel=1e-12)
    assert a_table.rms_noise == pytest.approx(0.003, rel=0.1)
    assert a_table.minimum == pytest.approx(0.001 * raw[:, 0].min() - 0.5)
    assert not check.ok
    for feeds in ("a_table", "a1", "a2", "a3", "x_table"):
        assert feeds in check.table()
    with pytest.raises(SensorCheckError, match=r"a2 \(dead\), a3 \(not a number\), x_table \(saturated\)"):
        check.require_ok()


# ---------------------------------------------------------------------------- opening the link


def test_a_port_in_use_or_an_address_that_cannot_be_reached_is_a_link_error_naming_the_key():
    import socket

    busy = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    busy.bind(("127.0.0.1", 0))
    try:
        port = busy.getsockname()[1]
        spec = link_config(f"bind_port = {port}\n").table.link
        with pytest.raises(LinkError, match=rf"bind_port = {port}: UDP port {port} on 127.0.0.1 is in use"):
            UdpLink(spec, 0.001, LimitsSpec()).open()
    finally:
        busy.close()
    # connect() of a UDP socket sends nothing: the kernel refuses a non-loopback peer for a loopback socket
    spec = link_config('address = "203.0.113.7"\nbind_port = 0\n').table.link
    with pytest.raises(LinkError, match=r"address = '203.0.113.7', port = 25000: the controller cannot be reached"):
        UdpLink(spec, 0.001, LimitsSpec()).open()


def test_bad_link_settings_through_the_command_line_exit_2_with_one_line(tmp_path, capsys):
    import socket

    from rtdsst.link.__main__ import main

    busy = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    busy.bind(("127.0.0.1", 0))
    try:
        cases = {"in_use.toml": f"bind_port = {busy.getsockname()[1]}\n", "gain.toml": "",
                 "port.toml": "port = 0\n"}
        sensors = {"gain.toml": SENSOR_TOML.replace('feeds = "a2"', 'feeds = "a2"\ngain = 0.0')}
        for name, extra in cases.items():
            path = tmp_path / name
            path.write_text('[table.link]\nkind = "udp"\n' + extra + sensors.get(name, SENSOR_TOML))
            code = main(["check", str(path)])
            err = capsys.readouterr().err
            assert code == 2, (name, err)
            lines = [ln for ln in err.splitlines() if "error" in ln]
            assert len(lines) == 1 and "Traceback" not in err, err
            assert {"in_use.toml": "in use", "gain.toml": "gain", "port.toml": "port"}[name] in lines[0]
    finally:
        busy.close()



@pytest.mark.parametrize("case, words", [
    ("in use", ("bind_port", "in use")),
    ("unreachable", ("address = '203.0.113.7'", "cannot be reached")),
    ("unknown field", ("sensors[8].name", "temperature")),
    ("field twice", ("sensors[9].feeds", "already sensors[4]")),
    ("zero gain", ("sensors[4].gain", "non-zero")),
])
def test_bad_link_settings_stop_rtdsst_up_with_exit_2_and_one_line_before_anything_starts(tmp_path, capsys, case,
                                                                                          words):
    import socket

    from rtdsst.cli.up import main

    busy = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    busy.bind(("127.0.0.1", 0))
    try:
        extra = {"in use": f"bind_port = {busy.getsockname()[1]}\n",
                 "unreachable": 'address = "203.0.113.7"\nbind_port = 0\n'}.get(case, "bind_port = 0\n")
        sensors = SENSOR_TOML
        if case == "unknown field":
            sensors += '[[table.link.sensors]]\nname = "temperature"\ntype = "f64"\n'
        elif case == "field twice":
            sensors += '[[table.link.sensors]]\nname = "spare"\ntype = "u16"\n' \
                       '[[table.link.sensors]]\nname = "channel"\nfeeds = "a2"\ntype = "f64"\n'
        elif case == "zero gain":
            sensors = SENSOR_TOML.replace('feeds = "a2"', 'feeds = "a2"\ngain = 0.0')
        path = tmp_path / "lab.toml"
        path.write_text('[table.link]\nkind = "udp"\n' + extra + sensors)
        code = main([str(path), "--out", str(tmp_path / "run"), "--quiet"])
    finally:
        busy.close()
    err = capsys.readouterr().err
    errors = [line for line in err.splitlines() if "error" in line]
    assert code == 2, err
    assert len(errors) == 1 and "Traceback" not in err, err
    assert all(w in errors[0] for w in words), errors[0]
    assert not (tmp_path / "run" / "logs").exists() or not any((tmp_path / "run" / "logs").iterdir())

# ---------------------------------------------------------------------------- identification from a run


def test_identify_from_a_link_recording_or_a_run_mcap_reads_the_same_sweep(tmp_path):
    """The two recordings a run directory can hold give the same fit (the fit's accuracy itself:
    tests/test_link_controller.py, through the reference controller)."""
    import json
    import time

    from rtdsst.bridge import wire
    from rtdsst.cli.main import main
    from rtdsst.config.schema import EmulatorSpec
    from rtdsst.identify import sine_sweep
    from rtdsst.identify.from_run import identify_from_run
    from rtdsst.link.driver import LinkRecord
    from rtdsst.recording import RunWriter
    from rtdsst.table import EmulatedTable

    config = load_config()
    dt = 1.0 / config.loop.rate
    s = sine_sweep(20.0, dt)
    table = EmulatedTable(config.table, EmulatorSpec(), None, dt, substeps=1)
    rows = np.zeros((s.acceleration.size, 16))
    rows[:, wire.MEASUREMENT.index("command_applied")] = s.acceleration
    rows[:, 0] = [table.step(float(u)) for u in s.acceleration]
    rows[7, 0] = math.nan  # one held sample: filled in
    LinkRecord(dt, s.acceleration, s.acceleration.copy(), rows).save(tmp_path / "npz")
    run_dir = tmp_path / "mcap"
    run_dir.mkdir()
    keys, t0, dt_ns = wire.Keys("sweep"), time.time_ns(), int(round(dt * 1e9))
    with RunWriter(run_dir / "run.mcap") as w:
        w.write_run_metadata(config, "sweep", t0)
        for k, row in enumerate(rows):
            ts = t0 + k * dt_ns
            w.write_wire(keys.reference, wire.REFERENCE.pack(k, k * dt_ns, ts, [0.0] * 7), ts)
            w.write_wire(keys.command, wire.COMMAND.pack(k, k * dt_ns, ts, [row[14], 0.0, 0.0, 0.0]), ts)
            w.write_wire(keys.measurement, wire.MEASUREMENT.pack(k, k * dt_ns, ts, row), ts)
    (run_dir / "summary.json").write_text(json.dumps({"n_steps": rows.shape[0]}))
    a, b = identify_from_run(tmp_path / "npz"), identify_from_run(run_dir)
    assert a.filled == b.filled == 1 and a.steps == b.steps == rows.shape[0]
    assert np.allclose(a.fit.denominator, b.fit.denominator, rtol=1e-12, atol=0)
    assert main(["study", "identify", "--from", str(tmp_path / "nothing")]) == 2
    rows[:500, 0] = math.nan
    LinkRecord(dt, s.acceleration, s.acceleration.copy(), rows).save(tmp_path / "holes")
    with pytest.raises(RtdsstError, match="500 of 20000 steps without a sample"):
        identify_from_run(tmp_path / "holes")
