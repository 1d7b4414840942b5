"""Apply the real-time settings of a process: placement, policy, memory locking, timer slack.

Each setting of :class:`rtdsst.config.schema.RealtimeSpec` is tried on its own. A
setting the machine does not permit (not root, no RT limits, a core that does not
exist) is skipped with ONE warning per process and the process keeps running: a
laptop without RT privileges still runs a test, only with worse timing. What was
actually applied is returned as :class:`AppliedSettings` for the run summary and
the recording's metadata.

Linux applies affinity, scheduling policy and timer slack per *thread*; threads
inherit them from the thread that creates them. Call :func:`apply_realtime` first
thing in a process, before opening the Zenoh session, so that Zenoh's own threads
inherit the placement; existing threads are also updated (``all_threads=True``).

Safety: a SCHED_FIFO/RR thread that never sleeps starves everything else on its
core. The kernel's RT throttle (``/proc/sys/kernel/sched_rt_runtime_us``, default
95 % of each second) is the last line of defence; we refuse ``wait="spin"``
together with an RT policy and warn when the throttle is disabled.

Threads created later inherit the RT policy (``threads_inherit=True``, the
default): Zenoh's own threads (``app-0``, ``net-0``, ``acc-0``) carry every sample
between the wire and ``recv()``, so they must run at the same priority as the
loop, or any normal process on the core delays each hop by milliseconds (seen in
``bench/latency_baselines.py``: with ``SCHED_RESET_ON_FORK`` they fell back to
SCHED_OTHER and the Zenoh ring's p99 was 4-8 ms). ``threads_inherit=False`` sets
``SCHED_RESET_ON_FORK``: threads and child processes then start as normal ones.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import logging
import os
import warnings
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

from rtdsst.config.schema import CHAIN_RANK, RealtimeSpec
from rtdsst.errors import ConfigError

__all__ = [
    "AppliedSettings",
    "above_the_chain",
    "critical_core",
    "loop_cores",
    "lab_spec",
    "RealtimeSettingWarning",
    "apply_off_critical",
    "apply_realtime",
    "restore_normal",
    "role_priority",
    "rt_throttle",
    "top_priority",
]

_log = logging.getLogger(__name__)

_MCL_CURRENT = 1
_MCL_FUTURE = 2
_PR_SET_TIMERSLACK = 29
_PR_GET_TIMERSLACK = 30
_POLICY_NAMES = {"other": "SCHED_OTHER", "fifo": "SCHED_FIFO", "rr": "SCHED_RR"}
_RT_THROTTLE_PATH = Path("/proc/sys/kernel/sched_rt_runtime_us")

_warned: set[str] = set()

#: The loop processes that leave the critical core to the soil on the pipelined schedule.
PIPELINED_OFF_CRITICAL = ("compensator", "emulator")


class RealtimeSettingWarning(UserWarning):
    """A real-time setting was not permitted here; the process runs without it."""


@dataclass(frozen=True)
class AppliedSettings:
    """What a process actually runs with, after :func:`apply_realtime`.

    Attributes
    ----------
    role : str
        Process role (``soil``, ``compensator``, ``emulator``, ``recorder``, ...).
    cpus : tuple of int
        CPU affinity in effect (all allowed CPUs when not pinned).
    policy : str
        ``other``, ``fifo``, ``rr`` (or ``batch``/``idle``) as read back from the kernel.
    priority : int
        Static RT priority (0 for normal policies).
    nice : int
        Nice value of the process.
    memory_locked : bool
        True when ``mlockall(MCL_CURRENT | MCL_FUTURE)`` succeeded.
    timer_slack_ns : int or None
        Timer slack of the calling thread [ns]; None when unknown.
    rt_runtime_us : int or None
        The kernel's RT throttle budget per period [us]; -1: throttle disabled.
    wait : str
        Waiting strategy asked for in the spec.
    not_applied : tuple of str
        One line per requested setting that was not permitted.
    """

    role: str
    cpus: tuple[int, ...]
    policy: str
    priority: int
    nice: int
    memory_locked: bool
    timer_slack_ns: int | None
    rt_runtime_us: int | None
    wait: str
    not_applied: tuple[str, ...] = field(default=())

    def as_dict(self) -> dict:
        """Plain dict (lists instead of tuples) for JSON and MCAP metadata."""
        d = asdict(self)
        d["cpus"] = list(self.cpus)
        d["not_applied"] = list(self.not_applied)
        return d


# ---------------------------------------------------------------------------
# Small wrappers (module-level so tests can monkeypatch them)
# ---------------------------------------------------------------------------


def _libc() -> ctypes.CDLL | None:
    name = ctypes.util.find_library("c") or "libc.so.6"
    try:
        return ctypes.CDLL(name, use_errno=True)
    except OSError:
        return None


def _mlockall(flags: int) -> None:
    libc = _libc()
    if libc is None or not hasattr(libc, "mlockall"):
        raise OSError("mlockall is not available (no libc)")
    if libc.mlockall(ctypes.c_int(flags)) != 0:
        err = ctypes.get_errno()
        raise OSError(err, os.strerror(err))


def _munlockall() -> None:
    libc = _libc()
    if libc is not None and hasattr(libc, "munlockall"):
        libc.munlockall()


def _prctl(option: int, arg: int) -> int:
    libc = _libc()
    if libc is None or not hasattr(libc, "prctl"):
        raise OSError("prctl is not available (no libc)")
    res = libc.prctl(ctypes.c_int(option), ctypes.c_ulong(arg), ctypes.c_ulong(0),
                     ctypes.c_ulong(0), ctypes.c_ulong(0))
    if res == -1:
        err = ctypes.get_errno()
        raise OSError(err, os.strerror(err))
    return int(res)


def _thread_ids() -> list[int]:
    """Kernel thread ids of this process (0 = the calling thread when /proc is missing)."""
    try:
        return sorted(int(p.name) for p in Path("/proc/self/task").iterdir())
    except OSError:
        return [0]


def rt_throttle() -> int | None:
    """The kernel's RT runtime budget per period [us]; -1 when throttling is off, None if unknown.

    Returns
    -------
    int or None
        ``kernel.sched_rt_runtime_us`` [us]; -1: off; None: not readable.
    """
    try:
        return int(_RT_THROTTLE_PATH.read_text().strip())
    except (OSError, ValueError):
        return None


def _warn_once(problems: list[str], role: str) -> None:
    if not problems:
        return
    text = f"rtdsst {role}: real-time settings not applied, running without them: " + "; ".join(problems)
    if text in _warned:
        return
    _warned.add(text)
    _log.warning(text)
    warnings.warn(text, RealtimeSettingWarning, stacklevel=3)


def _policy_name(code: int) -> str:
    code &= ~getattr(os, "SCHED_RESET_ON_FORK", 0)
    for name in ("other", "fifo", "rr"):
        if code == getattr(os, _POLICY_NAMES[name], None):
            return name
    if code == getattr(os, "SCHED_BATCH", None):
        return "batch"
    if code == getattr(os, "SCHED_IDLE", None):
        return "idle"
    return str(code)


def _read_back(role: str, wait: str, locked: bool, problems: list[str]) -> AppliedSettings:
    try:
        cpus = tuple(sorted(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        cpus = ()
    try:
        policy = _policy_name(os.sched_getscheduler(0))
        priority = int(os.sched_getparam(0).sched_priority)
    except (AttributeError, OSError):
        policy, priority = "other", 0
    try:
        nice = os.getpriority(os.PRIO_PROCESS, 0)
    except (AttributeError, OSError):
        nice = 0
    try:
        slack = _prctl(_PR_GET_TIMERSLACK, 0)
    except OSError:
        slack = None
    return AppliedSettings(role, cpus, policy, priority, nice, locked, slack, rt_throttle(), wait,
                           tuple(problems))


# ---------------------------------------------------------------------------
# Steps
# ---------------------------------------------------------------------------


def _set_affinity(cpus: set[int], all_threads: bool, problems: list[str]) -> None:
    try:
        allowed = os.sched_getaffinity(0)
    except (AttributeError, OSError) as exc:
        problems.append(f"CPU affinity {sorted(cpus)}: not supported here ({exc})")
        return
    missing = cpus - set(range(os.cpu_count() or 1))
    if missing:
        problems.append(f"CPU affinity: core(s) {sorted(missing)} do not exist "
                        f"(this machine has cores {sorted(allowed)})")
        return
    tids = _thread_ids() if all_threads else [0]
    try:
        for tid in tids:
            try:
                os.sched_setaffinity(tid, cpus)
            except ProcessLookupError:  # the thread ended meanwhile
                pass
    except (PermissionError, OSError) as exc:
        problems.append(f"CPU affinity {sorted(cpus)}: {exc.strerror or exc}")


def _set_policy(policy: str, priority: int, all_threads: bool, problems: list[str],
                reset_on_fork: bool = False) -> None:
    code = getattr(os, _POLICY_NAMES[policy], None)
    if code is None or not hasattr(os, "sched_setscheduler"):
        problems.append(f"policy {policy}: not supported on this system")
        return
    prio = priority if policy in ("fifo", "rr") else 0
    if policy in ("fifo", "rr") and reset_on_fork:
        code |= getattr(os, "SCHED_RESET_ON_FORK", 0)
    tids = _thread_ids() if all_threads else [0]
    try:
        for tid in tids:
            try:
                os.sched_setscheduler(tid, code, os.sched_param(prio))
            except ProcessLookupError:
                pass
    except (PermissionError, OSError) as exc:
        hint = " (needs root, CAP_SYS_NICE or an rtprio limit)" if isinstance(exc, PermissionError) else ""
        problems.append(f"policy {policy} priority {prio}: {exc.strerror or exc}{hint}")


def _lock_memory(problems: list[str]) -> bool:
    try:
        _mlockall(_MCL_CURRENT | _MCL_FUTURE)
        return True
    except OSError as exc:
        problems.append(f"memory locking: {exc.strerror or exc} (needs root, CAP_IPC_LOCK or a memlock limit)")
        return False


def _set_timer_slack(ns: int, problems: list[str]) -> None:
    try:
        _prctl(_PR_SET_TIMERSLACK, ns)
    except OSError as exc:
        problems.append(f"timer slack {ns} ns: {exc.strerror or exc}")


def role_priority(spec: RealtimeSpec, role: str, schedule: str = "ring") -> int:
    """The RT priority of ``role`` under ``spec`` (``priority`` plus its rank with ``chain``, in the ring).

    The chain puts each receiver of the ring above its sender, so that a hop's put
    runs its receiver at once. On the pipelined schedule no hop wakes anyone and every
    loop process runs at ``priority``: ranked, the emulator polling for a late command
    preempted the compensator computing it (at 2048 Hz the emulator was late on
    0.9-6 % of its steps ranked, 0.005-0.05 % unranked).

    Parameters
    ----------
    spec : RealtimeSpec
        The ``[realtime]`` settings (``priority``, ``chain``).
    role : str
        The process's role (:data:`CHAIN_RANK`; other roles get ``priority``).
    schedule : str
        ``loop.schedule``.

    Returns
    -------
    int
        The SCHED_FIFO / SCHED_RR priority.
    """
    return spec.priority + (CHAIN_RANK.get(role, 0) if spec.chain and schedule == "ring" else 0)


def top_priority(spec: RealtimeSpec) -> int:
    """The priority just above every loop process's (the soil's, the top of the chain, + 1; at most 99).

    Parameters
    ----------
    spec : RealtimeSpec
        The ``[realtime]`` settings (``priority``, ``chain``).

    Returns
    -------
    int
        The SCHED_FIFO / SCHED_RR priority.
    """
    return min(99, role_priority(spec, "soil") + 1)


@contextmanager
def above_the_chain(spec: RealtimeSpec, role: str):
    """Run the block at :func:`top_priority`, then at ``role``'s own priority again.

    For work that paces something before the test while the other loop processes
    start: they take their places on the critical core at the chain's priorities and
    open their sessions there (tenths of a second of work), which would hold off a
    process of a lower rank. Nothing is changed at the normal policy; what is not
    permitted is skipped, as :func:`apply_realtime` does.

    Parameters
    ----------
    spec : RealtimeSpec
        The ``[realtime]`` settings already applied to the process.
    role : str
        The process's role, whose priority is restored after the block.

    Yields
    ------
    int
        The priority the block runs at (0 at the normal policy).
    """
    if spec.policy not in ("fifo", "rr"):
        yield 0
        return
    problems: list[str] = []
    _set_policy(spec.policy, top_priority(spec), True, problems)
    try:
        yield top_priority(spec)
    finally:
        _set_policy(spec.policy, role_priority(spec, role), True, problems)
        _warn_once(problems, role)


def _other_cores(core: int) -> set[int]:
    """The cores of this machine but ``core``."""
    try:
        cores = set(os.sched_getaffinity(0)) | set(range(os.cpu_count() or 1))
    except (AttributeError, OSError):
        cores = set(range(os.cpu_count() or 1))
    cores.discard(core)
    return cores


def loop_cores(spec: RealtimeSpec, role: str, schedule: str = "ring") -> set[int] | None:
    """The cores of a loop process: the critical core, or off it for a pipelined follower.

    In the ring the three loop processes share the critical core: each hop wakes the
    next one, and on one core a wake-up costs no cross-core signal. On the pipelined
    schedule nobody waits on a message and each process wakes on its own clock; what
    bounds the rate is their CPU per step, and the three do not fit in one core's
    period at 4096 Hz (``bench/node_cpu.py``). There the soil, the clock owner, keeps
    the critical core to itself, and the compensator and the table emulator run on
    the other cores (at 2048 Hz, interleaved runs: 0.1-1.2 pp of late steps over the
    idle loop this way, 1.4-1.8 pp with the compensator beside the soil).

    Parameters
    ----------
    spec : RealtimeSpec
        The ``[realtime]`` settings (``pin``, ``cpu``).
    role : str
        The process's role.
    schedule : str
        ``loop.schedule`` (``ring`` or ``pipelined``).

    Returns
    -------
    set of int or None
        The cores, or None without pinning.
    """
    core = critical_core(spec)
    if core is None:
        return None
    if schedule == "pipelined" and role in PIPELINED_OFF_CRITICAL:
        return _other_cores(core) or {core}
    return {core}


def _check_spec(spec: RealtimeSpec) -> None:
    top = max(CHAIN_RANK.values()) if spec.chain else 0
    if spec.policy in ("fifo", "rr") and not 1 <= spec.priority <= 99 - top:
        raise ConfigError(
            f"realtime.priority: found {spec.priority} with policy '{spec.policy}'; expected 1..{99 - top} "
            "(SCHED_FIFO/RR need a priority of at least 1"
            + (f"; with realtime.chain the soil runs at priority + {top}, at most 99)" if top else ")")
        )
    if spec.policy in ("fifo", "rr") and spec.wait == "spin":
        raise ConfigError(
            f"realtime.wait: 'spin' with policy '{spec.policy}' would starve the critical core "
            "(the kernel's RT throttle stops it); use wait = 'block' or 'sleep', or policy = 'other'"
        )


# ---------------------------------------------------------------------------
# Public API
# ---------------------------------------------------------------------------


def critical_core(spec: RealtimeSpec) -> int | None:
    """The core of the critical processes, or None when ``spec.pin`` is off.

    ``spec.cpu`` when given (>= 0), else the last core this process may use (the
    same answer in every process started from one shell or from rtdsst-up).

    Parameters
    ----------
    spec : RealtimeSpec
        The ``[realtime]`` settings (``pin``, ``cpu``).

    Returns
    -------
    int or None
        The core's number, or None without pinning.
    """
    if not spec.pin:
        return None
    if spec.cpu >= 0:
        return spec.cpu
    try:
        return max(os.sched_getaffinity(0))
    except (AttributeError, OSError, ValueError):
        return (os.cpu_count() or 1) - 1


def apply_realtime(spec: RealtimeSpec, role: str, *, all_threads: bool = True,
                   threads_inherit: bool = True, chain_role: str | None = None,
                   schedule: str = "ring") -> AppliedSettings:
    """Apply ``spec`` to the calling process; warn once about what is not permitted.

    Parameters
    ----------
    spec : RealtimeSpec
        ``pin`` and ``cpu`` (see :func:`critical_core`), ``policy`` and ``priority``,
        ``lock_memory``, ``timer_slack_ns`` (0: kernel default) and ``wait``.
    role : str
        Name of the process, used in the warning and the returned record, and for its
        priority with ``spec.chain`` (:data:`CHAIN_RANK`; other roles get ``priority``).
    chain_role : str, optional
        The loop role whose rank in the chain sets the priority, when it is not ``role``
        (a benchmark's stand-in for one of the loop's processes).
    all_threads : bool
        Also apply affinity and policy to the threads that already exist (Zenoh's,
        when the session is already open). Threads created later inherit them.
    threads_inherit : bool
        False: set ``SCHED_RESET_ON_FORK`` so that threads and processes created
        later start with the normal policy (they keep the affinity).
    schedule : str
        The schedule the loop runs on its clocks: ``pipelined`` (in real time) puts the
        compensator and the emulator off the critical core (:func:`loop_cores`), and the
        chain's ranks do not apply (:func:`role_priority`).

    Returns
    -------
    AppliedSettings
        The settings read back from the kernel.

    Raises
    ------
    ConfigError
        For combinations that are never right: an RT policy with priority 0, or
        ``wait="spin"`` with an RT policy.
    """
    _check_spec(spec)
    problems: list[str] = []
    # Locking first, still unplaced and at the normal policy: mlockall faults in every page
    # of the process (the soil node's: 0.14 s of kernel time), which on the critical
    # core at an RT priority would hold off the lower-priority node already running there.
    locked = _lock_memory(problems) if spec.lock_memory else False
    cores = loop_cores(spec, chain_role or role, schedule)
    if cores is not None:
        _set_affinity(cores, all_threads, problems)
    if spec.policy != "other":
        throttle = rt_throttle()
        if throttle is not None and throttle < 0:
            _warn_once(["the kernel's RT throttle is disabled (sched_rt_runtime_us = -1): "
                        "a runaway RT loop can lock this core"], role)
    _set_policy(spec.policy, role_priority(spec, chain_role or role, schedule), all_threads, problems,
                reset_on_fork=not threads_inherit)
    if spec.timer_slack_ns > 0:
        _set_timer_slack(spec.timer_slack_ns, problems)
    _warn_once(problems, role)
    return _read_back(role, spec.wait, locked, problems)


def lab_spec(cpu: int | None = None) -> RealtimeSpec:
    """The measured best settings for the critical processes (``docs/timing.md``).

    All critical processes on one core (default: the last core this process may
    use), SCHED_FIFO priority 10 (above every normal task, below the kernel's IRQ
    threads at 50), memory locked, timer slack 1 us (only matters when FIFO is
    refused) and a blocking ``recv()``.

    Parameters
    ----------
    cpu : int or None
        The critical core; None: the last core this process may use.

    Returns
    -------
    RealtimeSpec
        The ``[realtime]`` settings with ``pin`` on and the core ``cpu``.
    """
    if cpu is None:
        try:
            cpu = max(os.sched_getaffinity(0))
        except (AttributeError, OSError):
            cpu = (os.cpu_count() or 1) - 1
    return replace(RealtimeSpec(), pin=True, cpu=cpu)  # the schema's defaults are these settings


def apply_off_critical(spec: RealtimeSpec, role: str, *, nice: int = 10,
                       all_threads: bool = True, schedule: str = "ring") -> AppliedSettings:
    """Keep an off-critical-path process (the recorder, a monitor) away from the critical core.

    The process is pinned to every allowed core except the critical one
    (:func:`critical_core`) and runs with the normal policy and a raised nice
    value. Without pinning (``spec.pin`` off) only the policy and nice value are set.
    On the pipelined schedule in real time it may use every core: the followers run at
    FIFO on the other cores (:func:`loop_cores`), and after a stall they catch up back
    to back; on a 2-core machine that starved rtdsst-up's heartbeat for a second at
    4096 Hz (a peer-lost stop), while the soil's core, which no hop wakes, had idle time.

    Parameters
    ----------
    spec : RealtimeSpec
        The critical processes' spec (its ``cpu`` is the core to avoid).
    role : str
        Process name for the warning and the record.
    nice : int
        Nice value to add (0..19); higher is kinder to the critical processes.
    all_threads : bool
        Also apply affinity and policy to the threads that already exist.
    schedule : str
        The schedule the loop runs on its clocks (``pipelined`` in real time: every core).

    Returns
    -------
    AppliedSettings
        The settings read back from the kernel.
    """
    problems: list[str] = []
    core = critical_core(spec)
    if core is not None:
        others = _other_cores(core) | ({core} if schedule == "pipelined" else set())
        if others:
            _set_affinity(others, all_threads, problems)
        else:
            problems.append(f"no core other than the critical core {core} for the {role}")
    _set_policy("other", 0, all_threads, problems)
    if nice > 0:
        try:
            current = os.getpriority(os.PRIO_PROCESS, 0)
            if current < nice:
                os.setpriority(os.PRIO_PROCESS, 0, nice)
        except (AttributeError, OSError) as exc:
            problems.append(f"nice {nice}: {exc}")
    _warn_once(problems, role)
    return _read_back(role, "block", False, problems)


def restore_normal(*, all_threads: bool = True) -> None:
    """Return the calling process to SCHED_OTHER and unlock its memory (used by tests and benches).

    Parameters
    ----------
    all_threads : bool
        Also return the threads that already exist, not only the calling one.
    """
    problems: list[str] = []
    _set_policy("other", 0, all_threads, problems)
    _munlockall()
