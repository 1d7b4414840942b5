"""bench/live_cost.py's arithmetic: the live arm's late fraction against the recorder arm's, in percentage points."""

from __future__ import annotations

from _bench import load_bench


def _bench():
    return load_bench("live_cost")


def _run(arm, late, steps=1000, every=True):
    run = dict(arm=arm, exit_code=0, late=late, steps=steps, n_steps=steps, late_fraction=late / steps, complete=True)
    if arm == "live":
        run["every_channel"] = every
    return run


def test_the_live_arm_is_compared_by_its_median_late_fraction_in_points():
    bench = _bench()
    runs = [_run("recorder", 10), _run("live", 40), _run("recorder", 2), _run("live", 30), _run("recorder", 6),
            _run("live", 500, every=False)]
    rows = bench.per_arm(runs)
    assert rows["recorder"]["late_fraction_median"] == 0.006  # medians 6 and 40 of 1000, not the means
    assert rows["live"]["late_fraction_median"] == 0.04
    assert rows["live"]["late_pp_over_recorder"] == 3.4
    assert rows["live"]["every_channel"] == "2/3"
    table = bench.markdown(rows)
    assert "| live | 3/3 | 4.00 % | 3.4 | 2/3 |" in table
