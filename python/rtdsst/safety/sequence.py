"""Step-number bookkeeping of one input: gaps (lost), duplicates and out-of-order, counted."""

from __future__ import annotations

from enum import Enum

#: Most skipped steps remembered to tell a late one from a duplicate (beyond: counted as duplicates).
MAX_MISSING = 100_000


class Arrival(Enum):
    """What a received step is, relative to the expected one."""

    EXPECTED = "expected"
    DUPLICATE = "duplicate"  # a step already received again
    OLD = "out_of_order"  # a step older than the newest received, not seen before
    GAP = "gap"  # newer than expected: the steps in between are lost


class SequenceCounter:
    """Classify the steps of one channel as they arrive; never lets an old one through.

    ``classify(step)`` returns an :class:`Arrival`; counters ``duplicates``,
    ``out_of_order`` and ``lost`` (steps skipped by a gap) accumulate.
    """

    def __init__(self) -> None:
        self.expected = 0  # next step the consumer wants
        self.newest = -1  # newest step seen
        self._missing: set[int] = set()  # steps skipped by gaps (bounded: see MAX_MISSING)
        self.duplicates = 0
        self.out_of_order = 0
        self.lost = 0

    def classify(self, step: int) -> Arrival:
        step = int(step)
        if step > self.newest:
            kind = Arrival.EXPECTED if step == self.newest + 1 else Arrival.GAP
            if kind is Arrival.GAP:
                self.lost += step - self.newest - 1
                if len(self._missing) + step - self.newest <= MAX_MISSING:
                    self._missing.update(range(self.newest + 1, step))
            self.newest = step
            return kind
        if step in self._missing:
            # skipped by a gap and counted lost: it arrives late, out of order (still never used)
            self._missing.discard(step)
            self.out_of_order += 1
            return Arrival.OLD
        self.duplicates += 1
        return Arrival.DUPLICATE

    def counts(self) -> dict:
        return dict(duplicates=self.duplicates, out_of_order=self.out_of_order, lost=self.lost)
