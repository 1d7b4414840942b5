"""What the live view serves: every message of a run, as the run file holds it, on Foxglove channels.

:class:`LiveView` turns the messages of a run (as the recorder hears them: the
loop nodes' tap batches, heartbeats, control, abort, ramp, events) into logs on
Foxglove SDK channels, one per topic. Each channel is what a run file's channel
is: the same topic without the run id (:mod:`rtdsst.recording.topics`), the same
``ros2msg`` schema and CDR payload (the wire bytes behind a 4-byte header), the
same sample-clock log time (:mod:`rtdsst.recording.clock`), so the Foxglove
layout of the recordings (``rtdsst/recording/foxglove_layout.json``) shows a
running test too. Nothing is decoded on the way: one concatenation and one
``Channel.log`` per message.

It never publishes on the bus. It is fed by :func:`rtdsst.live.server.serve`.
"""

from __future__ import annotations

import struct

from rtdsst.bridge import wire
from rtdsst.nodes.session import LAUNCHER_NAME as UP_NAME
from rtdsst.recording import schemas
from rtdsst.recording.clock import SampleClock
from rtdsst.recording.topics import EVENTS_TOPIC, topic_for_key

_PREFIX = struct.Struct("<HH")  # version, type_id
_STEP_AND_SAMPLE = struct.Struct("<8xQq")
#: The loop nodes whose taps carry the loop's data (the recorder's inputs' publishers).
LOOP_CHANNELS = wire.NODE_INPUTS["recorder"]
_FINAL_STATES = (wire.NodeState.DONE, wire.NodeState.STOPPED, wire.NodeState.FAILED)


class LiveView:
    """Foxglove channels of one run, fed message by message with :meth:`handle`.

    Parameters
    ----------
    context : foxglove.Context
        The SDK context the WebSocket server serves.
    run_id : str
        The run whose keys are heard (``rtdsst/<run_id>/...``).
    step_ns : int, optional
        The loop's dt [ns] for the log times of heartbeats and events (else learnt
        from the data, :class:`~rtdsst.recording.clock.SampleClock`).
    n_dofs : int, optional
        The specimen's DOFs: the size of the run's measurement (default the paper's 5).

    Attributes
    ----------
    counts : dict
        Messages logged per topic.
    dropped : int
        Messages that were not valid wire messages (not served).
    stop_seen : bool
        The run is over: a control STOP was heard, or rtdsst-up's heartbeat said a final
        state (after a fault it may stop every process without a STOP).
    """

    def __init__(self, context, run_id: str, step_ns: int | None = None, n_dofs: int = wire.PAPER_DOFS):
        import foxglove

        self._foxglove = foxglove
        self.context = context
        self.keys = wire.Keys(run_id)
        self.clock = SampleClock(step_ns)
        self.counts: dict[str, int] = {}
        self.dropped = 0
        self.stop_seen = False
        self._routes: dict[str, tuple] = {}  # key -> (channel, size, prefix, layout name)
        self._node_prefix = f"{wire.PREFIX}/{self.keys.run}/node/"
        self._up_status = self.keys.status(UP_NAME)
        # tap key -> the data key of each message type it carries; every data message comes
        # in two taps (its sender's and its receiver's): a step below the next expected is a copy
        self._taps = {self.keys.tap(wire.publisher(ch, table)) for ch in LOOP_CHANNELS for table in wire.TABLE_NODES}
        self._tapped = {int(wire.CHANNELS[ch].layout.type_id): self.keys.data(ch) for ch in LOOP_CHANNELS}
        self._next_step = {self.keys.data(ch): 0 for ch in LOOP_CHANNELS}
        self._events = events_channel(context)
        # Every topic a run has is advertised at once, before its first message: a viewer that
        # connects early is subscribed when the data starts, and its layout finds every topic.
        for key, layout in run_wire_keys(self.keys, wire.run_layouts(n_dofs)):
            self._route(key, layout)

    def handle(self, key: str, data: bytes, receive_ns: int) -> None:
        """One sample heard on the bus (``receive_ns``: its wall-clock receive time)."""
        if len(data) >= 4 and _PREFIX.unpack_from(data)[1] == wire.MessageType.PROBE:
            return  # the handshake's probes are not data
        if key in self._taps:
            self._batch(key, data)
        elif key.startswith(self._node_prefix) and key.endswith("/event"):
            self._event(key, data, receive_ns)
        else:
            self._wire(key, data)

    def _batch(self, key: str, data: bytes) -> None:
        try:
            messages = wire.split_batch(data)
        except wire.WireError:
            self.dropped += 1
            return
        for msg in messages:
            topic = self._tapped.get(_PREFIX.unpack_from(msg)[1])
            if topic is None:
                self._wire(key, msg)
                continue
            step = _STEP_AND_SAMPLE.unpack_from(msg)[0]
            if step < self._next_step[topic]:
                continue
            self._next_step[topic] = step + 1
            self._wire(topic, msg)

    def _wire(self, key: str, raw: bytes) -> None:
        route = self._routes.get(key) or self._open(key, raw)
        if route is None or len(raw) != route[1] or raw[:4] != route[2]:
            self.dropped += 1
            return
        channel, _size, _prefix, layout = route
        step, sample_ns = _STEP_AND_SAMPLE.unpack_from(raw)
        channel.log(schemas.CDR_LE_HEADER + raw, log_time=self.clock.wire_time(layout, step, sample_ns))
        topic = channel.topic()
        self.counts[topic] = self.counts.get(topic, 0) + 1
        if key == self.keys.control and wire.CONTROL.unpack(raw).values[0] == wire.ControlCode.STOP:
            self.stop_seen = True
        elif key == self._up_status and wire.STATUS.unpack(raw).values[0] in _FINAL_STATES:
            self.stop_seen = True

    def _open(self, key: str, raw: bytes):
        try:
            layout, _message = wire.unpack(raw)
            schemas.check_layout(layout)
        except (wire.WireError, ValueError):
            return None
        return self._route(key, layout)

    def _route(self, key: str, layout):
        channel = wire_channel(self.context, topic_for_key(key), layout, key)
        route = (channel, layout.size, struct.pack("<HH", wire.LAYOUT_VERSION, int(layout.type_id)), layout.name)
        self._routes[key] = route
        return route

    def _event(self, key: str, data: bytes, receive_ns: int) -> None:
        text, level, step = schemas.node_event(data)
        source = key[len(self._node_prefix):].split("/")[0]
        shown = self.clock.event_time(step)
        self._events.log(schemas.event_payload(receive_ns, level, text, source, step, log_time_ns=shown),
                         log_time=shown)
        self.counts[EVENTS_TOPIC] = self.counts.get(EVENTS_TOPIC, 0) + 1


def run_wire_keys(keys: wire.Keys, layouts: wire.RunLayouts | None = None) -> list[tuple[str, object]]:
    """(key, layout) of every wire topic a run has: the data channels and each process's heartbeat.

    ``layouts``: the run's (its measurement sized by its specimen); default the paper's.
    """
    channels = (layouts or wire.run_layouts()).channels
    out = [(ch.key(keys.run), ch.layout) for name, ch in channels.items() if name != "status"]
    return out + [(keys.status(node), wire.STATUS) for node in wire.NODES + (UP_NAME,)]


def wire_channel(context, topic: str, layout, wire_key: str):
    """A Foxglove channel of a wire topic, as a run file's channel is (ros2msg schema, CDR)."""
    import foxglove

    return foxglove.Channel(
        topic,
        schema=foxglove.Schema(name=schemas.ros2msg_name(layout), encoding="ros2msg",
                               data=schemas.ros2msg_text(layout).encode("utf-8")),
        message_encoding="cdr", context=context, metadata=schemas.channel_metadata(layout, wire_key),
    )


def events_channel(context):
    """The Foxglove channel of the text events (``foxglove.Log`` as JSON, as in a run file)."""
    import foxglove

    return foxglove.Channel(
        EVENTS_TOPIC,
        schema=foxglove.Schema(name=schemas.EVENT_SCHEMA_NAME, encoding="jsonschema",
                               data=_json_bytes(schemas.event_json_schema())),
        message_encoding="json", context=context,
    )


def _json_bytes(data) -> bytes:
    import json

    return json.dumps(data, sort_keys=True).encode("utf-8")


class FileMirror:
    """Foxglove channels mirroring a run file as its recorder writes it (the live view's ``--follow``).

    Fed the records of :class:`rtdsst.recording.salvage.Follow`: each channel of the file
    (topic, schema, encoding, metadata) becomes a Foxglove channel, each message is logged
    with the file's log time, unchanged. Channels without a schema (payloads kept raw)
    are not served.
    """

    def __init__(self, context):
        import foxglove

        self._foxglove = foxglove
        self.context = context
        self._schemas: dict[int, object] = {}
        self._channels: dict[int, object] = {}  # file channel id -> Foxglove channel
        # a run's topics are advertised before the file has them (as on the bus): a file channel of
        # the same topic and schema is served on them
        self._by_topic: dict[str, object] = {EVENTS_TOPIC: events_channel(context)}
        for key, layout in run_wire_keys(wire.Keys("run")):
            topic = topic_for_key(key)
            self._by_topic[topic] = wire_channel(context, topic, layout, topic)
        self.counts: dict[str, int] = {}
        self.dropped = 0
        self.new_channels = 0  # channels not advertised before the file named them

    def add(self, record) -> None:
        """One record of the file (schema, channel, message; others are ignored)."""
        from mcap.records import Channel, Message, Schema

        if isinstance(record, Message):
            channel = self._channels.get(record.channel_id)
            if channel is None:
                self.dropped += 1
                return
            channel.log(record.data, log_time=record.log_time)
            topic = channel.topic()
            self.counts[topic] = self.counts.get(topic, 0) + 1
        elif isinstance(record, Schema):
            self._schemas[record.id] = self._foxglove.Schema(name=record.name, encoding=record.encoding,
                                                             data=bytes(record.data))
        elif isinstance(record, Channel) and record.schema_id in self._schemas and record.id not in self._channels:
            schema = self._schemas[record.schema_id]
            channel = self._by_topic.get(record.topic)
            if channel is not None and (channel.schema() is None or bytes(channel.schema().data) != bytes(schema.data)):
                channel = None  # the file's own schema wins (an older layout version): a channel of its own
            if channel is None:
                channel = self._foxglove.Channel(record.topic, schema=schema, message_encoding=record.message_encoding,
                                                 context=self.context, metadata=dict(record.metadata))
                self._by_topic[record.topic] = channel
                self.new_channels += 1
            self._channels[record.id] = channel
