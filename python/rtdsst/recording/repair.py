"""Make an unfinished run file one that every MCAP reader opens: :func:`repair_run`.

A recorder that was killed, hung or died while closing leaves ``run.mcap``
without its summary and footer (and perhaps with its last chunk cut). The
standard readers (the mcap package's ``make_reader`` on a file, Foxglove) look
for the footer first and refuse such a file. :func:`repair_run` rewrites it with
the mcap library's own :class:`mcap.writer.Writer`: every complete record
(:class:`rtdsst.recording.salvage.Scan` reads them, a cut last chunk included) is
copied, the index, summary and footer are written, and an ``rtdsst.repair``
metadata record says what was kept and dropped.

The rewrite is atomic: the new file is written beside the original, flushed to
disk, then renamed over it, so a crash during the repair leaves the original as
it was. A file that already has its footer is left alone (the repair is
idempotent). Never repair a file a live recorder still writes: stop it first.
"""

from __future__ import annotations

import datetime
import json
import os
import struct
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

from mcap.reader import make_reader
from mcap.records import Attachment, Channel, Message, Metadata, Schema
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType, Writer

from rtdsst.recording.salvage import MAGIC, NotMcapError, Scan

#: Metadata record a repaired file carries.
REPAIR_RECORD = "rtdsst.repair"
#: Suffix of the original kept beside a repaired file (``keep_original``).
ORIGINAL_SUFFIX = ".orig"
_COMPRESSION = {"": CompressionType.NONE, "zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4}
_RECORD_HEAD = struct.Struct("<BQ")
_CHUNK_OPCODE = 0x06
_CHUNK_SIZE = 1 << 20


@dataclass(frozen=True)
class RepairReport:
    """What :func:`repair_run` found and did.

    Attributes
    ----------
    path : Path
        The run file.
    repaired : bool
        The file was rewritten (False: it already had its footer, nothing done).
    had_footer : bool
        The file was complete before.
    messages : dict
        Messages kept from the original, per topic.
    metadata : tuple of str
        Metadata records kept, in order.
    salvaged : int
        Messages kept from a last chunk cut by the end of the file.
    damaged_chunks : int
        Complete chunks dropped because their bytes were damaged (CRC, decompression).
    orphans : int
        Messages dropped because their channel's definition was lost with a damaged chunk.
    kept_bytes, dropped_bytes : int
        Bytes of the original up to the end of its last complete record, and after it
        (a cut record; the salvaged messages came from these).
    stop : str
        Why reading stopped before a footer ('' for a complete file).
    original : Path or None
        Where the original bytes were kept (``keep_original``), else None.
    """

    path: Path
    repaired: bool
    had_footer: bool
    messages: Mapping[str, int] = field(default_factory=dict)
    metadata: tuple[str, ...] = ()
    salvaged: int = 0
    damaged_chunks: int = 0
    orphans: int = 0
    kept_bytes: int = 0
    dropped_bytes: int = 0
    stop: str = ""
    original: Path | None = None

    def summary_text(self) -> str:
        """One paragraph for the console."""
        if not self.repaired:
            return f"{self.path}: complete ({sum(self.messages.values())} messages); nothing to repair"
        lost = []
        if self.dropped_bytes:
            lost.append(f"{self.dropped_bytes} bytes after the last complete record ({self.stop})")
        if self.damaged_chunks:
            lost.append(f"{self.damaged_chunks} damaged chunks")
        if self.orphans:
            lost.append(f"{self.orphans} messages whose channel was lost")
        kept = f"kept {sum(self.messages.values())} messages on {len(self.messages)} topics"
        kept += f" ({self.salvaged} from a cut chunk)" if self.salvaged else ""
        return f"{self.path}: repaired: {kept}, {len(self.metadata)} metadata records; " + (
            "dropped " + ", ".join(lost) if lost else "nothing dropped")


def is_complete(path: str | Path) -> bool:
    """Whether ``path`` is an MCAP file the standard seeking reader opens (footer and summary).

    Parameters
    ----------
    path : str or Path
        The file to look at.

    Returns
    -------
    bool
        True for a closed MCAP file; False for anything else, including a missing file.
    """
    try:
        with open(path, "rb") as stream:
            return make_reader(stream).get_summary() is not None
    except Exception:  # noqa: BLE001 - any bytes that are not a closed MCAP file: OSError, McapError, struct, ...
        return False


def repair_run(path: str | Path, *, keep_original: bool = False) -> RepairReport:
    """Rewrite an unfinished ``run.mcap`` into a complete one (see the module notes).

    Parameters
    ----------
    path : str or Path
        The run file; it must not be open for writing by a live recorder.
    keep_original : bool
        Keep the original bytes beside the repaired file as ``<name>.orig``.

    Returns
    -------
    RepairReport
        What was kept and dropped; ``repaired`` is False for a file already complete.

    Raises
    ------
    RecordingError
        If the file is missing, is not an MCAP file, or cannot be rewritten.
    """
    path = Path(path)
    _require_file(path)
    remove_stale_rewrites(path)
    if is_complete(path):
        return RepairReport(path=path, repaired=False, had_footer=True, messages=_summary_counts(path))
    with RunRewrite(path) as rewrite:
        rewrite.copy()
        return rewrite.commit(keep_original=keep_original)


def remove_stale_rewrites(path: str | Path) -> list[Path]:
    """Remove the files a rewrite of ``path`` left when its process died (the original is intact)."""
    path = Path(path)
    removed = []
    for tmp in path.parent.glob(f".{path.name}.*.repair"):
        pid = tmp.name[len(path.name) + 2: -len(".repair")]
        if pid.isdigit() and int(pid) != os.getpid() and not _alive(int(pid)):
            try:
                tmp.unlink()
                removed.append(tmp)
            except OSError:
                pass
    return removed


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


class RunRewrite:
    """Copy every complete record of a run file into a new file beside it, then replace it.

    Used as a context manager: :meth:`copy` the original's records, add what is
    missing (:meth:`channel`, :meth:`add_message`, :meth:`add_metadata`), then
    :meth:`commit`. Leaving the block without a commit removes the new file and
    leaves the original untouched.
    """

    def __init__(self, path: Path):
        self.path = Path(path)
        self.tmp = self.path.with_name(f".{self.path.name}.{os.getpid()}.repair")
        self.scan = Scan(self.path)
        self.writer: Writer | None = None
        self._stream = None
        self._schemas: dict[int, int] = {}  # old schema id -> new
        self._schema_by_content: dict[tuple[str, str, bytes], int] = {}
        self._channels: dict[int, int] = {}  # old channel id -> new
        self.topics: dict[int, str] = {}  # new channel id -> topic
        self.channel_records: dict[int, Channel] = {}  # new channel id -> the channel as written
        self._counts: dict[int, int] = {}  # new channel id -> messages written
        self._copied: dict[str, int] = {}  # topic -> messages copied from the original
        self.metadata: list[str] = []
        self.orphans = 0

    def __enter__(self) -> RunRewrite:
        return self

    def __exit__(self, *exc) -> None:
        if self._stream is not None and not self._stream.closed:
            self._stream.close()
        if self.tmp.exists():
            self.tmp.unlink()

    def _open(self) -> Writer:
        if self.writer is None:
            from rtdsst.errors import OutputError

            try:
                self._stream = open(self.tmp, "wb")
            except OSError as exc:
                raise OutputError(f"cannot write beside {self.path} ({exc.strerror or exc})") from None
            compression = _COMPRESSION.get(_first_chunk_compression(self.path), CompressionType.ZSTD)
            self.writer = Writer(self._stream, chunk_size=_CHUNK_SIZE, compression=compression)
            header = self.scan.header
            self.writer.start(profile=header.profile if header else "", library=header.library if header else "rtdsst")
        return self.writer

    def copy(self) -> None:
        """Copy every complete record of the original (see :class:`~rtdsst.recording.salvage.Scan`)."""
        from rtdsst.recording.reader import RecordingError

        channels, counts = self._channels, self._counts
        try:
            for record in self.scan.records():
                writer = self.writer or self._open()
                if type(record) is Message:  # the hot path: one call into the writer per message
                    new = channels.get(record.channel_id)
                    if new is None:
                        self.orphans += 1
                        continue
                    writer.add_message(new, log_time=record.log_time, data=record.data,
                                       publish_time=record.publish_time, sequence=record.sequence)
                    counts[new] = counts.get(new, 0) + 1
                elif isinstance(record, Schema):
                    if record.id not in self._schemas:
                        self._schemas[record.id] = self.schema(record.name, record.encoding, record.data)
                elif isinstance(record, Channel):
                    if record.id not in self._channels and (record.schema_id == 0 or record.schema_id in self._schemas):
                        self._channels[record.id] = self.register_channel(
                            record.topic, record.message_encoding, self._schemas.get(record.schema_id, 0),
                            dict(record.metadata))
                elif isinstance(record, Metadata):
                    self.add_metadata(record.name, dict(record.metadata))
                elif isinstance(record, Attachment):
                    writer.add_attachment(record.create_time, record.log_time, record.name, record.media_type,
                                          record.data)
        except NotMcapError as exc:
            raise RecordingError(f"{self.path}: not an MCAP file ({exc}); nothing to repair") from None
        except OSError as exc:
            raise RecordingError(f"{self.path}: cannot be read ({exc.strerror or exc})") from None
        self._open()
        self._copied = self.messages  # what the original held, before anything is added

    def schema(self, name: str, encoding: str, data: bytes) -> int:
        """The new file's id of a schema (registered once per content)."""
        key = (name, encoding, bytes(data))
        if key not in self._schema_by_content:
            self._schema_by_content[key] = self._open().register_schema(name, encoding, bytes(data))
        return self._schema_by_content[key]

    def register_channel(self, topic: str, encoding: str, schema_id: int, metadata: dict) -> int:
        new = self._open().register_channel(topic, encoding, schema_id, metadata)
        self.topics[new] = topic
        self.channel_records[new] = Channel(id=new, topic=topic, message_encoding=encoding, schema_id=schema_id,
                                            metadata=metadata)
        return new

    def channel(self, topic: str, layout, wire_key: str) -> int:
        """The channel of wire layout ``layout`` on ``topic``: the original's if it has one, else a new one."""
        from rtdsst.bridge import wire
        from rtdsst.recording import schemas
        from rtdsst.recording.reader import RecordingError
        from rtdsst.recording.topics import topic_for_key

        for cid, ch in self.channel_records.items():
            if topic_for_key(ch.topic) == topic and ch.message_encoding == MessageEncoding.CDR:
                version = ch.metadata.get("layout_version", str(wire.LAYOUT_VERSION))
                if version != str(wire.LAYOUT_VERSION) or ch.metadata.get("layout", layout.name) != layout.name:
                    raise RecordingError(
                        f"{self.path}: topic {topic!r} holds layout {ch.metadata.get('layout')!r} version {version}; "
                        f"cannot add messages of layout {layout.name!r} version {wire.LAYOUT_VERSION}")
                return cid
        schema_id = self.schema(schemas.ros2msg_name(layout), SchemaEncoding.ROS2,
                                schemas.ros2msg_text(layout).encode("utf-8"))
        return self.register_channel(topic, MessageEncoding.CDR, schema_id, schemas.channel_metadata(layout, wire_key))

    def events_channel(self) -> int:
        """The channel of the text events (the original's, else a new ``/events``)."""
        from rtdsst.recording import schemas
        from rtdsst.recording.topics import EVENTS_TOPIC

        for cid, ch in self.channel_records.items():
            if ch.message_encoding == MessageEncoding.JSON and ch.schema_id:
                names = [k[0] for k, v in self._schema_by_content.items() if v == ch.schema_id]
                if names == [schemas.EVENT_SCHEMA_NAME]:
                    return cid
        schema_id = self.schema(schemas.EVENT_SCHEMA_NAME, SchemaEncoding.JSONSchema,
                                json.dumps(schemas.event_json_schema(), sort_keys=True).encode("utf-8"))
        return self.register_channel(EVENTS_TOPIC, MessageEncoding.JSON, schema_id, {})

    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int = 0) -> None:
        self._open().add_message(channel_id, log_time=log_time, data=data, publish_time=publish_time, sequence=sequence)
        self._counts[channel_id] = self._counts.get(channel_id, 0) + 1

    @property
    def messages(self) -> dict[str, int]:
        """Messages written so far, per topic."""
        out: dict[str, int] = {}
        for cid, n in self._counts.items():
            out[self.topics[cid]] = out.get(self.topics[cid], 0) + n
        return out

    def add_metadata(self, name: str, data: dict) -> None:
        self._open().add_metadata(name, {str(k): str(v) for k, v in data.items()})
        self.metadata.append(name)

    def report(self, original: Path | None = None) -> RepairReport:
        """What the copy kept and dropped of the original."""
        scan = self.scan
        return RepairReport(
            path=self.path, repaired=True, had_footer=scan.footer, messages=dict(self._copied),
            metadata=tuple(n for n in self.metadata if n != REPAIR_RECORD), salvaged=scan.salvaged,
            damaged_chunks=scan.damaged_chunks, orphans=self.orphans, kept_bytes=scan.complete_until,
            dropped_bytes=scan.size - scan.complete_until, stop=scan.stop, original=original,
        )

    def commit(self, keep_original: bool = False, extra: Mapping[str, str] | None = None) -> RepairReport:
        """Write the ``rtdsst.repair`` record, the summary and footer; replace the original atomically."""
        from rtdsst.errors import OutputError

        original = self.path.with_name(self.path.name + ORIGINAL_SUFFIX) if keep_original else None
        report = self.report(original)
        record = {
            "had_footer": str(report.had_footer).lower(),
            "repaired_utc": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
            "original_bytes": str(self.scan.size), "kept_bytes": str(report.kept_bytes),
            "dropped_bytes": str(report.dropped_bytes), "stop": report.stop, "salvaged": str(report.salvaged),
            "damaged_chunks": str(report.damaged_chunks), "orphans": str(report.orphans),
        }
        record.update(extra or {})
        self.add_metadata(REPAIR_RECORD, record)
        writer = self._open()
        try:
            writer.finish()
            self._stream.flush()
            os.fsync(self._stream.fileno())
            self._stream.close()
            if original is not None:
                _keep(self.path, original)
            os.replace(self.tmp, self.path)
            _sync_dir(self.path.parent)
        except OSError as exc:
            raise OutputError(f"{self.path}: the repaired file cannot be written ({exc.strerror or exc}); "
                              "the original is unchanged") from None
        return report


def _require_file(path: Path) -> None:
    from rtdsst.recording.reader import RecordingError

    if not path.is_file():
        raise RecordingError(f"{path}: no such run file")


def _summary_counts(path: Path) -> dict[str, int]:
    with open(path, "rb") as stream:
        summary = make_reader(stream).get_summary()
    counts: dict[str, int] = {}
    for cid, n in summary.statistics.channel_message_counts.items() if summary.statistics else ():
        topic = summary.channels[cid].topic if cid in summary.channels else str(cid)
        counts[topic] = counts.get(topic, 0) + n
    return counts


def _first_chunk_compression(path: Path) -> str:
    """Compression of the file's first chunk, read from the record headers alone ('zstd' if none)."""
    with open(path, "rb") as stream:
        if stream.read(len(MAGIC)) != MAGIC:
            return "zstd"
        while True:
            head = stream.read(_RECORD_HEAD.size)
            if len(head) < _RECORD_HEAD.size:
                return "zstd"
            opcode, length = _RECORD_HEAD.unpack(head)
            if opcode == _CHUNK_OPCODE:
                fixed = stream.read(28 + 4)
                if len(fixed) < 32:
                    return "zstd"
                (n,) = struct.unpack_from("<I", fixed, 28)
                name = stream.read(n).decode("utf-8", errors="replace")
                return name if name in _COMPRESSION else "zstd"
            if opcode == 0:
                return "zstd"
            stream.seek(length, 1)


def _keep(path: Path, original: Path) -> None:
    """The original's bytes under a second name (a hard link where the file system allows it)."""
    if original.exists():
        original.unlink()
    try:
        os.link(path, original)
    except OSError:
        import shutil

        shutil.copy2(path, original)


def _sync_dir(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)
