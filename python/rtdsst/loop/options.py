"""Command-line overrides of a test description shared by ``rtdsst node`` and ``rtdsst-up``."""

from __future__ import annotations

import json
from pathlib import Path

from rtdsst.bridge.wire import AUTO_RUN_ID, new_run_id
from rtdsst.config import config_from_dict, config_to_dict, load_config, replace_in
from rtdsst.errors import ConfigError, OutputError


def read_config(path: str | Path | None):
    """A TOML test description, or the JSON one ``rtdsst-up`` writes in the run directory."""
    if path is not None and str(path).endswith(".json"):
        try:
            data = json.loads(Path(path).read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise ConfigError(f"{path}: cannot read the JSON test description ({exc})") from None
        return config_from_dict(data, source=str(path))
    return load_config(path)


def write_config_json(config, path: Path) -> Path:
    try:
        path.write_text(json.dumps(config_to_dict(config), indent=2) + "\n", encoding="utf-8")
    except OSError as exc:
        raise OutputError(f"{path}: cannot write the effective test description ({exc})") from None
    return path


def add_override_arguments(parser, motion: bool = True) -> None:
    """--mode, --rate, --duration, --clock, --run-id, --zenoh, and --motion, --pga unless ``motion`` is False
    (the caller then adds :func:`rtdsst.motion.add_motion_arguments`)."""
    g = parser.add_argument_group("test overrides (replace the config file's values)")
    g.add_argument("--mode", choices=("realtime", "lockstep"), help="loop.mode")
    g.add_argument("--rate", type=float, help="loop.rate [Hz]")
    g.add_argument("--duration", type=float, help="motion.duration [s] (0: whole record)")
    if motion:
        g.add_argument("--motion", help="motion.source: a file, a built-in name or synth:...")
        g.add_argument("--pga", help="motion.pga: m/s^2, or with suffix g or gal")
    g.add_argument("--clock", choices=("sample", "wall"), help="emulator.clock")
    g.add_argument("--run-id", help="zenoh.run_id: the <run> part of the key expressions (default auto: a new id "
                   "per launch of rtdsst-up; a process started on its own needs the run's id)")
    g.add_argument("--zenoh", help="zenoh.profile: auto (default: rtdsst-up's processes over unix sockets, mesh; "
                   "local with --endpoint or for a process on its own), local, mesh, multihost or a JSON5 file")


def apply_overrides(config, args):
    """``config`` with the overrides given on the command line."""
    pairs = (
        ("loop.mode", args.mode), ("loop.rate", args.rate), ("motion.duration", args.duration),
        ("motion.source", getattr(args, "motion", None)), ("motion.pga", getattr(args, "pga", None)),
        ("motion.level", getattr(args, "level", None)), ("emulator.clock", args.clock),
        ("zenoh.run_id", args.run_id), ("zenoh.profile", args.zenoh),
    )
    for dotted, value in pairs:
        if value is not None:
            config = replace_in(config, dotted, value, source=f"--{dotted.split('.')[-1]}")
    return config


def resolve_run_id(config):
    """``config`` with ``zenoh.run_id = "auto"`` replaced by a new, unique id (rtdsst-up, once per launch)."""
    if config.zenoh.run_id != AUTO_RUN_ID:
        return config
    return replace_in(config, "zenoh.run_id", new_run_id(), source="rtdsst-up")


def require_run_id(config, what: str):
    """``config`` unchanged, or a ConfigError if its run id is still ``auto`` (a process started on its own).

    Only rtdsst-up resolves ``auto``; a process started by hand cannot guess the id
    the others use, and the literal "auto" would join every other such process.
    """
    if config.zenoh.run_id == AUTO_RUN_ID:
        raise ConfigError(
            f"{what}: zenoh.run_id is \"{AUTO_RUN_ID}\", which only rtdsst-up resolves (a new id per launch); "
            "a process started on its own needs the run's id: --run-id ID, the same on every process of the "
            "test (or the run's config.json, which holds it)")
    return config
