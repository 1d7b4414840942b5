"""What one loop hop costs the machine in CPU, per transport, when nobody waits on a message.

On the pipelined schedule each node wakes on its own deadline and takes the newest
input already there: no process blocks on a message. What a hop then costs is CPU,
not latency, and it is paid on the critical core by both ends. This bench runs a
sender and a receiver process on one core at the same rate, each on its own absolute
deadline grid (the receiver half a period after the sender), for three transports:

``idle``
    the two paced loops and nothing sent: the cost of the wake-ups alone;
``zenoh``
    the loop's own path: a ``mesh`` session over a Unix socket, a publisher with the
    loop's options, and the receiver's FIFO channel read with ``try_recv``;
``udp``
    a loopback datagram (``sendto``, and a non-blocking ``recv`` until empty);
``mailbox``
    the pipelined loop's own path (:mod:`rtdsst.bridge.mailbox`): the writer's last
    messages in shared memory, each slot behind a sequence word; no system call at all.

It reports each process's CPU per step (user + system of all its threads, from
``getrusage``) and the hop's cost over ``idle`` measured in the same run, and checks
that the receiver took every step's newest message (``taken``, ``stale``).

    .venv/bin/python bench/hop_cpu.py [--rates 2048 4096] [--seconds 5] [--cpu -1] [--policy fifo]
                                      [--out bench/results/hop_cpu.json]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import socket
import subprocess
import sys
import time
from pathlib import Path

try:
    import rtdsst  # noqa: F401
except ImportError:  # running from a checkout without an install
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "python"))

from rtdsst.bridge import wire  # noqa: E402
from rtdsst.config.schema import RealtimeSpec  # noqa: E402
from rtdsst.rt.clock import abs_sleeper  # noqa: E402

TRANSPORTS = ("idle", "zenoh", "udp", "mailbox")
LAYOUT = wire.MEASUREMENT  # the paper's 5-DOF measurement, the largest loop message
KEY = "rtdsst/bench/hop"
SETTLE_S = 1.0  # sessions and sockets are open before the grids start


def _cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


class _Zenoh:
    def __init__(self, role: str, where: str):
        import zenoh

        from rtdsst.nodes.session import loop_publisher_options, open_session

        endpoint = f"unixsock-stream/{where}"
        if role == "rx":
            self.session = open_session("mesh", listen=[endpoint], connect=[], zenoh_threads="single")
            self.sub = self.session.declare_subscriber(KEY, zenoh.handlers.FifoChannel(4096))
        else:
            self.session = open_session("mesh", listen=[], connect=[endpoint], zenoh_threads="single")
            self.pub = self.session.declare_publisher(KEY, **loop_publisher_options())

    def send(self, data: bytes) -> None:
        self.pub.put(data)

    def newest(self):
        best = None
        while (sample := self.sub.try_recv()) is not None:
            best = sample.payload.to_bytes()
        return best

    def close(self) -> None:
        self.session.close()


class _Udp:
    def __init__(self, role: str, where: str):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        port = int(where)
        if role == "rx":
            self.sock.bind(("127.0.0.1", port))
            self.sock.setblocking(False)
        else:
            self.sock.connect(("127.0.0.1", port))

    def send(self, data: bytes) -> None:
        self.sock.send(data)

    def newest(self):
        best = None
        while True:
            try:
                best = self.sock.recv(2048)
            except BlockingIOError:
                return best

    def close(self) -> None:
        self.sock.close()


class _Mailbox:
    """The pipelined loop's own mailbox (:class:`rtdsst.bridge.mailbox.Mailbox`): the sender creates it."""

    def __init__(self, role: str, where: str):
        from rtdsst.bridge.mailbox import Mailbox

        self.path, self.box = Path(where), None
        self.open = (lambda: Mailbox.create(self.path, LAYOUT.size)) if role == "tx" else \
            (lambda: Mailbox.attach(self.path, LAYOUT.size))
        self.box = self.open() if role == "tx" else None

    def send(self, data: bytes) -> None:
        self.box.write(wire.unpack_header(data).step, data)

    def newest(self):
        if self.box is None:  # its writer starts after the receiver
            self.box = self.open()
            if self.box is None:
                return None
        return self.box.read(1 << 62)

    def close(self) -> None:
        if self.box is not None:
            self.box.close()


class _Idle:
    def __init__(self, role: str, where: str):
        pass

    def send(self, data: bytes) -> None:
        pass

    def newest(self):
        return None

    def close(self) -> None:
        pass


ENDS = {"idle": _Idle, "zenoh": _Zenoh, "udp": _Udp, "mailbox": _Mailbox}


def _place(policy: str) -> None:
    """The nodes' own scheduling: SCHED_FIFO at the loop's priority (or the normal policy), 1 us timer slack."""
    import ctypes

    ctypes.CDLL(None, use_errno=True).prctl(29, 1000, 0, 0, 0)  # PR_SET_TIMERSLACK, as the nodes set it
    if policy == "fifo":
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(RealtimeSpec().priority))


def run_end(role: str, transport: str, where: str, rate: float, steps: int, t0_ns: int, policy: str) -> dict:
    """One end's paced loop: the sender puts step k at t0 + k dt, the receiver takes the newest at t0 + (k + 1/2) dt."""
    _place(policy)
    end = ENDS[transport](role, where)
    period = int(round(1e9 / rate))
    phase = period // 2 if role == "rx" else 0
    sleep_until = abs_sleeper()
    payload = bytearray(LAYOUT.size)
    values = [0.0] * len(LAYOUT.field_names)
    taken = behind = ahead = late = 0
    last = -1
    while time.monotonic_ns() < t0_ns - 50_000_000:
        time.sleep(0.01)
    cpu0 = _cpu_s()
    for k in range(steps):
        deadline = t0_ns + k * period + phase
        if time.monotonic_ns() < deadline:
            sleep_until(deadline)
        if time.monotonic_ns() - deadline > period // 10:
            late += 1
        if role == "tx":
            LAYOUT.pack_into(payload, k, k * period, time.time_ns(), values, 0)  # idle packs too: hop = send
            end.send(bytes(payload))
        else:
            data = end.newest()
            if data is not None:
                step = wire.unpack_header(data).step
                if step != last:
                    taken += 1
                behind += step < k
                ahead += step > k
                last = step
    cpu = _cpu_s() - cpu0
    end.close()
    return dict(role=role, cpu_us_per_step=cpu / steps * 1e6, late=late, taken=taken, behind=behind, ahead=ahead)


def measure(transport: str, rate: float, seconds: float, cpu: int, policy: str) -> dict:
    """Both ends of ``transport`` on core ``cpu`` for ``seconds``; their CPU per step."""
    steps = int(seconds * rate)
    tag = f"rtdsst-hop-{os.getpid()}-{transport}"
    where = {"zenoh": f"/tmp/{tag}.sock", "udp": str(20000 + os.getpid() % 20000),
             "mailbox": f"/dev/shm/{tag}"}.get(transport, "")
    t0_ns = time.monotonic_ns() + int((SETTLE_S + 1.0) * 1e9)
    cmd = [sys.executable, __file__, "--end", "", "--transport", transport, "--where", where, "--rate", str(rate),
           "--steps", str(steps), "--t0", str(t0_ns), "--policy", policy]
    taskset = ["taskset", "-c", str(cpu)]
    rx = subprocess.Popen(taskset + [c if c else "rx" for c in cmd], stdout=subprocess.PIPE, text=True)
    time.sleep(SETTLE_S / 2)  # the receiver listens (or creates the mailbox) first
    tx = subprocess.Popen(taskset + [c if c else "tx" for c in cmd], stdout=subprocess.PIPE, text=True)
    out_tx, out_rx = tx.communicate(timeout=seconds + 60), rx.communicate(timeout=seconds + 60)
    if tx.returncode or rx.returncode:
        raise RuntimeError(f"{transport}: an end failed (tx {tx.returncode}, rx {rx.returncode})")
    ends = {"tx": json.loads(out_tx[0]), "rx": json.loads(out_rx[0])}
    if transport == "zenoh":
        Path(where).unlink(missing_ok=True)
    return dict(transport=transport, steps=steps, **ends,
                pair_cpu_us_per_step=ends["tx"]["cpu_us_per_step"] + ends["rx"]["cpu_us_per_step"])


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rates", type=float, nargs="+", default=[2048.0, 4096.0],
                        help="steps per second of both ends [Hz]")
    parser.add_argument("--rate", type=float, help=argparse.SUPPRESS)
    parser.add_argument("--seconds", type=float, default=5.0, help="length of each transport's run [s]")
    parser.add_argument("--cpu", type=int, default=-1, help="the core of both ends; -1: the last core")
    parser.add_argument("--policy", choices=("fifo", "other"), default="fifo",
                        help="both ends' scheduling: the loop's SCHED_FIFO priority, or the normal policy")
    parser.add_argument("--transports", nargs="+", choices=TRANSPORTS, default=list(TRANSPORTS))
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "hop_cpu.json")
    parser.add_argument("--end", choices=("tx", "rx"), help=argparse.SUPPRESS)
    parser.add_argument("--transport", choices=TRANSPORTS, help=argparse.SUPPRESS)
    parser.add_argument("--where", help=argparse.SUPPRESS)
    parser.add_argument("--steps", type=int, help=argparse.SUPPRESS)
    parser.add_argument("--t0", type=int, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.end:
        print(json.dumps(run_end(args.end, args.transport, args.where, args.rate, args.steps, args.t0, args.policy)))
        return 0
    cpu = args.cpu if args.cpu >= 0 else max(os.sched_getaffinity(0))
    load0 = os.getloadavg()
    rates = []
    for rate in args.rates:
        runs = [measure(t, rate, args.seconds, cpu, args.policy) for t in args.transports]
        idle = next((r["pair_cpu_us_per_step"] for r in runs if r["transport"] == "idle"), None)
        print(f"{'transport':9s} {'tx us/step':>10s} {'rx us/step':>10s} {'hop over idle':>14s} {'taken':>7s} "
              f"{'behind':>6s} {'ahead':>6s} {'late tx':>7s} {'late rx':>7s}   at {rate:g} Hz on core {cpu}")
        for r in runs:
            r["hop_over_idle_us"] = None if idle is None else r["pair_cpu_us_per_step"] - idle
            over = "" if r["hop_over_idle_us"] is None else f"{r['hop_over_idle_us']:.1f}"
            print(f"{r['transport']:9s} {r['tx']['cpu_us_per_step']:10.1f} {r['rx']['cpu_us_per_step']:10.1f} "
                  f"{over:>14s} {r['rx']['taken']:7d} {r['rx']['behind']:6d} {r['rx']['ahead']:6d} "
                  f"{r['tx']['late']:7d} {r['rx']['late']:7d}")
        rates.append(dict(rate_hz=rate, period_us=1e6 / rate, runs=runs))
    meta = dict(command="python bench/hop_cpu.py " + " ".join(argv if argv is not None else sys.argv[1:]),
                policy=args.policy, seconds=args.seconds, cpu=cpu, loadavg_start=load0, loadavg_end=os.getloadavg())
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(dict(meta=meta, rates=rates), indent=1) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
