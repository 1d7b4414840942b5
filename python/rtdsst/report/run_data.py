"""Everything a report needs from one run directory: the recorded loop, config, timing, the stop.

A run directory (written by ``rtdsst-up``) holds ``run.mcap`` (every wire message,
the config in its metadata), ``summary.json`` and ``motion.csv`` (the ground motion
of the test). ``run.mcap`` is required; the other two are read when present, so a
run copied elsewhere (without the nodes' ``.npz`` files) still gives a full report.

The loop histories are rebuilt from the recorded reference, command and measurement
topics, row k = control step k, keeping the steps 0..n-1 that all three channels hold
(a gap ends the usable record; it is reported). Each channel is found by its key
(``soil/reference``, ``table/command``, ``table/measurement``), not by its layout:
the emulator's ``table/ramp`` after a fault has the measurement layout too.

An aborted or failed run is read as far as it was recorded: :class:`StopRecord` says
why it stopped (``summary.json``'s fault record, else the recorded ``abort`` message
and the processes' error events).

The cycle latency of step k is ``measurement.send_time - reference.send_time`` (both
wall clocks of the same host when the nodes run on one machine, as with the emulator).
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
MOTION_FILE = "motion.csv"
DATA_CHANNELS = ("reference", "command", "measurement")


class RunDirError(RtdsstError, ValueError):
    """A run directory is missing, incomplete or unreadable."""


@dataclass(frozen=True)
class NodeTiming:
    """Last status of one node (counts over the whole run).

    ``state`` is the process's final state from ``summary.json`` when the run wrote
    one, else the state of its last recorded heartbeat (``state_source`` says which).
    """

    name: str
    state: str
    steps: int
    late: int
    lost: int
    held: int
    overruns: int
    cycle_max_s: float
    state_source: str = "last heartbeat"


@dataclass(frozen=True)
class StopRecord:
    """Why a run stopped before its end (None in :attr:`RunData.stop` for a complete run)."""

    cause: str
    process: str
    step: int
    message: str
    source: str  # where it was read: summary.json, or the recorded abort message

    def sentence(self) -> str:
        at = f" at step {self.step}" if self.step >= 0 else ""
        what = f": {self.message}" if self.message else ""
        return f"{self.cause.replace('_', ' ')} in {self.process}{at}{what} ({self.source})"


@dataclass(frozen=True)
class MotionDescription:
    """The ground motion as the user described it (name, level, PGA), read defensively.

    ``level`` and ``pga`` come from the config when it names them; a run whose config
    points at the resolved record (``RUN_DIR/motion.csv``) is described from that
    file: its ``# name`` / ``# source`` lines, its PGA, and the GB 50011 level whose
    preset PGA it matches.
    """

    name: str
    source: str
    level: str
    pga: float | None
    duration: float
    how: str  # "config", or the file the description was read from

    def text(self) -> str:
        pga = f"{self.pga:.3f} m/s^2" if self.pga else "-"
        return (f"{self.name} ({self.source}), level {self.level or '-'}, pga {pga}, "
                f"duration {f'{self.duration:g} s' if self.duration else 'whole record'}")


@dataclass(frozen=True)
class RunData:
    """One run, read once.

    Attributes
    ----------
    run_dir : Path
        The run directory read.
    name : str
        ``meta.name`` of the test and the directory name, for titles.
    config : TestConfig
        The test description recorded in the MCAP metadata.
    summary : dict
        ``summary.json`` ({} when absent: ``notes`` says so).
    trace : LoopTrace
        Steps 0..n-1 present in all three data channels (n may be 0 for a run that
        stopped before its first step).
    latency_us : ndarray
        Cycle latency per step [us] (NaN where unknown).
    nodes : tuple of NodeTiming
        From the status topics (empty if none were recorded).
    run_info : dict
        The ``rtdsst.run`` metadata record (start time, host, command line).
    truncated : bool
        The recorder was killed: the file ends without a footer.
    stop : StopRecord or None
        Why the run stopped early; None for a run that ran to its end.
    recording : Recording
        The whole file as read (for exports and the topics the report does not use).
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
    stop: StopRecord | None = None
    recording: object = None
    notes: list = field(default_factory=list)

    @property
    def dt(self) -> float:
        return self.trace.dt

    @property
    def planned_steps(self) -> int | None:
        """Steps the test was to run (summary.json), None if unknown."""
        value = self.summary.get("n_steps")
        return int(value) if isinstance(value, (int, float)) else None


def load_run(run_dir: str | Path) -> RunData:
    """Read ``run_dir`` (see the module notes); raise :class:`RunDirError` if unusable.

    Parameters
    ----------
    run_dir : str or Path
        The run directory (``run.mcap``, with ``summary.json`` if present).

    Returns
    -------
    RunData
        The run, read once.
    """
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
        topics[channel] = channel_topic(recording, channel)
        if topics[channel] is None:
            notes.append(f"no {channel} messages were recorded ({wire.CHANNELS[channel].key('<run>')})")
    trace, latency, n_gap = _trace_from_topics(topics, 1.0 / config.loop.rate,
                                               wire.run_layouts(config.structure.n_dofs))
    if n_gap:
        notes.append(f"the record stops at step {trace.n_steps}: a channel misses that step "
                     f"({n_gap} later rows ignored)")
    stop = _stop_record(summary, recording)
    nodes = _node_timing(recording, summary)
    name = f"{config.meta.name} / {run_dir.resolve().name}"
    return RunData(run_dir=run_dir, name=name, config=config, summary=summary, trace=trace, latency_us=latency,
                   nodes=nodes, run_info=dict(recording.metadata.get(RUN_RECORD, {})),
                   truncated=recording.truncated, stop=stop, recording=recording, notes=notes)


def channel_topic(recording, channel: str):
    """The recorded topic of data channel ``channel`` (by its key), or None if it was not recorded.

    The key's run part is not matched, so a recording whose topics drop the run id
    is read the same.
    """
    spec = wire.CHANNELS[channel]
    tail = spec.key_template.split("{run}/", 1)[1]
    found = [t for t in recording.topics.values()
             if t.layout == spec.layout.name and (t.topic == tail or t.topic.endswith("/" + tail))]
    if len(found) > 1:
        raise RunDirError(f"{recording.path}: {len(found)} topics for the {channel} channel "
                          f"({', '.join(t.topic for t in found)}); expected one")
    return found[0] if found and len(found[0]) else None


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


def _rows_by_step(topic) -> dict[int, int]:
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


def _trace_from_topics(topics: dict, dt: float, layouts: wire.RunLayouts) -> tuple[LoopTrace, np.ndarray, int]:
    indices = {c: (_rows_by_step(t) if t is not None else {}) for c, t in topics.items()}
    n = min(_contiguous(ix) for ix in indices.values())
    n_extra = max(len(ix) for ix in indices.values()) - n
    arrays = {}
    rows = {}
    for channel, topic in topics.items():
        layout = layouts.channels[channel].layout
        rows[channel] = np.array([indices[channel][k] for k in range(n)], dtype=np.int64)
        cols = []
        for f in layout.fields:
            values = topic.fields.get(f.name) if topic is not None else None
            cols.append(np.asarray(values, dtype=float)[rows[channel]] if values is not None else np.full(n, np.nan))
        arrays[channel] = np.column_stack(cols) if n else np.zeros((0, len(layout.fields)))
    if n:
        sent = np.asarray(topics["reference"].send_time_ns, dtype=np.int64)[rows["reference"]]
        back = np.asarray(topics["measurement"].send_time_ns, dtype=np.int64)[rows["measurement"]]
    else:
        sent = back = np.zeros(0, np.int64)
    latency = (back - sent).astype(float) / 1e3
    latency[(sent <= 0) | (back <= 0)] = np.nan
    trace = LoopTrace(dt, arrays["reference"], arrays["command"], arrays["measurement"])
    return trace, latency, int(n_extra)


def _stop_record(summary: dict, recording) -> StopRecord | None:
    """summary.json's fault record, else the first recorded abort message; None for a whole run."""
    fault = summary.get("fault")
    if isinstance(fault, dict):
        return StopRecord(str(fault.get("cause", "unknown")), str(fault.get("process", "?")),
                          int(fault.get("step", -1) if fault.get("step") is not None else -1),
                          str(fault.get("message", "")), "summary.json")
    abort = next((t for t in recording.topics.values() if t.layout == "abort" and len(t)), None)
    if abort is None:
        return None
    code = int(np.asarray(abort.fields["cause"])[0])
    try:
        cause = wire.AbortCause(code).name.lower()
    except ValueError:
        cause = f"cause {code}"
    process = wire.node_name(int(np.asarray(abort.fields["node"])[0]))
    step = int(np.asarray(abort.fields["fault_step"])[0])
    errors = [e for e in recording.events if e.level.lower() in ("error", "fatal", "critical")]
    words = next((e.message for e in errors if e.source == process), errors[0].message if errors else "")
    return StopRecord(cause, process, step, words, "the recorded abort message")


def _node_timing(recording, summary: dict) -> tuple[NodeTiming, ...]:
    final = summary.get("nodes") if isinstance(summary.get("nodes"), dict) else {}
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
        source = "last heartbeat"
        if isinstance(final.get(name), dict) and final[name].get("state"):
            state, source = str(final[name]["state"]).lower(), "summary.json"
        elif name not in wire.NODES and isinstance(summary.get("exit_code"), int):  # rtdsst-up itself
            state, source = f"exited with code {summary['exit_code']}", "summary.json"
        elif name == wire.NODES[-1] or name not in wire.NODES:
            # the recorder and rtdsst-up send no heartbeat once they stop: the last one said "running"
            state, source = f"{state} (last heartbeat before it stopped)", "last heartbeat"
        out.append(NodeTiming(name, state, int(last.get("steps", 0)), int(last.get("late", 0)),
                              int(last.get("lost", 0)), int(last.get("held", 0)), int(last.get("overruns", 0)),
                              float(last.get("cycle_max", float("nan"))), source))
    return tuple(sorted(out, key=lambda n: n.name))


# --- the ground motion of the run --------------------------------------------------------
@dataclass(frozen=True)
class RunGround:
    """The bedrock acceleration of the test on the loop's grid k dt, and where it came from."""

    acceleration: np.ndarray
    source: str
    notes: tuple[str, ...] = ()


def run_motion_file(run: RunData) -> Path | None:
    """The run's resolved ground-motion file: ``RUN_DIR/motion.csv``, or the config's file if it exists."""
    local = run.run_dir / MOTION_FILE
    if local.is_file():
        return local
    source = Path(str(run.config.motion.source)).expanduser()
    return source if source.suffix and source.is_file() else None


def ground_motion(run: RunData, lead: int) -> RunGround:
    """The ug(k) the loop was driven with, as ``summary.json``'s integrated solutions use it.

    The recorded field ``ug`` of reference row k is the ground motion at the predicted
    time, ug(k + lead), so it cannot drive a comparison as it is. In order:

    1. the run's motion file (``RUN_DIR/motion.csv``; the test's own record), or the
       config's motion resolved again, on the loop's grid (``loop_ground_motion``),
       kept if its samples ``lead..`` equal the recorded ``ug`` (the test used it);
    2. else the recorded ``ug`` moved ``lead`` samples later, the first ``lead``
       samples (unknown: never sent) taken as 0, the record at rest (and noted).
    """
    from rtdsst.loop import build

    recorded = run.trace.column("reference", "ug") if run.trace.n_steps else np.zeros(0)
    notes: list[str] = []
    candidates = []
    path = run_motion_file(run)
    if path is not None:
        candidates.append((f"the run's motion file {path.name}", lambda: _motion_from_file(run, path)))
    candidates.append((f"the config's motion ({run.config.motion.source})",
                       lambda: build.loop_ground_motion(run.config)))
    for what, get in candidates:
        try:
            ug = np.asarray(get(), dtype=float)
        except (RtdsstError, OSError, ValueError) as exc:
            notes.append(f"{what} could not be read ({exc})")
            continue
        if _matches_recorded(ug, recorded, lead):
            return RunGround(ug, what, tuple(notes))
        notes.append(f"{what} is not the ground motion the soil recorded (field ug): not used")
    ug = np.zeros(max(recorded.size, 1))
    if recorded.size > lead:
        ug[lead:] = recorded[: recorded.size - lead]
    notes.append(f"the first {lead} ground-motion samples are unknown (the soil sends ug {lead} samples ahead) "
                 "and were taken as 0")
    return RunGround(ug, f"the recorded ug, {lead} samples later", tuple(notes))


def _motion_from_file(run: RunData, path: Path) -> np.ndarray:
    """The processed record in ``path`` on the loop's grid, cut to the test's duration (nothing applied again)."""
    import dataclasses

    from rtdsst.motion import resolve_spec

    # the file holds the base motion (converted from motion.defined_at already)
    spec = dataclasses.replace(run.config.motion, source=str(path), resolved="", defined_at="bedrock", pga="",
                               level="", baseline=-1, baseline_displacement=-1, bandpass=(0.0, 0.0), units="",
                               record_dt=0.0, format="auto")
    return resolve_spec(spec, run.dt).acceleration


def _matches_recorded(ug: np.ndarray, recorded: np.ndarray, lead: int) -> bool:
    """True if the recorded ug(k + lead) rows are this motion's samples, continued past its end as the soil
    continues it (:func:`rtdsst.loop.soil_foh.continued`)."""
    from rtdsst.loop.soil_foh import continued

    if recorded.size == 0:
        return True
    ahead = continued(ug, lead + 1)
    expected = ahead[lead:lead + recorded.size]
    if expected.size != recorded.size:
        return False
    scale = max(float(np.max(np.abs(ug))) if ug.size else 0.0, 1e-12)
    return bool(np.max(np.abs(expected - recorded)) <= 1e-9 * scale)


def describe_motion(run: RunData) -> MotionDescription:
    """The motion as the user described it: from the config, else from the run's motion file."""
    spec = run.config.motion
    pga = _number(spec.pga)
    level = str(spec.level or "")
    name, source = str(spec.source), str(spec.source)
    how = "config"
    path = run_motion_file(run)
    if path is not None and (Path(str(spec.source)).name == path.name or not (level or pga)):
        declared = _declared_lines(path)
        name = declared.get("name", path.stem)
        source = declared.get("source", str(path))
        how = str(path)
        if not (level or pga):
            try:
                from rtdsst.motion.readers import read_motion

                pga = float(read_motion(path).pga)
            except RtdsstError:
                pga = None
            level = _level_of(pga)
    if level and not pga:
        pga = _preset_of(level)
    return MotionDescription(name, source, level, pga, float(spec.duration or 0.0), how)


def _preset_of(level: str) -> float | None:
    """The time-history PGA of a GB 50011 level such as ``8-frequent`` [m/s^2] (None if unreadable)."""
    from rtdsst.motion.gb50011 import parse_level, preset_pga

    try:
        return float(preset_pga(*parse_level(level)))
    except (RtdsstError, ValueError, KeyError):
        return None


def _number(value) -> float | None:
    if value in (None, ""):
        return None
    try:
        from rtdsst.motion.units import parse_acceleration

        return float(parse_acceleration(value))
    except (RtdsstError, ValueError, TypeError):
        return None


def _declared_lines(path: Path) -> dict[str, str]:
    """``# key = value`` lines at the top of a motion file (name, source, units, dt, npts)."""
    out = {}
    try:
        with open(path, encoding="utf-8", errors="replace") as fh:
            for line in fh:
                if not line.startswith("#"):
                    break
                key, sep, value = line[1:].partition("=")
                if sep:
                    out[key.strip().lower()] = value.strip()
    except OSError:
        pass
    return out


def _level_of(pga: float | None) -> str:
    """The GB 50011 intensity-8 level whose time-history PGA is ``pga`` ('' if none)."""
    if not pga:
        return ""
    from rtdsst.motion.gb50011 import LEVELS, preset_pga

    for level in LEVELS:
        if abs(preset_pga("8", level) - pga) <= 1e-3 * pga:
            return f"8-{level}"
    return ""
