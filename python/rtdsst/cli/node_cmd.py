"""``rtdsst node NAME``: run one process of a split test (soil, compensator, emulator, recorder)."""

from __future__ import annotations

import importlib
from pathlib import Path

from rtdsst.errors import ConfigError
from rtdsst.loop.options import add_override_arguments, apply_overrides, read_config
from rtdsst.nodes import NODE_MODULES


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "node",
        help="run one process of a split real-time test",
        description="Run one node of a split test; rtdsst-up starts all of them. "
        "The node declares its Zenoh publishers and subscribers, answers the start "
        "handshake, runs the loop and exits.",
    )
    p.add_argument("name", choices=tuple(NODE_MODULES), help="which node")
    p.add_argument("--config", help="test description (TOML, or the run's config.json); default: built-in")
    add_override_arguments(p)
    p.add_argument("--connect", action="append", metavar="ENDPOINT",
                   help="Zenoh endpoint to connect to (replaces the profile's; repeatable)")
    p.add_argument("--out", type=Path, help="run directory for the node's trace and counters")
    p.add_argument("--timeout", type=float, default=20.0, help="longest wait for one input or the handshake [s]")
    p.add_argument("--blocks", default="rtdsst.loop.build", help="module building the loop blocks")
    p.set_defaults(func=run)


def run(args) -> int:
    from rtdsst.nodes.base import NodeOptions

    config = apply_overrides(read_config(args.config), args)
    try:
        module = importlib.import_module(NODE_MODULES[args.name])
    except ModuleNotFoundError as exc:
        raise ConfigError(f"node {args.name!r} is not available in this build ({exc})") from None
    options = NodeOptions(
        name=args.name,
        config=config,
        profile=config.zenoh.profile,
        connect=tuple(args.connect) if args.connect else None,
        out_dir=args.out,
        timeout=args.timeout,
        blocks=args.blocks,
    )
    return module.run_node(options)
