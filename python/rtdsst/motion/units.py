"""Acceleration units of ground-motion files and of ``--pga`` values."""

from __future__ import annotations

import math
import re

from rtdsst.constants import GAL, STANDARD_GRAVITY
from rtdsst.errors import ConfigError

#: Factor that turns one unit into m/s^2, by normalised unit name.
_FACTORS = {
    "g": STANDARD_GRAVITY,
    "m/s^2": 1.0,
    "cm/s^2": GAL,
    "gal": GAL,
    "mm/s^2": 1e-3,
}

#: Spellings accepted for each unit (compared after lower-casing and removing blanks).
_ALIASES = {
    "g": "g",
    "gs": "g",
    "m/s^2": "m/s^2",
    "m/s2": "m/s^2",
    "m/s**2": "m/s^2",
    "m/s/s": "m/s^2",
    "m/sec^2": "m/s^2",
    "m/sec2": "m/s^2",
    "m/sec/sec": "m/s^2",
    "ms-2": "m/s^2",
    "mps2": "m/s^2",
    "cm/s^2": "cm/s^2",
    "cm/s2": "cm/s^2",
    "cm/s**2": "cm/s^2",
    "cm/s/s": "cm/s^2",
    "cm/sec^2": "cm/s^2",
    "cm/sec2": "cm/s^2",
    "cm/sec/sec": "cm/s^2",
    "gal": "gal",
    "gals": "gal",
    "mm/s^2": "mm/s^2",
    "mm/s2": "mm/s^2",
}

#: The names listed in error messages.
KNOWN_UNITS = ("g", "m/s^2", "cm/s^2", "gal", "mm/s^2")


def normalise_unit(text: str) -> str | None:
    """The canonical unit name for ``text`` (e.g. ``"cm/sec/sec"`` -> ``"cm/s^2"``), or None."""
    key = re.sub(r"\s+", "", str(text)).lower().replace("²", "^2")
    return _ALIASES.get(key)


def unit_factor(unit: str) -> float:
    """Factor turning a value in ``unit`` into m/s^2.

    Raises
    ------
    ConfigError
        If the unit is not one of :data:`KNOWN_UNITS` (or an accepted spelling).
    """
    name = normalise_unit(unit)
    if name is None:
        raise ConfigError(f"unknown acceleration unit {unit!r}; expected one of {', '.join(KNOWN_UNITS)}")
    return _FACTORS[name]


_PGA_RE = re.compile(r"^\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*([A-Za-z/^*²0-9\s-]*)\s*$")


def parse_acceleration(value: str | float, *, what: str = "--pga") -> float:
    """Turn ``value`` into an acceleration [m/s^2].

    The result must be finite and > 0.

    Parameters
    ----------
    value : str or float
        A bare number is m/s^2; a string may carry a unit suffix: ``"0.3g"``,
        ``"70gal"``, ``"70 cm/s^2"``, ``"2.0"``, ``"2.0 m/s^2"``.
    what : str
        What the value is (an option, a key), named in the error message.

    Returns
    -------
    float
        The acceleration [m/s^2].

    Raises
    ------
    ConfigError
        On anything else, naming ``what``.
    """
    if isinstance(value, bool):
        raise ConfigError(f"{what}: expected an acceleration, got {value!r}")
    if isinstance(value, (int, float)):
        number, factor = float(value), 1.0
    else:
        match = _PGA_RE.match(str(value))
        if match is None:
            raise ConfigError(
                f"{what}: cannot read {value!r}; expected a number in m/s^2 or with a unit suffix, "
                "e.g. 2.0, 0.3g, 70gal, 70cm/s^2"
            )
        number = float(match.group(1))
        suffix = match.group(2).strip()
        if suffix:
            try:
                factor = unit_factor(suffix)
            except ConfigError:
                raise ConfigError(
                    f"{what}: unknown unit {suffix!r} in {value!r}; expected one of {', '.join(KNOWN_UNITS)}"
                ) from None
        else:
            factor = 1.0
    result = number * factor
    if not (math.isfinite(result) and result > 0.0):
        raise ConfigError(f"{what}: expected a finite acceleration > 0, got {value!r}")
    return result
