"""The Pacer's deadlines, lateness accounting and overrun rule, on an injected fake clock."""

from __future__ import annotations

import pytest

from rtdsst.rt.clock import Pacer

T = 1_000_000  # 1 kHz period [ns]


class FakeClock:
    """A clock that only moves when slept on, spun on, or told to (the loop's 'work')."""

    def __init__(self, start: int = 5_000_000_000, wake_delays=(), tick: int = 0):
        self.now = start
        self.wake_delays = list(wake_delays)  # extra delay after each sleep (scheduler latency)
        self.tick = tick  # advance per clock read (for spinning)
        self.sleeps: list[int] = []

    def __call__(self) -> int:
        self.now += self.tick
        return self.now

    def sleep_until(self, deadline: int) -> None:
        self.sleeps.append(deadline)
        delay = self.wake_delays.pop(0) if self.wake_delays else 0
        self.now = max(self.now, deadline) + delay

    def work(self, ns: int) -> None:
        self.now += ns


def make(clock: FakeClock, wait: str = "sleep", **kw) -> Pacer:
    return Pacer(T, t0_ns=clock.now, wait=wait, clock=clock, sleep_until=clock.sleep_until, **kw)


def test_on_time_steps_follow_the_absolute_grid():
    clock = FakeClock()
    t0 = clock.now
    pacer = make(clock)
    for k in range(1, 6):
        clock.work(300_000)  # work shorter than a period never shifts the grid
        assert pacer.wait_next() == 0
        assert clock.now == t0 + k * T
    assert clock.sleeps == [t0 + k * T for k in range(1, 6)]
    assert (pacer.steps, pacer.late, pacer.overruns, pacer.skipped) == (5, 0, 0, 0)


def test_lateness_is_returned_and_late_steps_use_the_fraction():
    delays = [0, 50_000, 150_000, 99_999, 100_001]
    clock = FakeClock(wake_delays=delays)
    pacer = make(clock, late_fraction=0.1)  # late: > 100 us
    got = [pacer.wait_next() for _ in delays]
    assert got == delays
    assert pacer.late == 2
    assert pacer.overruns == 0
    assert pacer.histogram.count == 5
    assert pacer.histogram.max_ns == 150_000


def test_overrun_skips_passed_grid_points_and_does_not_burst():
    clock = FakeClock()
    t0 = clock.now
    pacer = make(clock)
    pacer.wait_next()  # deadline t0 + T, on time
    clock.work(int(3.5 * T))  # a stall: now = t0 + 4.5 T
    lateness = pacer.wait_next()  # aimed at t0 + 2T
    assert lateness == int(2.5 * T)
    assert pacer.overruns == 1
    assert pacer.skipped == 2  # grid points t0 + 3T and t0 + 4T are lost
    assert pacer.next_deadline_ns == t0 + 5 * T  # first grid point after the wake-up
    wakes = []
    for _ in range(4):
        pacer.wait_next()
        wakes.append(clock.now)
    assert wakes == [t0 + k * T for k in range(5, 9)]
    assert pacer.overruns == 1 and pacer.steps == 6


def test_exactly_one_period_late_is_an_overrun():
    clock = FakeClock(wake_delays=[T])
    pacer = make(clock)
    assert pacer.wait_next() == T
    assert (pacer.overruns, pacer.skipped) == (1, 1)


def test_never_more_than_one_step_per_grid_slot_under_random_stalls():
    import random

    rng = random.Random(3)
    clock = FakeClock(wake_delays=[rng.choice([0, 0, 0, 20_000, 700_000, 2_300_000]) for _ in range(300)])
    t0 = clock.now
    pacer = make(clock)
    slots = []
    for _ in range(300):
        clock.work(rng.randrange(0, 2 * T))
        pacer.wait_next()
        slots.append((clock.now - t0) // T)
    assert len(slots) == len(set(slots))  # one step per slot at most: no catch-up burst
    assert pacer.steps + pacer.skipped <= slots[-1]  # every slot is a step or counted as skipped
    assert (pacer.next_deadline_ns - t0) % T == 0  # still on the original grid


def test_block_mode_does_not_wait_and_reports_early_steps_as_negative():
    clock = FakeClock()
    pacer = Pacer(T, t0_ns=clock.now, wait="block", clock=clock)
    clock.work(400_000)
    assert pacer.wait_next() == -600_000
    assert clock.sleeps == []
    assert pacer.histogram.max_ns == 0


def test_account_counts_against_a_given_deadline_and_keeps_no_grid():
    """A follower (the sample-clock emulator) is judged on the leader's deadlines."""
    clock = FakeClock()
    pacer = Pacer(T, t0_ns=clock.now, wait="block", clock=clock)
    grid = pacer.next_deadline_ns
    d = clock.now + 7 * T
    clock.now = d - 300_000
    assert pacer.account(d) == -300_000  # early: neither late nor an overrun
    clock.now = d + 150_000
    assert pacer.account(d) == 150_000  # 15 % of a period: late
    clock.now = d + 2 * T + 1
    assert pacer.account(d) == 2 * T + 1  # an overrun
    assert (pacer.steps, pacer.late, pacer.overruns, pacer.skipped) == (3, 2, 1, 0)
    assert pacer.next_deadline_ns == grid and clock.sleeps == []  # no grid of its own moved


def test_spin_stops_at_the_first_reading_past_the_deadline():
    clock = FakeClock(tick=7)
    start = clock.now
    pacer = Pacer(T, t0_ns=start, wait="spin", clock=clock)
    lateness = pacer.wait_next()
    assert 0 <= lateness < 7
    assert clock.sleeps == []


def test_hybrid_sleeps_until_the_spin_margin_then_spins():
    clock = FakeClock(tick=3)
    start = clock.now
    pacer = Pacer(T, t0_ns=start, wait="hybrid", spin_ns=50_000, clock=clock, sleep_until=clock.sleep_until)
    lateness = pacer.wait_next()
    assert clock.sleeps == [start + T - 50_000]
    assert 0 <= lateness < 3


@pytest.mark.parametrize(
    "kwargs, word",
    [({"period_ns": 0}, "period_ns"), ({"period_ns": T, "wait": "nap"}, "wait"),
     ({"period_ns": T, "late_fraction": 0.0}, "late_fraction")],
)
def test_bad_arguments_name_the_argument(kwargs, word):
    with pytest.raises(ValueError, match=word):
        Pacer(**kwargs)


def test_a_fake_clock_needs_a_fake_sleeper():
    with pytest.raises(ValueError, match="sleep_until"):
        Pacer(T, wait="sleep", clock=FakeClock())


def test_stats_are_consistent_with_the_counters():
    clock = FakeClock(wake_delays=[0, 200_000, 0, 3 * T])
    pacer = make(clock)
    for _ in range(4):
        pacer.wait_next()
    s = pacer.stats()
    assert s["steps"] == 4 and s["late"] == 2 and s["overruns"] == 1 and s["skipped"] == 3
    assert s["late_fraction"] == pytest.approx(0.5)
    assert s["lateness_us"]["max"] == pytest.approx(3000.0)


def test_epoch_instant_maps_onto_the_monotonic_clock(monkeypatch):
    import time

    from rtdsst.rt import clock as clock_module

    # fake clocks: epoch 1.7e18 ns while the monotonic clock reads 1234 s
    monkeypatch.setattr(time, "time_ns", lambda: 1_700_000_000_000_000_000)
    monkeypatch.setattr(time, "monotonic_ns", lambda: 1_234_000_000_000)
    t_start = 1_700_000_000_000_000_000 + 2_000_000_000  # START two seconds from "now"
    assert clock_module.epoch_to_monotonic_ns(t_start) == 1_234_000_000_000 + 2_000_000_000


@pytest.mark.parametrize("policy, wait", [("fifo", "hybrid"), ("rr", "hybrid"), ("other", "sleep"),
                                          ("batch", "sleep")])
def test_pacer_wait_follows_the_applied_policy(policy, wait):
    from rtdsst.rt import pacer_wait_for

    assert pacer_wait_for(policy) == wait


def test_slack_is_the_time_left_before_the_next_deadline_on_the_grid():
    clock = FakeClock()
    pacer = make(clock)
    clock.work(300_000)
    assert pacer.slack_ns() == T - 300_000
    pacer.wait_next()
    clock.work(1_250_000)  # a quarter period past the next deadline: negative
    assert pacer.slack_ns() == -250_000
    pacer.wait_next()  # late (not an overrun): the deadline after it stays on the grid
    assert pacer.slack_ns() == 750_000
