"""The loop's mailbox in shared memory (rtdsst.bridge.mailbox): the newest message a step may take, whole."""

from __future__ import annotations

import multiprocessing

import pytest

from rtdsst.bridge import wire
from rtdsst.bridge.mailbox import Mailbox
from rtdsst.config import TestConfig, replace_in

LAYOUT = wire.COMMAND


def _message(step: int, value: float = 0.0) -> bytes:
    return LAYOUT.pack(step, step * 1000, 0, [value] * len(LAYOUT.field_names))


@pytest.fixture
def path(tmp_path):
    return tmp_path / "rtdsst-test-command"


def test_a_reader_takes_the_newest_step_it_may_use_and_nothing_before_the_first(path):
    writer = Mailbox.create(path, LAYOUT.size, depth=8)
    reader = Mailbox.attach(path, LAYOUT.size, depth=8)
    try:
        assert reader.read(5) is None and reader.newest_step() == -1  # nothing written yet
        for k in range(6):
            writer.write(k, _message(k, float(k)))
        assert LAYOUT.unpack(reader.read(10)).step == 5  # the newest
        assert LAYOUT.unpack(reader.read(3)).step == 3  # a step behind the writer: its own message
        assert LAYOUT.unpack(reader.read(3)).values[0] == 3.0
        for k in range(6, 20):
            writer.write(k, _message(k))
        assert reader.read(11) is None  # 19 - 11 >= depth 8: overwritten, never another step's
        assert LAYOUT.unpack(reader.read(12)).step == 12
    finally:
        reader.close()
        writer.close()
    assert not path.exists()  # its writer removes it


def test_one_writer_and_one_layout_per_mailbox(path):
    writer = Mailbox.create(path, LAYOUT.size)
    try:
        with pytest.raises(FileExistsError):
            Mailbox.create(path, LAYOUT.size)  # a second writer of the channel
        with pytest.raises(ValueError, match="another layout"):
            Mailbox.attach(path, LAYOUT.size + 8)
        assert Mailbox.attach(path.with_name("none-such"), LAYOUT.size) is None  # its writer not there yet
        assert oct(path.stat().st_mode & 0o777) == "0o600"
    finally:
        writer.close()


def _write_patterns(path, count: int) -> None:
    box = Mailbox.create(path, LAYOUT.size, depth=4)  # a short ring: the writer laps the reader often
    for k in range(count):
        box.write(k, _message(k, float(k % 251)))
    box.close(unlink=False)


def test_a_read_beside_a_writer_process_is_always_one_whole_message_of_the_step_it_names(path):
    writer = multiprocessing.get_context("spawn").Process(target=_write_patterns, args=(path, 300_000))
    writer.start()
    reader = None
    seen = set()
    try:
        while writer.is_alive() or reader is None:
            reader = reader or Mailbox.attach(path, LAYOUT.size, depth=4)
            if reader is None:
                continue
            data = reader.read(10 ** 9)
            if data is None:
                continue
            msg = LAYOUT.unpack(data)
            assert set(msg.values) == {float(msg.step % 251)}, f"a torn read at step {msg.step}: {msg.values}"
            assert msg.sample_time_ns == msg.step * 1000
            seen.add(msg.step)
        writer.join(10)
        assert writer.exitcode == 0
        assert len(seen) > 10  # it read while the writer wrote
    finally:
        if reader is not None:
            reader.close(unlink=True)


def test_the_pipelined_schedule_in_real_time_is_the_one_that_uses_mailboxes():
    from rtdsst.loop.schedule import clock_schedule

    config = replace_in(TestConfig(), "loop.schedule", "pipelined")
    assert clock_schedule(replace_in(config, "loop.mode", "realtime")) == "pipelined"
    assert clock_schedule(replace_in(config, "loop.mode", "lockstep")) == "ring"  # each node waits on Zenoh
    assert clock_schedule(replace_in(replace_in(config, "loop.schedule", "ring"), "loop.mode", "realtime")) == "ring"
