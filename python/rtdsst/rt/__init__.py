"""Real-time support: process settings, the pacing clock and latency histograms."""

from rtdsst.rt.clock import WAIT_STRATEGIES, Pacer, abs_sleeper, epoch_to_monotonic_ns, pacer_wait_for
from rtdsst.rt.histogram import LatencyHistogram
from rtdsst.rt.settings import (
    AppliedSettings,
    RealtimeSettingWarning,
    apply_off_critical,
    apply_realtime,
    lab_spec,
    restore_normal,
    rt_throttle,
)

__all__ = [
    "WAIT_STRATEGIES",
    "AppliedSettings",
    "LatencyHistogram",
    "Pacer",
    "RealtimeSettingWarning",
    "abs_sleeper",
    "apply_off_critical",
    "apply_realtime",
    "epoch_to_monotonic_ns",
    "lab_spec",
    "pacer_wait_for",
    "restore_normal",
    "rt_throttle",
]
