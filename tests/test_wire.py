"""The wire contract: byte layouts pinned by hand-written vectors, round trips, keys."""

from __future__ import annotations

import json
import struct

import pytest

from rtdsst.bridge import wire

# reference, step 3, t = 3 ms, sent at 42 ns, fields 1..7, written out by hand:
# version 3 | type 1 | 7 fields | slip 0 | step 3 | 3_000_000 ns | 42 ns | 1.0 2.0 3.0 4.0 5.0 6.0 7.0
REFERENCE_VECTOR = (
    b"\x03\x00" b"\x01\x00" b"\x07\x00" b"\x00\x00"
    b"\x03\x00\x00\x00\x00\x00\x00\x00"
    b"\xc0\xc6\x2d\x00\x00\x00\x00\x00"
    b"\x2a\x00\x00\x00\x00\x00\x00\x00"
    b"\x00\x00\x00\x00\x00\x00\xf0\x3f"  # 1.0
    b"\x00\x00\x00\x00\x00\x00\x00\x40"  # 2.0
    b"\x00\x00\x00\x00\x00\x00\x08\x40"  # 3.0
    b"\x00\x00\x00\x00\x00\x00\x10\x40"  # 4.0
    b"\x00\x00\x00\x00\x00\x00\x14\x40"  # 5.0
    b"\x00\x00\x00\x00\x00\x00\x18\x40"  # 6.0
    b"\x00\x00\x00\x00\x00\x00\x1c\x40"  # 7.0
)

# control START, t0 = 1 s epoch in sample_time_ns, fields code 1.0, n_steps 2000.0 (0x409F400000000000)
CONTROL_VECTOR = (
    b"\x03\x00" b"\x05\x00" b"\x02\x00" b"\x00\x00"
    b"\x00\x00\x00\x00\x00\x00\x00\x00"
    b"\x00\xca\x9a\x3b\x00\x00\x00\x00"
    b"\xff\xff\xff\xff\xff\xff\xff\xff"  # send time -1 ns (signed)
    b"\x00\x00\x00\x00\x00\x00\xf0\x3f"
    b"\x00\x00\x00\x00\x00\x40\x9f\x40"
)


def test_reference_bytes_match_the_hand_written_vector():
    assert wire.REFERENCE.pack(3, 3_000_000, 42, [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0]) == REFERENCE_VECTOR


def test_pack_into_writes_the_same_bytes_without_allocating_a_new_buffer():
    buf = bytearray(wire.REFERENCE.size)
    wire.REFERENCE.pack_into(buf, 3, 3_000_000, 42, (1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0))
    assert bytes(buf) == REFERENCE_VECTOR


def test_slip_is_the_u16_at_offset_6_and_unwraps():
    """Layout 3: the soil's skipped periods travel in the header (bytes 6-7, little-endian)."""
    data = wire.REFERENCE.pack(3, 3_000_000, 42, [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0], slip=0x1234)
    assert data[6:8] == b"\x34\x12" and data[:6] + b"\x00\x00" + data[8:] == REFERENCE_VECTOR
    assert wire.REFERENCE.unpack(data).slip == 0x1234 and wire.unpack_header(data).slip == 0x1234
    assert wire.REFERENCE.unpack(REFERENCE_VECTOR).slip == 0
    wrapped = wire.REFERENCE.pack(3, 0, 0, [0.0] * 7, slip=65536 + 5)
    assert wire.REFERENCE.unpack(wrapped).slip == 5
    # a reader unwraps: the count never decreases, so a smaller u16 has wrapped
    assert wire.unwrap_slip(0, 0) == 0 and wire.unwrap_slip(7, 9) == 9
    assert wire.unwrap_slip(65530, 5) == 65541 and wire.unwrap_slip(65541, 5) == 65541


def test_control_bytes_and_signed_times():
    msg = wire.CONTROL.pack(0, 1_000_000_000, -1, [wire.ControlCode.START, 2000])
    assert msg == CONTROL_VECTOR
    layout, decoded = wire.unpack(CONTROL_VECTOR)
    assert layout is wire.CONTROL and decoded.send_time_ns == -1 and decoded.values == (1.0, 2000.0)


def test_decoding_the_vector_gives_the_hand_written_values():
    layout, msg = wire.unpack(REFERENCE_VECTOR)
    assert layout.name == "reference"
    assert (msg.step, msg.sample_time_ns, msg.send_time_ns) == (3, 3_000_000, 42)
    assert wire.REFERENCE.as_dict(msg)["uphi_ddot"] == 4.0


@pytest.mark.parametrize("name", sorted(wire.LAYOUTS))
def test_every_layout_is_header_plus_float64s_and_round_trips(name):
    lay = wire.LAYOUTS[name]
    values = [0.5 * i - 1.0 for i in range(len(lay.fields))]
    data = lay.pack(2**40 + 7, -5, 2**62, values)
    assert len(data) == 32 + 8 * len(lay.fields) == lay.size
    # independent decoding with struct alone, as an outside tool would
    head = struct.unpack_from("<HHHHQqq", data)
    assert head == (3, int(lay.type_id), len(lay.fields), 0, 2**40 + 7, -5, 2**62)
    assert list(struct.unpack_from("<" + "d" * len(lay.fields), data, 32)) == values
    assert list(lay.unpack(data).values) == values


def test_measurement_field_order_is_pinned():
    names = wire.MEASUREMENT.field_names
    assert names[:6] == ("a_table", "a1", "a2", "a3", "a4", "a5")
    assert names[6:11] == ("d1", "d2", "d3", "d4", "d5")
    assert names[11:] == ("x_table", "v_table", "base_shear", "command_applied", "command_step")


@pytest.mark.parametrize("n", [1, 3, 10])
def test_a_measurement_carries_its_specimens_dofs_and_says_how_many_in_its_header(n):
    lay = wire.measurement_layout(n)
    names = lay.field_names
    assert names == ("a_table", *(f"a{i}" for i in range(1, n + 1)), *(f"d{i}" for i in range(1, n + 1)),
                     "x_table", "v_table", "base_shear", "command_applied", "command_step")
    values = [float(i) for i in range(len(names))]
    data = lay.pack(42, 0, 0, values)
    # an outside reader needs nothing but the header: n_fields = 2 n + 6
    n_fields = struct.unpack_from("<HHH", data)[2]
    assert n_fields == 2 * n + 6 and wire.measurement_dofs(n_fields) == n
    layout, msg = wire.unpack(data)
    assert layout == lay and list(msg.values) == values
    row = wire.measurement_row(n)
    assert (row.size, row.x_table, row.command_step) == (2 * n + 6, 2 * n + 1, 2 * n + 5)
    assert names[row.a] == tuple(f"a{i}" for i in range(1, n + 1))
    assert names[row.d] == tuple(f"d{i}" for i in range(1, n + 1))
    run = wire.run_layouts(n)
    assert run.channels["measurement"].layout is lay and run.channels["ramp"].layout is lay
    assert run.channels["reference"].layout is wire.REFERENCE  # the other layouts do not depend on the specimen
    assert run.describe()["measurement"]["size"] == 32 + 8 * (2 * n + 6)
    # a message of another specimen's size is refused by a layout of this one
    with pytest.raises(wire.WireError, match="fields"):
        wire.measurement_layout(n + 1).unpack(data)


def test_a_measurement_of_an_impossible_size_is_refused():
    with pytest.raises(wire.WireError, match="2 n \\+ 6"):
        wire.measurement_dofs(7)  # odd: no specimen has it
    with pytest.raises(wire.WireError):
        wire.measurement_dofs(6)  # no DOF at all
    with pytest.raises(ValueError, match="1 to"):
        wire.measurement_layout(0)


def test_bad_messages_are_rejected_with_a_reason():
    with pytest.raises(wire.WireError, match="version"):
        wire.unpack(b"\x01\x00" + REFERENCE_VECTOR[2:])  # version 1: the layouts before a_table
    with pytest.raises(wire.WireError, match="shorter"):
        wire.unpack(REFERENCE_VECTOR[:10])
    with pytest.raises(wire.WireError, match="bytes"):
        wire.REFERENCE.unpack(REFERENCE_VECTOR[:-8])
    with pytest.raises(wire.WireError, match="expected a command"):
        wire.COMMAND.unpack(REFERENCE_VECTOR)
    with pytest.raises(wire.WireError, match="unknown message type"):
        wire.unpack(b"\x03\x00\x63\x00" + REFERENCE_VECTOR[4:])


def test_layouts_description_has_units_and_makes_a_json_schema():
    desc = wire.layouts()
    assert set(desc) == {"reference", "command", "measurement", "status", "control", "probe"}
    ref = {f["name"]: f for f in desc["reference"]["fields"]}
    assert ref["uphi_ddot"]["unit"] == "rad/s^2" and ref["M"]["unit"] == "N m"
    schema = wire.MEASUREMENT.json_schema()
    json.dumps(schema)
    assert set(schema["required"]) >= {"step", "a_table", "base_shear"}


def test_keys_and_channel_lookup():
    keys = wire.Keys("lab1")
    assert keys.reference == "rtdsst/lab1/soil/reference"
    assert keys.command == "rtdsst/lab1/table/command"
    assert keys.measurement == "rtdsst/lab1/table/measurement"
    assert keys.status("soil") == "rtdsst/lab1/node/soil/status"
    assert keys.control == "rtdsst/lab1/control"
    assert wire.channel_for_key("rtdsst/lab1/node/emulator/status").name == "status"
    assert wire.channel_for_key(keys.measurement).layout is wire.MEASUREMENT
    with pytest.raises(wire.WireError):
        wire.Keys("a/b")
    with pytest.raises(wire.WireError):
        wire.channel_for_key("other/lab1/soil/reference")


def test_a_tap_batch_splits_back_into_its_messages():
    msgs = [wire.REFERENCE.pack(k, k * 1000, 7 + k, tuple(float(i + k) for i in range(len(wire.REFERENCE.fields))))
            for k in range(3)] + [wire.MEASUREMENT.pack(9, 0, 1, tuple(range(len(wire.MEASUREMENT.fields))))]
    batch = b"".join(msgs)
    assert wire.split_batch(batch) == msgs
    assert wire.split_batch(b"") == []
    with pytest.raises(wire.WireError, match="cut"):
        wire.split_batch(batch[:-8])
    with pytest.raises(wire.WireError, match="shorter than a header"):
        wire.split_batch(batch + b"\0" * 8)
    other = bytearray(msgs[0])
    other[0] = wire.LAYOUT_VERSION + 1
    with pytest.raises(wire.WireError, match="version"):
        wire.split_batch(bytes(other))


def test_mesh_plan_links_every_pair_of_processes_once(tmp_path):
    from rtdsst.bridge.zenoh_config import ZenohProfileError, mesh_plan

    names = ("up", "soil", "compensator", "emulator", "recorder")
    plan = mesh_plan(names, tmp_path)
    links = set()
    for name, (listen, connect) in plan.items():
        assert listen == [f"unixsock-stream/{tmp_path.resolve()}/{name}.sock"]
        for endpoint in connect:
            other = endpoint.rsplit("/", 1)[1].removesuffix(".sock")
            assert names.index(other) < names.index(name)  # only to processes started before it
            links.add(frozenset((name, other)))
    assert len(links) == len(names) * (len(names) - 1) // 2  # every pair, once
    with pytest.raises(ZenohProfileError, match="too long"):
        mesh_plan(names, tmp_path / ("x" * 120))
    with pytest.raises(ValueError, match="repeated"):
        mesh_plan(("soil", "soil"), tmp_path)


def test_the_default_zenoh_profile_is_auto_and_rtdsst_up_resolves_it():
    from rtdsst.bridge.zenoh_config import load_zenoh_config, profile_path, resolve_auto_profile
    from rtdsst.config import load_config

    assert load_config().zenoh.profile == "auto"
    assert resolve_auto_profile("auto") == "mesh"  # the faster, for its own processes (--endpoint or not)
    # a table node started elsewhere must publish: the mesh's sockets cannot take it, local's rendezvous can
    assert resolve_auto_profile("auto", table_joins=True) == "local"
    assert resolve_auto_profile("mesh", table_joins=True) == "mesh"  # refused by rtdsst-up, not replaced
    assert resolve_auto_profile("multihost") == "multihost"
    assert resolve_auto_profile("local") == "local"
    # a process started on its own reads auto as local (it joins through a rendezvous)
    assert profile_path("auto") == profile_path("local")
    load_zenoh_config("auto")
