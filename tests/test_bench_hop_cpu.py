"""bench/hop_cpu.py: each transport's receiver takes the sender's newest message, and a mailbox read is never torn."""

from __future__ import annotations

import json
import multiprocessing
import os

import pytest

from _bench import load_bench


def _bench():
    return load_bench("hop_cpu")


def _write_patterns(name: str, count: int) -> None:
    bench = _bench()
    box = bench._Mailbox("tx", name)
    for i in range(count):  # each message one byte value throughout: a torn read mixes two
        box.send(bytes([i % 251]) * bench.PAYLOAD)
    box.close()


def test_a_mailbox_read_beside_a_writer_process_is_always_one_whole_message():
    bench = _bench()
    name = f"rtdsst-test-hop-{os.getpid()}"
    reader = bench._Mailbox("rx", name)
    try:
        writer = multiprocessing.get_context("spawn").Process(target=_write_patterns, args=(name, 200_000))
        writer.start()
        reads = set()
        while writer.is_alive():
            data = reader.newest()
            if data is not None:
                assert len(set(data)) == 1, f"a torn read: {sorted(set(data))[:5]}"
                reads.add(data[0])
        writer.join(10)
        assert writer.exitcode == 0
        assert len(reads) > 10  # it read while the writer wrote, not only its last message
    finally:
        reader.close()


@pytest.mark.realtime
def test_every_transport_delivers_each_step_newest_message_and_idle_sends_none(tmp_path):
    bench = _bench()
    out = tmp_path / "hop.json"
    assert bench.main(["--rates", "500", "--seconds", "0.6", "--policy", "other", "--out", str(out)]) == 0
    (rate,) = json.loads(out.read_text())["rates"]
    runs = {r["transport"]: r for r in rate["runs"]}
    assert set(runs) == set(bench.TRANSPORTS)
    assert runs["idle"]["rx"]["taken"] == 0
    for name in ("zenoh", "udp", "mailbox"):
        rx = runs[name]["rx"]
        assert rx["taken"] >= 0.9 * runs[name]["steps"], (name, rx)
        assert rx["behind"] + rx["ahead"] <= 0.1 * runs[name]["steps"], (name, rx)
        assert runs[name]["pair_cpu_us_per_step"] > 0
