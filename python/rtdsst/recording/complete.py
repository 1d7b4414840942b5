"""Give a run file what its recorder missed: :func:`complete_run`.

When the recorder dies, hangs or is stopped before the loop ends, ``run.mcap``
lacks the last messages, the fault and the ramp-down: the very part a safety
review needs. Each loop node saves what it sent in ``RUN_DIR/<node>.npz`` at
its end, whatever stopped it:

==============  ==============================  ======================================
file            arrays                          messages rebuilt
==============  ==============================  ======================================
soil.npz        ``reference``, ``send_ns``      ``/soil/reference`` (layout reference)
compensator.npz ``command``, ``send_ns``        ``/table/command`` (layout command)
emulator.npz    ``measurement``, ``send_ns``,   ``/table/measurement``; ``/table/ramp``
                ``ramp``                        (steps from ``emulator.json`` ramp
                                                ``start_step``)
==============  ==============================  ======================================

:func:`complete_run` adds every step the file lacks from those arrays (the
values, step, sample time k*dt and send time the node sent), the fault as an
``abort`` message and an ``error`` event when the file has none, and an
``rtdsst.completion`` record saying what came from where. It repairs the file in
the same rewrite (:mod:`rtdsst.recording.repair`), so the result opens in every
MCAP reader. Two things the nodes do not save are marked, not invented: the
header's ``slip`` of a rebuilt loop message is carried from the topic's last
recorded message (a lower bound: the count never decreases), and a ramp sample's
send time is 0 (unknown). Messages the file already holds are never replaced.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rtdsst.bridge import wire
from rtdsst.recording import schemas
from rtdsst.recording.clock import SampleClock
from rtdsst.recording.metadata import recorded_layouts
from rtdsst.recording.reader import Recording, RecordingError, read_run
from rtdsst.recording.repair import RepairReport, RunRewrite, is_complete, remove_stale_rewrites
from rtdsst.recording.topics import CHANNEL_TOPICS, EVENTS_TOPIC

#: Metadata record of a completed file.
COMPLETION_RECORD = "rtdsst.completion"
#: Wire channel -> (node whose file holds it, array name).
NODE_ARRAYS = {
    "reference": ("soil", "reference"),
    "command": ("compensator", "command"),
    "measurement": ("emulator", "measurement"),
    "ramp": ("emulator", "ramp"),
}
#: Source named in the event of a fault given by the launcher.
FAULT_SOURCE = "rtdsst-up"


@dataclass(frozen=True)
class CompletionReport:
    """What :func:`complete_run` added.

    Attributes
    ----------
    path : Path
        The run file.
    rewritten : bool
        The file was rewritten (False: it was complete and lacked nothing).
    added : dict
        Messages added per topic, from the nodes' files.
    abort_added, event_added : bool
        The fault was added as an ``abort`` message / as an ``error`` event.
    sources : tuple of str
        The node files read.
    missing : tuple of str
        Node files that were not there or not readable (what they hold could not be added).
    repair : RepairReport or None
        The rewrite's account of the original bytes (None if not rewritten).
    """

    path: Path
    rewritten: bool
    added: Mapping[str, int] = field(default_factory=dict)
    abort_added: bool = False
    event_added: bool = False
    sources: tuple[str, ...] = ()
    missing: tuple[str, ...] = ()
    repair: RepairReport | None = None

    def summary_text(self) -> str:
        """One paragraph for the console."""
        if not self.rewritten:
            return f"{self.path}: complete; nothing to add"
        parts = [f"{n} {topic}" for topic, n in sorted(self.added.items())]
        parts += ["the abort"] * self.abort_added + ["the fault event"] * self.event_added
        text = f"{self.path}: added " + (", ".join(parts) if parts else "nothing")
        text += f" from {', '.join(self.sources)}" if self.sources else ""
        if self.missing:
            text += f"; not found: {', '.join(self.missing)}"
        if self.repair is not None and self.repair.repaired and not self.repair.had_footer:
            text += f"\n{self.repair.summary_text()}"
        return text


def complete_run(run_dir: str | Path, fault: Mapping | None = None, *, path: str | Path | None = None,
                 keep_original: bool = False) -> CompletionReport:
    """Add to ``RUN_DIR/run.mcap`` the messages it lacks from the nodes' files, and the fault.

    Parameters
    ----------
    run_dir : str or Path
        The run directory (``<node>.npz``, ``emulator.json``, ``config.json``).
    fault : Mapping or None
        The fault that stopped the run, as ``summary.json`` records it:
        ``{"process", "cause", "message", "step", "detected_ns"}`` (``cause`` an
        :class:`~rtdsst.bridge.wire.AbortCause` name in lower case, or its code).
        Added as an ``abort`` message if the file holds none, and as an ``error``
        event unless one with the same message is there. None: no fault added.
    path : str or Path or None
        The run file; default ``run_dir/run.mcap``.
    keep_original : bool
        Keep the original bytes beside it as ``run.mcap.orig``.

    Returns
    -------
    CompletionReport
        What was added; ``rewritten`` is False if the file lacked nothing.

    Raises
    ------
    RecordingError
        If the run file is missing or unreadable, or ``fault`` is malformed.
    """
    from rtdsst.nodes.recorder import RUN_FILE

    run_dir = Path(run_dir)
    path = Path(path) if path is not None else run_dir / RUN_FILE
    recording = read_run(path)
    remove_stale_rewrites(path)
    step_ns = _step_ns(recording, run_dir)
    run_id = recording.metadata.get("rtdsst.run", {}).get("run_id")
    layouts = recorded_layouts(recording.metadata)
    pending, sources, missing, notes = _missing_messages(recording, run_dir, step_ns, layouts)
    abort = _fault_abort(fault, path) if fault is not None and not _has_abort(recording) else None
    event = _fault_event(fault) if fault is not None and not _has_event(recording, fault) else None
    node_events = _missing_node_events(recording, run_dir)
    if not pending and abort is None and event is None and not node_events and is_complete(path):
        return CompletionReport(path=path, rewritten=False, sources=tuple(sources), missing=tuple(missing))
    clock = SampleClock(step_ns)
    added: dict[str, int] = {}
    with RunRewrite(path) as rewrite:
        rewrite.copy()
        for channel, messages in pending.items():
            layout = layouts.channels[channel].layout
            topic = CHANNEL_TOPICS[channel]
            cid = rewrite.channel(topic, layout, wire.Keys(run_id).data(channel) if run_id else topic)
            for raw, send_ns in messages:
                step, sample_ns = int.from_bytes(raw[8:16], "little"), int.from_bytes(raw[16:24], "little", signed=True)
                rewrite.add_message(cid, clock.wire_time(layout.name, step, sample_ns), schemas.CDR_LE_HEADER + raw,
                                    max(send_ns, 0), step & 0xFFFFFFFF)
            added[topic] = len(messages)
        if abort is not None:
            cid = rewrite.channel(CHANNEL_TOPICS["abort"], wire.ABORT, wire.Keys(run_id).abort if run_id else "/abort")
            step = int(fault.get("step", -1))
            rewrite.add_message(cid, clock.wire_time(wire.ABORT.name, max(step, 0), 0), schemas.CDR_LE_HEADER + abort,
                                max(_detected_ns(fault), 0), max(step, 0) & 0xFFFFFFFF)
        if event is not None:
            text, step, t_ns = event
            payload = schemas.event_payload(t_ns, "error", text, FAULT_SOURCE, step, log_time_ns=clock.event_time(step))
            rewrite.add_message(rewrite.events_channel(), clock.event_time(step), payload, max(t_ns, 0))
        for source, text, level, step, t_ns in node_events:
            payload = schemas.event_payload(t_ns, level, text, source, step, log_time_ns=clock.event_time(step))
            rewrite.add_message(rewrite.events_channel(), clock.event_time(step), payload, max(t_ns, 0))
        if node_events:
            added[EVENTS_TOPIC] = len(node_events)
        record = {
            "added": json.dumps(added, sort_keys=True),
            "sources": json.dumps(sources),
            "missing": json.dumps(missing),
            "abort_added": str(abort is not None).lower(),
            "event_added": str(event is not None).lower(),
            "notes": "; ".join(notes),
        }
        if fault is not None:
            record["fault"] = json.dumps(dict(fault), sort_keys=True, default=str)
        rewrite.add_metadata(COMPLETION_RECORD, record)
        repair = rewrite.commit(keep_original=keep_original)
    return CompletionReport(path=path, rewritten=True, added=added, abort_added=abort is not None,
                            event_added=event is not None, sources=tuple(sources), missing=tuple(missing),
                            repair=repair)


def _step_ns(recording: Recording, run_dir: Path) -> int:
    """The loop's dt [ns], from the recorded test description (else ``config.json``)."""
    from rtdsst.config import config_from_dict

    try:
        data = recording.config
        source = f"{recording.path} metadata"
    except KeyError:
        try:
            data = json.loads((run_dir / "config.json").read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise RecordingError(f"{recording.path}: no test description in the file nor a readable "
                                 f"{run_dir / 'config.json'} ({exc}); the sample time is needed") from None
        source = str(run_dir / "config.json")
    try:
        return config_from_dict(data, source=source).loop.period_ns
    except ValueError as exc:
        raise RecordingError(f"{source}: not a valid test description ({exc})") from None


def _node_arrays(run_dir: Path, node: str, cache: dict, sources: list, missing: list):
    if node not in cache:
        file = run_dir / f"{node}.npz"
        if node in wire.TABLE_NODES and not file.exists():  # the table node that ran: emulator or link
            file = next((f for f in (run_dir / f"{t}.npz" for t in wire.TABLE_NODES) if f.exists()), file)
        try:
            with np.load(file) as data:
                cache[node] = {k: data[k] for k in data.files}
            sources.append(file.name)
        except (OSError, ValueError, EOFError) as exc:
            cache[node] = None
            missing.append(f"{file.name} ({type(exc).__name__})" if file.exists() else file.name)
    return cache[node]


def _ramp_start(run_dir: Path, arrays: dict) -> int:
    """First step of the ramp: ``emulator.json``'s ramp ``start_step``, else the step after the last measurement."""
    try:
        info = json.loads((run_dir / "emulator.json").read_text(encoding="utf-8")).get("ramp") or {}
        return int(info["start_step"])
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return int(len(arrays.get("measurement", ())))


def _missing_messages(recording: Recording, run_dir: Path, step_ns: int, layouts: wire.RunLayouts):
    """Channel -> [(wire bytes, send time)] of the steps the file lacks; files read, not found; notes."""
    cache: dict = {}
    sources: list[str] = []
    missing: list[str] = []
    pending: dict[str, list] = {}
    notes: list[str] = []
    for channel, (node, name) in NODE_ARRAYS.items():
        arrays = _node_arrays(run_dir, node, cache, sources, missing)
        if arrays is None or name not in arrays:
            continue
        rows = np.asarray(arrays[name], dtype=np.float64)
        layout = layouts.channels[channel].layout
        if rows.ndim != 2 or rows.shape[1] != len(layout.fields):
            missing.append(f"{node}.npz {name} (shape {rows.shape}, expected (n, {len(layout.fields)}))")
            continue
        first = _ramp_start(run_dir, arrays) if channel == "ramp" else 0
        send = np.asarray(arrays.get("send_ns", ()), dtype=np.int64) if channel != "ramp" else np.zeros(0, np.int64)
        try:
            topic = recording.channel(channel)
            have, slips = np.asarray(topic.steps, dtype=np.int64), np.asarray(topic.slip, dtype=np.int64)
        except KeyError:
            have, slips = np.zeros(0, np.int64), np.zeros(0, np.int64)
        order = np.argsort(have, kind="stable")
        have, slips = have[order], slips[order]
        steps = first + np.arange(rows.shape[0], dtype=np.int64)
        lacking = np.nonzero(~np.isin(steps, have))[0]
        out = []
        for i in lacking:
            k = int(steps[i])
            below = np.searchsorted(have, k) - 1
            slip = int(slips[below]) if below >= 0 and channel != "ramp" else 0
            send_ns = int(send[i]) if i < send.size else 0
            out.append((layout.pack(k, k * step_ns, send_ns, rows[i].tolist(), slip), send_ns))
        if out:
            pending[channel] = out
            if channel == "ramp":
                notes.append("ramp send times unknown (0)")
            else:
                notes.append(f"{CHANNEL_TOPICS[channel]}: slip carried from the last recorded message")
    return pending, sources, missing, notes


def _has_abort(recording: Recording) -> bool:
    try:
        return len(recording.channel("abort")) > 0
    except KeyError:
        return False


def _missing_node_events(recording: Recording, run_dir: Path) -> list[tuple]:
    """(source, text, level, step, time_ns) of the events the nodes sent (``<node>.json`` ``events``) not recorded."""
    recorded = {(e.source, e.message) for e in recording.events}
    out = []
    for file in sorted(run_dir.glob("*.json")):
        try:
            events = json.loads(file.read_text(encoding="utf-8")).get("events")
        except (OSError, ValueError, AttributeError):
            continue
        if not isinstance(events, list):
            continue
        for e in events:
            if not isinstance(e, dict) or (file.stem, str(e.get("message", ""))) in recorded:
                continue
            level = e.get("level") if e.get("level") in schemas.EVENT_LEVELS else "info"
            out.append((file.stem, str(e.get("message", "")), level, int(e.get("step", -1)), int(e.get("time_ns", 0))))
    return out


def _has_event(recording: Recording, fault: Mapping) -> bool:
    text = str(fault.get("message", ""))
    return any(e.message == text for e in recording.events)


def _detected_ns(fault: Mapping) -> int:
    try:
        return int(fault.get("detected_ns") or 0)
    except (TypeError, ValueError):
        return 0


def _fault_abort(fault: Mapping, path: Path) -> bytes:
    """The ``abort`` message of a fault record (as rtdsst-up publishes it)."""
    cause = fault.get("cause", "unknown")
    try:
        code = wire.AbortCause(int(cause)) if isinstance(cause, (int, float)) else wire.AbortCause[str(cause).upper()]
        step = int(fault.get("step", -1))
    except (KeyError, ValueError, TypeError):
        raise RecordingError(
            f"{path}: fault cause {cause!r} / step {fault.get('step')!r}: expected one of "
            f"{', '.join(c.name.lower() for c in wire.AbortCause)} and an integer step") from None
    node = wire.node_index(str(fault.get("process", "rtdsst-up")))
    return wire.ABORT.pack(max(step, 0), 0, max(_detected_ns(fault), 0), (int(code), node, step))


def _fault_event(fault: Mapping) -> tuple[str, int, int]:
    try:
        step = int(fault.get("step", -1))
    except (TypeError, ValueError):
        step = -1
    process = fault.get("process", "?")
    text = str(fault.get("message") or f"fault in {process}: {fault.get('cause', 'unknown')}")
    return text, step, _detected_ns(fault)
