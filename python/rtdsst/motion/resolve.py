"""Turn a motion specification (file, built-in name, ``synth:...``) into a GroundMotion.

:func:`resolve_motion` is the one way a description becomes a processed record:
a test's ``[motion]`` goes through :func:`resolve_spec` (which adds the test's own
rules: the scaling, the loop's rate, the duration), a motion command's options through
:func:`motion_from_args`. Both use :func:`add_motion_arguments`, so ``--pga``,
``--level`` and the processing options mean the same everywhere.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from importlib import resources
from pathlib import Path

import numpy as np

from rtdsst.errors import ConfigError, MotionFileError
from rtdsst.motion.gb50011 import parse_level, preset_pga
from rtdsst.motion.processing import RESAMPLE_METHODS, bandpass, baseline_correct, resample, scale_to_pga
from rtdsst.motion.readers import FORMATS, read_motion
from rtdsst.motion.record import GroundMotion
from rtdsst.motion.synth import ProgressCallback, parse_synth_spec, synthesize
from rtdsst.motion.units import KNOWN_UNITS, parse_acceleration

#: Built-in records (package data), by name -> (file, units).
BUILTIN_MOTIONS = {
    "elcentro": ("elcentro_1940_NS_chopra_dt0.02.csv", "El Centro 1940 N-S (Chopra, Appendix 6), dt 0.02 s"),
}
_BUILTIN_ALIASES = {"elcentro": "elcentro", "el-centro": "elcentro", "el_centro": "elcentro",
                    "elcentro1940": "elcentro"}

#: The motion the default test case uses.
DEFAULT_MOTION = "elcentro"


def builtin_path(name: str) -> Path:
    """Path of the package-data file of built-in motion ``name``."""
    key = _BUILTIN_ALIASES.get(name.strip().lower())
    if key is None:
        raise MotionFileError(f"no built-in motion {name!r}; built-in names: {', '.join(BUILTIN_MOTIONS)}")
    return Path(str(resources.files("rtdsst") / "data" / BUILTIN_MOTIONS[key][0]))


def is_builtin(spec: str) -> bool:
    return spec.strip().lower() in _BUILTIN_ALIASES


def load_motion(
    spec: str,
    *,
    units: str | None = None,
    record_dt: float | None = None,
    fmt: str = "auto",
    progress: ProgressCallback | None = None,
) -> GroundMotion:
    """The unprocessed motion named by ``spec`` (see :func:`resolve_motion`)."""
    text = str(spec).strip()
    if not text:
        raise ConfigError("motion: empty specification; expected a file, a built-in name "
                          f"({', '.join(BUILTIN_MOTIONS)}) or synth:key=value,...")
    if text.lower() == "synth" or text.lower().startswith("synth:"):
        motion, _ = synthesize(parse_synth_spec(text), progress=progress)
        return motion
    if is_builtin(text):
        key = _BUILTIN_ALIASES[text.lower()]
        motion = read_motion(builtin_path(key), name=key)
        meta = dict(motion.metadata)
        meta["builtin"] = key
        meta["description"] = BUILTIN_MOTIONS[key][1]
        return GroundMotion(dt=motion.dt, acceleration=motion.acceleration, name=key, source=f"builtin:{key}",
                            metadata=meta)
    path = Path(text).expanduser()
    if not path.exists():
        raise MotionFileError(
            f"{text}: no such ground-motion file, and not a built-in name ({', '.join(BUILTIN_MOTIONS)}) "
            "or a synth:... specification"
        )
    return read_motion(path, units=units, dt=record_dt, fmt=fmt)


def target_pga(pga: str | float | None, level: str | None) -> tuple[float | None, str]:
    """(PGA [m/s^2] or None, description) from ``--pga`` or ``--level``; not both."""
    if pga is not None and level is not None:
        raise ConfigError(f"give either --pga ({pga}) or --level ({level}), not both")
    if pga is not None:
        value = parse_acceleration(pga, what="--pga")
        return value, f"--pga {pga}"
    if level is not None:
        intensity, name = parse_level(level)
        return preset_pga(intensity, name), f"GB 50011 intensity {intensity} {name}"
    return None, ""


def resolve_motion(
    spec: str,
    *,
    pga: str | float | None = None,
    level: str | None = None,
    dt: float | None = None,
    interpolation: str = "linear",
    units: str | None = None,
    record_dt: float | None = None,
    fmt: str = "auto",
    baseline: int | None = None,
    baseline_displacement: int | None = None,
    band: tuple[float | None, float | None] | None = None,
    band_order: int = 4,
    progress: ProgressCallback | None = None,
) -> GroundMotion:
    """Load and process a ground motion.

    Processing order: baseline, band-pass, scaling, resampling; each step is recorded
    in ``metadata["history"]``.

    Parameters
    ----------
    spec : str
        A file path (any format of :mod:`rtdsst.motion.readers`), a built-in name
        (``elcentro``), or ``synth:key=value,...`` (see
        :func:`rtdsst.motion.synth.parse_synth_spec`).
    pga : str or float, optional
        Scale to this PGA: m/s^2, or with a unit suffix (``0.3g``, ``70gal``).
    level : str, optional
        Scale to a GB 50011 time-history preset (``8-frequent``, ``8:design``,
        ``minor``); exclusive with ``pga``.
    dt : float, optional
        Resample to this time step [s] (e.g. the 1 kHz control rate, 0.001).
    interpolation : {"linear", "cubic", "bandlimited"}
        Resampling method (see :func:`rtdsst.motion.processing.resample`).
    units : str, optional
        Acceleration units of a file that does not declare them (``g``, ``m/s^2``, ``gal`` ...).
    record_dt : float, optional
        Time step [s] of a file without a time column or DT header.
    fmt : str
        File format (:data:`rtdsst.motion.readers.FORMATS`); ``auto``: from the content.
    baseline : int, optional
        Degree of the polynomial removed from the acceleration (None: no correction).
    baseline_displacement : int, optional
        Degree of the polynomial removed from the displacement (>= 2).
    band : (low, high), optional
        Zero-phase Butterworth band-pass corners [Hz] (either may be None).
    band_order : int
        Butterworth order.
    progress : callable, optional
        Progress of synthetic-motion matching.

    Returns
    -------
    GroundMotion
        The processed record.
    """
    if interpolation not in RESAMPLE_METHODS:
        raise ConfigError(f"interpolation {interpolation!r} unknown; expected one of {', '.join(RESAMPLE_METHODS)}")
    target, why = target_pga(pga, level)
    motion = load_motion(spec, units=units, record_dt=record_dt, fmt=fmt, progress=progress)
    if baseline is not None or baseline_displacement is not None:
        motion = baseline_correct(motion, -1 if baseline is None else baseline, baseline_displacement)
    if band is not None:
        motion = bandpass(motion, band[0], band[1], band_order)
    if target is not None:
        motion = scale_to_pga(motion, target, reason=why)
    if dt is not None:
        motion = resample(motion, dt, interpolation)
    return motion


def test_scaling(spec) -> tuple[str | None, str | None]:
    """(pga, level) a test's ``[motion]`` scales by: ``pga`` when given, else ``level``, else neither."""
    if spec.pga:
        return spec.pga, None
    return None, (spec.level or None)


def resolve_spec(spec, dt: float, *, band_hz: float | None = None,
                 to_base: Callable[[np.ndarray, float], np.ndarray] | None = None,
                 progress: ProgressCallback | None = None) -> GroundMotion:
    """The ground motion of a test (``[motion]``, :class:`rtdsst.config.schema.MotionSpec`) at the step ``dt``.

    Read, baseline, band-pass, scale (:func:`test_scaling`: the PGA is the record's, where
    it is defined), resample to ``dt`` (``spec.interpolation``), convert the whole record
    to the soil model's base with ``to_base`` when ``spec.defined_at`` is not
    ``bedrock``, cut to ``spec.duration`` (the samples k dt within it), then low-pass at
    ``band_hz`` (the drive's band, ``compensator.bandwidth_hz``: the zero-phase
    band-limited resampling at the same step, the cut record at rest after its end). A
    ``spec.resolved`` record (``RUN_DIR/motion.csv``, written by the launcher from this)
    is read as it is: it must already be at ``dt``, and it is the base motion (converted
    already).

    A test's motion comes from :func:`rtdsst.loop.build.loop_motion`, which gives
    ``band_hz`` and ``to_base``; the loop and the integrated solutions then see the same
    motion.

    Parameters
    ----------
    spec : MotionSpec
        The test's ``[motion]`` section.
    dt : float
        The loop's time step [s].
    band_hz : float, optional
        The drive's band [Hz] (``compensator.bandwidth_hz``) the record is low-passed at;
        None: no low-pass.
    to_base : callable(acc, dt) -> acc, optional
        The record defined at ``spec.defined_at`` -> the acceleration at the soil model's
        fixed base (:func:`rtdsst.models.site_response.base_motion_of` with the test's soil);
        needed unless the record is defined at the bedrock.
    progress : callable, optional
        Progress of synthetic-motion matching.

    Returns
    -------
    GroundMotion
        The test's base motion at the step ``dt``.

    Raises
    ------
    ConfigError
        A duration longer than the record, a resolved record at another step, or a record
        defined off the bedrock without ``to_base``.
    """
    if spec.resolved:
        motion = read_motion(Path(spec.resolved))
        if not math.isclose(motion.dt, dt, rel_tol=1e-9):
            raise ConfigError(f"motion.resolved {spec.resolved}: sampled at {motion.dt:g} s; expected the loop's "
                              f"step {dt:g} s (a run's motion.csv belongs to its own loop.rate)")
        return motion
    pga, level = test_scaling(spec)
    low, high = spec.bandpass
    motion = resolve_motion(
        spec.source, pga=pga, level=level, dt=dt, interpolation=spec.interpolation,
        units=spec.units or None, record_dt=spec.record_dt or None, fmt=spec.format,
        baseline=spec.baseline if spec.baseline >= 0 else None,
        baseline_displacement=spec.baseline_displacement if spec.baseline_displacement >= 0 else None,
        band=(low or None, high or None) if (low or high) else None, band_order=spec.bandpass_order,
        progress=progress,
    )
    if spec.defined_at != "bedrock":
        if to_base is None:
            raise ConfigError(f"motion.defined_at = {spec.defined_at!r}: the record must be converted to the soil's "
                              "base through the test's soil (rtdsst.loop.build.loop_motion does it)")
        # the whole record: its base motion within the duration depends on the record after it
        motion = motion.with_step(np.asarray(to_base(np.asarray(motion.acceleration, dtype=float), motion.dt)),
                                  {"step": "to_base", "defined_at": spec.defined_at})
    if spec.duration:
        if spec.duration > motion.duration + dt * 1e-6:
            raise ConfigError(f"motion.duration {spec.duration:g} s: longer than the record {motion.name!r} "
                              f"({motion.duration:g} s); expected at most that, or 0 for the whole record")
        n = int(math.floor(spec.duration / dt + 1e-9)) + 1
        motion = motion.with_step(motion.acceleration[:n], {"step": "duration", "seconds": spec.duration})
    if band_hz is not None:
        motion = resample(motion, motion.dt, "bandlimited", cutoff_hz=band_hz)
    return motion


def scaling_text(motion: GroundMotion) -> str:
    """How the record was scaled, from its history ("" when it was not).

    Parameters
    ----------
    motion : GroundMotion
        A record from :func:`resolve_motion`.

    Returns
    -------
    str
        E.g. ``scaled from PGA 3.42 to 0.7 m/s^2 (8-frequent)``.
    """
    for step in motion.metadata.get("history", ()):
        if step.get("step") == "scale":
            target, factor = step["target_pga"], step["factor"]
            return f"scaled from PGA {target / factor:.3g} to {target:.3g} m/s^2 ({step.get('preset') or 'pga'})"
    return ""


# --- argparse helpers ---------------------------------------------------------------
def add_motion_arguments(
    parser: argparse.ArgumentParser,
    *,
    positional: bool = False,
    default: str | None = None,
    resampling: bool = True,
    level: bool = True,
    overrides: bool = False,
) -> None:
    """Add the ground-motion options to ``parser``.

    Parameters
    ----------
    parser : argparse.ArgumentParser
        The command's parser.
    positional : bool
        Take the motion as a positional ``MOTION`` argument instead of ``--motion``.
    default : str, optional
        Default of ``--motion`` (e.g. :data:`DEFAULT_MOTION`); None leaves it to the
        caller (e.g. the test description).
    resampling : bool
        Add ``--interpolation`` (for commands that resample to their control rate).
    level : bool
        Add ``--level`` (scaling to a GB 50011 preset); a command that uses
        ``--level`` for something else passes False.
    overrides : bool
        The options override a test description's ``[motion]``
        (:mod:`rtdsst.cli.overrides`): none has a default of its own.
    """
    what = (f"a file, a built-in name ({', '.join(BUILTIN_MOTIONS)}) or synth:key=value,... "
            "(e.g. synth:site=III,group=1,intensity=8,level=frequent,seed=1,duration=20)")
    if positional:
        parser.add_argument("motion", metavar="MOTION", help=f"ground motion: {what}")
    else:
        parser.add_argument("--motion", metavar="SPEC", default=default, help=f"ground motion: {what}")
    group = parser.add_argument_group("ground-motion options")
    group.add_argument("--pga", metavar="VALUE", help="scale to this PGA: m/s^2 or with a unit, e.g. 2.0, 0.3g, 70gal")
    if level:
        group.add_argument(
            "--level", metavar="PRESET",
            help="scale to a GB 50011 time-history PGA: INTENSITY-LEVEL (6, 7, 7.5, 8, 8.5, 9; frequent/design/"
            "rare or minor/medium/major), e.g. 8-frequent, 8:design, minor (= 8-frequent)",
        )
    group.add_argument("--units", choices=KNOWN_UNITS, help="acceleration units of a file that does not declare them")
    group.add_argument("--record-dt", type=float, metavar="S",
                       help="time step [s] of a file without time column or DT header")
    group.add_argument("--motion-format", dest="motion_format", choices=FORMATS, default=None if overrides else "auto",
                       help="file format (default: from the content)")
    group.add_argument("--baseline", type=int, metavar="ORDER",
                       help="remove a polynomial of this degree from the acceleration")
    group.add_argument("--baseline-displacement", type=int, metavar="ORDER",
                       help="remove a polynomial of this degree (>= 2) from the displacement")
    group.add_argument("--bandpass", metavar="LOW,HIGH",
                       help="zero-phase Butterworth band-pass corners [Hz]; leave one empty for high/low-pass only, "
                            "e.g. 0.1,25 or 0.1,")
    group.add_argument("--bandpass-order", type=int, default=None if overrides else 4, metavar="N",
                       help="Butterworth order (default 4)")
    if resampling:
        group.add_argument(
            "--interpolation", choices=RESAMPLE_METHODS, default=None if overrides else "linear",
            help="resampling to the control rate (default linear: what a held-input integrator expects)",
        )


def parse_band(text: str | None) -> tuple[float | None, float | None] | None:
    """Read ``--bandpass LOW,HIGH`` (either side may be empty)."""
    if text is None:
        return None
    parts = [p.strip() for p in str(text).split(",")]
    if len(parts) != 2:
        raise ConfigError(f"--bandpass {text!r}: expected LOW,HIGH in Hz, e.g. 0.1,25 (or 0.1, / ,25)")
    try:
        low, high = (float(p) if p else None for p in parts)
    except ValueError:
        raise ConfigError(f"--bandpass {text!r}: expected numbers in Hz, e.g. 0.1,25") from None
    return low, high


def motion_from_args(
    args: argparse.Namespace,
    *,
    spec: str | None = None,
    dt: float | None = None,
    progress: ProgressCallback | None = None,
    pga: str | float | None = None,
    level_option: bool = True,
) -> GroundMotion:
    """Resolve the motion named by the options of :func:`add_motion_arguments`.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed options.
    spec : str, optional
        Overrides ``args.motion`` (e.g. the test description's motion when the option is absent).
    dt : float, optional
        The time step to resample to [s]; None: the record's own.
    progress : callable, optional
        Progress of synthetic-motion matching.
    pga : str or float, optional
        The PGA to scale to when ``--pga`` is absent.
    level_option : bool
        False ignores ``args.level`` (for a command whose ``--level`` means something else).

    Returns
    -------
    GroundMotion
        The processed record.
    """
    chosen = spec if spec is not None else getattr(args, "motion", None)
    if chosen is None:
        raise ConfigError("no ground motion given; use --motion (a file, a built-in name or synth:...)")
    return resolve_motion(
        chosen,
        pga=getattr(args, "pga", None) if getattr(args, "pga", None) is not None else pga,
        level=getattr(args, "level", None) if level_option else None,
        dt=dt,
        interpolation=getattr(args, "interpolation", "linear"),
        units=getattr(args, "units", None),
        record_dt=getattr(args, "record_dt", None),
        fmt=getattr(args, "motion_format", "auto"),
        baseline=getattr(args, "baseline", None),
        baseline_displacement=getattr(args, "baseline_displacement", None),
        band=parse_band(getattr(args, "bandpass", None)),
        band_order=getattr(args, "bandpass_order", 4),
        progress=progress,
    )
