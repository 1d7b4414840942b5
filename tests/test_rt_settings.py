"""Real-time settings: applied when permitted, one warning and still running when not.

The process running pytest is never switched to an RT policy: every kernel call
that would change it is monkeypatched; the one real check runs in a short-lived
child process that exits at once.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import warnings
from dataclasses import replace
from pathlib import Path

import pytest

from rtdsst.config.schema import RealtimeSpec
from rtdsst.errors import ConfigError
from rtdsst.rt import settings
from rtdsst.rt.settings import RealtimeSettingWarning, apply_off_critical, apply_realtime

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(autouse=True)
def fresh_warning_memory(monkeypatch):
    monkeypatch.setattr(settings, "_warned", set())


def _deny(*args, **kwargs):
    raise PermissionError(1, "Operation not permitted")


def _deny_oserror(*args, **kwargs):
    raise OSError(1, "Operation not permitted")


@pytest.fixture(autouse=True)
def _the_test_process_keeps_its_placement():
    """Every setting a test here really applies is undone: the policy, the memory lock, the cores and the nice
    value. (Left in place, the rest of the suite ran at SCHED_FIFO on one core: every process a later test
    started inherited it, and one that spun, a browser, starved the others on that core.)"""
    cores = os.sched_getaffinity(0)
    nice = os.getpriority(os.PRIO_PROCESS, 0)
    yield
    settings.restore_normal()
    for tid in settings._thread_ids():
        try:
            os.sched_setaffinity(tid, cores)
            os.setpriority(os.PRIO_PROCESS, tid, nice)
        except OSError:  # a thread that ended meanwhile
            pass


@pytest.fixture
def nothing_permitted(monkeypatch):
    monkeypatch.setattr(os, "sched_setaffinity", _deny)
    monkeypatch.setattr(os, "sched_setscheduler", _deny)
    monkeypatch.setattr(os, "setpriority", _deny)
    monkeypatch.setattr(settings, "_mlockall", _deny_oserror)
    real_prctl = settings._prctl

    def prctl(option, arg):
        if option == settings._PR_SET_TIMERSLACK:
            raise OSError(1, "Operation not permitted")
        return real_prctl(option, arg)

    monkeypatch.setattr(settings, "_prctl", prctl)


FULL_SPEC = RealtimeSpec(cpu=0, policy="fifo", priority=10, lock_memory=True, timer_slack_ns=1000)


def test_nothing_permitted_warns_once_and_runs(nothing_permitted):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        applied = apply_realtime(FULL_SPEC, "soil")
        again = apply_realtime(FULL_SPEC, "soil")
    ours = [w for w in caught if issubclass(w.category, RealtimeSettingWarning)]
    assert len(ours) == 1
    text = str(ours[0].message)
    for word in ("affinity", "fifo", "memory", "slack"):
        assert word in text
    assert len(applied.not_applied) == 4
    assert applied.policy == "other" and applied.priority == 0
    assert applied.memory_locked is False
    assert again.not_applied == applied.not_applied


def test_what_is_applied_is_requested_from_the_kernel(monkeypatch):
    calls = {"affinity": [], "sched": [], "mlock": [], "prctl": []}
    monkeypatch.setattr(os, "sched_setaffinity", lambda tid, cpus: calls["affinity"].append((tid, set(cpus))))
    monkeypatch.setattr(os, "sched_setscheduler",
                        lambda tid, pol, param: calls["sched"].append((tid, pol, param.sched_priority)))
    monkeypatch.setattr(settings, "_mlockall", lambda flags: calls["mlock"].append(flags))
    monkeypatch.setattr(settings, "_prctl", lambda opt, arg: calls["prctl"].append((opt, arg)) or 0)
    monkeypatch.setattr(settings, "_thread_ids", lambda: [101, 102])
    with warnings.catch_warnings():
        warnings.simplefilter("error", RealtimeSettingWarning)
        applied = apply_realtime(FULL_SPEC, "compensator")
    assert calls["affinity"] == [(101, {0}), (102, {0})]
    assert calls["sched"] == [(101, os.SCHED_FIFO, 10), (102, os.SCHED_FIFO, 10)]
    assert calls["mlock"] == [1 | 2]  # MCL_CURRENT | MCL_FUTURE
    assert (29, 1000) in calls["prctl"]  # PR_SET_TIMERSLACK
    assert applied.memory_locked is True and applied.not_applied == ()


def test_memory_is_locked_before_the_process_takes_its_core_and_priority(monkeypatch):
    """mlockall faults in every page of the process: done on the critical core at an RT priority, it held
    off the lower-priority link node's sensor check there for 220 ms (the controller's watchdog ramped)."""
    order = []
    monkeypatch.setattr(os, "sched_setaffinity", lambda tid, cpus: order.append("affinity"))
    monkeypatch.setattr(os, "sched_setscheduler", lambda tid, pol, param: order.append("policy"))
    monkeypatch.setattr(settings, "_mlockall", lambda flags: order.append("mlock"))
    monkeypatch.setattr(settings, "_prctl", lambda opt, arg: 0)
    monkeypatch.setattr(settings, "_thread_ids", lambda: [101])
    apply_realtime(FULL_SPEC, "soil")
    assert order == ["mlock", "affinity", "policy"]


def _priorities_asked(monkeypatch, spec, roles, **kwargs):
    asked = {}
    monkeypatch.setattr(os, "sched_setaffinity", lambda tid, cpus: None)
    monkeypatch.setattr(settings, "_mlockall", lambda flags: None)
    monkeypatch.setattr(settings, "_prctl", lambda opt, arg: 0)
    monkeypatch.setattr(settings, "_thread_ids", lambda: [7])
    for role in roles:
        monkeypatch.setattr(os, "sched_setscheduler",
                            lambda tid, pol, param, role=role: asked.setdefault(role, param.sched_priority))
        apply_realtime(spec, role, **kwargs)
    return asked


def test_the_chain_puts_each_receiver_above_its_sender(monkeypatch):
    # reference: soil -> compensator, command: -> emulator, measurement: -> soil. Each
    # put wakes a process above its sender, except the soil's (the cycle's start).
    asked = _priorities_asked(monkeypatch, FULL_SPEC, ("soil", "compensator", "emulator", "recorder"))
    assert asked == {"compensator": 10, "emulator": 11, "soil": 12, "recorder": 10}
    flat = _priorities_asked(monkeypatch, replace(FULL_SPEC, chain=False), ("soil", "compensator", "emulator"))
    assert flat == {"compensator": 10, "emulator": 10, "soil": 10}
    # a benchmark's stand-in takes the rank of the role it stands for
    hop = _priorities_asked(monkeypatch, FULL_SPEC, ("ring-hop0",), chain_role="soil")
    assert hop == {"ring-hop0": 12}


def test_a_chain_above_99_is_a_config_error():
    with pytest.raises(ConfigError, match="realtime.priority.*1..97"):
        apply_realtime(replace(FULL_SPEC, priority=98), "compensator")
    assert RealtimeSpec(priority=98).check()  # the config loader names the file and the field
    assert not RealtimeSpec(priority=98, chain=False).check()
    assert not RealtimeSpec(priority=98, policy="other").check()


def test_a_core_that_does_not_exist_is_a_warning_not_a_crash(monkeypatch):
    monkeypatch.setattr(os, "sched_setaffinity", _deny)  # must not even be tried
    spec = RealtimeSpec(cpu=(os.cpu_count() or 1) + 7)
    with pytest.warns(RealtimeSettingWarning, match="do not exist"):
        applied = apply_realtime(spec, "emulator")
    assert len(applied.not_applied) == 1


@pytest.mark.parametrize(
    "spec, field",
    [
        (RealtimeSpec(policy="fifo", priority=0), "realtime.priority"),
        (RealtimeSpec(policy="rr", priority=5, wait="spin"), "realtime.wait"),
    ],
)
def test_dangerous_or_invalid_combinations_are_config_errors(spec, field):
    with pytest.raises(ConfigError, match=field):
        apply_realtime(spec, "soil")


def test_off_critical_avoids_the_critical_core(monkeypatch):
    calls = []
    monkeypatch.setattr(os, "sched_setaffinity", lambda tid, cpus: calls.append(set(cpus)))
    monkeypatch.setattr(os, "sched_setscheduler", lambda *a: None)
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 1, 2, 3})
    monkeypatch.setattr(os, "cpu_count", lambda: 4)
    monkeypatch.setattr(os, "getpriority", lambda which, who: 0)
    niced = []
    monkeypatch.setattr(os, "setpriority", lambda which, who, value: niced.append(value))
    monkeypatch.setattr(settings, "_thread_ids", lambda: [7])
    apply_off_critical(RealtimeSpec(cpu=2, policy="fifo", priority=20), "recorder", nice=10)
    assert calls == [{0, 1, 3}]
    assert niced == [10]


def test_off_critical_without_permission_warns_and_runs(nothing_permitted):
    with pytest.warns(RealtimeSettingWarning):
        applied = apply_off_critical(RealtimeSpec(cpu=0), "recorder", nice=5)
    assert applied.role == "recorder" and applied.not_applied


_CHILD = r"""
import json, os, sys, warnings
from dataclasses import replace
from pathlib import Path
from rtdsst.config.schema import RealtimeSpec
from rtdsst.rt.settings import apply_realtime, restore_normal
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    policy, priority = sys.argv[1], int(sys.argv[2])
    applied = apply_realtime(RealtimeSpec(cpu=0, policy=policy, priority=priority, timer_slack_ns=1234), "probe")
kernel = {
    "policy_is_fifo": os.sched_getscheduler(0) & ~getattr(os, "SCHED_RESET_ON_FORK", 0) == os.SCHED_FIFO,
    "affinity": sorted(os.sched_getaffinity(0)),
    "slack": int(Path("/proc/self/timerslack_ns").read_text()) if Path("/proc/self/timerslack_ns").exists() else None,
}
restore_normal()
print(json.dumps({"applied": applied.as_dict(), "kernel": kernel, "warnings": len(caught)}))
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="Linux scheduling API")
@pytest.mark.parametrize("policy, priority", [("other", 0), ("fifo", 1)])
def test_real_kernel_agrees_in_a_short_lived_child(policy, priority):
    env = dict(os.environ, PYTHONPATH=str(REPO / "python") + os.pathsep + os.environ.get("PYTHONPATH", ""))
    out = subprocess.run([sys.executable, "-c", _CHILD, policy, str(priority)], capture_output=True,
                         text=True, timeout=60, env=env, check=True)
    res = json.loads(out.stdout.strip().splitlines()[-1])
    applied, kernel = res["applied"], res["kernel"]
    if applied["not_applied"]:
        assert res["warnings"] == 1  # not permitted here: warned once, still ran
    # Whatever was applied, the record says what the kernel reports.
    assert (applied["policy"] == "fifo") == kernel["policy_is_fifo"]
    assert applied["cpus"] == kernel["affinity"]
    if kernel["slack"] is not None and not kernel["policy_is_fifo"]:
        # /proc reads the kernel value independently of the prctl read-back
        assert kernel["slack"] == applied["timer_slack_ns"] == 1234


def test_threads_inherit_false_asks_for_reset_on_fork(monkeypatch):
    if not hasattr(os, "SCHED_RESET_ON_FORK"):
        pytest.skip("no SCHED_RESET_ON_FORK on this platform")
    calls = []
    monkeypatch.setattr(os, "sched_setscheduler", lambda tid, pol, param: calls.append(pol))
    monkeypatch.setattr(settings, "_thread_ids", lambda: [0])
    apply_realtime(RealtimeSpec(policy="rr", priority=3), "soil", threads_inherit=False)
    assert calls == [os.SCHED_RR | os.SCHED_RESET_ON_FORK]


def test_lab_spec_is_a_valid_rt_spec_on_an_existing_core():
    from rtdsst.rt import lab_spec

    spec = lab_spec()
    assert spec.cpu in os.sched_getaffinity(0)
    assert spec.policy == "fifo" and 1 <= spec.priority <= 99 and spec.wait != "spin"
    assert lab_spec(cpu=0).cpu == 0



def test_zenoh_threads_keeps_the_users_setting_and_refuses_an_unknown_mode(monkeypatch):
    from rtdsst.bridge.zenoh_config import set_zenoh_threads

    monkeypatch.setenv("ZENOH_RUNTIME", "(rx: (worker_threads: 3))")
    set_zenoh_threads("single")
    assert os.environ["ZENOH_RUNTIME"] == "(rx: (worker_threads: 3))"
    with pytest.raises(ValueError, match="expected single or default"):
        set_zenoh_threads("many")


def test_above_the_chain_runs_the_block_over_the_soil_then_restores_the_role(monkeypatch):
    """The link's sensor check runs above every starting loop process, then at the link's own rank."""
    asked = []
    monkeypatch.setattr(os, "sched_setscheduler", lambda tid, pol, param: asked.append((pol, param.sched_priority)))
    monkeypatch.setattr(settings, "_thread_ids", lambda: [0])
    spec = RealtimeSpec(policy="fifo", priority=10)  # chain: compensator 10, link 11, soil 12
    with settings.above_the_chain(spec, "link") as inside:
        assert asked == [(os.SCHED_FIFO, 13)] and inside == 13
    assert asked[-1] == (os.SCHED_FIFO, 11)
    asked.clear()
    with settings.above_the_chain(replace(spec, policy="other"), "link") as inside:
        assert inside == 0
    assert asked == []  # nothing to raise at the normal policy


def test_on_the_pipelined_schedule_the_soil_keeps_the_critical_core_and_its_followers_leave_it(monkeypatch):
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 1, 2})
    spec = RealtimeSpec(cpu=2)
    ring = {role: settings.loop_cores(spec, role) for role in ("soil", "compensator", "emulator")}
    assert ring == {"soil": {2}, "compensator": {2}, "emulator": {2}}  # the ring: one core, each hop wakes the next
    piped = {role: settings.loop_cores(spec, role, "pipelined") for role in ("soil", "compensator", "emulator")}
    assert piped == {"soil": {2}, "compensator": {0, 1}, "emulator": {0, 1}}
    assert settings.loop_cores(replace(spec, pin=False), "emulator", "pipelined") is None
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0})
    monkeypatch.setattr(os, "cpu_count", lambda: 1)
    assert settings.loop_cores(replace(spec, cpu=0), "emulator", "pipelined") == {0}  # one core: all on it
    monkeypatch.setattr(os, "cpu_count", lambda: 3)
    # apply_realtime places a process by it
    asked = []
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 1, 2})
    monkeypatch.setattr(os, "sched_setaffinity", lambda tid, cpus: asked.append(set(cpus)))
    monkeypatch.setattr(os, "sched_setscheduler", lambda *a: None)
    monkeypatch.setattr(settings, "_mlockall", lambda flags: None)
    monkeypatch.setattr(settings, "_prctl", lambda opt, arg: 0)
    monkeypatch.setattr(settings, "_thread_ids", lambda: [7])
    apply_realtime(spec, "compensator", schedule="pipelined")
    assert asked and all(cpus == {0, 1} for cpus in asked)


def test_off_critical_may_use_every_core_on_the_pipelined_schedule(monkeypatch):
    calls = []
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 1})
    monkeypatch.setattr(os, "sched_setaffinity", lambda tid, cpus: calls.append(set(cpus)))
    monkeypatch.setattr(os, "sched_setscheduler", lambda *a: None)
    monkeypatch.setattr(settings, "_thread_ids", lambda: [7])
    apply_off_critical(RealtimeSpec(cpu=1), "recorder", nice=0)
    assert calls and all(c == {0} for c in calls)  # the ring: off the critical core
    calls.clear()
    apply_off_critical(RealtimeSpec(cpu=1), "recorder", nice=0, schedule="pipelined")
    assert calls and all(c == {0, 1} for c in calls)  # no hop wakes the soil's core: its idle time is free
