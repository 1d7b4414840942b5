"""bench/hop_cpu.py: every transport's receiver takes the newest message (the mailbox itself: test_mailbox.py)."""

from __future__ import annotations

import json

import pytest

from _bench import load_bench


def _bench():
    return load_bench("hop_cpu")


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
        # the steps flow and the one taken is mostly its own step's: loose bounds, as another test may load the
        # machine meanwhile (a zenoh receiver at the normal policy took 217 of 300 then); the timing is the bench's
        assert rx["taken"] >= 0.5 * runs[name]["steps"], (name, rx)
        assert rx["behind"] + rx["ahead"] <= 0.5 * runs[name]["steps"], (name, rx)
        assert runs[name]["pair_cpu_us_per_step"] > 0
