"""Export a run's recording to MATLAB (.mat), HDF5 (.h5) or CSV, for the lab's own tools.

Every topic of ``run.mcap`` becomes one group of named channels (``rtdsst export``):

==================  ==========================================================
group               topic
==================  ==========================================================
``reference``       ``soil/reference`` (the soil's output at every step)
``command``         ``table/command`` (the compensator's drive)
``measurement``     ``table/measurement`` (table and specimen response)
``ramp``            ``table/ramp`` (the emulator's ramp to rest after a fault)
``control``         ``control`` (START / STOP from rtdsst-up)
``abort``           ``abort`` (fault announcements)
``status_<node>``   ``node/<node>/status`` (each process's heartbeat)
==================  ==========================================================

Each group holds ``step`` (control step), ``time`` (the sample time k dt [s]),
``send_time_ns`` and ``receive_time_ns`` (wall clocks of the sender and the
recorder [ns]) and one column per field of its wire layout, in SI units; the units
and the field descriptions go with them. The run's metadata (``dt``, run id, start
time, host, command line, versions, the test description as JSON) is stored too.

* **.mat** (MATLAB 5 format, ``scipy.io.savemat``): ``S = load('run.mat')`` gives
  ``S.measurement.a5``, ``S.units.measurement.a5``, ``S.dt``, ``S.meta.config_json``
  and ``S.channels`` (every ``group.field`` name).
* **.h5** (``h5py``): one HDF5 group per topic group, one dataset per channel with
  attributes ``unit`` and ``description``; the metadata as root attributes.
* **CSV**: a folder with ``<group>.csv`` (header ``name [unit]``), ``events.csv``
  and ``metadata.json``.

numpy, scipy and h5py are imported when a run is exported, not with this module, so
that ``rtdsst export --help`` stays fast.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

from rtdsst.bridge import wire
from rtdsst.errors import OutputError, RtdsstError

FORMATS = ("mat", "hdf5", "csv")
#: Default file name in the run directory for each format.
DEFAULT_NAMES = {"mat": "run.mat", "hdf5": "run.h5", "csv": "run-csv"}
#: Columns every group has before its fields: name -> (unit, description).
HEADER_COLUMNS = {
    "step": ("", "control step k"),
    "time": ("s", "sample time k dt of the message"),
    "send_time_ns": ("ns", "sender's wall clock when it was sent"),
    "receive_time_ns": ("ns", "recorder's wall clock when it was received (the MCAP log time)"),
}


class ExportError(RtdsstError, ValueError):
    """A run cannot be exported (unreadable recording, bad output)."""


@dataclass(frozen=True)
class Group:
    """One topic's channels: name -> values, with units and descriptions."""

    name: str
    topic: str
    layout: str
    columns: dict
    units: dict
    descriptions: dict


@dataclass(frozen=True)
class RunExport:
    """Everything an export writes, read once from the recording."""

    dt: float
    groups: tuple[Group, ...]
    events: dict
    metadata: dict = field(default_factory=dict)

    @property
    def channels(self) -> list[str]:
        """Every ``group.column`` name."""
        return [f"{g.name}.{c}" for g in self.groups for c in g.columns]


def collect(run_dir) -> RunExport:
    """Read ``RUN_DIR/run.mcap`` into named groups (see the module notes)."""
    import numpy as np

    from rtdsst.recording import read_run
    from rtdsst.recording.metadata import CONFIG_RECORD, LAYOUTS_RECORD, RUN_RECORD, VERSIONS_RECORD

    run_dir = Path(run_dir)
    path = run_dir / "run.mcap" if run_dir.is_dir() else run_dir
    if not path.is_file():
        raise ExportError(f"{run_dir}: no run.mcap here; expected a run directory written by rtdsst-up")
    try:
        recording = read_run(path)
    except RtdsstError as exc:
        raise ExportError(str(exc)) from None
    config = json.loads(recording.metadata.get(CONFIG_RECORD, {}).get("json", "{}") or "{}")
    rate = float(config.get("loop", {}).get("rate", 0.0) or 0.0)
    run_info = dict(recording.metadata.get(RUN_RECORD, {}))
    groups = []
    for topic in recording.topics.values():
        groups.append(_group(topic, _group_name(topic.topic, topic.layout)))
    names = [g.name for g in groups]
    duplicates = sorted({n for n in names if names.count(n) > 1})
    if duplicates:
        raise ExportError(f"{path}: several topics map to the group(s) {', '.join(duplicates)}; "
                          "expected one topic per channel")
    events = {
        "time_ns": np.array([e.time_ns for e in recording.events], dtype=np.int64),
        "step": np.array([e.step for e in recording.events], dtype=np.int64),
        "level": [e.level for e in recording.events],
        "source": [e.source for e in recording.events],
        "message": [e.message for e in recording.events],
    }
    metadata = {
        "dt": 1.0 / rate if rate else float("nan"),
        "run_file": str(path.resolve()),
        "run": run_info,
        "versions": dict(recording.metadata.get(VERSIONS_RECORD, {})),
        "config_json": recording.metadata.get(CONFIG_RECORD, {}).get("json", ""),
        "layouts_json": recording.metadata.get(LAYOUTS_RECORD, {}).get("json", ""),
        "truncated": bool(recording.truncated),
    }
    return RunExport(metadata["dt"], tuple(sorted(groups, key=lambda g: _order(g.name))), events, metadata)


def _group_name(topic: str, layout: str) -> str:
    """``reference``, ``command``, ``measurement``, ``ramp``, ``control``, ``abort`` or ``status_<node>``."""
    parts = topic.split("/")
    if layout == "status" and len(parts) >= 2:
        return f"status_{_identifier(parts[-2])}"
    for name, channel in wire.CHANNELS.items():
        tail = channel.key_template.split("{run}/", 1)[1]
        if name != "status" and (topic == tail or topic.endswith("/" + tail)):
            return name
    return _identifier("_".join(parts[2:]) or topic)


def _identifier(text: str) -> str:
    """A MATLAB/HDF5-safe name: letters, digits, underscores, starting with a letter."""
    out = "".join(c if c.isalnum() else "_" for c in text)
    return out if out[:1].isalpha() else f"x_{out}"


def _order(name: str) -> tuple[int, str]:
    known = list(wire.CHANNELS)
    return (known.index(name) if name in known else len(known), name)


def _group(topic, name: str) -> Group:
    import numpy as np

    layout = wire.ALL_LAYOUTS.get(topic.layout)
    if layout is wire.MEASUREMENT:  # sized by the run's specimen
        try:
            layout = wire.measurement_layout(wire.measurement_dofs(len(topic.fields)))
        except wire.WireError:
            layout = None
    docs = {f.name: f.doc for f in layout.fields} if layout is not None else {}
    columns = {
        "step": np.asarray(topic.steps),
        "time": np.asarray(topic.sample_time_ns, dtype=np.int64) * 1e-9,
        "send_time_ns": np.asarray(topic.send_time_ns),
        "receive_time_ns": np.asarray(topic.receive_time_ns),
    }
    units = {k: u for k, (u, _d) in HEADER_COLUMNS.items()}
    descriptions = {k: d for k, (_u, d) in HEADER_COLUMNS.items()}
    for fname, values in topic.fields.items():
        columns[fname] = np.asarray(values)
        units[fname] = topic.units.get(fname, "")
        descriptions[fname] = docs.get(fname, "")
    return Group(name, topic.topic, topic.layout, columns, units, descriptions)


# --- writers -----------------------------------------------------------------------------
@dataclass(frozen=True)
class Exported:
    """What :func:`export_run` wrote: the file (folder for csv) and every channel name in it."""

    path: Path
    channels: tuple[str, ...]


def export_run(run_dir, fmt: str, out=None) -> Exported:
    """Write the export of ``run_dir`` in ``fmt`` (``mat``, ``hdf5`` or ``csv``).

    Parameters
    ----------
    run_dir : path
        A run directory (``run.mcap``).
    fmt : str
        One of :data:`FORMATS`.
    out : path, optional
        Output file (folder for csv); default ``RUN_DIR/`` + :data:`DEFAULT_NAMES`.
    """
    if fmt not in FORMATS:
        raise ExportError(f"export format {fmt!r}; expected one of {', '.join(FORMATS)}")
    data = collect(run_dir)
    run_dir = Path(run_dir)
    target = Path(out) if out else (run_dir if run_dir.is_dir() else run_dir.parent) / DEFAULT_NAMES[fmt]
    writer = {"mat": write_mat, "hdf5": write_hdf5, "csv": write_csv}[fmt]
    try:
        return Exported(writer(data, target), tuple(data.channels))
    except OSError as exc:
        raise OutputError(f"{target}: cannot write the export ({exc.strerror or exc})") from None


def _metadata_strings(data: RunExport) -> dict:
    meta = {k: v for k, v in data.metadata["run"].items()}
    meta.update(config_json=data.metadata["config_json"], layouts_json=data.metadata["layouts_json"],
                run_file=data.metadata["run_file"], truncated=str(data.metadata["truncated"]).lower())
    return meta


def write_mat(data: RunExport, path: Path) -> Path:
    """MATLAB 5 ``.mat``: one struct per group, ``units``, ``descriptions``, ``meta``, ``dt``, ``channels``."""
    import numpy as np
    import scipy.io

    path = Path(path)
    content = {g.name: {c: _column(v) for c, v in g.columns.items()} for g in data.groups}
    content["units"] = {g.name: dict(g.units) for g in data.groups}
    content["descriptions"] = {g.name: dict(g.descriptions) for g in data.groups}
    content["topics"] = {g.name: g.topic for g in data.groups}
    content["events"] = {k: (_column(v) if isinstance(v, np.ndarray) else np.array(v, dtype=object).reshape(-1, 1))
                         for k, v in data.events.items()}
    content["meta"] = dict(_metadata_strings(data), versions=dict(data.metadata["versions"]))
    content["dt"] = data.dt
    content["channels"] = np.array(data.channels, dtype=object).reshape(-1, 1)
    for name in content:
        if name != _identifier(name) or len(name) > 63:
            raise ExportError(f"group {name!r} is not a MATLAB variable name")
    scipy.io.savemat(path, content, do_compression=True, oned_as="column")
    return path


def _column(values):
    import numpy as np

    return np.asarray(values).reshape(-1, 1)


def write_hdf5(data: RunExport, path: Path) -> Path:
    """HDF5: ``/<group>/<channel>`` datasets with ``unit`` and ``description`` attributes."""
    import h5py
    import numpy as np

    path = Path(path)
    strings = h5py.string_dtype()
    with h5py.File(path, "w") as h5:
        h5.attrs["dt"] = data.dt
        h5.attrs["dt_unit"] = "s"
        for key, value in _metadata_strings(data).items():
            h5.attrs[key] = value
        versions = h5.create_group("versions")
        for key, value in data.metadata["versions"].items():
            versions.attrs[key] = value
        for g in data.groups:
            grp = h5.create_group(g.name)
            grp.attrs["topic"] = g.topic
            grp.attrs["layout"] = g.layout
            for name, values in g.columns.items():
                ds = grp.create_dataset(name, data=values, compression="gzip")
                ds.attrs["unit"] = g.units[name]
                ds.attrs["description"] = g.descriptions[name]
        ev = h5.create_group("events")
        for key, values in data.events.items():
            arr = values if isinstance(values, np.ndarray) else np.array(values, dtype=object)
            ev.create_dataset(key, data=arr, dtype=strings if arr.dtype == object else arr.dtype)
    return path


def write_csv(data: RunExport, folder: Path) -> Path:
    """A folder of ``<group>.csv`` files (``name [unit]`` headers), ``events.csv`` and ``metadata.json``."""
    import csv

    from rtdsst.json_io import json_default

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    for g in data.groups:
        names = list(g.columns)
        header = [f"{n} [{g.units[n]}]" if g.units[n] else n for n in names]
        cols = [g.columns[n] for n in names]
        with open(folder / f"{g.name}.csv", "w", newline="", encoding="utf-8") as fh:
            writer = csv.writer(fh)
            writer.writerow(header)
            for row in zip(*cols):
                writer.writerow([_cell(v) for v in row])
    with open(folder / "events.csv", "w", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh)
        writer.writerow(list(data.events))
        writer.writerows(zip(*(list(v) for v in data.events.values())))
    meta = dict(data.metadata, config=json.loads(data.metadata["config_json"] or "{}"),
                groups={g.name: {"topic": g.topic, "file": f"{g.name}.csv",
                                 "columns": {n: {"unit": g.units[n], "description": g.descriptions[n]}
                                             for n in g.columns}} for g in data.groups})
    meta.pop("config_json")
    (folder / "metadata.json").write_text(json.dumps(meta, indent=2, default=json_default) + "\n", encoding="utf-8")
    return folder


def _cell(value) -> str:
    """Exact text of one value: integers as integers, floats with 17 significant digits."""
    import numpy as np

    if isinstance(value, (np.integer, int)):
        return str(int(value))
    return repr(float(value))
