"""The nominal table G(s) of the config, discretised exactly (ZOH) as a stepping block."""

from __future__ import annotations

import numpy as np

from rtdsst.table.discrete import ZohBlock
from rtdsst.table.model import TableModel


class NominalTable:
    """The nominal shaking-table model: ``step(u) -> y`` with u, y accelerations [m/s^2].

    ``step(u)`` holds the command u over one sample and returns the table acceleration at
    the end of that sample (exact ZOH discretisation of a balanced realisation of G).

    Parameters
    ----------
    spec : TableSpec or TableModel
        A :class:`rtdsst.config.schema.TableSpec` or a :class:`TableModel`.
    dt : float
        Control sample time [s].
    state_gains : array_like, optional
        Rows G whose products with the model's advanced state are wanted after every
        step (``block.state_outputs``; see :class:`ZohBlock`).
    """

    def __init__(self, spec, dt: float, state_gains=None) -> None:
        self.model = spec if isinstance(spec, TableModel) else TableModel.from_spec(spec)
        self.dt = float(dt)
        self._block = ZohBlock(*self.model.state_space(), self.dt, state_gains=state_gains)

    # continuous-model facts, forwarded
    @property
    def poles(self) -> np.ndarray:
        return self.model.poles

    @property
    def dc_gain(self) -> float:
        return self.model.dc_gain

    def frequency_response(self, frequencies) -> np.ndarray:
        """Continuous G(j 2 pi f), f in Hz."""
        return self.model.frequency_response(frequencies)

    @property
    def block(self) -> ZohBlock:
        """The discrete state-space block (Phi, Gamma, C and the state)."""
        return self._block

    def reset(self) -> None:
        self._block.reset()

    def step(self, u: float) -> float:
        return self._block.step(u)
