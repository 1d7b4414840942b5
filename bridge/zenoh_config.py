"""Zenoh configuration profiles of rtdsst (``bridge/zenoh/*.json5``), see README.md.

``ZenohSpec.profile`` is ``local``, ``multihost`` or a path to a JSON5 file.
"""

from __future__ import annotations

import json
import socket
from importlib import resources
from pathlib import Path

PROFILES = ("local", "multihost")


class ZenohProfileError(ValueError):
    """A Zenoh profile that does not exist or cannot be read."""


def profile_path(profile: str) -> Path:
    """Path of a named profile, or ``profile`` itself when it is a file path."""
    if profile in PROFILES:
        return Path(str(resources.files(__package__) / "zenoh" / f"{profile}.json5"))
    path = Path(profile)
    if not path.is_file():
        raise ZenohProfileError(
            f"zenoh profile {profile!r}: expected one of {', '.join(PROFILES)} or the path of a JSON5 file"
        )
    return path


def load_zenoh_config(profile: str = "local", *, listen=None, connect=None):
    """A ``zenoh.Config`` from a profile, with optional endpoint lists replacing the file's.

    Parameters
    ----------
    profile : str
        ``local``, ``multihost`` or a path to a Zenoh JSON5 configuration.
    listen, connect : list of str, optional
        Endpoints such as ``tcp/127.0.0.1:7447`` replacing ``listen/endpoints`` and
        ``connect/endpoints``; ``[]`` clears them.
    """
    import zenoh

    path = profile_path(profile)
    try:
        config = zenoh.Config.from_file(str(path))
    except Exception as exc:  # zenoh raises its own ZError
        raise ZenohProfileError(f"zenoh profile {path}: cannot be loaded ({exc})") from None
    if listen is not None:
        config.insert_json5("listen/endpoints", json.dumps(list(listen)))
    if connect is not None:
        config.insert_json5("connect/endpoints", json.dumps(list(connect)))
    return config


def free_loopback_endpoint() -> str:
    """A TCP loopback endpoint on a port free right now (for one run's rendezvous)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    return f"tcp/127.0.0.1:{port}"
