"""A fixed-size log-linear latency histogram (HDR style) for per-step timing.

Values are non-negative integers in nanoseconds. Values below 16 ns get one bin
each; above, every power of two is split into 16 equal bins, so a bin's width is
at most 1/16 of its lower edge (relative resolution 6.25 %) from 16 ns up to
about 2^41 ns (36 min). All bins are allocated once: recording a value is an
index computation and one increment, with no allocation that grows with the
number of steps.
"""

from __future__ import annotations

import math

_SUB_BITS = 4
_SUB = 1 << _SUB_BITS  # bins per octave
_MAX_SHIFT = 37
N_BINS = (_MAX_SHIFT + 2) * _SUB

__all__ = ["LatencyHistogram", "N_BINS", "bin_edges", "bin_index"]


def bin_index(value_ns: int) -> int:
    """Index of the bin holding ``value_ns``.

    Parameters
    ----------
    value_ns : int
        A latency [ns] (negative values count as 0).

    Returns
    -------
    int
        The bin, 0 to ``N_BINS - 1`` (the last holds every larger value).
    """
    if value_ns < _SUB:
        return value_ns if value_ns > 0 else 0
    shift = value_ns.bit_length() - _SUB_BITS - 1
    if shift > _MAX_SHIFT:
        return N_BINS - 1
    return (shift + 1) * _SUB + (value_ns >> shift) - _SUB


def bin_edges(index: int) -> tuple[int, int]:
    """Lower (inclusive) and upper (exclusive) edge of bin ``index`` [ns].

    Parameters
    ----------
    index : int
        A bin index, 0 to ``N_BINS - 1``.

    Returns
    -------
    int
        Lower edge, inclusive [ns].
    int
        Upper edge, exclusive [ns].
    """
    if index < _SUB:
        return index, index + 1
    shift = index // _SUB - 1
    lower = (_SUB + index % _SUB) << shift
    return lower, lower + (1 << shift)


class LatencyHistogram:
    """Counts of latencies [ns] in preallocated log-linear bins, with exact count, sum, min and max."""

    __slots__ = ("_bins", "count", "total_ns", "min_ns", "max_ns")

    def __init__(self) -> None:
        self._bins = [0] * N_BINS
        self.reset()

    def reset(self) -> None:
        """Forget every recorded value (keeps the allocated bins)."""
        for i in range(N_BINS):
            self._bins[i] = 0
        self.count = 0
        self.total_ns = 0
        self.min_ns = 0
        self.max_ns = 0

    def record(self, value_ns: int) -> None:
        """Add one value [ns]; negative values are recorded as 0."""
        if value_ns < 0:
            value_ns = 0
        self._bins[bin_index(value_ns)] += 1
        if self.count == 0 or value_ns < self.min_ns:
            self.min_ns = value_ns
        if value_ns > self.max_ns:
            self.max_ns = value_ns
        self.count += 1
        self.total_ns += value_ns

    def record_many(self, values_ns) -> None:
        """Add every value of an iterable [ns]."""
        for v in values_ns:
            self.record(int(v))

    def merge(self, other: LatencyHistogram) -> None:
        """Add the counts of ``other`` to this histogram."""
        if other.count == 0:
            return
        for i, c in enumerate(other._bins):
            if c:
                self._bins[i] += c
        self.min_ns = other.min_ns if self.count == 0 else min(self.min_ns, other.min_ns)
        self.max_ns = max(self.max_ns, other.max_ns)
        self.count += other.count
        self.total_ns += other.total_ns

    def percentile(self, q: float) -> int:
        """Value [ns] at or below which ``q`` percent of the recorded values lie.

        Returns the upper edge of the bin where the cumulative count reaches q %
        (a conservative estimate, at most one bin width above the true value),
        clipped to the exact maximum. 0 when nothing was recorded.
        """
        if not 0.0 <= q <= 100.0:
            raise ValueError(f"percentile q: found {q}; expected 0..100")
        if self.count == 0:
            return 0
        rank = max(1, math.ceil(q * self.count / 100.0 - 1e-9))
        seen = 0
        for i, c in enumerate(self._bins):
            seen += c
            if seen >= rank:
                return min(bin_edges(i)[1] - 1, self.max_ns)
        return self.max_ns

    def mean_ns(self) -> float:
        """Mean of the recorded values [ns] (exact); 0 when empty."""
        return self.total_ns / self.count if self.count else 0.0

    def summary_us(self, quantiles=(50.0, 90.0, 99.0, 99.9)) -> dict:
        """Count, percentiles and max in microseconds, for tables and JSON."""
        out = {"count": self.count}
        for q in quantiles:
            out[f"p{q:g}"] = self.percentile(q) / 1e3
        out["max"] = self.max_ns / 1e3
        out["mean"] = self.mean_ns() / 1e3
        return out

    def nonzero_bins(self) -> list[tuple[int, int, int]]:
        """``(lower_ns, upper_ns, count)`` of every non-empty bin, for export."""
        return [(*bin_edges(i), c) for i, c in enumerate(self._bins) if c]
