"""Real-time support: process settings, the pacing clock and latency histograms."""

from rtdsst.rt.clock import WAIT_STRATEGIES, Pacer, abs_sleeper, epoch_to_monotonic_ns
from rtdsst.rt.histogram import LatencyHistogram
from rtdsst.rt.settings import (
    AppliedSettings,
    RealtimeSettingWarning,
    apply_off_critical,
    apply_realtime,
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
    "restore_normal",
    "rt_throttle",
]
