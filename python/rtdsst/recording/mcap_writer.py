"""Write one run to an MCAP file: a CDR channel per wire topic, an events channel, metadata.

Channel design (see :mod:`rtdsst.recording.schemas`): each Zenoh key becomes one MCAP
topic, the key without its ``rtdsst/<run>`` prefix (:mod:`rtdsst.recording.topics`);
its messages are the raw wire bytes behind a 4-byte CDR header, with a ``ros2msg``
schema naming every field and unit. Nothing is decoded on the way in, so recording
costs one concatenation and one ``add_message`` per message, and the float64 values
are stored bit for bit.

Times: the MCAP log time is the test's sample clock (:mod:`rtdsst.recording.clock`),
so a viewer plots a lockstep run on its own time axis; the publish time is the
recorder's wall-clock receive time (the send time is in every wire header).

The file is chunked and compressed. A chunk reaches the disk when it is full
(``chunk_size``) or when :meth:`RunWriter.flush` is called; the recorder flushes
about once a second, so a killed recorder loses at most the last second. Such a
file has no footer: :func:`rtdsst.recording.read_run` reads it as it is, and
:func:`rtdsst.recording.repair_run` rewrites it so that every MCAP reader opens it.
"""

from __future__ import annotations

import json
import struct
import time
import warnings
from pathlib import Path
from typing import Any

from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType, Writer

from rtdsst.errors import OutputError
from rtdsst.recording import metadata as meta
from rtdsst.recording import schemas
from rtdsst.recording.clock import SampleClock
from rtdsst.recording.topics import EVENTS_TOPIC, topic_for_key

_STEP_AND_SAMPLE = struct.Struct("<8xQq")  # step (u64 at 8), sample_time_ns (i64 at 16)


def resolve_compression(name: str) -> tuple[CompressionType, str]:
    """The mcap compression for a :class:`RecorderSpec` name, and the name actually used.

    zstd needs the ``zstandard`` package and lz4 the ``lz4`` package (both are
    dependencies of ``mcap``). If the one asked for is missing, fall back to the
    other, then to none, with one warning.

    Parameters
    ----------
    name : {'zstd', 'lz4', 'none'}
        The compression asked for (``recorder.compression``).

    Returns
    -------
    CompressionType
        The mcap compression to write with.
    str
        Its name (``name``, or the fallback used).
    """
    available = {"none": True, "zstd": _importable("zstandard"), "lz4": _importable("lz4.frame")}
    if name not in available:
        raise ValueError(f"recorder compression {name!r}: expected zstd, lz4 or none")
    used = name
    if not available[name]:
        used = next(c for c in ("zstd", "lz4", "none") if available[c])
        warnings.warn(
            f"recorder compression {name!r} needs the package "
            f"{'zstandard' if name == 'zstd' else 'lz4'}, which is not installed; using {used!r}",
            RuntimeWarning,
            stacklevel=2,
        )
    kinds = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}
    return kinds[used], used


def _importable(module: str) -> bool:
    try:
        __import__(module)
    except ImportError:
        return False
    return True


class _Route:
    """Where messages of one topic go, and what they must look like to go there."""

    __slots__ = ("channel_id", "size", "prefix", "layout")

    def __init__(self, channel_id: int, size: int, prefix: bytes, layout: str):
        self.channel_id = channel_id
        self.size = size
        self.prefix = prefix
        self.layout = layout


class RunWriter:
    """An open MCAP run file.

    Parameters
    ----------
    path : str or Path
        File to create (overwritten if it exists).
    compression : {'zstd', 'lz4', 'none'}
        ``"zstd"``, ``"lz4"`` or ``"none"`` (:class:`rtdsst.config.schema.RecorderSpec`).
    chunk_size : int
        Uncompressed chunk size [B] at which a chunk is compressed and written.
    events_topic : str
        Topic of the text events; a Zenoh key (``rtdsst/<run>/events``) becomes
        ``/events`` like every key (:func:`rtdsst.recording.topics.topic_for_key`).
    step_ns : int or None
        The loop's sample time dt [ns], for the log times of heartbeats and events
        (:mod:`rtdsst.recording.clock`); :meth:`write_run_metadata` sets it from the config.

    Notes
    -----
    Not thread-safe: one thread (the recorder's writer thread) owns it. Wall-clock
    times are nanoseconds of ``time.time_ns()`` (Unix epoch); log times are on the
    sample clock.
    """

    def __init__(
        self,
        path: str | Path,
        compression: str = "zstd",
        chunk_size: int = 1 << 20,
        events_topic: str = EVENTS_TOPIC,
        step_ns: int | None = None,
    ):
        self.path = Path(path)
        kind, self.compression = resolve_compression(compression)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._stream = open(self.path, "wb")
        except OSError as exc:
            raise OutputError(f"cannot create the run file {self.path}: {exc.strerror or exc}") from None
        self._writer = Writer(self._stream, chunk_size=chunk_size, compression=kind)
        self._writer.start(profile="", library=f"rtdsst {meta.package_versions()['rtdsst']}")
        self.clock = SampleClock(step_ns)
        self._schema_ids: dict[str, int] = {}
        self._routes: dict[str, _Route] = {}
        self._raw_channels: dict[str, int] = {}
        self.counts: dict[str, int] = {}
        self.malformed: dict[str, int] = {}
        self.closed = False
        event_schema = self._writer.register_schema(
            schemas.EVENT_SCHEMA_NAME,
            SchemaEncoding.JSONSchema,
            _json_bytes(schemas.event_json_schema()),
        )
        self.events_topic = topic_for_key(events_topic)
        self._events_channel = self._writer.register_channel(self.events_topic, MessageEncoding.JSON, event_schema)
        self.n_events = 0

    # -- metadata -------------------------------------------------------------

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """One MCAP metadata record (written to disk at once, outside the chunks)."""
        self._writer.add_metadata(name, {str(k): str(v) for k, v in data.items()})
        self._stream.flush()

    def write_run_metadata(self, config: Any, run_id: str, start_time_ns: int, argv: list[str] | None = None) -> None:
        """The records every run carries: run info, config, package versions, wire layouts."""

        info = meta.run_info(run_id, start_time_ns, argv)
        info["compression"] = self.compression
        if self.clock.step_ns is None:
            self.clock.step_ns = config.loop.period_ns
        self.add_metadata(meta.RUN_RECORD, info)
        self.add_metadata(meta.CONFIG_RECORD, meta.config_record(config))
        self.add_metadata(meta.VERSIONS_RECORD, meta.package_versions())
        self.add_metadata(meta.LAYOUTS_RECORD, meta.layouts_record(config.structure.n_dofs))

    # -- messages -------------------------------------------------------------

    def write_wire(self, topic: str, raw: bytes, receive_time_ns: int) -> bool:
        """Record one wire message received on ``topic`` (a Zenoh key or a topic).

        Returns False if ``raw`` is not a valid message of the topic's layout; it
        is then kept on a raw channel of the same topic (``application/octet-stream``)
        and counted in :attr:`malformed`. :attr:`counts` and :attr:`malformed` are
        keyed by ``topic`` as given.
        """
        route = self._routes.get(topic)
        if route is None:
            route = self._open_route(topic, raw)
            if route is None:
                self._write_raw(topic, raw, receive_time_ns)
                return False
        if len(raw) != route.size or raw[:4] != route.prefix:
            self._write_raw(topic, raw, receive_time_ns)
            return False
        step, sample_time_ns = _STEP_AND_SAMPLE.unpack_from(raw)
        self._writer.add_message(
            route.channel_id,
            log_time=self.clock.wire_time(route.layout, step, sample_time_ns),
            data=schemas.CDR_LE_HEADER + raw,
            publish_time=max(int(receive_time_ns), 0),
            sequence=step & 0xFFFFFFFF,
        )
        self.counts[topic] = self.counts.get(topic, 0) + 1
        return True

    def _open_route(self, topic: str, raw: bytes) -> _Route | None:
        from rtdsst.bridge import wire

        try:
            layout, _message = wire.unpack(raw)
        except wire.WireError:
            return None
        schemas.check_layout(layout)
        schema_id = self._schema_ids.get(layout.name)
        if schema_id is None:
            schema_id = self._writer.register_schema(
                schemas.ros2msg_name(layout), SchemaEncoding.ROS2, schemas.ros2msg_text(layout).encode("utf-8")
            )
            self._schema_ids[layout.name] = schema_id
        channel_id = self._writer.register_channel(
            topic_for_key(topic), MessageEncoding.CDR, schema_id, metadata=schemas.channel_metadata(layout, topic)
        )
        route = _Route(channel_id, layout.size, bytes(raw[:4]), layout.name)
        self._routes[topic] = route
        return route

    def _write_raw(self, topic: str, raw: bytes, receive_time_ns: int) -> None:
        channel_id = self._raw_channels.get(topic)
        if channel_id is None:
            channel_id = self._writer.register_channel(
                topic_for_key(topic), schemas.RAW_ENCODING, 0, metadata={"wire_key": topic}
            )
            self._raw_channels[topic] = channel_id
        self._writer.add_message(channel_id, log_time=self.clock.now_ns, data=bytes(raw),
                                 publish_time=max(int(receive_time_ns), 0))
        self.malformed[topic] = self.malformed.get(topic, 0) + 1

    def log_event(
        self,
        message: str,
        level: str = "info",
        source: str = "recorder",
        step: int = -1,
        time_ns: int | None = None,
    ) -> None:
        """Record a text event (``level``: debug, info, warning, error, fatal).

        ``time_ns`` is its wall-clock time (default: now); it is logged on the sample
        clock, at ``step`` when it has one.
        """
        t = time.time_ns() if time_ns is None else int(time_ns)
        shown = self.clock.event_time(int(step))
        payload = schemas.event_payload(t, level, message, source, step, log_time_ns=shown)
        self._writer.add_message(self._events_channel, log_time=shown, data=payload, publish_time=max(t, 0))
        self.n_events += 1

    # -- durability -----------------------------------------------------------

    def flush(self) -> None:
        """Write the chunk in progress and flush the file (bounds what a kill loses)."""
        self._writer.flush()

    def close(self, summary: dict[str, str] | None = None) -> None:
        """Add the ``rtdsst.summary`` record, write the index and footer, close the file."""
        if self.closed:
            return
        record = {"messages": _json_text(self.counts), "malformed": _json_text(self.malformed),
                  "events": str(self.n_events)}
        record.update(summary or {})
        self._writer.add_metadata(meta.SUMMARY_RECORD, {str(k): str(v) for k, v in record.items()})
        self._writer.finish()
        self._stream.close()
        self.closed = True

    def __enter__(self) -> RunWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _json_bytes(data: Any) -> bytes:
    return _json_text(data).encode("utf-8")


def _json_text(data: Any) -> str:
    return json.dumps(data, sort_keys=True)
