"""``python -m rtdsst.link``: the lab's first steps with a table controller over UDP.

* ``check CONFIG``: the dry run's sensor check: zero commands for
  ``[table.link] sensor_check_samples`` steps, each channel's bias, RMS noise and
  range printed; exit code 2 (refused to arm) when a channel is dead, saturated or NaN.
* ``sweep CONFIG --out RUN_DIR``: a sine sweep through the link, recorded in RUN_DIR
  (``link.npz``, ``link.json``) for ``rtdsst study identify --from RUN_DIR``. It moves
  the table: it needs ``[table.link] armed = true`` or ``--arm``.

Both talk to the controller at ``[table.link] address:port`` (docs/lab.md).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

from rtdsst.errors import ConfigError, RtdsstError


def _link(config, armed: bool | None):
    from rtdsst.link.udp import UdpLink

    spec = config.table.link
    if spec.kind != "udp":
        raise ConfigError(f"[table.link] kind = {spec.kind!r}: expected 'udp' (a controller over UDP) for this command")
    return UdpLink.for_test(config, 1.0 / config.loop.rate, armed).open()


def run_check(args) -> int:
    from rtdsst.config import load_config
    from rtdsst.link.sensor_check import run_sensor_check

    config = load_config(args.config)
    n = args.samples or config.table.link.sensor_check_samples
    print(f"dry run: {n} samples with the command zero ...", file=sys.stderr, flush=True)
    with _link(config, armed=False) as link:
        check, record = run_sensor_check(link, n)
        link.close(final_step=record.steps)
    print(check.table())
    print(f"datagrams: {record.counters}", file=sys.stderr)
    if record.fault:
        print(f"link: {record.fault}", file=sys.stderr)
    check.require_ok()
    print("sensor check: every channel ok; the test may be armed", file=sys.stderr)
    return 0


def run_sweep(args) -> int:
    from rtdsst.config import load_config
    from rtdsst.identify import sine_sweep
    from rtdsst.link.driver import drive_link
    from rtdsst.safety.guard import TableGuard

    config = load_config(args.config)
    if not (config.table.link.armed or args.arm):
        raise ConfigError("sweep: the table would not move: set [table.link] armed = true or pass --arm "
                          "(after a dry run: python -m rtdsst.link check)")
    dt = 1.0 / config.loop.rate
    sweep = sine_sweep(args.duration, dt, f_start=args.f_start, f_end=args.f_end, amplitude=args.amplitude)
    print(f"sweep {args.f_start:g}-{args.f_end:g} Hz, {args.amplitude:g} m/s^2, {args.duration:g} s through "
          f"{config.table.link.address}:{config.table.link.port} ...", file=sys.stderr, flush=True)
    with _link(config, armed=True) as link:  # guarded as the link node is: limits by kind, the force interlock
        guard = TableGuard.for_lab_table(config, link.dt, link.shaper.governor)
        record = drive_link(link, sweep.acceleration, guard=guard)
        link.close(final_step=record.steps)
    record.info.update(sweep=dict(f_start=args.f_start, f_end=args.f_end, amplitude=args.amplitude,
                                  duration=args.duration), config=str(args.config or "default"),
                       table=dataclasses.asdict(config.table) | {"link": None})
    record.save(args.out)
    print(f"recorded {record.steps} steps in {args.out} (held {record.counters.get('held', 0)}); "
          f"identify with: rtdsst study identify --from {args.out}", file=sys.stderr)
    if record.fault:
        raise RtdsstError(f"sweep ended early: {record.fault}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m rtdsst.link", description=__doc__.split("\n\n", 1)[1],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    c = sub.add_parser("check", help="dry run: each sensor channel's bias, noise and range")
    c.add_argument("config", nargs="?", help="test description (TOML) with [table.link] kind = 'udp'")
    c.add_argument("--samples", type=int, default=0, help="samples (default [table.link] sensor_check_samples)")
    c.set_defaults(func=run_check)
    s = sub.add_parser("sweep", help="a sine sweep through the link, recorded for the identification")
    s.add_argument("config", nargs="?", help="test description (TOML) with [table.link] kind = 'udp'")
    s.add_argument("--out", type=Path, required=True, metavar="RUN_DIR", help="where the recording goes")
    s.add_argument("--duration", type=float, default=60.0, help="sweep length [s] (default 60)")
    s.add_argument("--f-start", type=float, default=0.0, help="start frequency [Hz] (default 0)")
    s.add_argument("--f-end", type=float, default=40.0, help="end frequency [Hz] (default 40)")
    s.add_argument("--amplitude", type=float, default=0.5, help="acceleration amplitude [m/s^2] (default 0.5)")
    s.add_argument("--arm", action="store_true", help="move the table even if [table.link] armed = false")
    s.set_defaults(func=run_sweep)
    return p


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "func", None) is None:
        parser.print_help(sys.stderr)
        return 2
    try:
        return int(args.func(args) or 0)
    except RtdsstError as exc:
        print(f"{parser.prog}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{parser.prog}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
