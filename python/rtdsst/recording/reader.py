"""Read a run file back into numpy arrays, one :class:`RecordedTopic` per topic.

The decoding uses only what the file holds (each channel's ``ros2msg`` schema), not
the wire table of the installed rtdsst, so an old run stays readable after the wire
layouts change. Topics are named without the run id (``/table/measurement``,
:mod:`rtdsst.recording.topics`), in old files too; a Zenoh key of the run
(``rtdsst/<run>/table/measurement``) finds the same topic.

Channels are kept apart by topic, never by layout: the ramp-down (``/table/ramp``)
shares the measurement layout but is its own topic (:meth:`Recording.channel`).

A file whose recorder was killed has no summary or footer; it is read record by
record as far as its bytes go (:class:`rtdsst.recording.salvage.Scan`: a cut last
chunk included), and :attr:`Recording.truncated` is True.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from mcap.records import Channel, Message, Metadata, Schema

from rtdsst.bridge import wire
from rtdsst.errors import RtdsstError
from rtdsst.recording import metadata as meta
from rtdsst.recording import schemas
from rtdsst.recording.salvage import NotMcapError, Scan
from rtdsst.recording.topics import channel_name, topic_for_key


class RecordingError(RtdsstError, ValueError):
    """A run file cannot be read (missing, not MCAP, or written by something else)."""


# ROS 2 primitive -> numpy little-endian type; XCDR1 aligns each to its own size.
_ROS2_TYPES = {
    "bool": "u1", "byte": "u1", "char": "u1", "uint8": "u1", "int8": "i1",
    "uint16": "<u2", "int16": "<i2", "uint32": "<u4", "int32": "<i4", "float32": "<f4",
    "uint64": "<u8", "int64": "<i8", "float64": "<f8",
}
_HEADER_NAMES = tuple(name for name, *_ in wire.HEADER_FIELDS)
#: the header's u16 at offset 6 was named ``reserved`` (always 0) before layout version 3
_LEGACY_SLIP = "reserved"


@dataclass(frozen=True)
class RecordedTopic:
    """Every message recorded on one topic, in the order received.

    Attributes
    ----------
    topic : str
        The topic, e.g. ``/table/measurement`` (the Zenoh key without ``rtdsst/<run>``).
    layout : str
        Wire layout name (``reference``, ``command``, ``measurement``, ``status``, ``control``).
    steps : ndarray
        Control step of each message (uint64).
    sample_time_ns, send_time_ns, receive_time_ns : ndarray
        Simulated time k*dt, the sender's wall clock at send, the recorder's wall
        clock at receipt [ns] (int64; wall clocks are ``time.time_ns()``; messages
        added from the nodes' files by :func:`~rtdsst.recording.complete_run` were
        never received: their receive time is their send time, or 0 if unknown).
    fields : Mapping of str to ndarray
        Float64 field name -> array (one value per message), read-only.
    units : Mapping of str to str
        Field name -> SI unit ('' for counts and flags).
    slip : ndarray or None
        The soil's skipped periods at each message, as sent (uint16, modulo 65536;
        zeros in files of layout version 2, whose header had no slip).
    """

    topic: str
    layout: str
    steps: np.ndarray
    sample_time_ns: np.ndarray
    send_time_ns: np.ndarray
    receive_time_ns: np.ndarray
    fields: Mapping[str, np.ndarray]
    units: Mapping[str, str]
    slip: np.ndarray | None = None

    def __len__(self) -> int:
        return int(self.steps.size)

    @property
    def channel(self) -> str | None:
        """The wire channel this topic carries (``reference`` ... ``ramp``, ``status``), or None."""
        return channel_name(self.topic)

    @property
    def time(self) -> np.ndarray:
        """Simulated time of each sample [s]."""
        return self.sample_time_ns * 1e-9


@dataclass(frozen=True)
class Event:
    """A text event of the run (see :meth:`RunWriter.log_event`).

    Attributes
    ----------
    time_ns : int
        Its wall-clock time [ns] (``time.time_ns()``).
    level : str
        debug, info, warning, error or fatal.
    message : str
        The text.
    source : str
        The process that logged it.
    step : int
        The control step it belongs to (-1: none).
    sample_time_ns : int or None
        The sample-clock time it is shown at [ns] (None in files written before events had one).
    """

    time_ns: int
    level: str
    message: str
    source: str
    step: int
    sample_time_ns: int | None = None


@dataclass(frozen=True)
class Recording(Mapping):
    """A read run file: a mapping topic -> :class:`RecordedTopic`, plus metadata and events.

    Attributes
    ----------
    path : Path
        The file read.
    topics : Mapping of str to RecordedTopic
        The topics read, by name (``/table/measurement``).
    metadata : Mapping of str to Mapping
        Record name -> {key: value}; see :mod:`rtdsst.recording.metadata`.
    events : tuple of Event
        Text events in file order.
    malformed : Mapping of str to tuple of bytes
        Topic -> payloads that were not valid wire messages.
    truncated : bool
        True if the recording was not closed by its recorder: the file ends without
        a footer (recorder killed; everything its bytes hold was read), or it was
        rewritten by :func:`~rtdsst.recording.repair_run` from such a file.
    damaged_chunks : int
        Chunks skipped because their bytes were damaged (CRC or decompression).
    """

    path: Path
    topics: Mapping[str, RecordedTopic]
    metadata: Mapping[str, Mapping[str, str]]
    events: tuple[Event, ...]
    malformed: Mapping[str, tuple[bytes, ...]] = field(default_factory=dict)
    truncated: bool = False
    damaged_chunks: int = 0

    def __getitem__(self, topic: str) -> RecordedTopic:
        """The topic ``/table/measurement``, also found as the key ``rtdsst/<run>/table/measurement``."""
        found = self.topics.get(topic)
        if found is None:
            found = self.topics.get(topic_for_key(topic))
        if found is None:
            raise KeyError(f"{self.path}: no topic {topic!r}; topics: {', '.join(self.topics) or 'none'}")
        return found

    def __iter__(self) -> Iterator[str]:
        return iter(self.topics)

    def __len__(self) -> int:
        return len(self.topics)

    def channel(self, name: str) -> RecordedTopic:
        """The topic of wire channel ``name`` (``reference``, ``command``, ``measurement``,
        ``ramp``, ``control``, ``abort``; a heartbeat: ``self[status_topic(node)]``).

        Raises ``KeyError`` if the channel was not recorded.
        """
        found = [t for t in self.topics.values() if t.channel == name]
        if len(found) != 1:
            raise KeyError(
                f"{self.path}: {len(found)} topics of channel {name!r} "
                f"({', '.join(t.topic for t in found) or 'none recorded'})"
            )
        return found[0]

    def by_layout(self, layout: str) -> RecordedTopic:
        """The topic of the wire channel named ``layout``, else the one topic of that layout.

        ``by_layout("measurement")`` is the loop's measurement even when the ramp-down
        (same layout, its own topic) was recorded too; :meth:`channel` says it directly.
        """
        if layout in wire.CHANNELS and layout != "status":
            try:
                return self.channel(layout)
            except KeyError:
                pass
        found = [t for t in self.topics.values() if t.layout == layout and t.channel in (None, layout)]
        if len(found) != 1:
            raise KeyError(
                f"{self.path}: {len(found)} topics with layout {layout!r} "
                f"({', '.join(t.topic for t in found) or 'none'}); use the topic name"
            )
        return found[0]

    @property
    def config(self) -> dict:
        """The test description of the run, as plain data (``config_to_dict``)."""
        return json.loads(self.metadata[meta.CONFIG_RECORD]["json"])


def read_run(path: str | Path, topics: Iterable[str] | None = None) -> Recording:
    """Read a run file written by :class:`rtdsst.recording.RunWriter`.

    Parameters
    ----------
    path : str or Path
        The ``run.mcap`` file.
    topics : iterable of str, optional
        Keep only these topics (``/table/measurement``, or the run's Zenoh keys), to
        save memory on long runs; default: all. Events and metadata are always read.

    Returns
    -------
    Recording
        The topics, metadata and events read.

    Raises
    ------
    RecordingError
        If the file is missing or is not an MCAP file.
    """
    path = Path(path)
    if not path.is_file():
        raise RecordingError(f"{path}: no such run file")
    wanted = None if topics is None else {topic_for_key(t) for t in topics}
    scan = Scan(path)
    schemas_by_id: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    payloads: dict[int, list[bytes]] = {}
    times: dict[int, list[int]] = {}
    metadata: dict[str, dict[str, str]] = {}
    received_at_publish: set[int] = set()  # channels whose receive time is the publish time
    try:
        for record in scan.records():
            if isinstance(record, Message):
                if record.channel_id in payloads:
                    payloads[record.channel_id].append(record.data)
                    times[record.channel_id].append(record.publish_time if record.channel_id in received_at_publish
                                                    else record.log_time)
            elif isinstance(record, Channel):
                keep = wanted is None or topic_for_key(record.topic) in wanted or record.message_encoding == "json"
                if keep and record.id not in channels:
                    channels[record.id] = record
                    payloads[record.id] = []
                    times[record.id] = []
                    if _receive_in_publish(record):
                        received_at_publish.add(record.id)
            elif isinstance(record, Schema):
                schemas_by_id.setdefault(record.id, record)
            elif isinstance(record, Metadata):
                metadata[record.name] = dict(record.metadata)
    except NotMcapError as exc:
        raise RecordingError(f"{path}: not a readable MCAP run file ({exc}); "
                             "expected the run.mcap of an rtdsst recorder") from None
    except OSError as exc:
        raise RecordingError(f"{path}: cannot be read ({exc.strerror or exc})") from None
    by_topic: dict[str, list[int]] = {}
    for cid, channel in channels.items():
        by_topic.setdefault(topic_for_key(channel.topic), []).append(cid)
    decoded: dict[str, RecordedTopic] = {}
    events: list[Event] = []
    malformed: dict[str, list[bytes]] = {}
    for topic, ids in by_topic.items():
        channel = channels[ids[0]]
        try:
            cdr = [c for c in ids if channels[c].message_encoding == "cdr"]
            if cdr:
                schema = schemas_by_id[channels[cdr[0]].schema_id]
                if any(schemas_by_id[channels[c].schema_id].data != schema.data for c in cdr[1:]):
                    raise RecordingError(f"{path}: topic {topic!r} is recorded with two different schemas; "
                                         "expected one layout per topic")
                decoded[topic] = _decode_topic(path, topic, channels[cdr[0]], schema,
                                               [p for c in cdr for p in payloads[c]],
                                               [t for c in cdr for t in times[c]])
            for cid in ids:
                channel = channels[cid]
                if channel.message_encoding == "json" and channel.schema_id in schemas_by_id:
                    if schemas_by_id[channel.schema_id].name == schemas.EVENT_SCHEMA_NAME:
                        events.extend(_decode_event(p) for p in payloads[cid])
                elif channel.message_encoding == schemas.RAW_ENCODING:
                    malformed.setdefault(topic, []).extend(payloads[cid])
        except RecordingError:
            raise
        except (KeyError, ValueError, TypeError, IndexError, AttributeError) as exc:  # damaged schema or metadata
            raise RecordingError(
                f"{path}: topic {channel.topic!r} cannot be decoded ({type(exc).__name__}: {exc}); "
                "expected an intact rtdsst schema and channel metadata"
            ) from None
    return Recording(
        path=path,
        topics=decoded,
        metadata=metadata,
        events=tuple(events),
        malformed={k: tuple(v) for k, v in malformed.items()},
        truncated=not scan.footer or _repaired_from_cut(metadata),
        damaged_chunks=scan.damaged_chunks,
    )


def _receive_in_publish(channel: Channel) -> bool:
    """Whether the channel's publish time is the receive time (else its log time is)."""
    return channel.metadata.get("publish_time") == schemas.PUBLISH_TIME_BASE


def _repaired_from_cut(metadata: Mapping[str, Mapping[str, str]]) -> bool:
    from rtdsst.recording.repair import REPAIR_RECORD

    return metadata.get(REPAIR_RECORD, {}).get("had_footer") == "false"


def parse_ros2msg(text: str) -> tuple[np.dtype, dict[str, str]]:
    """Numpy dtype of a flat ROS 2 ``.msg`` of primitives, as XCDR1 lays it out, and units.

    Parameters
    ----------
    text : str
        The ``.msg`` definition: one ``<primitive type> <name>`` a line; a unit is read
        from a trailing comment ``# [unit] ...`` ('' if none).

    Returns
    -------
    numpy.dtype
        The message's fields at their XCDR1 offsets.
    dict
        Field name -> unit.
    """
    names, formats, offsets, units = [], [], [], {}
    offset = 0
    for line in text.splitlines():
        body, _, comment = line.partition("#")
        parts = body.split()
        if not parts:
            continue
        if len(parts) != 2 or parts[0] not in _ROS2_TYPES:
            raise ValueError(f"unsupported .msg line {line!r}: expected '<primitive type> <name>'")
        typ, name = parts
        np_type = np.dtype(_ROS2_TYPES[typ])
        offset += -offset % np_type.itemsize  # XCDR1 alignment
        names.append(name)
        formats.append(np_type)
        offsets.append(offset)
        offset += np_type.itemsize
        comment = comment.strip()
        units[name] = comment[1 : comment.index("]")] if comment.startswith("[") and "]" in comment else ""
    return np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": offset}), units


def _decode_topic(path: Path, topic: str, channel: Channel, schema: Schema, payloads: list[bytes],
                  receive_times: list[int]) -> RecordedTopic:
    body, units = parse_ros2msg(schema.data.decode("utf-8"))
    if "wire_names" in channel.metadata:  # restore names ROS 2 does not allow (V, M)
        names = json.loads(channel.metadata["wire_names"])
        if len(names) != len(body.names):
            raise RecordingError(f"{path}: topic {topic!r}: wire_names and schema disagree; "
                                 "expected one name per schema field")
        units = {new: units[old] for old, new in zip(body.names, names)}
        body = np.dtype({"names": names, "formats": [body.fields[n][0] for n in body.names],
                         "offsets": [body.fields[n][1] for n in body.names], "itemsize": body.itemsize})
    slip_name = "slip" if "slip" in body.names else _LEGACY_SLIP
    missing = [n for n in _HEADER_NAMES if n not in body.names and not (n == "slip" and _LEGACY_SLIP in body.names)]
    if missing:
        raise RecordingError(f"{path}: topic {topic!r} has no wire header fields {missing}; "
                             "expected an rtdsst wire layout")
    # Decode all messages at once: the 4-byte CDR header is folded into the record.
    record = np.dtype(
        {
            "names": ["cdr"] + list(body.names),
            "formats": ["<u4"] + [body.fields[n][0] for n in body.names],
            "offsets": [0] + [4 + body.fields[n][1] for n in body.names],
            "itemsize": 4 + body.itemsize,
        }
    )
    bad = [i for i, p in enumerate(payloads) if len(p) != record.itemsize]
    if bad:
        raise RecordingError(
            f"{path}: topic {topic!r}: message {bad[0]} has {len(payloads[bad[0]])} bytes, "
            f"expected {record.itemsize} as its schema {schema.name!r} says"
        )
    data = np.frombuffer(b"".join(payloads), dtype=record)
    if np.any(data["cdr"] != int.from_bytes(schemas.CDR_LE_HEADER, "little")):
        raise RecordingError(f"{path}: topic {topic!r} holds a payload that is not little-endian CDR; "
                             "expected CDR_LE payloads")
    float_fields = [n for n in body.names if n not in _HEADER_NAMES and n != _LEGACY_SLIP]
    return RecordedTopic(
        topic=topic,
        layout=channel.metadata.get("layout", schema.name),
        steps=_frozen(data["step"]),
        sample_time_ns=_frozen(data["sample_time_ns"]),
        send_time_ns=_frozen(data["send_time_ns"]),
        receive_time_ns=_frozen(np.asarray(receive_times, dtype=np.uint64).astype(np.int64)),
        fields={n: _frozen(data[n]) for n in float_fields},
        units={n: units[n] for n in float_fields},
        slip=_frozen(data[slip_name]),  # version 2's "reserved" was always 0
    )


def _frozen(values: np.ndarray) -> np.ndarray:
    out = np.ascontiguousarray(values)
    out = out.copy() if out.base is not None else out
    out.setflags(write=False)
    return out


_LEVEL_NAMES = {v: k for k, v in schemas.EVENT_LEVELS.items()}


def _decode_event(payload: bytes) -> Event:
    record = json.loads(payload)
    stamp = record.get("timestamp", {})
    shown = int(stamp.get("sec", 0)) * 1_000_000_000 + int(stamp.get("nsec", 0))
    wall = record.get("wall_time_ns")  # absent in older files, whose timestamp was the wall clock
    return Event(
        time_ns=shown if wall is None else int(wall),
        level=_LEVEL_NAMES.get(record.get("level"), "unknown"),
        message=record.get("message", ""),
        source=record.get("name", ""),
        step=int(record.get("step", -1)),
        sample_time_ns=None if wall is None else shown,
    )
