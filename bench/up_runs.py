"""Helpers of the benches that run ``rtdsst-up``: the nodes of a run, its run.mcap as the standard reader sees it."""

from __future__ import annotations

import os
import sys
from pathlib import Path

TESTS_DIR = Path(__file__).resolve().parents[1] / "tests"


def realtime_up(out_dir: Path, duration: float, start_within: float, standin: bool) -> tuple[list[str], dict]:
    """(command, environment) of a real-time ``rtdsst-up`` run of ``duration`` s into ``out_dir``.

    ``standin``: the tests' stand-in blocks (``--blocks test_loop_standin``, tests/ importable).
    """
    cmd = [sys.executable, "-m", "rtdsst.cli.up", "--mode", "realtime", "--duration", f"{duration:g}",
           "--out", str(out_dir), "--start-timeout", f"{start_within:g}"]
    env = dict(os.environ)
    if standin:
        cmd += ["--blocks", "test_loop_standin"]
        inherited = [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p]
        env["PYTHONPATH"] = os.pathsep.join([str(TESTS_DIR)] + inherited)
    return cmd, env


def node_pids(out_dir: Path) -> dict[str, int]:
    """pid of each node rtdsst-up started for ``out_dir`` (from their command lines; nodes in one process share it)."""
    found = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            argv = Path(f"/proc/{entry}/cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if b"rtdsst.cli.node_cmd" in argv and str(out_dir).encode() in argv:
            names = [argv[argv.index(b"rtdsst.cli.node_cmd") + 1]]  # and the nodes sharing its process
            names += [argv[i + 1] for i, arg in enumerate(argv[:-1]) if arg == b"--and"]
            found.update((name.decode(), int(entry)) for name in names)
    return found


#: The reference controller's sensor noise in the UDP arm: an armed link refuses a channel that
#: is exactly constant at rest (a dead sensor), and the loop's drive must not meet more noise.
LINK_NOISE = ("--noise", "1e-6", "--channel-noise", "x_table:1e-7", "--channel-noise", "v_table:1e-7")


def link_config(config: str | None, port: int, clock: str, directory: Path) -> Path:
    """The test description ``config`` (built-in if None) with its table behind the UDP link on ``port``."""
    text = Path(config).read_text() if config else ""
    path = directory / f"udp-{clock}-{port}.toml"
    path.write_text(text + f'\n[table.link]\nkind = "udp"\naddress = "127.0.0.1"\nport = {port}\n'
                    f'bind_address = "127.0.0.1"\nbind_port = 0\nclock = "{clock}"\narmed = true\n')
    return path


def run_file(run_dir: Path) -> dict:
    """What the standard MCAP reader finds in ``run_dir/run.mcap``.

    ``opens``: ``mcap.reader.make_reader(...).get_summary()`` returns a summary (the
    file has its footer and summary section); ``messages``: the count of each of the
    run's channels (``abort``, ``ramp``, ``measurement``, ...) from the summary's
    statistics; ``error``: why it did not open.
    """
    from mcap.reader import make_reader

    from rtdsst.recording.topics import channel_name

    path = Path(run_dir) / "run.mcap"
    if not path.exists():
        return dict(opens=False, error="no run.mcap", messages={})
    try:
        with open(path, "rb") as stream:
            summary = make_reader(stream).get_summary()
    except Exception as exc:  # any reader error: the file is not what a user's tool can open
        return dict(opens=False, error=f"{type(exc).__name__}: {exc}", messages={})
    if summary is None:
        return dict(opens=False, error="no summary section", messages={})
    counts = summary.statistics.channel_message_counts if summary.statistics else {}
    messages: dict[str, int] = {}
    for cid, channel in summary.channels.items():
        name = channel_name(channel.topic) or channel.topic
        messages[name] = messages.get(name, 0) + int(counts.get(cid, 0))
    return dict(opens=True, error=None, messages=messages)
