"""Everything a report needs from one run directory: the recorded loop, config, timing.

A run directory (written by ``rtdsst-up``) holds ``run.mcap`` (every wire message,
the config in its metadata) and ``summary.json``. Only these two are read, so a run
copied elsewhere (without the nodes' ``.npz`` files) still gives a full report.

The loop histories are rebuilt from the recorded reference, command and measurement
topics, row k = control step k, keeping the steps 0..n-1 that all three channels hold
(a gap ends the usable record; it is reported). The cycle latency of step k is
``measurement.send_time - reference.send_time`` (both wall clocks of the same host
when the nodes run on one machine, as with the emulator).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rtdsst.bridge import wire
from rtdsst.errors import ConfigError, RtdsstError
from rtdsst.loop.trace import LoopTrace

RUN_FILE = "run.mcap"
SUMMARY_FILE = "summary.json"
DATA_CHANNELS = ("reference", "command", "measurement")


class RunDirError(RtdsstError, ValueError):
    """A run directory is missing, incomplete or unreadable."""


@dataclass(frozen=True)
class NodeTiming:
    """Last status of one node (counts over the whole run)."""

    name: str
    state: str
    steps: int
    late: int
    lost: int
    held: int
    overruns: int
    cycle_max_s: float


@dataclass(frozen=True)
class RunData:
    """One run, read once.

    Attributes
    ----------
    run_dir : Path
    name : str
        ``meta.name`` of the test and the directory name, for titles.
    config : TestConfig
        The test description recorded in the MCAP metadata.
    summary : dict
        ``summary.json`` ({} when absent: ``notes`` says so).
    trace : LoopTrace
        Steps 0..n-1 present in all three data channels.
    latency_us : ndarray
        Cycle latency per step [us] (NaN where unknown).
    nodes : tuple of NodeTiming
        From the status topics (empty if none were recorded).
    run_info : dict
        The ``rtdsst.run`` metadata record (start time, host, command line).
    truncated : bool
        The recorder was killed: the file ends without a footer.
    notes : list of str
        What was missing or odd, for the report.
    """

    run_dir: Path
    name: str
    config: object
    summary: dict
    trace: LoopTrace
    latency_us: np.ndarray
    nodes: tuple[NodeTiming, ...]
    run_info: dict
    truncated: bool
    notes: list = field(default_factory=list)

    @property
    def dt(self) -> float:
        return self.trace.dt


def load_run(run_dir: str | Path) -> RunData:
    """Read ``run_dir`` (see the module notes); raise :class:`RunDirError` if unusable."""
    from rtdsst.config import config_from_dict
    from rtdsst.recording import read_run
    from rtdsst.recording.metadata import CONFIG_RECORD, RUN_RECORD

    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise RunDirError(f"{run_dir}: no such run directory")
    mcap_path = run_dir / RUN_FILE
    if not mcap_path.is_file():
        raise RunDirError(f"{run_dir}: no {RUN_FILE} in this run directory (was the recorder disabled?)")
    notes: list[str] = []
    try:
        recording = read_run(mcap_path)
    except RtdsstError as exc:
        raise RunDirError(f"{mcap_path}: {exc}") from None
    if CONFIG_RECORD not in recording.metadata:
        raise RunDirError(f"{mcap_path}: no test description in the metadata (record {CONFIG_RECORD!r})")
    try:
        config = config_from_dict(recording.config, source=f"{mcap_path} metadata")
    except (ConfigError, ValueError) as exc:
        raise RunDirError(f"{mcap_path}: the recorded test description is not valid ({exc})") from None
    if recording.truncated:
        notes.append("run.mcap ends without a footer (recorder killed): read up to the last complete chunk")
    summary = _read_summary(run_dir / SUMMARY_FILE, notes)
    topics = {}
    for channel in DATA_CHANNELS:
        try:
            topics[channel] = recording.by_layout(channel)
        except KeyError:
            raise RunDirError(f"{mcap_path}: no {channel} messages recorded; cannot report the loop") from None
    trace, latency, n_gap = _trace_from_topics(topics, 1.0 / config.loop.rate)
    if trace.n_steps == 0:
        raise RunDirError(f"{mcap_path}: no step was recorded on all of {', '.join(DATA_CHANNELS)}")
    if n_gap:
        notes.append(f"the record stops at step {trace.n_steps}: a channel misses that step "
                     f"({n_gap} later rows ignored)")
    nodes = _node_timing(recording)
    name = f"{config.meta.name} / {run_dir.resolve().name}"
    return RunData(run_dir=run_dir, name=name, config=config, summary=summary, trace=trace, latency_us=latency,
                   nodes=nodes, run_info=dict(recording.metadata.get(RUN_RECORD, {})),
                   truncated=recording.truncated, notes=notes)


def _read_summary(path: Path, notes: list) -> dict:
    if not path.exists():
        notes.append(f"no {SUMMARY_FILE} in the run directory: counters from the status messages only")
        return {}
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise RunDirError(f"{path}: not a readable JSON summary ({exc})") from None
    if not isinstance(data, dict):
        raise RunDirError(f"{path}: expected a JSON object, found {type(data).__name__}")
    return data


def _rows_by_step(topic, layout) -> dict[int, int]:
    """Step -> index of its first message (a repeated step keeps the first)."""
    steps = np.asarray(topic.steps, dtype=np.int64)
    uniq, first = np.unique(steps, return_index=True)
    return dict(zip(uniq.tolist(), first.tolist()))


def _contiguous(index: dict[int, int]) -> int:
    """Number of steps 0, 1, ... present without a gap."""
    keys = np.array(sorted(index), dtype=np.int64)
    if keys.size == 0 or keys[0] != 0:
        return 0
    gaps = np.nonzero(keys != np.arange(keys.size))[0]
    return int(gaps[0]) if gaps.size else int(keys.size)


def _trace_from_topics(topics: dict, dt: float) -> tuple[LoopTrace, np.ndarray, int]:
    indices = {c: _rows_by_step(t, c) for c, t in topics.items()}
    n = min(_contiguous(ix) for ix in indices.values())
    n_extra = max(len(ix) for ix in indices.values()) - n
    arrays = {}
    for channel, topic in topics.items():
        layout = wire.CHANNELS[channel].layout
        rows = np.array([indices[channel][k] for k in range(n)], dtype=np.int64)
        cols = []
        for f in layout.fields:
            values = topic.fields.get(f.name)
            cols.append(np.asarray(values, dtype=float)[rows] if values is not None else np.full(n, np.nan))
        arrays[channel] = np.column_stack(cols) if n else np.zeros((0, len(layout.fields)))
    ref_rows = np.array([indices["reference"][k] for k in range(n)], dtype=np.int64)
    meas_rows = np.array([indices["measurement"][k] for k in range(n)], dtype=np.int64)
    sent = np.asarray(topics["reference"].send_time_ns, dtype=np.int64)[ref_rows] if n else np.zeros(0, np.int64)
    back = np.asarray(topics["measurement"].send_time_ns, dtype=np.int64)[meas_rows] if n else np.zeros(0, np.int64)
    latency = (back - sent).astype(float) / 1e3
    latency[(sent <= 0) | (back <= 0)] = np.nan
    trace = LoopTrace(dt, arrays["reference"], arrays["command"], arrays["measurement"])
    return trace, latency, int(n_extra)


def _node_timing(recording) -> tuple[NodeTiming, ...]:
    out = []
    for topic in recording.topics.values():
        if topic.layout != "status" or len(topic) == 0:
            continue
        parts = topic.topic.split("/")
        name = parts[-2] if len(parts) >= 2 else topic.topic
        last = {k: float(np.asarray(v)[-1]) for k, v in topic.fields.items()}
        code = int(last.get("state", -1))
        try:
            state = wire.NodeState(code).name.lower()
        except ValueError:
            state = str(code)
        out.append(NodeTiming(name, state, int(last.get("steps", 0)), int(last.get("late", 0)),
                              int(last.get("lost", 0)), int(last.get("held", 0)), int(last.get("overruns", 0)),
                              float(last.get("cycle_max", float("nan")))))
    return tuple(sorted(out, key=lambda n: n.name))
