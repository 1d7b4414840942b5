"""Sequence counting, the heartbeat watchdog, divergence checks and the command-path limits."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rtdsst.bridge import wire
from rtdsst.bridge.wire import measurement_row
from rtdsst.config import TestConfig
from rtdsst.config.schema import LimitsSpec
from rtdsst.safety import CommandLimiter, Fault, PeerWatchdog, SequenceCounter, check_values
from rtdsst.safety.sequence import Arrival

#: Where each quantity sits in a measurement row of the paper's specimen.
ROW = measurement_row()


def test_gaps_duplicates_and_out_of_order_steps_are_told_apart_and_counted():
    seq = SequenceCounter()
    kinds = [seq.classify(s) for s in (0, 1, 1, 4, 2, 2, 3, 5, 0)]
    assert kinds == [Arrival.EXPECTED, Arrival.EXPECTED, Arrival.DUPLICATE, Arrival.GAP, Arrival.OLD,
                     Arrival.DUPLICATE, Arrival.OLD, Arrival.EXPECTED, Arrival.DUPLICATE]
    # 4 after 1 skipped 2 and 3; both came later, out of order; 1, 2 and 0 came twice
    assert seq.counts() == {"lost": 2, "out_of_order": 2, "duplicates": 3, "conflicts": 0}


def _message(step, drive):
    return wire.COMMAND.pack(step, step * 1000, 5, (drive, 0.0, 0.0, 0.0))


def test_a_step_that_comes_again_with_other_contents_is_a_second_writer():
    seq = SequenceCounter()
    first = [_message(k, 0.1 * k) for k in range(4)]
    assert [seq.classify(k, m) for k, m in enumerate(first)] == [Arrival.EXPECTED] * 4
    # an exact copy (a replay) is a harmless duplicate; the same step with another drive is not
    assert seq.classify(2, bytes(first[2])) is Arrival.DUPLICATE
    assert seq.classify(2, _message(2, 9.0)) is Arrival.CONFLICT
    assert seq.classify(3, _message(3, 0.3 + 1e-12)) is Arrival.CONFLICT  # one bit of one field
    # a step skipped by a gap is out of order, whatever its contents (it was never accepted)
    assert seq.classify(6, _message(6, 0.6)) is Arrival.GAP
    assert seq.classify(5, _message(5, 7.0)) is Arrival.OLD
    assert seq.counts() == {"lost": 2, "out_of_order": 1, "duplicates": 1, "conflicts": 2}
    # without the bytes (a caller that does not compare) a repeat stays a duplicate
    assert seq.classify(2) is Arrival.DUPLICATE


def test_a_repeat_older_than_the_held_steps_cannot_be_compared_and_is_a_conflict():
    from rtdsst.safety.sequence import HELD_STEPS

    seq = SequenceCounter()
    messages = [_message(k, 0.0) for k in range(HELD_STEPS + 2)]
    for k, m in enumerate(messages):
        seq.classify(k, m)
    assert seq.classify(HELD_STEPS + 1, messages[-1]) is Arrival.DUPLICATE  # still held
    assert seq.classify(2, messages[2]) is Arrival.DUPLICATE  # its slot still holds it
    assert seq.classify(0, messages[0]) is Arrival.CONFLICT  # its slot now holds step HELD_STEPS


def test_the_watchdog_names_the_first_silent_peer_after_its_limit():
    now = [0.0]
    dog = PeerWatchdog(["soil", "emulator", "recorder"], limit_s=1.0, clock=lambda: now[0])
    dog.heard("soil")
    dog.heard("emulator")
    assert dog.silent() is None  # not armed before START
    now[0] = 0.5
    dog.arm()  # the recorder was never heard: not part of this run (--no-recorder), not watched
    now[0] = 1.4
    dog.heard("soil")
    assert dog.silent() is None  # emulator silent for 0.9 s < 1 s
    now[0] = 1.6
    name, silence = dog.silent()
    assert name == "emulator" and silence == pytest.approx(1.1)
    dog.heard("emulator")
    assert dog.silent() is None
    now[0] = 2.5
    assert dog.silent()[0] == "soil"
    dog.heard("recorder")  # ignored
    assert "recorder" not in dog.last


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, 2e3])
def test_a_non_finite_or_out_of_bound_value_is_a_divergence_naming_the_field(bad):
    with pytest.raises(Fault, match="u_eq") as info:
        check_values((bad, 0.0), ("u_eq", "ug"), (1e3, 1e3), "soil reference", 17)
    assert info.value.cause == wire.AbortCause.DIVERGENCE and info.value.step == 17
    check_values((999.0, -999.0), ("u_eq", "ug"), (1e3, 1e3), "soil reference", 17)  # inside: no fault


def _ramp_command(n, peak, dt):
    t = np.arange(n) * dt
    return peak * np.sin(2 * np.pi * 1.0 * t)


def test_the_command_limiter_keeps_the_commanded_motion_inside_stroke_and_velocity():
    dt = 1e-3
    limits = LimitsSpec(stroke=0.05, velocity=0.2, acceleration=40.0)
    limiter = CommandLimiter(limits, dt)
    x = v = 0.0
    for k, u in enumerate(_ramp_command(3000, 5.0, dt)):  # 1 Hz, 5 m/s^2: 0.8 m/s, 0.13 m unlimited
        row = np.array([u, u, 0.0, 0.0])
        limiter.apply(k, row)
        x += v * dt + 0.5 * row[0] * dt * dt  # independent double integration of what is sent
        v += row[0] * dt
        assert abs(x) <= limits.stroke + 1e-12 and abs(v) <= limits.velocity + 1e-12
        assert abs(row[0]) <= limits.acceleration
    counts = limiter.counts()
    assert counts["limited"] > 0 and counts["limited_stroke"] + counts["limited_velocity"] > 0


def test_a_command_within_the_limits_passes_unchanged():
    limiter = CommandLimiter(LimitsSpec(), 1e-3)
    drive = _ramp_command(500, 0.5, 1e-3)
    for k, u in enumerate(drive):
        row = np.array([u, u, 0.0, 0.0])
        limiter.apply(k, row)
        assert row[0] == u and row[3] == 0.0
    assert limiter.n_limited == 0


def test_with_on_limit_abort_the_first_saturation_is_a_limit_fault_after_saturating():
    limiter = CommandLimiter(LimitsSpec(stroke=0.01, velocity=0.1, on_limit="abort"), 1e-3)
    with pytest.raises(Fault, match=r"beyond the table's limits \(velocity limit met") as info:
        for k in range(5000):
            row = np.array([3.0, 3.0, 0.0, 0.0])
            limiter.apply(k, row)
    assert info.value.cause == wire.AbortCause.LIMIT
    assert abs(row[0]) < 3.0 and row[3] == 1.0  # the value left in the row is the saturated one


class _Runtime:
    """What the emulator's ramp-down uses of its node runtime: step count, publish, status, events, the taps."""

    def __init__(self, steps: int):
        self.counts = {"steps": steps}
        self.published, self.events = [], []
        self.flushed_before = None  # how many ramp samples were out when the recorder's batch left

    def publish(self, channel, k, t_ns, values):
        self.published.append((channel, k))

    def flush_tap(self):
        if self.flushed_before is None:
            self.flushed_before = len(self.published)

    def publish_status(self):
        pass

    def event(self, text, level, step):
        self.events.append((level, text))


def test_the_emulators_guard_and_ramp_take_the_tables_governor_and_bring_it_to_rest_in_closed_loop():
    from rtdsst.loop.build import build_emulator_block
    from rtdsst.nodes.emulator import emulator_guard, ramp_down
    from rtdsst.safety.kinematics import table_governor
    from rtdsst.safety.ramp import MotionLimits, RestTolerance, settle_time

    config = TestConfig()
    dt = 1.0 / config.loop.rate
    block = build_emulator_block(config)
    block.reset()
    governor, table = table_governor(block)
    guard = emulator_guard(block, config, dt)
    emulated = block.table.table
    assert guard.command_limits == MotionLimits.of_governor(governor)
    assert guard.settle == settle_time(emulated.model, guard.command_limits, emulated.delay, RestTolerance())
    # the force is an interlock: it stops the test in the default "saturate" mode too
    row = np.zeros(ROW.size)
    row[ROW.base_shear] = 1.5 * config.limits.force
    with pytest.raises(Fault, match="force interlock"):
        guard.check(0, 0.0, 0.0, row.tolist())
    block.reset()
    guard = emulator_guard(block, config, dt)
    # a slow sine into the stroke, the governor changing commands, then a fault inside a sample (the block stepped,
    # the guard not): the ramp starts from the governor's state and ends with the commanded motion held at 0
    drive = 1.5 * np.sin(2 * np.pi * 0.2 * np.arange(1600) * dt)
    for k, u in enumerate(drive[:-1]):
        block.step(k, float(u), row, k)
        guard.check(k, float(u), table.applied_command, row.tolist())
    block.step(len(drive) - 1, float(drive[-1]), row, len(drive) - 1)
    assert guard.counts()["limited_stroke"] > 0 and governor.velocity_command != guard.commanded[1]
    start = [governor.displacement_command, governor.velocity_command, table.applied_command]
    runtime = _Runtime(len(drive))
    rows, info = ramp_down(runtime, block, guard, config, Fault(wire.AbortCause.PEER_LOST, "test", 0), int(dt * 1e9),
                           pace=False)
    assert info["start_state"] == start and info["within_limits"], info["plan"]
    assert len(rows) == info["samples"] == round(config.limits.ramp_down / dt) == len(runtime.published)
    assert runtime.flushed_before == 0  # the messages held for the recorder left before the ramp's burst of puts
    assert governor.velocity_command == 0.0 and table.applied_command == 0.0  # held at rest by exact zeros
    assert info["at_rest"] and abs(info["end_velocity"]) <= 1e-3 and abs(info["end_displacement"]) <= 0.25
    level, text = runtime.events[-1]
    assert level == "warning" and text.startswith("emulator: table at rest after 0.5 s"), text
    assert f"v = {info['end_velocity']:.3g} m/s" in text


def test_the_abort_layout_round_trips_and_names_nodes():
    data = wire.ABORT.pack(12, 0, 5, (int(wire.AbortCause.DIVERGENCE), wire.node_index("soil"), 12))
    layout, msg = wire.unpack(data)
    assert layout is wire.ABORT and len(data) == 32 + 3 * 8
    assert wire.AbortCause(int(msg.values[0])) == wire.AbortCause.DIVERGENCE
    assert wire.node_name(int(msg.values[1])) == "soil" and wire.node_name(-1) == "rtdsst-up"
    keys = wire.Keys("r1")
    assert wire.channel_for_key(keys.abort).layout is wire.ABORT
    assert wire.channel_for_key(keys.ramp).layout is wire.MEASUREMENT


def test_the_emulator_never_exceeds_the_limits_whatever_it_is_commanded():
    from rtdsst.loop.build import build_emulator_block
    from rtdsst.safety.kinematics import table_governor

    config = TestConfig()
    lim = config.limits
    block = build_emulator_block(config)
    block.reset()
    governor, table = table_governor(block)  # the one-call plant of the default case, or the table itself
    rng = np.random.default_rng(3)
    commands = np.concatenate([rng.normal(0.0, 200.0, 1500), np.full(300, 1e6), [math.nan, math.inf, -math.inf],
                               np.full(500, -1e6)])
    row = np.zeros(ROW.size)
    peak_x = peak_v = peak_a = 0.0
    for k, u in enumerate(commands):
        block.step(k, float(u), row, k)
        peak_x = max(peak_x, abs(row[ROW.x_table]))
        peak_v = max(peak_v, abs(row[ROW.v_table]))
        peak_a = max(peak_a, abs(table.true_acceleration))
        # (command_applied, ROW.command_applied, records the command as received, NaN included)
        assert np.all(np.isfinite(np.delete(row, ROW.command_applied)))
    assert peak_x <= lim.stroke and peak_v <= lim.velocity and peak_a <= lim.acceleration
    assert governor.n_limited > 0 and governor.n_invalid == 3
