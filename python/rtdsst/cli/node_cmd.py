"""``rtdsst node NAME``: run one process of a split test (soil, compensator, emulator, recorder)."""

from __future__ import annotations

import argparse
from pathlib import Path

from rtdsst.cli.overrides import add_override_arguments, apply_overrides
from rtdsst.nodes import NODE_MODULES

DESCRIPTION = (
    "Run one node of a split test; rtdsst-up starts all of them. The node declares its Zenoh "
    "publishers and subscribers, answers the start handshake, runs the loop and exits."
)


def register(subparsers) -> None:
    p = subparsers.add_parser("node", help="run one process of a split real-time test", description=DESCRIPTION)
    _add_arguments(p)
    q = subparsers.add_parser(
        "loop", help="run the control loop in one process (the reference of the split test)",
        description="Run the soil, compensator and emulator blocks in order in this process, no "
        "transport: the definition the split processes reproduce. Prints peaks and the error "
        "against the integrated solution; --out saves the time histories (.npz).",
    )
    q.add_argument("config", nargs="?", help="test description (TOML); default: built-in")
    q.add_argument("--config", dest="config_opt", help="same as the positional CONFIG")
    add_override_arguments(q)
    q.add_argument("--out", type=Path, help="write the loop trace here (.npz)")
    q.add_argument("--blocks", default="rtdsst.loop.build", help="module building the loop blocks")
    q.set_defaults(func=run_loop)


def _add_arguments(p) -> None:
    p.add_argument("name", choices=tuple(NODE_MODULES), help="which node")
    p.add_argument("--config", help="test description (TOML, or the run's config.json); default: built-in")
    add_override_arguments(p)
    p.add_argument("--connect", action="append", metavar="ENDPOINT",
                   help="Zenoh endpoint to connect to (replaces the profile's; repeatable)")
    p.add_argument("--listen", action="append", metavar="ENDPOINT",
                   help="Zenoh endpoint to listen on (replaces the profile's; repeatable)")
    p.add_argument("--side-listen", action="append", metavar="ENDPOINT",
                   help="the mesh's side bus (status, control, taps): endpoint to listen on (rtdsst-up sets it)")
    p.add_argument("--side-connect", action="append", metavar="ENDPOINT",
                   help="the mesh's side bus: endpoint to connect to (repeatable; rtdsst-up sets it)")
    p.add_argument("--out", type=Path, help="run directory for the node's trace and counters")
    p.add_argument("--timeout", type=float, default=20.0, help="longest wait for one input or the handshake [s]")
    p.add_argument("--start-timeout", type=float, default=300.0, help="longest wait for the start handshake [s]")
    p.add_argument("--blocks", default="rtdsst.loop.build", help="module building the loop blocks")
    p.add_argument("--and", dest="cohosted", nargs=argparse.REMAINDER, default=[], metavar="NAME ...",
                   help="another loop node in this process, with its own options (every option after it "
                        "is its own; it may end with --and in turn). Step k of each runs in the order given, "
                        "on one clock: followers on the pipelined schedule in real time only (rtdsst-up "
                        "starts the emulator --and the compensator so)")
    p.set_defaults(func=run)


def run_loop(args) -> int:
    """``rtdsst loop``: the in-process reference loop."""
    import json
    import sys

    from rtdsst.config import load_config
    from rtdsst.loop.reference import LoopStopped, run_blocks
    from rtdsst.loop.summary import compare, peaks
    from rtdsst.nodes.runner import blocks_module
    from rtdsst.safety.kinematics import CommandLimiter

    config = apply_overrides(load_config(args.config_opt or args.config), args)
    module = blocks_module(args.blocks)
    blocks = module.build_blocks(config)
    limiter = CommandLimiter(config.limits, blocks.dt)  # as the compensator process applies it
    try:
        trace = run_blocks(blocks, limiter=limiter)
    except LoopStopped as stopped:  # limits.on_limit = "abort": stopped like rtdsst-up, with what ran
        if args.out:
            stopped.trace.save(args.out)
        print(f"rtdsst loop: stopped at step {stopped.fault.step}: {stopped.fault}"
              + (f"; the {stopped.trace.n_steps} steps before it are in {args.out}" if args.out else ""),
              file=sys.stderr)
        return 1
    if args.out:
        trace.save(args.out)
    result = {"steps": trace.n_steps, "dt": trace.dt, "limited": limiter.counts(),
              "peaks": {k: v["value"] for k, v in peaks(trace).items()}}
    try:
        from rtdsst.models.es import ESModel

        result["comparison"] = compare(trace, module.integrated_solutions(config), ESModel.from_spec(config.structure))
    except Exception as exc:  # the loop result still stands
        result["comparison"] = {"unavailable": str(exc)}
    json.dump(result, sys.stdout, indent=2)
    print()
    return 0


def run(args) -> int:
    # The real-time settings are applied by the node itself once its model is built
    # (NodeRuntime, before the session opens): mlockall/FIFO during the build made it > 10x slower.
    from rtdsst.nodes import run_process

    options = _node_options(args)
    cohosted = []
    rest = args.cohosted
    while rest:  # NAME [options] [--and NAME [options] ...]: the same options, for each node
        parser = argparse.ArgumentParser(prog="rtdsst node ... --and")
        _add_arguments(parser)
        more = parser.parse_args(rest)
        cohosted.append((more.name, _node_options(more)))
        rest = more.cohosted
    return run_process(args.name, options, cohosted)


def _node_options(args):
    """The :class:`~rtdsst.nodes.runtime.NodeOptions` of one node from its command-line options."""
    from rtdsst.config import load_config
    from rtdsst.config.run_id import require_run_id
    from rtdsst.nodes.runtime import NodeOptions

    config = require_run_id(apply_overrides(load_config(args.config), args), f"rtdsst node {args.name}")
    return NodeOptions(
        name=args.name,
        config=config,
        profile=config.zenoh.profile,
        connect=tuple(args.connect) if args.connect else None,
        listen=tuple(args.listen) if args.listen else None,
        side_listen=tuple(args.side_listen) if args.side_listen else None,
        side_connect=tuple(args.side_connect) if args.side_connect else None,
        out_dir=args.out,
        timeout=args.timeout,
        start_timeout=args.start_timeout,
        blocks=args.blocks,
        realtime_settings=True,
    )


def main(argv=None) -> int:
    """``python -m rtdsst.cli.node_cmd NAME ...`` (how rtdsst-up starts the nodes: it does not
    depend on the other sub-commands importing)."""
    import argparse
    import sys

    from rtdsst.errors import RtdsstError
    from rtdsst.nodes.session import ExitCode

    parser = argparse.ArgumentParser(prog="rtdsst node", description=DESCRIPTION)
    _add_arguments(parser)
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except RtdsstError as exc:
        print(f"rtdsst node {args.name}: error: {exc}", file=sys.stderr)
        return int(ExitCode.USAGE)


if __name__ == "__main__":  # a node process: files are written and the session closed by now
    from rtdsst.nodes.session import exit_now

    exit_now(main())
