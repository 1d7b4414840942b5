"""Watch a running test from outside rtdsst: a Zenoh client of rtdsst-up's read-only watch endpoint.

Start a test with a watch endpoint and a known run id, then watch it from another shell
(or another program: anything that speaks Zenoh and reads the wire layouts of
``bridge/README.md``)::

    rtdsst-up --endpoint tcp/127.0.0.1:7447 --run-id lab1
    python examples/watch_run.py --connect tcp/127.0.0.1:7447 --run-id lab1

Twice a second it prints the step and the table's measured acceleration; when
the test is over (rtdsst-up's STOP, or its heartbeat in a final state) it prints what it saw as one JSON line
(measurements heard, the peak table acceleration and its step). The endpoint carries
the loop's data in the nodes' recording taps (batches of wire messages, every 50 ms),
never the loop's own keys: nothing a watcher does can reach the loop.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import zenoh

from rtdsst.bridge import wire
from rtdsst.bridge.zenoh_config import load_zenoh_config

FINAL = (wire.NodeState.DONE, wire.NodeState.STOPPED, wire.NodeState.FAILED)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--connect", required=True, help="rtdsst-up's watch endpoint, e.g. tcp/127.0.0.1:7447")
    parser.add_argument("--run-id", required=True, help="the run to watch (rtdsst-up --run-id)")
    parser.add_argument("--timeout", type=float, default=600.0, help="give up after this long [s] (default 600)")
    args = parser.parse_args(argv)

    keys = wire.Keys(args.run_id)
    table = {}  # step -> measured table acceleration [m/s^2]
    final = []

    def on_tap(sample):  # Zenoh's thread: a batch of the table node's sent and received messages
        for message in wire.split_batch(sample.payload.to_bytes()):
            head = wire.unpack_header(message)
            if head.type_id == wire.MessageType.MEASUREMENT:  # sized by the run's specimen: a_table comes first
                table[head.step] = wire.unpack(message)[1].values[0]

    def on_status(sample):  # rtdsst-up's heartbeat: its state is the test's (after a fault, maybe without a STOP)
        if wire.STATUS.unpack(sample.payload.to_bytes()).values[0] in FINAL:
            final.append(True)

    def on_control(sample):  # the end of a test: rtdsst-up's STOP
        if wire.CONTROL.unpack(sample.payload.to_bytes()).values[0] == wire.ControlCode.STOP:
            final.append(True)

    conf = load_zenoh_config("watch", connect=[args.connect])
    conf.insert_json5("connect/timeout_ms", "30000")  # rtdsst-up may not listen yet
    with zenoh.open(conf) as session:
        subscribers = [session.declare_subscriber(keys.tap(node), on_tap) for node in wire.TABLE_NODES]
        subscribers += [session.declare_subscriber(keys.status("up"), on_status),
                        session.declare_subscriber(keys.control, on_control)]
        end = time.monotonic() + args.timeout
        while not final and time.monotonic() < end:
            time.sleep(0.5)
            if table:
                step = max(table)
                print(f"step {step}: table acceleration {table[step]:+.3f} m/s^2", file=sys.stderr, flush=True)
        time.sleep(0.5)  # the last tap batches
        for subscriber in subscribers:
            subscriber.undeclare()
    if not table:
        print("watch_run: nothing heard (is rtdsst-up running with --endpoint and this --run-id?)", file=sys.stderr)
        return 1
    peak_step = max(table, key=lambda k: abs(table[k]))
    print(json.dumps({"measurements": len(table), "peak_a_table": table[peak_step], "peak_step": peak_step,
                      "ended": bool(final)}))
    return 0 if final else 1


if __name__ == "__main__":
    raise SystemExit(main())
