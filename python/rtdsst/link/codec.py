"""The datagram codec: a ``[table.link]`` layout compiled once, packed and unpacked in place.

A layout (a tuple of :class:`rtdsst.config.schema.LinkField`) becomes a
:class:`DatagramLayout`: byte offsets, the size, and one :class:`struct.Struct` per run
of fields that share a byte order (one for every layout whose fields all use one
order). :class:`CommandEncoder` writes the command of a step into a preallocated
buffer; :class:`SensorDecoder` reads the controller's datagram, checks it (length,
magic, version, every channel finite, inside its bound and not saturated) and maps
its channels, physical = gain * raw + offset, into a preallocated measurement row.
The byte layouts are specified for third parties in ``bridge/datagram.md``.
"""

from __future__ import annotations

import enum
import math
import struct
from dataclasses import dataclass

import numpy as np

from rtdsst.bridge import wire
from rtdsst.config.schema import LINK_INTEGER_TYPES

#: struct codes of the word types.
STRUCT_CODES = {"i16": "h", "u16": "H", "i32": "i", "u32": "I", "i64": "q", "u64": "Q", "f32": "f", "f64": "d"}
#: Bytes of each word type.
TYPE_SIZES = {t: struct.calcsize("<" + c) for t, c in STRUCT_CODES.items()}
ORDER_PREFIX = {"little": "<", "big": ">"}

# Status bits of the command datagram (rtdsst -> controller).
CMD_ARMED = 1 << 0  # the command may move the table (clear: dry run, the command is zero)
CMD_RAMP = 1 << 1  # rtdsst is bringing the table to rest (its safe stop)
CMD_FINAL = 1 << 2  # the last datagram of the test: rtdsst stops sending

# Status bits of the sensor datagram (controller -> rtdsst).
SENSOR_ENABLED = 1 << 0  # the controller applies the commands it receives
SENSOR_RAMPING = 1 << 1  # the controller's own watchdog is bringing the table to rest
SENSOR_TRIPPED = 1 << 2  # a limit tripped the controller: it ignores commands until reset
SENSOR_HELD = 1 << 3  # the command of this sample came late: the previous one was held
SENSOR_LIMITED = 1 << 4  # the controller clipped the command at its own limits


def integer_range(type_: str) -> tuple[int, int]:
    """(lowest, highest) value of an integer word type."""
    bits = 8 * TYPE_SIZES[type_]
    if type_[0] == "i":
        return -(1 << (bits - 1)), (1 << (bits - 1)) - 1
    return 0, (1 << bits) - 1


@dataclass(frozen=True)
class CompiledField:
    """One field placed in its datagram: the schema's field, its byte offset and size."""

    spec: object  # LinkField
    offset: int
    size: int

    @property
    def name(self) -> str:
        return self.spec.name

    @property
    def integer(self) -> bool:
        return self.spec.type in LINK_INTEGER_TYPES


class DatagramLayout:
    """A layout compiled once: offsets, size, the :class:`struct.Struct` of each byte-order run.

    Parameters
    ----------
    fields : sequence of LinkField
        The layout, in wire order (validated by the config loader).
    """

    def __init__(self, fields) -> None:
        self.fields: tuple[CompiledField, ...] = ()
        placed, offset = [], 0
        for f in fields:
            size = TYPE_SIZES[f.type]
            placed.append(CompiledField(f, offset, size))
            offset += size
        self.fields = tuple(placed)
        self.size = offset
        runs: list[tuple[int, str, list[int]]] = []  # (offset, order, field indices)
        for i, cf in enumerate(self.fields):
            if runs and runs[-1][1] == cf.spec.order:
                runs[-1][2].append(i)
            else:
                runs.append((cf.offset, cf.spec.order, [i]))
        self.segments = tuple(
            (off, struct.Struct(ORDER_PREFIX[order] + "".join(STRUCT_CODES[self.fields[i].spec.type] for i in idx)),
             tuple(idx)) for off, order, idx in runs)
        self._single = self.segments[0][1] if len(self.segments) == 1 else None

    def index(self, name: str, feeds: str = "") -> int:
        """Position of a field (a channel by the measurement field it feeds); -1 if absent."""
        for i, cf in enumerate(self.fields):
            if cf.name == name and (not feeds or cf.spec.feeds == feeds):
                return i
        return -1

    def pack_into(self, buffer, values) -> None:
        """Write ``values`` (one per field, wire order, already raw) into ``buffer``."""
        if self._single is not None:
            self._single.pack_into(buffer, 0, *values)
            return
        for offset, st, idx in self.segments:
            st.pack_into(buffer, offset, *[values[i] for i in idx])

    def unpack(self, data) -> tuple:
        """The raw values of a datagram of exactly :attr:`size` bytes, in wire order."""
        if self._single is not None:
            return self._single.unpack_from(data, 0)
        out: list = [None] * len(self.fields)
        for offset, st, idx in self.segments:
            for i, v in zip(idx, st.unpack_from(data, offset)):
                out[i] = v
        return tuple(out)

    def controller_spec(self) -> str:
        """The layout as the reference controller's ``--command-layout``/``--sensor-layout`` argument.

        ``name:type:order[:gain:offset]`` per field, comma-separated; a channel is named
        by the measurement field it feeds; magic and version carry their value as the
        fourth item (bridge/datagram.md, "The reference controller").
        """
        items = []
        for cf in self.fields:
            f = cf.spec
            name = f.feeds if f.name == "channel" else f.name
            item = f"{name}:{f.type}:{'le' if f.order == 'little' else 'be'}"
            if f.name in ("magic", "version"):
                item += f":{f.value}"
            elif f.gain != 1.0 or f.offset != 0.0:
                item += f":{f.gain!r}:{f.offset!r}"
            items.append(item)
        return ",".join(items)

    def describe(self) -> list[dict]:
        """One row per field (offset, type, order, meaning), for documents and the run's files."""
        rows = []
        for cf in self.fields:
            f = cf.spec
            row = dict(offset=cf.offset, size=cf.size, name=f.name, type=f.type, order=f.order)
            if f.name in ("magic", "version"):
                row["value"] = f.value
            if f.name == "channel":
                row.update(feeds=f.feeds, gain=f.gain, offset_si=f.offset)
            rows.append(row)
        return rows


def _raw_encoder(cf: CompiledField):
    """physical -> raw for one command field: (value - offset) / gain, rounded and clipped for integers."""
    f = cf.spec
    gain, offset = f.gain, f.offset
    if cf.integer:
        lo, hi = integer_range(f.type)

        def encode(x: float) -> int:
            r = (x - offset) / gain
            if not math.isfinite(r):
                return 0
            return int(min(max(round(r), lo), hi))
        return encode
    if gain == 1.0 and offset == 0.0:
        return float
    return lambda x: (x - offset) / gain


class CommandEncoder:
    """Pack the command of step k into a preallocated datagram.

    Parameters
    ----------
    fields : sequence of LinkField
        The ``[table.link] command`` layout.
    dt : float
        Sample time [s] (for the ``sample_time`` field).
    """

    def __init__(self, fields, dt: float) -> None:
        self.layout = DatagramLayout(fields)
        self.dt = float(dt)
        self.buffer = bytearray(self.layout.size)
        self._values: list = [0] * len(self.layout.fields)
        self._kinematic: list[tuple[int, int, object]] = []  # (field index, which, encoder)
        self._step = self._status = self._time = -1
        self._step_mask = 0
        self._step_signed = False
        self._time_ns = False
        which = {"acceleration": 0, "velocity": 1, "displacement": 2}
        for i, cf in enumerate(self.layout.fields):
            name = cf.name
            if name in ("magic", "version"):
                self._values[i] = int(cf.spec.value)
            elif name == "spare":
                self._values[i] = 0 if cf.integer else 0.0
            elif name == "step":
                self._step = i
                lo, hi = integer_range(cf.spec.type)
                self._step_mask = hi - lo
                self._step_signed = lo < 0
            elif name == "status":
                self._status = i
            elif name == "sample_time":
                self._time = i
                self._time_ns = cf.integer
            else:
                self._kinematic.append((i, which[name], _raw_encoder(cf)))
                self._values[i] = 0 if cf.integer else 0.0

    def wrap_step(self, step: int) -> int:
        """The step as its word carries it (modulo the word's range)."""
        raw = step & self._step_mask
        if self._step_signed and raw > self._step_mask >> 1:
            raw -= self._step_mask + 1
        return raw

    def pack(self, step: int, status: int, acceleration: float, velocity: float, displacement: float):
        """Write the datagram of ``step`` into :attr:`buffer` and return it (no allocation but Python's)."""
        values = self._values
        values[self._step] = self.wrap_step(step)
        if self._status >= 0:
            values[self._status] = status
        if self._time >= 0:
            values[self._time] = step * round(self.dt * 1e9) if self._time_ns else step * self.dt
        kin = (acceleration, velocity, displacement)
        for i, which, encode in self._kinematic:
            values[i] = encode(kin[which])
        self.layout.pack_into(self.buffer, values)
        return self.buffer


class Check(enum.IntEnum):
    """What :meth:`SensorDecoder.decode` found in one datagram."""

    OK = 0
    LENGTH = 1  # not the layout's size
    MAGIC = 2  # the magic word differs
    VERSION = 3  # the version word differs
    NOT_FINITE = 4  # a channel is NaN or infinite
    OUT_OF_RANGE = 5  # a channel beyond its divergence bound (safety.max_acceleration / max_displacement)
    SATURATED = 6  # a channel at its full scale (an integer type's limit, or full_scale)


_LARGEST = 1.7976931348623157e308


class SensorDecoder:
    """Check one datagram from the controller and map its channels to a measurement row.

    Parameters
    ----------
    fields : sequence of LinkField
        The ``[table.link] sensors`` layout.
    bounds : dict, optional
        Largest |physical value| per measurement field (default: none but finiteness);
        see :func:`channel_bounds`.
    n_dofs : int, optional
        The specimen's DOFs: the measurement row the channels feed (default the paper's 5).

    Attributes
    ----------
    step, command_step, status : int
        The raw words (``step`` as sent: unwrap it with :meth:`unwrap_step`); -1 when absent.
    raw, physical : list of float
        Each channel's raw value and gain * raw + offset, in layout order (:attr:`channels`).
    bad_channel : int
        Index in :attr:`channels` of the first channel that failed its check (-1: none).

    Notes
    -----
    The attributes above are set by :meth:`decode`, for a datagram of the right length.
    """

    def __init__(self, fields, bounds: dict | None = None, n_dofs: int = wire.PAPER_DOFS) -> None:
        self.layout = DatagramLayout(fields)
        #: where each quantity sits in the measurement row (:func:`rtdsst.bridge.wire.measurement_row`)
        self.row = wire.measurement_row(n_dofs)
        row_fields = wire.measurement_layout(n_dofs).field_names
        self.size = self.layout.size
        self.buffer = bytearray(max(self.size, 1) + 1)  # one byte more: a longer datagram is seen as such
        self.channels: tuple[CompiledField, ...] = tuple(cf for cf in self.layout.fields if cf.name == "channel")
        self.feeds = tuple(cf.spec.feeds for cf in self.channels)
        bounds = bounds or {}
        # a bound of the largest float, not inf: ``abs(x) <= bound`` is then False for inf and NaN alike
        self._bound = tuple(min(bounds.get(f, _LARGEST), _LARGEST) for f in self.feeds)
        self._saturation = tuple(self._raw_limits(cf) for cf in self.channels)
        # per channel: (word index, gain, offset, bound, whether saturation is checked)
        self._plan = tuple((i, cf.spec.gain, cf.spec.offset, self._bound[j],
                            self._saturation[j] is not None or cf.spec.full_scale > 0.0)
                           for j, (i, cf) in enumerate(zip(
                               (i for i, f in enumerate(self.layout.fields) if f.name == "channel"), self.channels)))
        unknown = [f for f in self.feeds if f not in row_fields]
        if unknown:
            raise ValueError(f"link channels feed {', '.join(unknown)}: not fields of the measurement of a "
                             f"{n_dofs}-DOF specimen ({', '.join(row_fields)})")
        self._row_index = tuple(row_fields.index(f) for f in self.feeds)
        self._row_fields = row_fields
        self._words = {name: self.layout.index(name) for name in ("magic", "version", "step", "command_step", "status")}
        self._magic = self.layout.fields[self._words["magic"]].spec.value if self._words["magic"] >= 0 else None
        self._version = self.layout.fields[self._words["version"]].spec.value if self._words["version"] >= 0 else None
        step = self.layout.fields[self._words["step"]].spec
        lo, hi = integer_range(step.type)
        self._step_modulus = hi - lo + 1
        self.raw = [0.0] * len(self.channels)
        self.physical = [0.0] * len(self.channels)
        self.step = self.command_step = self.status = -1
        self.bad_channel = -1

    @staticmethod
    def _raw_limits(cf: CompiledField):
        """(lowest, highest) raw value that means saturated, or None (a float channel without full_scale)."""
        f = cf.spec
        if f.full_scale > 0.0:
            return None  # judged on the physical value
        if cf.integer:
            return integer_range(f.type)
        return None

    def unwrap_step(self, raw: int, expected: int) -> int:
        """The full step of a step word of limited range, taken nearest to ``expected``."""
        m = self._step_modulus
        return expected + ((raw - expected + m // 2) % m) - m // 2

    def decode(self, data, nbytes: int | None = None) -> Check:
        """Check a received datagram (``data[:nbytes]``); fill :attr:`raw`, :attr:`physical` and the words."""
        n = len(data) if nbytes is None else nbytes
        self.bad_channel = -1
        if n != self.size:
            return Check.LENGTH
        values = self.layout.unpack(data)
        w = self._words
        if self._magic is not None and values[w["magic"]] != self._magic:
            return Check.MAGIC
        if self._version is not None and values[w["version"]] != self._version:
            return Check.VERSION
        self.step = values[w["step"]]
        self.command_step = values[w["command_step"]] if w["command_step"] >= 0 else -1
        self.status = values[w["status"]] if w["status"] >= 0 else 0
        result = Check.OK
        raw, phys = self.raw, self.physical
        j = 0
        for i, gain, offset, bound, saturable in self._plan:
            r = values[i]
            x = gain * r + offset
            raw[j] = r
            phys[j] = x
            if result is Check.OK:
                if not abs(x) <= bound:  # NaN and inf too
                    result = Check.OUT_OF_RANGE if math.isfinite(x) else Check.NOT_FINITE
                    self.bad_channel = j
                elif saturable and self._is_saturated(j, r, x):
                    result, self.bad_channel = Check.SATURATED, j
            j += 1
        return result

    def _is_saturated(self, j: int, raw, x: float) -> bool:
        limits = self._saturation[j]
        if limits is not None:
            return raw <= limits[0] or raw >= limits[1]
        full = self.channels[j].spec.full_scale
        return full > 0.0 and abs(x) >= full

    def shear_plan(self, weights) -> tuple[tuple[int, float], ...] | None:
        """(channel, weight) pairs that sum the base shear from the channels, or None if one is missing.

        ``weights``: the base shear per unit of [a_table, a_1..a_N] (m_i on a_i when every DOF has
        an accelerometer; with the others interpolated, :func:`rtdsst.loop.load_estimate.interpolation`).
        """
        plan = []
        for field_name, w in zip(self._row_fields[: 1 + self.row.n_dofs], weights):
            if w == 0.0:
                continue
            if field_name not in self.feeds:
                return None
            plan.append((self.feeds.index(field_name), float(w)))
        return tuple(plan)

    def write_row(self, row, shear=None) -> None:
        """Write the decoded channels into a measurement row (the fields the channels feed; the base
        shear from the ``shear`` plan of :meth:`shear_plan` when given)."""
        phys = self.physical
        for i, x in zip(self._row_index, phys):
            row[i] = x
        if shear is not None:
            total = 0.0
            for j, w in shear:
                total += w * phys[j]
            row[self.row.base_shear] = total


def channel_bounds(safety, n_dofs: int = wire.PAPER_DOFS) -> dict:
    """Divergence bound of every measurement field from its unit (``safety.max_acceleration`` and
    ``max_displacement``, as :func:`rtdsst.safety.divergence.row_bounds`)."""
    from rtdsst.safety.divergence import row_bounds

    layout = wire.measurement_layout(n_dofs)
    return dict(zip(layout.field_names, row_bounds(layout, safety)))


def empty_row(n_dofs: int = wire.PAPER_DOFS) -> np.ndarray:
    """A measurement row (wire layout of a specimen of ``n_dofs`` DOFs) of zeros."""
    return np.zeros(wire.measurement_row(n_dofs).size)
