"""repair_run: a run file cut anywhere, or left by a killed writer, opens in the standard MCAP readers.

The expectations come from the mcap library's own index of the intact file (its
chunk, message and metadata indexes), not from the scanner the repair uses: a
message is complete in a cut file when its record (uncompressed chunks) or its
whole chunk (compressed ones) lies before the cut.
"""

from __future__ import annotations

import hashlib
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import NonSeekingReader, make_reader
from mcap.stream_reader import StreamReader

from rtdsst.bridge import wire
from rtdsst.config import load_config
from rtdsst.errors import OutputError
from rtdsst.recording import RecordingError, RunWriter, is_complete, read_run, repair_run
from rtdsst.recording import repair as repair_module

ROOT = Path(__file__).resolve().parents[1]
KEYS = wire.Keys("cut")
N = 240


def _rows(k: int) -> tuple[list, list]:
    """The values of step k: distinct in every message, so a payload names its step."""
    return [k + i / 100 for i in range(len(wire.MEASUREMENT.fields))], [k, -k, k / 2, 0.0]


def _write(path: Path, compression: str, chunk_size: int = 3000) -> None:
    with RunWriter(path, compression=compression, chunk_size=chunk_size, events_topic="rtdsst/cut/events") as w:
        w.write_run_metadata(load_config(), "cut", time.time_ns(), argv=["test"])
        for k in range(N):
            meas, cmd = _rows(k)
            w.write_wire(KEYS.measurement, wire.MEASUREMENT.pack(k, k * 1_000_000, 10**18 + k, meas), 10**18 + k)
            w.write_wire(KEYS.command, wire.COMMAND.pack(k, k * 1_000_000, 10**18 + k, cmd), 10**18 + k)
            if k % 60 == 59:
                w.log_event(f"step {k}", step=k)
                w.flush()
                w.add_metadata(f"mark{k}", {"step": str(k)})  # metadata between chunks, as a writer may add


def _index(path: Path) -> dict:
    """From the intact file's own indexes: each message's (topic, record start, its chunk's end) and
    each metadata record's (name, end offset)."""
    with open(path, "rb") as stream:
        summary = make_reader(stream).get_summary()
        messages = []
        for chunk in summary.chunk_indexes:
            header = 9 + 8 + 8 + 8 + 4 + 4 + len(chunk.compression) + 8  # record head + the chunk's fields
            chunk_end = chunk.chunk_start_offset + chunk.chunk_length
            for channel_id, offset in chunk.message_index_offsets.items():
                stream.seek(offset)
                index = next(StreamReader(stream, skip_magic=True).records)
                for _log_time, at in index.records:
                    messages.append((summary.channels[channel_id].topic, chunk.chunk_start_offset + header + at,
                                     chunk_end))
        metadata = [(m.name, m.offset + m.length) for m in summary.metadata_indexes]
    return {"messages": messages, "metadata": metadata}


def _message_ends(path: Path, compression: str) -> list[tuple[str, int, int]]:
    """(topic, the least cut that may keep it, the least cut that must) of every message: the end of
    its record and of its chunk in an uncompressed file; the start and end of its chunk in a
    compressed one (a cut chunk decodes block by block: somewhere between)."""
    ends = []
    raw = path.read_bytes()
    with open(path, "rb") as stream:
        starts = {c.chunk_start_offset + c.chunk_length: c.chunk_start_offset
                  for c in make_reader(stream).get_summary().chunk_indexes}
    for topic, start, chunk_end in _index(path)["messages"]:
        if compression == "none":
            length = int.from_bytes(raw[start + 1: start + 9], "little")
            ends.append((topic, start + 9 + length, chunk_end))
        else:
            ends.append((topic, starts[chunk_end] + 1, chunk_end))
    return ends


def _standard_read(path: Path) -> list[tuple[str, bytes]]:
    """Every message as the mcap library's seeking reader gives it, and the same from its streaming reader."""
    with open(path, "rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        seeking = [(ch.topic, msg.data) for _s, ch, msg in reader.iter_messages(log_time_order=False)]
        assert len(seeking) == summary.statistics.message_count
    with open(path, "rb") as stream:
        streaming = [(ch.topic, msg.data) for _s, ch, msg in NonSeekingReader(stream).iter_messages()]
    assert streaming == seeking
    return seeking


def _steps(messages, topic) -> list[int]:
    return [int.from_bytes(data[4 + 8: 4 + 16], "little") for t, data in messages if t == topic]


# ~100 cuts each: the uncompressed file (every message exact) in the quick tier, the compressed ones in make test;
# a compressed cut file is repaired in make check too (the damaged-chunk, atomic, ros2 and killed-writer tests)
# every cut offset of a whole file, each repaired and read: make test runs it (make check: the other repairs)
@pytest.mark.parametrize("compression", [pytest.param("none", marks=pytest.mark.slow),
                                         pytest.param("zstd", marks=pytest.mark.slow),
                                         pytest.param("lz4", marks=pytest.mark.slow)])
def test_a_file_cut_at_any_offset_opens_in_the_standard_readers_after_repair(tmp_path, compression):
    good = tmp_path / "good.mcap"
    _write(good, compression)
    raw = good.read_bytes()
    ends = _message_ends(good, compression)
    meta_ends = _index(good)["metadata"]
    boundaries = sorted({e for _t, e, _c in ends} | {c for _t, _e, c in ends} | {e for _n, e in meta_ends})
    rng = np.random.default_rng(1)
    cuts = {8, 9, 40, len(raw) - 1}
    cuts |= {b + d for b in boundaries[:: max(1, len(boundaries) // 25)] for d in (-1, 0, 1)}
    cuts |= set(rng.integers(8, len(raw), size=40).tolist())
    previous = -1
    for cut in sorted(c for c in cuts if 8 <= c < len(raw)):
        path = tmp_path / "run.mcap"
        path.write_bytes(raw[:cut])
        assert not is_complete(path)
        before = read_run(path)  # what the reader reads of the cut file ...
        report = repair_run(path)
        assert report.repaired and report.had_footer == (cut >= len(raw) - 8)  # only the closing magic cut
        kept = _standard_read(path)  # ... the standard readers read after the repair
        after = read_run(path)
        for topic in ("/table/measurement", "/table/command"):
            in_cut = len(before[topic]) if topic in before else 0
            assert (len(after[topic]) if topic in after else 0) == in_cut, f"cut {cut}: {topic}"
            steps = _steps(kept, topic)
            assert steps == list(range(len(steps))), f"cut {cut}: {topic} is not a prefix in order"
            complete_chunks = sum(1 for t, _e, c in ends if t == topic and c <= cut)
            complete_records = sum(1 for t, e, _c in ends if t == topic and e <= cut)
            assert complete_chunks <= len(steps) <= complete_records, f"cut {cut}: {topic}"
            if compression == "none":  # every complete message record, exactly
                assert len(steps) == complete_records, f"cut {cut}: {topic}"
        total = len(kept)
        assert total >= previous or cut in meta_ends, f"cut {cut}: fewer messages than a shorter cut"
        previous = total
        names = {name for name, end in meta_ends if end <= cut}
        assert names <= set(after.metadata), f"cut {cut}: metadata lost"
        assert after.truncated == (not report.had_footer) and "rtdsst.repair" in after.metadata
        assert sum(report.messages.values()) == total
        again = path.read_bytes()
        assert not repair_run(path).repaired and path.read_bytes() == again  # idempotent


def test_a_repaired_file_decodes_with_mcap_ros2_as_before(tmp_path):
    mcap_ros2 = pytest.importorskip("mcap_ros2.decoder")
    good = tmp_path / "good.mcap"
    _write(good, "zstd")
    raw = good.read_bytes()
    path = tmp_path / "run.mcap"
    path.write_bytes(raw[: len(raw) * 2 // 3])
    repair_run(path)
    decoded = {}
    with open(path, "rb") as stream:
        reader = make_reader(stream, decoder_factories=[mcap_ros2.DecoderFactory()])
        for _schema, _channel, _message, msg in reader.iter_decoded_messages(topics=["/table/measurement"]):
            decoded[msg.step] = [getattr(msg, f.name) for f in wire.MEASUREMENT.fields]
    assert decoded and sorted(decoded) == list(range(len(decoded)))
    for k, values in decoded.items():
        assert values == _rows(k)[0]


WRITER = textwrap.dedent("""
    import sys, time
    from rtdsst.bridge import wire
    from rtdsst.recording import RunWriter
    keys = wire.Keys("killed")
    w = RunWriter(sys.argv[1], chunk_size=int(sys.argv[2]), events_topic="rtdsst/killed/events")
    w.flush()  # the file's start on disk: a kill right after "started" leaves a file to repair, not 0 bytes
    print("started", flush=True)
    k = 0
    while True:
        row = [k + i / 100 for i in range(16)]
        w.write_wire(keys.measurement, wire.MEASUREMENT.pack(k, k * 1000000, time.time_ns(), row), time.time_ns())
        k += 1
        if k % 50 == 0:
            w.flush()
            print("flushed", k, flush=True)
""")


@pytest.mark.parametrize("kill_after", [0, 1, 3, 9, 30])
def test_a_writer_killed_mid_write_leaves_a_file_repair_makes_whole(tmp_path, kill_after):
    """SIGKILL at a random moment (mid-chunk writes included): every message flushed before is kept."""
    path = tmp_path / "run.mcap"
    proc = subprocess.Popen([sys.executable, "-c", WRITER, str(path), "2000"], stdout=subprocess.PIPE, text=True,
                            cwd=ROOT)
    flushed = 0
    try:
        assert proc.stdout.readline().strip() == "started"
        while flushed < kill_after * 50:
            flushed = int(proc.stdout.readline().split()[1])
        time.sleep(np.random.default_rng(kill_after).uniform(0, 0.01))  # anywhere in the next writes
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.stdout.close()
    assert proc.returncode == -signal.SIGKILL
    report = repair_run(path)
    assert report.repaired and not report.had_footer
    steps = _steps(_standard_read(path), "/table/measurement")
    assert steps == list(range(len(steps))) and len(steps) >= flushed
    if not steps:  # killed before its first message (kill_after 0 on a busy machine): nothing else to compare
        return
    topic = read_run(path)["/table/measurement"]
    for i, k in enumerate(topic.steps[:50]):
        assert [topic.fields[f.name][i] for f in wire.MEASUREMENT.fields] == [k + j / 100 for j in range(16)]


def test_a_damaged_chunk_is_dropped_and_said(tmp_path):
    good = tmp_path / "good.mcap"
    _write(good, "zstd")
    with open(good, "rb") as stream:
        chunks = make_reader(stream).get_summary().chunk_indexes
    middle = chunks[len(chunks) // 2]
    raw = bytearray(good.read_bytes()[: chunks[-1].chunk_start_offset + chunks[-1].chunk_length // 2])
    raw[middle.chunk_start_offset + middle.chunk_length - 10] ^= 0xFF  # inside its compressed data
    path = tmp_path / "run.mcap"
    path.write_bytes(bytes(raw))
    report = repair_run(path)
    assert report.damaged_chunks == 1
    steps = _steps(_standard_read(path), "/table/measurement")
    gap = sorted(set(range(max(steps) + 1)) - set(steps))
    assert gap and gap == list(range(gap[0], gap[-1] + 1))  # one chunk's steps, and only those
    assert "1 damaged chunks" in report.summary_text()


def test_repair_is_atomic_the_original_survives_a_failure(tmp_path, monkeypatch):
    good = tmp_path / "good.mcap"
    _write(good, "zstd")
    path = tmp_path / "run.mcap"
    cut = good.read_bytes()[:-5000]
    path.write_bytes(cut)

    def fail(*_args):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(repair_module.os, "replace", fail)
    with pytest.raises(OutputError, match="original is unchanged"):
        repair_run(path)
    assert path.read_bytes() == cut
    assert sorted(p.name for p in tmp_path.iterdir()) == ["good.mcap", "run.mcap"]  # no file left beside it
    monkeypatch.undo()

    def interrupted(self):
        raise KeyboardInterrupt

    monkeypatch.setattr(repair_module.Writer, "finish", interrupted)
    with pytest.raises(KeyboardInterrupt):
        repair_run(path)
    assert path.read_bytes() == cut and sorted(p.name for p in tmp_path.iterdir()) == ["good.mcap", "run.mcap"]


@pytest.mark.slow  # writes a 60 000-message file, then kills a repair of it
def test_a_repair_killed_midway_leaves_the_original_or_a_whole_file(tmp_path):
    big = tmp_path / "big.mcap"
    with RunWriter(big, chunk_size=1 << 16) as w:
        for k in range(60_000):
            w.write_wire(KEYS.measurement, wire.MEASUREMENT.pack(k, k, k, _rows(k)[0]), k)
    path = tmp_path / "run.mcap"
    cut = big.read_bytes()[:-20_000]
    path.write_bytes(cut)
    digest = hashlib.sha256(cut).hexdigest()
    proc = subprocess.Popen([sys.executable, "-c", "import sys; from rtdsst.recording import repair_run; "
                             "print('go', flush=True); repair_run(sys.argv[1])", str(path)],
                            stdout=subprocess.PIPE, text=True, cwd=ROOT)
    assert proc.stdout.readline().strip() == "go"
    time.sleep(0.3)
    proc.kill()
    proc.wait(10)
    proc.stdout.close()
    if hashlib.sha256(path.read_bytes()).hexdigest() != digest:  # it finished before the kill
        assert is_complete(path)
    report = repair_run(path)  # a later repair (the next start) completes it either way ...
    assert is_complete(path) and len(read_run(path)["/table/measurement"]) == sum(report.messages.values())
    assert sorted(p.name for p in tmp_path.iterdir()) == ["big.mcap", "run.mcap"]  # ... and clears what was left


def test_keep_original_keeps_the_bytes_beside_it(tmp_path):
    good = tmp_path / "good.mcap"
    _write(good, "lz4")
    path = tmp_path / "run.mcap"
    cut = good.read_bytes()[:-3000]
    path.write_bytes(cut)
    report = repair_run(path, keep_original=True)
    assert report.original == tmp_path / "run.mcap.orig" and report.original.read_bytes() == cut
    assert is_complete(path)


def test_a_complete_file_is_left_alone(tmp_path):
    path = tmp_path / "run.mcap"
    _write(path, "zstd")
    before = path.read_bytes()
    report = repair_run(path)
    assert not report.repaired and report.had_footer and path.read_bytes() == before
    assert report.messages == {"/table/measurement": N, "/table/command": N, "/events": N // 60}


def test_what_is_not_a_run_file_is_a_clear_error(tmp_path):
    with pytest.raises(RecordingError, match="no such run file"):
        repair_run(tmp_path / "missing.mcap")
    for name, data in (("junk.mcap", b"this is not an mcap file at all"), ("empty.mcap", b"")):
        path = tmp_path / name
        path.write_bytes(data)
        with pytest.raises(RecordingError, match="not an MCAP file"):
            repair_run(path)
        assert path.read_bytes() == data


def test_a_file_holding_only_its_header_becomes_an_empty_valid_file(tmp_path):
    good = tmp_path / "good.mcap"
    _write(good, "zstd")
    path = tmp_path / "run.mcap"
    path.write_bytes(good.read_bytes()[:60])  # the magic and the header record, a little more
    repair_run(path)
    assert _standard_read(path) == [] and is_complete(path)


def test_no_repair_file_is_left_beside_a_repaired_one(tmp_path):
    good = tmp_path / "good.mcap"
    _write(good, "none")
    path = tmp_path / "run.mcap"
    path.write_bytes(good.read_bytes()[:-100])
    repair_run(path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["good.mcap", "run.mcap"]
    assert os.stat(path).st_size > 0
