"""The dry run's sensor check: each channel's bias, noise and range with the table at rest.

From N samples read while the command is zero, per channel of the ``sensors``
layout: bias (mean), RMS noise (standard deviation), minimum and maximum of the
physical value. The check refuses to arm (:class:`SensorCheckError`) when a channel

* is not a number (a NaN or infinite reading in any sample),
* is saturated (a raw reading at the integer type's limit, or |value| at the
  channel's ``full_scale``),
* is dead (zero variance: every raw reading the same; a live sensor at rest still
  shows its noise),
* or never came (no sample of the check had it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rtdsst.link.errors import SensorCheckError

OK = "ok"
DEAD = "dead"
SATURATED = "saturated"
NOT_A_NUMBER = "not a number"
NO_DATA = "no data"


@dataclass(frozen=True)
class ChannelReport:
    """One channel's statistics over the check [SI units of the field it feeds]."""

    index: int
    feeds: str
    samples: int
    bias: float
    rms_noise: float
    minimum: float
    maximum: float
    verdict: str

    @property
    def ok(self) -> bool:
        return self.verdict == OK


@dataclass(frozen=True)
class SensorCheck:
    """The per-channel reports of one dry run and the decision to arm.

    Attributes
    ----------
    channels : tuple of ChannelReport
        One report per channel of the sensor layout, in layout order.
    samples : int
        Samples the dry run recorded.
    """

    channels: tuple[ChannelReport, ...]
    samples: int

    @property
    def ok(self) -> bool:
        """True when every channel may be trusted: the test may be armed."""
        return all(c.ok for c in self.channels)

    def table(self) -> str:
        """The plain-text table printed for the lab (one row per channel)."""
        head = f"{'channel':>7}  {'feeds':<8} {'samples':>7} {'bias':>12} {'rms noise':>12} " \
               f"{'min':>12} {'max':>12}  verdict"
        lines = [head]
        for c in self.channels:
            lines.append(f"{c.index:>7}  {c.feeds:<8} {c.samples:>7} {c.bias:>12.4e} {c.rms_noise:>12.4e} "
                         f"{c.minimum:>12.4e} {c.maximum:>12.4e}  {c.verdict}")
        return "\n".join(lines)

    def require_ok(self) -> None:
        """Raise :class:`SensorCheckError` naming every channel that fails (one line; print :meth:`table` too)."""
        bad = [c for c in self.channels if not c.ok]
        if bad:
            names = ", ".join(f"{c.feeds} ({c.verdict})" for c in bad)
            raise SensorCheckError(f"sensor check: refusing to arm: {names}")

    def as_dict(self) -> dict:
        return dict(samples=self.samples, ok=self.ok, channels=[c.__dict__ for c in self.channels])


def check_channels(decoder, raw, physical, present=None) -> SensorCheck:
    """The check from recorded channel values (rows = samples, columns = the decoder's channels).

    Parameters
    ----------
    decoder : SensorDecoder
        For the channels' names, types and full scales.
    raw, physical : array_like (n, channels)
        Raw readings and gain * raw + offset.
    present : array_like of bool (n,), optional
        Which rows hold a sample (default all).

    Returns
    -------
    SensorCheck
        One report per channel and the decision to arm.
    """
    from rtdsst.link.codec import integer_range

    raw = np.asarray(raw, dtype=float).reshape(-1, len(decoder.channels))
    physical = np.asarray(physical, dtype=float).reshape(raw.shape)
    if present is not None:
        keep = np.asarray(present, dtype=bool)
        raw, physical = raw[keep], physical[keep]
    reports = []
    for j, cf in enumerate(decoder.channels):
        f = cf.spec
        r, x = raw[:, j], physical[:, j]
        n = int(r.size)
        if n == 0:
            reports.append(ChannelReport(j, f.feeds, 0, math.nan, math.nan, math.nan, math.nan, NO_DATA))
            continue
        finite = bool(np.all(np.isfinite(x)))
        stats = (float(np.mean(x)), float(np.std(x)), float(np.min(x)), float(np.max(x))) if finite else \
            (math.nan,) * 4
        if not finite:
            verdict = NOT_A_NUMBER
        elif cf.integer and f.full_scale == 0.0 and (np.any(r <= integer_range(f.type)[0])
                                                     or np.any(r >= integer_range(f.type)[1])):
            verdict = SATURATED
        elif f.full_scale > 0.0 and np.any(np.abs(x) >= f.full_scale):
            verdict = SATURATED
        elif np.all(r == r[0]):
            verdict = DEAD
        else:
            verdict = OK
        reports.append(ChannelReport(j, f.feeds, n, *stats, verdict))
    return SensorCheck(tuple(reports), int(raw.shape[0]))


def run_sensor_check(link, n_samples: int | None = None, **drive) -> tuple[SensorCheck, object]:
    """Drive the link with a zero command, record every channel of every sample and check them.

    Every sample is kept, valid or not.

    Parameters
    ----------
    link : UdpLink
        The open link to the controller.
    n_samples : int or None
        Steps of the dry run; None: the link's ``sensor_check_samples``.
    **drive
        Passed to :func:`rtdsst.link.driver.drive_link` (``pace``, ``timeout``).

    Returns
    -------
    (SensorCheck, LinkRecord)
        The check (:meth:`SensorCheck.require_ok` refuses to arm) and the recording.
    """
    from rtdsst.link.driver import drive_link

    n = int(n_samples if n_samples is not None else link.spec.sensor_check_samples)
    dec = link.decoder
    raw = np.full((n, len(dec.channels)), math.nan)
    phys = np.full_like(raw, math.nan)
    present = np.zeros(n, dtype=bool)

    def keep(k: int, row) -> None:
        if link.channels_step == k:
            raw[k] = dec.raw
            phys[k] = dec.physical
            present[k] = True

    enforce, link.enforce_hold = link.enforce_hold, False
    try:
        record = drive_link(link, np.zeros(n), on_step=keep, **drive)
    finally:
        link.enforce_hold = enforce
    return check_channels(dec, raw, phys, present), record
