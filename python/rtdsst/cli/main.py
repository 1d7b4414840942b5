"""``rtdsst``: the command-line entry point.

Each sub-command lives in its own module under :mod:`rtdsst.cli` and exposes
``register(subparsers)``, which adds its parser and sets ``func`` to a callable
taking the parsed arguments and returning an exit code. A user error
(:class:`rtdsst.errors.RtdsstError`) prints one line and exits with code 2.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from rtdsst import __version__
from rtdsst.errors import RtdsstError

# Sub-command modules, in the order their help is listed.
COMMAND_MODULES = (
    "rtdsst.cli.model_cmd",
    "rtdsst.cli.simulate_cmd",
    "rtdsst.cli.motion_cmd",
    "rtdsst.cli.node_cmd",
    "rtdsst.cli.report_cmd",
    "rtdsst.cli.study_cmd",
)

EXIT_USAGE = 2


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="rtdsst",
        description="Real-time dynamic substructuring shaking-table tests of "
        "equipment-structure-soil systems.",
    )
    parser.add_argument("--version", action="version", version=f"rtdsst {__version__}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name == name:  # that command is not part of this build yet
                continue
            raise
        module.register(subparsers)
    return parser


def run(argv: Sequence[str] | None, parser: argparse.ArgumentParser) -> int:
    """Parse ``argv``, run the command and map user errors to exit code 2."""
    args = parser.parse_args(argv)
    if getattr(args, "func", None) is None:
        parser.print_help(sys.stderr)
        return EXIT_USAGE
    try:
        return int(args.func(args) or 0)
    except RtdsstError as exc:
        print(f"{parser.prog}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print(f"{parser.prog}: interrupted", file=sys.stderr)
        return 130


def main(argv: Sequence[str] | None = None) -> int:
    return run(argv, build_parser())


if __name__ == "__main__":
    sys.exit(main())
