"""No compensation: the table is driven with the reference itself."""

from __future__ import annotations

from rtdsst.compensation.base import Compensator, finite_or_zero


class NoCompensation(Compensator):
    """command = reference (the baseline the other methods are measured against)."""

    name = "none"

    def __init__(self, dt: float) -> None:
        super().__init__(dt)
        self.params = None

    def reset(self) -> None:
        pass

    def step(self, reference: float, measured: float) -> float:
        return finite_or_zero(reference)
