"""The wire contract of the split real-time process: every key expression and message layout.

This module is the ONE table that defines what travels between the processes
(soil, compensator, emulator, recorder, ``rtdsst-up``). Anything that talks to the
bus, including tools outside rtdsst, can be written from this page alone: it uses
only the standard library (``struct``).

Key expressions
---------------
``<run>`` is :attr:`rtdsst.config.schema.ZenohSpec.run_id`; its default
:data:`AUTO_RUN_ID` makes ``rtdsst-up`` pick a new one per launch (:func:`new_run_id`).

==========================================  ============  =========================  ==========
key expression                              layout        publisher                  rate
==========================================  ============  =========================  ==========
``rtdsst/<run>/soil/reference``             reference     soil                       every step
``rtdsst/<run>/table/command``              command       compensator                every step
``rtdsst/<run>/table/measurement``          measurement   emulator (or the lab)      every step
``rtdsst/<run>/node/<name>/status``         status        every node                 ~5 Hz
``rtdsst/<run>/control``                    control       ``rtdsst-up``              on demand
``rtdsst/<run>/abort``                      abort         any process                on a fault
``rtdsst/<run>/table/ramp``                 measurement   emulator                   safe ramp-down
``rtdsst/<run>/node/<name>/event``          UTF-8 JSON    any process                on demand
``rtdsst/<run>/node/<name>/tap``            batch         soil, compensator,         20 Hz
                                                          emulator
==========================================  ============  =========================  ==========

Recording tap (``recorder.tap``, default on): the loop's data messages reach the
recorder in batches, not one by one. Each loop node appends every data message it
publishes or consumes (the exact bytes) to a buffer and puts the buffer on its ``tap`` key
every :data:`TAP_PERIOD_NS` or when it holds :data:`TAP_CAPACITY` messages, and
once more at its end. A *batch* is complete messages back to back (each sized by
its own header). Every message is thus in two taps, its sender's and its
receiver's: a process killed before its last batch went out loses nothing from
the record (the recorder keeps the first copy of each step). The recorder then does
not subscribe to the data keys, so each step's messages go only to the loop process
that needs them: on one host, a delivery to the recorder's core costs the sending
core a wake-up of the other CPU per message (measured: cycle p50 -26 %, p99 -37 %
at 2 kHz without those deliveries, docs/timing.md). With ``recorder.tap = false`` (a lab's own process in
the loop that does not tap) the recorder subscribes to the data keys directly.
During the handshake the nodes probe their tap key too.

Faults (``rtdsst.safety``): the first process that sees a fault (a limit with
``on_limit = "abort"``, a diverged value, a lost peer, a signal) publishes one
``abort`` message (cause, node, step) and a JSON event ``{"message", "level",
"step"}`` naming it; every node then goes to its safe state. The emulator ramps
the table to rest and publishes the ramp samples on ``table/ramp`` (measurement
layout, steps continuing from the fault); the status ``state`` becomes FAILED
(or STOPPED for a signal/STOP). The status messages are the heartbeat (every
``safety.heartbeat_period``, default 0.2 s, in every process): a node
that hears nothing from a peer for ``safety.watchdog_periods`` heartbeat
periods treats the peer as lost.

Message layout
--------------
Every message is fixed-size little-endian binary: a 32-byte header, then
``n_fields`` IEEE-754 float64 values in the order of the layout's fields.

======  =====  ================  ==========================================================
offset  type   name              meaning
======  =====  ================  ==========================================================
0       u16    version           :data:`LAYOUT_VERSION`; a reader rejects any other value
2       u16    type_id           :class:`MessageType` (1 reference ... 6 probe)
4       u16    n_fields          number of float64 fields that follow (checks the size)
6       u16    slip              periods the soil's grid has slipped behind the START clock
                                 by this step (its skipped periods, modulo 65536; 0 if none)
8       u64    step              control step k (status: steps done; control: 0)
16      i64    sample_time_ns    simulated time of the sample, k * dt [ns]
24      i64    send_time_ns      sender's wall clock at send, ``time.time_ns()`` [ns]
32      f64[]  fields            see :func:`layouts`
======  =====  ================  ==========================================================

For a ``control`` message the header's ``sample_time_ns`` carries the start time t0
(``time.time_ns()`` epoch, the deadline of step 0) when ``code`` is START.

Handshake (no message lost at start)
------------------------------------
Zenoh drops the first puts until declarations have propagated, so before the test:

1. Each node declares its publishers and subscribers, then repeatedly (every ~20 ms)
   sends a *probe* (type 6, zero fields, step 0) on each of its data output keys and
   its status with ``state = READY`` once it has received a probe on EVERY key it
   subscribes to (``state = WAITING`` before).
2. ``rtdsst-up`` sends ``control`` START (with t0) when every node reports READY.
   Zenoh delivery is reliable and in order per publisher once a route exists, so the
   data that follows a received probe is not lost.
3. A node stops probing when it sees START; a reader ignores probes (type 6).

Units are SI: m, s, m/s, m/s^2, rad, rad/s^2, N, N m.
"""

from __future__ import annotations

import enum
import functools
import os
import secrets
import struct
import time
from dataclasses import dataclass
from typing import NamedTuple

#: Version of every layout below; bump it on any change of this table.
#: 2: ``reference`` carries ``a_table`` of measurement k-1 (the compensator's feedback).
#: 3: the header's reserved u16 is ``slip``: the soil's skipped periods, carried on by
#:    every loop message of the step so the emulator judges lateness on the soil's grid.
LAYOUT_VERSION = 3

#: ``slip`` is a u16 on the wire: readers unwrap it (it never decreases within a run).
SLIP_MODULUS = 1 << 16

#: Header: version, type_id, n_fields, slip (u16 each), step (u64),
#: sample_time_ns, send_time_ns (i64 each). Little-endian, no padding.
HEADER = struct.Struct("<HHHHQqq")
HEADER_SIZE = HEADER.size  # 32 bytes

#: Degrees of freedom of the paper's specimen (4 storeys + the equipment): the measurement
#: layout of :data:`MEASUREMENT` and of the tables in this module's docs. A run's measurement
#: carries its own specimen's DOFs (:func:`measurement_layout`, :func:`run_layouts`).
PAPER_DOFS = 5
#: Most DOFs a measurement may carry (its field count is a u16; a bound that names a typo).
MAX_DOFS = 1000

#: Key expression prefix.
PREFIX = "rtdsst"


class MessageType(enum.IntEnum):
    """The ``type_id`` of the header."""

    REFERENCE = 1
    COMMAND = 2
    MEASUREMENT = 3
    STATUS = 4
    CONTROL = 5
    PROBE = 6
    ABORT = 7


class NodeState(enum.IntEnum):
    """Value of the status field ``state``."""

    STARTING = 0
    WAITING = 1  # declared, waiting for probes on its inputs
    READY = 2  # heard a probe on every input: handshake done
    RUNNING = 3
    DONE = 4  # ran all steps
    STOPPED = 5  # stopped by control STOP or a signal before the end
    FAILED = 6  # stopped by an error (a limit, a timeout, an exception)


class ControlCode(enum.IntEnum):
    """Value of the control field ``code``."""

    START = 1
    STOP = 2


class AbortCause(enum.IntEnum):
    """Value of the abort field ``cause``."""

    UNKNOWN = 0
    PROCESS_DIED = 1  # a process exited or was killed (rtdsst-up saw it)
    PEER_LOST = 2  # a heartbeat or input stopped for the watchdog time
    LIMIT = 3  # a table limit with limits.on_limit = "abort"
    DIVERGENCE = 4  # a non-finite or out-of-bound state or response
    SIGNAL = 5  # SIGINT/SIGTERM (Ctrl-C) or a control STOP before the end
    SEQUENCE = 6  # a lost input message (gap in step numbers)
    ERROR = 7  # any other error of a process
    HOLD = 8  # the wall-clock emulator held a command for too long
    CONTROLLER = 9  # the lab's table controller went silent or took over (its own watchdog, a trip)


@dataclass(frozen=True)
class Field:
    """One float64 field of a layout: name, unit and meaning."""

    name: str
    unit: str
    doc: str


@dataclass(frozen=True)
class Layout:
    """One message layout: header + ``fields`` as float64.

    Use :meth:`pack_into` with a preallocated ``bytearray(layout.size)`` on the hot path.
    """

    name: str
    type_id: MessageType
    fields: tuple[Field, ...]
    doc: str

    def __post_init__(self) -> None:
        object.__setattr__(self, "_body", struct.Struct("<" + "d" * len(self.fields)))
        object.__setattr__(self, "_whole", struct.Struct("<HHHHQqq" + "d" * len(self.fields)))
        # the header's constant part (version, type, field count), for pack and pack_into
        object.__setattr__(self, "_head", (LAYOUT_VERSION, int(self.type_id), len(self.fields)))

    @property
    def size(self) -> int:
        """Message size [bytes]."""
        return HEADER_SIZE + 8 * len(self.fields)

    @property
    def field_names(self) -> tuple[str, ...]:
        return tuple(f.name for f in self.fields)

    def index(self, name: str) -> int:
        """Position of field ``name`` among the float64 fields."""
        for i, f in enumerate(self.fields):
            if f.name == name:
                return i
        raise KeyError(f"layout {self.name!r} has no field {name!r}; fields: {', '.join(self.field_names)}")

    def pack_into(self, buffer, step: int, sample_time_ns: int, send_time_ns: int, values, slip: int = 0) -> None:
        """Write one message into ``buffer`` (at least :attr:`size` bytes) without allocating.

        ``values``: fastest as a list of floats (``row.tolist()``); a numpy row works too.
        ``slip``: the soil's skipped periods so far (written modulo :data:`SLIP_MODULUS`).
        """
        self._whole.pack_into(buffer, 0, *self._head, slip & 0xFFFF, step, sample_time_ns, send_time_ns, *values)

    def pack(self, step: int, sample_time_ns: int, send_time_ns: int, values, slip: int = 0) -> bytes:
        """One message as ``bytes``; ``values`` in field order."""
        if len(values) != len(self.fields):
            raise ValueError(f"layout {self.name!r} takes {len(self.fields)} values, got {len(values)}")
        return self._whole.pack(*self._head, slip & 0xFFFF, step, sample_time_ns, send_time_ns, *values)

    def unpack(self, data) -> Message:
        """Decode and check one message of this layout (one ``struct`` call on the hot path)."""
        if len(data) == self.size:
            version, type_id, n_fields, slip, step, t_ns, send_ns = HEADER.unpack_from(data, 0)
            if version == LAYOUT_VERSION and type_id == self.type_id and n_fields == len(self.fields):
                return Message(type_id, step, t_ns, send_ns, self._body.unpack_from(data, HEADER_SIZE), slip)
        header = unpack_header(data)  # says what is wrong
        if header.type_id != self.type_id:
            raise WireError(f"expected a {self.name} message (type {int(self.type_id)}), got type {header.type_id}")
        raise WireError(
            f"{self.name} message of {len(data)} bytes with {header.n_fields} fields; "
            f"expected {self.size} bytes with {len(self.fields)} fields"
        )

    def describe(self) -> dict:
        """Plain-data description (for JSON schemas, docs and recorders)."""
        return {
            "name": self.name,
            "type_id": int(self.type_id),
            "version": LAYOUT_VERSION,
            "size": self.size,
            "doc": self.doc,
            "header": [dict(name=n, type=t, unit=u, doc=d) for n, t, u, d in HEADER_FIELDS],
            "fields": [dict(name=f.name, type="float64", unit=f.unit, doc=f.doc) for f in self.fields],
        }

    def json_schema(self) -> dict:
        """JSON schema (draft 2020-12) of a message decoded to a flat dict (header + fields)."""
        props = {}
        for name, _type, unit, doc in HEADER_FIELDS:
            props[name] = {"type": "integer", "description": f"{doc} [{unit}]" if unit else doc}
        for f in self.fields:
            props[f.name] = {"type": "number", "description": f"{f.doc} [{f.unit}]" if f.unit else f.doc}
        return {
            "$schema": "https://json-schema.org/draft/2020-12/schema",
            "title": f"rtdsst.{self.name}.v{LAYOUT_VERSION}",
            "description": self.doc,
            "type": "object",
            "properties": props,
            "required": list(props),
        }

    def as_dict(self, message: Message) -> dict:
        """A decoded message as a flat dict: header fields then named float fields."""
        out = {
            "version": LAYOUT_VERSION,
            "type_id": int(message.type_id),
            "step": message.step,
            "sample_time_ns": message.sample_time_ns,
            "send_time_ns": message.send_time_ns,
        }
        out.update(zip(self.field_names, message.values))
        return out


#: (name, struct type, unit, meaning) of the header fields, in wire order.
HEADER_FIELDS = (
    ("version", "uint16", "", "layout version"),
    ("type_id", "uint16", "", "message type id"),
    ("n_fields", "uint16", "", "number of float64 fields after the header"),
    ("slip", "uint16", "", "soil's skipped periods by this step, modulo 65536 (0 if none)"),
    ("step", "uint64", "", "control step k"),
    ("sample_time_ns", "int64", "ns", "simulated time k*dt (control START: t0, time.time_ns epoch)"),
    ("send_time_ns", "int64", "ns", "sender wall clock at send, time.time_ns epoch"),
)


class Header(NamedTuple):
    """A decoded header (a named tuple: built on every received message, so it must be cheap)."""

    version: int
    type_id: int
    n_fields: int
    step: int
    sample_time_ns: int
    send_time_ns: int
    slip: int = 0


class Message(NamedTuple):
    """A decoded message: header values and the float64 fields (tuple, field order).

    A named tuple rather than a frozen dataclass: it is built for every message on the
    real-time path, and a frozen dataclass costs ~1.5 us to build against ~0.3 us here.
    """

    type_id: int
    step: int
    sample_time_ns: int
    send_time_ns: int
    values: tuple[float, ...]
    slip: int = 0  # the header's u16 as sent (see :func:`unwrap_slip`)


class WireError(ValueError):
    """A message that does not match the contract (version, type, size)."""


def unpack_header(data) -> Header:
    """Decode and check the header of any message."""
    if len(data) < HEADER_SIZE:
        raise WireError(f"message of {len(data)} bytes is shorter than the {HEADER_SIZE}-byte header")
    version, type_id, n_fields, slip, step, t_ns, send_ns = HEADER.unpack_from(data, 0)
    if version != LAYOUT_VERSION:
        raise WireError(f"message layout version {version}; this build reads version {LAYOUT_VERSION}")
    return Header(version, type_id, n_fields, step, t_ns, send_ns, slip)


def unwrap_slip(previous: int, wire_slip: int) -> int:
    """The full slip count from the last one known and a header's u16 (the count never decreases)."""
    return previous + ((wire_slip - previous) & (SLIP_MODULUS - 1))


REFERENCE = Layout(
    "reference",
    MessageType.REFERENCE,
    (
        Field("u_eq", "m/s^2", "table reference: equivalent acceleration ug + uh_ddot + hbar*uphi_ddot [9], "
                               "predicted lead samples ahead"),
        Field("ug", "m/s^2", "ground (bedrock) acceleration at the predicted time"),
        Field("uh_ddot", "m/s^2", "foundation horizontal acceleration relative to bedrock"),
        Field("uphi_ddot", "rad/s^2", "foundation rocking acceleration"),
        Field("V", "N", "interface shear used: absolute inertia force sum m_i a_i of measurement k-1 (0 at k=0)"),
        Field("M", "N m", "interface moment used: sum m_i h_i a_i of measurement k-1 (0 at k=0)"),
        Field("a_table", "m/s^2", "measured table acceleration of measurement k-1, as the soil received it "
              "(0 at k=0): the compensator's feedback, so that only the soil needs the measurement"),
    ),
    "soil output at step k: the table's reference and the inputs that produced it",
)

COMMAND = Layout(
    "command",
    MessageType.COMMAND,
    (
        Field("drive", "m/s^2", "table drive command for step k (after limits)"),
        Field("reference", "m/s^2", "the reference u_eq(k) this command answers"),
        Field("measured", "m/s^2", "measured table acceleration used (measurement k-1; 0 at k=0)"),
        Field("limited", "", "1 if a table limit changed the drive at this step, else 0"),
    ),
    "compensator output at step k",
)

def _dofs(prefix: str, unit: str, what: str, n_dofs: int) -> tuple[Field, ...]:
    return tuple(Field(f"{prefix}{i}", unit, f"{what}, DOF {i} of the specimen (its DOF order)")
                 for i in range(1, n_dofs + 1))


#: The measurement's fields that follow the DOFs' a1..aN, d1..dN, in wire order.
MEASUREMENT_TAIL = (
    Field("x_table", "m", "table displacement"),
    Field("v_table", "m/s", "table velocity"),
    Field("base_shear", "N", "base shear of the ES, sum m_i * a_i (absolute accelerations)"),
    Field("command_applied", "m/s^2", "drive command applied over this sample (held if late)"),
    Field("command_step", "", "step of the command applied (k, or older when held)"),
)


@functools.cache
def measurement_layout(n_dofs: int = PAPER_DOFS) -> Layout:
    """The measurement of a specimen of ``n_dofs`` DOFs: a_table, a1..aN, d1..dN, then :data:`MEASUREMENT_TAIL`.

    Its ``n_fields`` is ``2 n_dofs + 6``, so a reader knows the DOFs from the header alone
    (:func:`measurement_dofs`).
    """
    n = int(n_dofs)
    if not 1 <= n <= MAX_DOFS:
        raise ValueError(f"a measurement carries 1 to {MAX_DOFS} DOFs, got {n_dofs}")
    return Layout(
        "measurement",
        MessageType.MEASUREMENT,
        (
            Field("a_table", "m/s^2", "measured table (platen) acceleration"),
            *_dofs("a", "m/s^2", "measured absolute floor acceleration", n),
            *_dofs("d", "m", "floor displacement relative to the table", n),
            *MEASUREMENT_TAIL,
        ),
        "table and specimen response over sample k (the emulator, or the lab's sensors)",
    )


def measurement_dofs(n_fields: int) -> int:
    """The specimen's DOFs of a measurement with ``n_fields`` fields (inverse of :func:`measurement_layout`)."""
    n, odd = divmod(int(n_fields) - 1 - len(MEASUREMENT_TAIL), 2)
    if odd or not 1 <= n <= MAX_DOFS:
        raise WireError(f"a measurement of {n_fields} fields; expected 2 n + {1 + len(MEASUREMENT_TAIL)} "
                        f"for a specimen of n = 1..{MAX_DOFS} DOFs")
    return n


class MeasurementRow(NamedTuple):
    """Where each quantity sits in a measurement row of a specimen of ``n_dofs`` DOFs."""

    n_dofs: int
    size: int
    a: slice  # a1..aN: absolute floor accelerations
    d: slice  # d1..dN: floor displacements relative to the table
    x_table: int
    v_table: int
    base_shear: int
    command_applied: int
    command_step: int


@functools.cache
def measurement_row(n_dofs: int = PAPER_DOFS) -> MeasurementRow:
    """The indices of a measurement row (:func:`measurement_layout`) as a named tuple."""
    layout = measurement_layout(n_dofs)
    n = int(n_dofs)
    return MeasurementRow(n, len(layout.fields), slice(1, 1 + n), slice(1 + n, 1 + 2 * n),
                          *(layout.index(f.name) for f in MEASUREMENT_TAIL))


#: The measurement of the paper's specimen (:data:`PAPER_DOFS`).
MEASUREMENT = measurement_layout(PAPER_DOFS)

STATUS = Layout(
    "status",
    MessageType.STATUS,
    (
        Field("state", "", "NodeState code"),
        Field("steps", "", "steps completed"),
        Field("late", "", "input messages that arrived after their deadline"),
        Field("lost", "", "input messages never received (gaps in step numbers)"),
        Field("held", "", "samples where a previous value was held (emulator wall clock)"),
        Field("overruns", "", "cycles that ended after their deadline (realtime)"),
        Field("cycle_last", "s", "last cycle latency (soil: reference k sent -> measurement k received)"),
        Field("cycle_max", "s", "largest cycle latency so far"),
    ),
    "heartbeat of one node",
)

CONTROL = Layout(
    "control",
    MessageType.CONTROL,
    (
        Field("code", "", "ControlCode: 1 START, 2 STOP"),
        Field("n_steps", "", "number of steps of the test (START), else 0"),
    ),
    "commands from rtdsst-up to all nodes; START carries t0 in sample_time_ns",
)

PROBE = Layout("probe", MessageType.PROBE, (), "handshake probe sent on a data key before START")

ABORT = Layout(
    "abort",
    MessageType.ABORT,
    (
        Field("cause", "", "AbortCause code"),
        Field("node", "", "index in wire.NODES of the failed or reporting process; -1: rtdsst-up"),
        Field("fault_step", "", "control step at which the fault was seen (-1: unknown)"),
    ),
    "a fault: every node goes to its safe state (the emulator ramps the table down)",
)

#: The layouts of the loop and its control for the paper's specimen, by name (the set of
#: LAYOUT_VERSION, pinned by the tests). A run's own: :func:`run_layouts`.
LAYOUTS: dict[str, Layout] = {lay.name: lay for lay in (REFERENCE, COMMAND, MEASUREMENT, STATUS, CONTROL, PROBE)}
#: Every layout including the fault messages (``abort``), by name.
ALL_LAYOUTS: dict[str, Layout] = dict(LAYOUTS, abort=ABORT)
_BY_TYPE = {int(lay.type_id): lay for lay in ALL_LAYOUTS.values()}


def layout_for_type(type_id: int, n_fields: int | None = None) -> Layout:
    """The layout of a message type; a measurement's is sized by ``n_fields`` (default: the paper's)."""
    if int(type_id) == MessageType.MEASUREMENT and n_fields is not None:
        return measurement_layout(measurement_dofs(n_fields))
    try:
        return _BY_TYPE[int(type_id)]
    except KeyError:
        raise WireError(f"unknown message type {type_id}") from None


def unpack(data) -> tuple[Layout, Message]:
    """Decode any message: its layout (a measurement's from its field count) and contents."""
    header = unpack_header(data)
    layout = layout_for_type(header.type_id, header.n_fields)
    return layout, layout.unpack(data)


def layouts(n_dofs: int = PAPER_DOFS) -> dict[str, dict]:
    """Description of every layout (field names, types, units) of a specimen of ``n_dofs`` DOFs, by name."""
    return run_layouts(n_dofs).describe()


# ---------------------------------------------------------------------------
# Key expressions
# ---------------------------------------------------------------------------

#: Node names (the ``<name>`` in status keys).
#: Process names on the bus, in the order of their index in an abort message (new ones go last).
#: ``emulator`` and ``link`` are the table node (one of them runs): rtdsst's emulated table, or a
#: lab's table through its controller; each publishes what the channels list as the emulator's.
NODES = ("soil", "compensator", "emulator", "recorder", "link")
TABLE_NODES = ("emulator", "link")


@dataclass(frozen=True)
class Channel:
    """One data channel: key template (``{run}``, ``{name}``), layout and publisher."""

    name: str
    key_template: str
    layout: Layout
    publisher: str

    def key(self, run: str, name: str = "*") -> str:
        return self.key_template.format(prefix=PREFIX, run=run, name=name)


def _channels(measurement: Layout) -> dict[str, Channel]:
    return {
        "reference": Channel("reference", "{prefix}/{run}/soil/reference", REFERENCE, "soil"),
        "command": Channel("command", "{prefix}/{run}/table/command", COMMAND, "compensator"),
        "measurement": Channel("measurement", "{prefix}/{run}/table/measurement", measurement, "emulator"),
        "status": Channel("status", "{prefix}/{run}/node/{name}/status", STATUS, "each node"),
        "control": Channel("control", "{prefix}/{run}/control", CONTROL, "rtdsst-up"),
        "abort": Channel("abort", "{prefix}/{run}/abort", ABORT, "any process"),
        "ramp": Channel("ramp", "{prefix}/{run}/table/ramp", measurement, "emulator"),
    }


#: The channels of a run with the paper's specimen. Their keys and publishers are every run's;
#: a run's measurement and ramp layouts are its specimen's (:func:`run_layouts`).
CHANNELS: dict[str, Channel] = _channels(MEASUREMENT)


@dataclass(frozen=True)
class RunLayouts:
    """The layouts and channels of one run: the measurement carries its specimen's DOFs.

    Every process of a run builds it once from its specimen
    (``run_layouts(config.structure.n_dofs)``); the recording keeps :meth:`describe`.
    """

    n_dofs: int
    measurement: Layout
    row: MeasurementRow
    layouts: dict
    channels: dict

    def describe(self) -> dict[str, dict]:
        """Description of every layout (field names, types, units), by name."""
        return {name: lay.describe() for name, lay in self.layouts.items()}


@functools.cache
def run_layouts(n_dofs: int = PAPER_DOFS) -> RunLayouts:
    """The layouts and channels of a run whose specimen has ``n_dofs`` DOFs (one object per size)."""
    measurement = measurement_layout(n_dofs)
    layouts = dict(LAYOUTS, measurement=measurement)
    return RunLayouts(int(n_dofs), measurement, measurement_row(n_dofs), layouts, _channels(measurement))


#: Recording tap: a node puts its batch at least this often [ns] ...
#: 50 ms rather than 10 ms: each put wakes the recorder on the other core, a cost paid on the critical
#: one (2 kHz A/B, 3 interleaved pairs: cycle p50 / p99 409 / 717 -> 394 / 640 us, late 31 -> 17 %).
TAP_PERIOD_NS = 50_000_000
#: ... or when it holds this many messages (the buffer is preallocated for them).
TAP_CAPACITY = 256  # 2 kHz: 100 steps x 2 messages per period fit; 4096 Hz flushes on size (~31 ms)


def split_batch(data) -> list[bytes]:
    """The messages of a tap batch, in order (each sized by its header's ``n_fields``).

    Raises :class:`WireError` for a truncated batch or a message of another version.
    """
    view = memoryview(data)
    out, offset = [], 0
    while offset < len(view):
        if len(view) - offset < HEADER.size:
            raise WireError(f"tap batch: {len(view) - offset} trailing bytes, shorter than a header")
        version, _type_id, n_fields = struct.unpack_from("<HHH", view, offset)
        if version != LAYOUT_VERSION:
            raise WireError(f"tap batch: a message of layout version {version}; expected {LAYOUT_VERSION}")
        size = HEADER.size + 8 * n_fields
        if offset + size > len(view):
            raise WireError(f"tap batch: a message of {size} bytes cut at {len(view) - offset}")
        out.append(bytes(view[offset:offset + size]))
        offset += size
    return out


def node_index(name: str) -> int:
    """Index of a process name in :data:`NODES` (-1 for rtdsst-up or an unknown name)."""
    return NODES.index(name) if name in NODES else -1


def node_name(index: int) -> str:
    """Inverse of :func:`node_index`."""
    return NODES[index] if 0 <= index < len(NODES) else "rtdsst-up"

#: The data channels each node subscribes to and publishes (probes go on the outputs).
NODE_INPUTS = {
    "soil": ("measurement",),
    "compensator": ("reference",),  # a_table of measurement k-1 comes inside reference k
    "emulator": ("command",),
    "link": ("command",),
    "recorder": ("reference", "command", "measurement"),
}
NODE_OUTPUTS = {
    "soil": ("reference",),
    "compensator": ("command",),
    "emulator": ("measurement",),
    "link": ("measurement",),
    "recorder": (),
}


def publisher(channel: str, table_node: str = "emulator") -> str:
    """The process publishing ``channel`` when the table node is ``table_node`` (``emulator`` or ``link``)."""
    name = CHANNELS[channel].publisher
    return table_node if name == "emulator" else name


#: ``zenoh.run_id`` value that rtdsst-up replaces by a new, unique id at every launch.
AUTO_RUN_ID = "auto"


def new_run_id(now_s: float | None = None) -> str:
    """A run id unique to one launch: start time (UTC, to the second), pid and 32 random bits.

    Two launches on one host then never share key expressions, so a stray process of
    one run (a recorder, a node left from a killed test) cannot talk to the other.
    """
    stamp = time.strftime("%Y%m%dT%H%M%S", time.gmtime(time.time() if now_s is None else now_s))
    return f"{stamp}-{os.getpid()}-{secrets.token_hex(4)}"


def check_run_id(run: str) -> str:
    """A run id usable as one key-expression chunk (no '/', '*', '$', '?', '#', spaces)."""
    if not run or any(c in run for c in "/*$?# \t\n"):
        raise WireError(f"run id {run!r}: expected a non-empty name without '/', '*', '$', '?', '#' or spaces")
    return run


@dataclass(frozen=True)
class Keys:
    """The concrete key expressions of one run."""

    run: str

    def __post_init__(self) -> None:
        check_run_id(self.run)

    @property
    def reference(self) -> str:
        return CHANNELS["reference"].key(self.run)

    @property
    def command(self) -> str:
        return CHANNELS["command"].key(self.run)

    @property
    def measurement(self) -> str:
        return CHANNELS["measurement"].key(self.run)

    @property
    def control(self) -> str:
        return CHANNELS["control"].key(self.run)

    @property
    def abort(self) -> str:
        return CHANNELS["abort"].key(self.run)

    @property
    def ramp(self) -> str:
        return CHANNELS["ramp"].key(self.run)

    def event(self, name: str) -> str:
        """Key of the text events of process ``name`` (UTF-8 JSON, recorded as events)."""
        return f"{PREFIX}/{self.run}/node/{name}/event"

    def status(self, name: str = "*") -> str:
        """Status key of node ``name`` (``*``: every node)."""
        return CHANNELS["status"].key(self.run, name)

    def tap(self, name: str = "*") -> str:
        """Recording-tap key of node ``name`` (``*``: every node): batches of its data messages."""
        return f"{PREFIX}/{self.run}/node/{name}/tap"

    def recorded(self, tap: bool = True) -> tuple[str, ...]:
        """Key expressions the recorder subscribes to: every message of the run, the
        loop's data from the taps when ``tap`` (never the data keys themselves)."""
        if not tap:
            return (self.all(),)
        return (f"{PREFIX}/{self.run}/node/**", self.control, self.abort, self.ramp)

    def data(self, channel: str) -> str:
        """Key of a data channel by name (reference, command, measurement)."""
        return CHANNELS[channel].key(self.run)

    def all(self) -> str:
        """Key expression matching every message of the run."""
        return f"{PREFIX}/{self.run}/**"


def channel_for_key(key: str) -> Channel:
    """The channel a concrete key expression belongs to."""
    parts = str(key).split("/")
    if len(parts) >= 3 and parts[0] == PREFIX:
        tail = "/".join(parts[2:])
        if tail == "soil/reference":
            return CHANNELS["reference"]
        if tail == "table/command":
            return CHANNELS["command"]
        if tail == "table/measurement":
            return CHANNELS["measurement"]
        if tail == "control":
            return CHANNELS["control"]
        if tail == "abort":
            return CHANNELS["abort"]
        if tail == "table/ramp":
            return CHANNELS["ramp"]
        if len(parts) == 5 and parts[2] == "node" and parts[4] == "status":
            return CHANNELS["status"]
    raise WireError(f"key {key!r} is not an rtdsst key expression")
