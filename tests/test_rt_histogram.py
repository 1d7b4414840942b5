"""The log-linear latency histogram against numpy's exact percentiles."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from rtdsst.rt.histogram import N_BINS, LatencyHistogram, bin_edges, bin_index


@given(st.integers(min_value=0, max_value=2**40))
def test_every_value_lies_in_its_bin_and_bins_are_narrow(v):
    i = bin_index(v)
    assert 0 <= i < N_BINS
    lo, hi = bin_edges(i)
    assert lo <= v < hi
    assert hi - lo <= max(1, lo // 16)


def test_bins_tile_the_line_without_gaps():
    for i in range(N_BINS - 1):
        assert bin_edges(i)[1] == bin_edges(i + 1)[0]


@pytest.mark.parametrize("seed", [0, 1])
def test_percentiles_bracket_the_exact_nearest_rank_values(seed):
    rng = np.random.default_rng(seed)
    values = np.concatenate([rng.lognormal(np.log(60e3), 0.5, 5000), rng.uniform(1e6, 7e7, 20)]).astype(np.int64)
    h = LatencyHistogram()
    h.record_many(values)
    for q in (50, 90, 99, 99.9, 100):
        exact = int(np.percentile(values, q, method="inverted_cdf"))
        got = h.percentile(q)
        assert exact <= got <= exact + max(1, exact // 16)
    assert h.max_ns == values.max() and h.min_ns == values.min()
    assert h.mean_ns() == pytest.approx(values.mean())


def test_merge_equals_recording_everything_in_one():
    rng = np.random.default_rng(5)
    a, b = rng.integers(0, 10**7, 300), rng.integers(0, 10**5, 200)
    one, two, both = LatencyHistogram(), LatencyHistogram(), LatencyHistogram()
    one.record_many(a)
    two.record_many(b)
    both.record_many(np.concatenate([a, b]))
    one.merge(two)
    assert one.nonzero_bins() == both.nonzero_bins()
    assert (one.count, one.max_ns, one.min_ns) == (both.count, both.max_ns, both.min_ns)


def test_empty_and_reset():
    h = LatencyHistogram()
    assert h.percentile(99) == 0 and h.summary_us()["count"] == 0
    h.record(-5)  # negative lateness counts as zero
    assert h.max_ns == 0 and h.count == 1
    h.reset()
    assert h.count == 0 and h.nonzero_bins() == []
    with pytest.raises(ValueError, match="percentile"):
        h.percentile(101)
