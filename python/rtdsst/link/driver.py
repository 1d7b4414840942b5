"""A plain driver loop over a :class:`TableLink` (no Zenoh): a command sequence in, a recording out.

Used for the table's identification sweep and the dry run before the link node runs
a test, and by the tests against the reference controller. The recording
(:class:`LinkRecord`, ``link.npz`` + ``link.json`` in a run directory) is what
``rtdsst study identify --from RUN_DIR`` reads.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rtdsst.bridge import wire
from rtdsst.errors import OutputError, RtdsstError

RECORD_ARRAYS = "link.npz"
RECORD_INFO = "link.json"


@dataclass
class LinkRecord:
    """What a driver loop sent and received, step by step.

    Attributes
    ----------
    dt : float
        Sample time [s].
    drive : ndarray (n,)
        The drive asked for at each step [m/s^2].
    command : ndarray (n,)
        The acceleration sent (after the governor; 0 in a dry run) [m/s^2].
    measurement : ndarray (n, 16)
        The measurement row of each step (wire layout); NaN where no sample came (held).
    counters : dict
        The link's counters at the end.
    fault : str
        The fault that ended the loop early ('' if none).
    info : dict
        Anything else worth keeping (clock, armed, layouts, the controller's address).
    """

    dt: float
    drive: np.ndarray
    command: np.ndarray
    measurement: np.ndarray
    counters: dict = field(default_factory=dict)
    fault: str = ""
    info: dict = field(default_factory=dict)

    @property
    def steps(self) -> int:
        return int(self.drive.shape[0])

    @property
    def received(self) -> np.ndarray:
        """True where the step's sample came in time."""
        return np.isfinite(self.measurement[:, 0])

    def column(self, name: str) -> np.ndarray:
        """One measurement field over the steps (NaN where held)."""
        return self.measurement[:, self.layout.index(name)]

    @property
    def layout(self) -> wire.Layout:
        """The measurement layout of the rows (sized by the specimen's DOFs)."""
        return wire.measurement_layout(wire.measurement_dofs(self.measurement.shape[1]))

    def save(self, run_dir: str | Path) -> Path:
        """Write ``link.npz`` and ``link.json`` into ``run_dir`` (created); return the directory."""
        run_dir = Path(run_dir)
        try:
            run_dir.mkdir(parents=True, exist_ok=True)
            np.savez(run_dir / RECORD_ARRAYS, dt=self.dt, drive=self.drive, command=self.command,
                     measurement=self.measurement)
            info = dict(self.info, dt=self.dt, steps=self.steps, counters=self.counters, fault=self.fault,
                        measurement_fields=list(self.layout.field_names))
            (run_dir / RECORD_INFO).write_text(json.dumps(info, indent=2, default=str) + "\n", encoding="utf-8")
        except OSError as exc:
            raise OutputError(f"{run_dir}: cannot write the link recording ({exc})") from None
        return run_dir

    @classmethod
    def load(cls, run_dir: str | Path) -> LinkRecord:
        """Read a recording written by :meth:`save`."""
        run_dir = Path(run_dir)
        arrays, info_path = run_dir / RECORD_ARRAYS, run_dir / RECORD_INFO
        if not arrays.is_file():
            raise RtdsstError(f"{run_dir}: no {RECORD_ARRAYS} (a recording of the link's driver loop)")
        try:
            with np.load(arrays) as data:
                dt, drive, command, measurement = (float(data["dt"]), data["drive"], data["command"],
                                                   data["measurement"])
            info = json.loads(info_path.read_text(encoding="utf-8")) if info_path.is_file() else {}
        except (OSError, KeyError, ValueError) as exc:
            raise RtdsstError(f"{run_dir}: the link recording cannot be read ({exc})") from None
        return cls(dt, drive, command, measurement, info.pop("counters", {}), info.pop("fault", ""), info)


def drive_link(link, drives, *, on_step=None, pace: bool = True, timeout: float | None = None,
               guard=None) -> LinkRecord:
    """Run ``drives`` (one per step) through an open link in its clock mode; return the recording.

    rtdsst clock: the loop paces itself (absolute deadlines, :class:`rtdsst.rt.clock.Pacer`)
    and gives each sample ``reply_window`` of a period from its command's send; controller clock: each sample
    paces the next command. A fault (:class:`rtdsst.safety.faults.Fault`: the link's, or
    the guard's) ends the loop: the recording keeps the steps done and names the fault
    (nothing is raised).

    Parameters
    ----------
    link : TableLink
        Opened (:meth:`UdpLink.open`).
    drives : array_like
        Drive per step [m/s^2].
    on_step : callable, optional
        ``on_step(k, row_or_None)`` after each exchange (the sensor check uses it).
    pace : bool
        rtdsst clock: False sends each command as soon as the last sample came (lockstep,
        as fast as the controller answers: a record that does not depend on the host's load).
    timeout : float, optional
        With ``pace = False``: how long each sample may take [s] (default: the reply window).
    guard : TableGuard, optional
        Checks each step as the link node does (:meth:`rtdsst.safety.guard.TableGuard.check`:
        limits counted by kind, abort with ``limits.on_limit = "abort"``, the force
        interlock, divergence); its counts join the recording's counters. None: no checks.
    """
    from rtdsst.rt.clock import Pacer
    from rtdsst.safety.faults import Fault

    drives = np.asarray(drives, dtype=float)
    n = drives.size
    rows = np.full((n, link.row.size), math.nan)
    command = np.zeros(n)
    period = link.period_ns
    paced = pace and not link.controller_clock
    pacer = Pacer(period, time.monotonic_ns() - period, wait="sleep") if paced else None
    wait_ns = None if timeout is None or link.controller_clock else int(timeout * 1e9)
    fault = ""
    k = 0
    try:
        for k in range(n):
            if pacer is not None:
                pacer.wait_next()
            # the reply window counts from the send: a late wake-up of this loop is not the controller's lateness
            deadline = None if wait_ns is None else time.monotonic_ns() + wait_ns
            row = link.exchange(k, float(drives[k]), deadline)
            command[k] = link.shaper.acceleration if link.armed else 0.0
            if guard is not None:
                guard.check(k, link.shaper.requested, link.shaper.acceleration, link.row)
            if row is not None:
                rows[k] = row
            if on_step is not None:
                on_step(k, row)
        k = n
    except Fault as exc:
        fault = exc.describe()
    info = dict(clock=link.spec.clock, armed=link.armed, controller=link.peer, steps_done=k)
    counters = link.counters.as_dict() | (guard.counts() if guard is not None else {})
    return LinkRecord(link.dt, drives[:k].copy(), command[:k], rows[:k], counters, fault, info)
