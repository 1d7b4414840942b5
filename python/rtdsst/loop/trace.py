"""The time histories of one loop run, in wire field order, saved as .npz.

The file holds ``dt`` and one (n, fields) array per channel, with the names and SI
units of its columns beside it: ``measurement_fields`` and ``measurement_units`` name
the columns of ``measurement`` (``np.load("trace.npz")["measurement_fields"]``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rtdsst.bridge import wire
from rtdsst.errors import OutputError


@dataclass(frozen=True)
class LoopTrace:
    """Rows k = 0..n-1 of each channel; columns are the wire layout's fields.

    Attributes
    ----------
    dt : float
        Sample time [s].
    reference, command, measurement : ndarray
        Shapes (n, 7), (n, 4), (n, 2 N + 6) for a specimen of N DOFs: see
        :mod:`rtdsst.bridge.wire` for fields and units.
    """

    dt: float
    reference: np.ndarray
    command: np.ndarray
    measurement: np.ndarray

    @property
    def n_steps(self) -> int:
        return int(self.reference.shape[0])

    @property
    def time(self) -> np.ndarray:
        """Sample times k dt [s]."""
        return np.arange(self.n_steps) * self.dt

    @property
    def n_dofs(self) -> int:
        """The specimen's DOFs (from the measurement's width)."""
        return wire.measurement_dofs(self.measurement.shape[1])

    def layout(self, channel: str) -> wire.Layout:
        """The wire layout of a channel's rows (the measurement's sized by its specimen)."""
        return wire.run_layouts(self.n_dofs).channels[channel].layout

    def column(self, channel: str, field: str) -> np.ndarray:
        """One field over time, e.g. ``column("measurement", "a5")``."""
        return getattr(self, channel)[:, self.layout(channel).index(field)]

    def save(self, path: str | Path) -> Path:
        path = Path(path)
        names = {}
        for channel in ("reference", "command", "measurement"):
            fields = self.layout(channel).fields
            names[f"{channel}_fields"] = np.array([f.name for f in fields])
            names[f"{channel}_units"] = np.array([f.unit for f in fields])
        try:
            np.savez(path, dt=self.dt, reference=self.reference, command=self.command, measurement=self.measurement,
                     **names)
        except OSError as exc:
            raise OutputError(f"{path}: cannot write the loop trace ({exc})") from None
        return path

    @classmethod
    def load(cls, path: str | Path) -> LoopTrace:
        with np.load(Path(path)) as data:
            return cls(float(data["dt"]), data["reference"], data["command"], data["measurement"])
