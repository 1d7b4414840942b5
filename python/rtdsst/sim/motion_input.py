"""Ground motion for the integrated simulation: the motion package's resolver when present.

:func:`load_ground_motion` returns ``(acceleration [m/s^2], dt [s], name)``. It uses
``rtdsst.motion.resolve_motion`` (source, level preset or PGA) when that exists and
otherwise a small fallback of its own: a file read by
:func:`rtdsst.motion.readers.read_motion` or the built-in ``elcentro`` record,
scaled to ``pga`` (m/s^2, or with suffix g / gal) or to the GB 50011 preset ``level``.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import numpy as np

from rtdsst.errors import ConfigError

_BUILTIN = {"elcentro": "elcentro_1940_NS_chopra_dt0.02.csv"}


def _resolver():
    try:
        from rtdsst.motion import resolve_motion  # the motion engineer's API
    except ImportError:
        return None
    return resolve_motion


def target_pga(pga: str | float | None, level: str | None) -> float | None:
    """The PGA [m/s^2] asked for by ``pga`` (wins) or the preset ``level``; None for none."""
    if pga not in (None, ""):
        from rtdsst.motion.units import parse_acceleration

        return parse_acceleration(pga, what="--pga")
    if level:
        from rtdsst.motion.gb50011 import parse_level, preset_pga

        return preset_pga(*parse_level(level))
    return None


def load_ground_motion(source: str, *, pga=None, level=None, duration: float = 0.0):
    """Resolve a motion to ``(acc [m/s^2], dt [s], name)``; the record is scaled to the PGA asked."""
    resolve = _resolver()
    if resolve is not None:
        try:
            motion = resolve(source, pga=pga or None, level=level or None)
        except TypeError:  # another signature: fall back to ours
            motion = None
        if motion is not None:
            acc, dt, name = np.asarray(motion.acceleration, dtype=float), float(motion.dt), motion.name
            return _truncate(acc, dt, duration), dt, name
    from rtdsst.motion.readers import read_motion

    if source in _BUILTIN:
        path = Path(str(resources.files("rtdsst") / "data" / _BUILTIN[source]))
        name = source
    elif source.startswith("synth:"):
        raise ConfigError(f"motion {source!r}: synthetic motions need the rtdsst.motion resolver")
    else:
        path, name = Path(source), Path(source).stem
    if not path.exists():
        raise ConfigError(f"motion {source!r}: no such file or built-in record (built-in: {', '.join(_BUILTIN)})")
    motion = read_motion(path)
    acc, dt = np.array(motion.acceleration, dtype=float), float(motion.dt)
    target = target_pga(pga, level)
    if target is not None:
        peak = np.max(np.abs(acc))
        if not peak > 0:
            raise ConfigError(f"motion {source!r}: all zero, cannot be scaled to a PGA")
        acc *= target / peak
    return _truncate(acc, dt, duration), dt, name


def _truncate(acc: np.ndarray, dt: float, duration: float) -> np.ndarray:
    if duration and duration > 0:
        return acc[: int(np.floor(duration / dt + 1e-9)) + 1]
    return acc
