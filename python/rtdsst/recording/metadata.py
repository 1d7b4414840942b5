"""What a run file says about itself: config, versions, host, time, command line.

MCAP metadata records map strings to strings; nested data (the config, the wire
layouts) is stored as JSON text under the key ``json``.
"""

from __future__ import annotations

import datetime
import json
import os
import platform
import socket
import sys
from collections.abc import Mapping
from importlib.metadata import PackageNotFoundError, version
from typing import Any

#: Distribution names whose versions every run records.
VERSIONED_PACKAGES = ("rtdsst", "numpy", "scipy", "eclipse-zenoh", "mcap", "zstandard", "lz4")

#: Metadata record names.
RUN_RECORD = "rtdsst.run"
CONFIG_RECORD = "rtdsst.config"
VERSIONS_RECORD = "rtdsst.versions"
LAYOUTS_RECORD = "rtdsst.layouts"
SUMMARY_RECORD = "rtdsst.summary"


def package_versions() -> dict[str, str]:
    """Installed version of each of :data:`VERSIONED_PACKAGES` (``"not installed"`` if absent)."""
    out = {"python": platform.python_version()}
    for name in VERSIONED_PACKAGES:
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = "not installed"
    return out


def run_info(run_id: str, start_time_ns: int, argv: list[str] | None = None) -> dict[str, str]:
    """Host, start time and command line of the recording process."""
    start = datetime.datetime.fromtimestamp(start_time_ns / 1e9, tz=datetime.UTC)
    return {
        "run_id": run_id,
        "start_time_ns": str(start_time_ns),
        "start_time_utc": start.isoformat(timespec="microseconds"),
        "host": socket.gethostname(),
        "platform": platform.platform(),
        "pid": str(os.getpid()),
        "command_line": json.dumps(list(sys.argv if argv is None else argv)),
    }


def config_record(config: Any) -> dict[str, str]:
    """The full test description as JSON (``rtdsst.config.config_to_dict``) and its digest."""
    from rtdsst.config import config_digest, config_to_dict

    return {
        "json": json.dumps(config_to_dict(config), sort_keys=True),
        "digest": config_digest(config),
    }


def layouts_record(n_dofs: int) -> dict[str, str]:
    """The run's wire layouts (``wire.layouts(n_dofs)``: its specimen's DOFs) as JSON, with the layout version."""
    from rtdsst.bridge import wire

    return {"json": json.dumps(wire.layouts(n_dofs), sort_keys=True), "layout_version": str(wire.LAYOUT_VERSION)}


def recorded_layouts(metadata: Mapping[str, Mapping[str, str]]):
    """The run's :class:`~rtdsst.bridge.wire.RunLayouts` from a recording's metadata (the paper's if it has none)."""
    from rtdsst.bridge import wire

    record = metadata.get(LAYOUTS_RECORD, {})
    try:
        fields = json.loads(record["json"])["measurement"]["fields"]
        return wire.run_layouts(wire.measurement_dofs(len(fields)))
    except (KeyError, TypeError, ValueError):  # a file without the record, or of an older writer
        return wire.run_layouts(wire.PAPER_DOFS)
