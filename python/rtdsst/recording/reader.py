"""Read a run file back into numpy arrays, one :class:`RecordedTopic` per topic.

The decoding uses only what the file holds (each channel's ``ros2msg`` schema), not
the wire table of the installed rtdsst, so an old run stays readable after the wire
layouts change.

A file whose recorder was killed has no summary or footer; it is read record by
record up to the last complete chunk, and :attr:`Recording.truncated` is True.
"""

from __future__ import annotations

import json
import struct
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from mcap.exceptions import EndOfFile, McapError
from mcap.records import Channel, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from rtdsst.bridge import wire
from rtdsst.errors import RtdsstError
from rtdsst.recording import metadata as meta
from rtdsst.recording import schemas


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
    topic
        The Zenoh key expression, e.g. ``rtdsst/default/table/measurement``.
    layout
        Wire layout name (``reference``, ``command``, ``measurement``, ``status``, ``control``).
    steps
        Control step of each message (uint64).
    sample_time_ns, send_time_ns, receive_time_ns
        Simulated time k*dt, the sender's wall clock at send, the recorder's wall
        clock at receipt [ns] (int64; wall clocks are ``time.time_ns()``).
    fields
        Float64 field name -> array (one value per message), read-only.
    units
        Field name -> SI unit ('' for counts and flags).
    slip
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
    def time(self) -> np.ndarray:
        """Simulated time of each sample [s]."""
        return self.sample_time_ns * 1e-9


@dataclass(frozen=True)
class Event:
    """A text event of the run (see :meth:`RunWriter.log_event`)."""

    time_ns: int
    level: str
    message: str
    source: str
    step: int


@dataclass(frozen=True)
class Recording(Mapping):
    """A read run file: a mapping topic -> :class:`RecordedTopic`, plus metadata and events.

    Attributes
    ----------
    path
        The file read.
    metadata
        Record name -> {key: value}; see :mod:`rtdsst.recording.metadata`.
    events
        Text events in file order.
    malformed
        Topic -> payloads that were not valid wire messages.
    truncated
        True if the file ends without a footer (recorder killed); everything up to
        the last complete chunk was read.
    """

    path: Path
    topics: Mapping[str, RecordedTopic]
    metadata: Mapping[str, Mapping[str, str]]
    events: tuple[Event, ...]
    malformed: Mapping[str, tuple[bytes, ...]] = field(default_factory=dict)
    truncated: bool = False

    def __getitem__(self, topic: str) -> RecordedTopic:
        try:
            return self.topics[topic]
        except KeyError:
            raise KeyError(f"{self.path}: no topic {topic!r}; topics: {', '.join(self.topics) or 'none'}") from None

    def __iter__(self) -> Iterator[str]:
        return iter(self.topics)

    def __len__(self) -> int:
        return len(self.topics)

    def by_layout(self, layout: str) -> RecordedTopic:
        """The one topic recorded with wire layout ``layout`` (e.g. ``"measurement"``)."""
        found = [t for t in self.topics.values() if t.layout == layout]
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
    path
        The ``run.mcap`` file.
    topics
        Keep only these topics (key expressions), to save memory on long runs;
        default: all. Events and metadata are always read.

    Raises
    ------
    RecordingError
        If the file is missing or is not an MCAP file.
    """
    path = Path(path)
    if not path.is_file():
        raise RecordingError(f"{path}: no such run file")
    schemas_by_id: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    payloads: dict[int, list[bytes]] = {}
    log_times: dict[int, list[int]] = {}
    metadata: dict[str, dict[str, str]] = {}
    truncated = True
    wanted = None if topics is None else set(topics)
    with open(path, "rb") as stream:
        try:
            for record in StreamReader(stream).records:
                if isinstance(record, Message):
                    if record.channel_id in payloads:
                        payloads[record.channel_id].append(record.data)
                        log_times[record.channel_id].append(record.log_time)
                elif isinstance(record, Channel):
                    keep = wanted is None or record.topic in wanted or record.message_encoding == "json"
                    if keep and record.id not in channels:
                        channels[record.id] = record
                        payloads[record.id] = []
                        log_times[record.id] = []
                elif isinstance(record, Schema):
                    schemas_by_id.setdefault(record.id, record)
                elif isinstance(record, Metadata):
                    metadata[record.name] = dict(record.metadata)
                elif isinstance(record, Footer):
                    truncated = False
        except (EndOfFile, struct.error):
            pass  # killed recorder: the last record is cut; keep every complete one before it
        except McapError as exc:
            raise RecordingError(f"{path}: not a readable MCAP run file ({exc}); expected the run.mcap of an rtdsst recorder") from None
        except Exception as exc:  # noqa: BLE001 - damaged bytes surface as zstd/lz4, Unicode or MemoryError
            raise RecordingError(
                f"{path}: damaged near byte {stream.tell()} ({type(exc).__name__}: {exc}); "
                "expected an intact MCAP run file"
            ) from None
    decoded: dict[str, RecordedTopic] = {}
    events: list[Event] = []
    malformed: dict[str, list[bytes]] = {}
    for cid, channel in channels.items():
        try:
            if channel.message_encoding == "cdr":
                schema = schemas_by_id[channel.schema_id]
                decoded[channel.topic] = _decode_topic(path, channel, schema, payloads[cid], log_times[cid])
            elif channel.message_encoding == "json" and channel.schema_id in schemas_by_id:
                if schemas_by_id[channel.schema_id].name == schemas.EVENT_SCHEMA_NAME:
                    events.extend(_decode_event(p) for p in payloads[cid])
            elif channel.message_encoding == schemas.RAW_ENCODING:
                malformed.setdefault(channel.topic, []).extend(payloads[cid])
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
        truncated=truncated,
    )


def parse_ros2msg(text: str) -> tuple[np.dtype, dict[str, str]]:
    """Numpy dtype of a flat ROS 2 ``.msg`` of primitives, as XCDR1 lays it out, and units.

    A unit is read from a trailing comment ``# [unit] ...`` ('' if none).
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


def _decode_topic(path: Path, channel: Channel, schema: Schema, payloads: list[bytes], log_times: list[int]) -> RecordedTopic:
    body, units = parse_ros2msg(schema.data.decode("utf-8"))
    if "wire_names" in channel.metadata:  # restore names ROS 2 does not allow (V, M)
        names = json.loads(channel.metadata["wire_names"])
        if len(names) != len(body.names):
            raise RecordingError(f"{path}: topic {channel.topic!r}: wire_names and schema disagree; expected one name per schema field")
        units = {new: units[old] for old, new in zip(body.names, names)}
        body = np.dtype({"names": names, "formats": [body.fields[n][0] for n in body.names],
                         "offsets": [body.fields[n][1] for n in body.names], "itemsize": body.itemsize})
    slip_name = "slip" if "slip" in body.names else _LEGACY_SLIP
    missing = [n for n in _HEADER_NAMES if n not in body.names and not (n == "slip" and _LEGACY_SLIP in body.names)]
    if missing:
        raise RecordingError(f"{path}: topic {channel.topic!r} has no wire header fields {missing}; expected an rtdsst wire layout")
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
            f"{path}: topic {channel.topic!r}: message {bad[0]} has {len(payloads[bad[0]])} bytes, "
            f"expected {record.itemsize} as its schema {schema.name!r} says"
        )
    data = np.frombuffer(b"".join(payloads), dtype=record)
    if np.any(data["cdr"] != int.from_bytes(schemas.CDR_LE_HEADER, "little")):
        raise RecordingError(f"{path}: topic {channel.topic!r} holds a payload that is not little-endian CDR; expected CDR_LE payloads")
    float_fields = [n for n in body.names if n not in _HEADER_NAMES and n != _LEGACY_SLIP]
    return RecordedTopic(
        topic=channel.topic,
        layout=channel.metadata.get("layout", schema.name),
        steps=_frozen(data["step"]),
        sample_time_ns=_frozen(data["sample_time_ns"]),
        send_time_ns=_frozen(data["send_time_ns"]),
        receive_time_ns=_frozen(np.asarray(log_times, dtype=np.int64)),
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
    return Event(
        time_ns=int(stamp.get("sec", 0)) * 1_000_000_000 + int(stamp.get("nsec", 0)),
        level=_LEVEL_NAMES.get(record.get("level"), "unknown"),
        message=record.get("message", ""),
        source=record.get("name", ""),
        step=int(record.get("step", -1)),
    )
