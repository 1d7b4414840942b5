"""GB 50011-2010 (Code for seismic design of buildings): input levels and design spectrum.

Tables used (values in the code's own units, converted to SI on use):

* Table 5.1.2-2, peak acceleration of time histories for time-history analysis
  [cm/s^2]: frequent 18 / 35 (55) / 70 (110) / 140, rare 125 / 220 (310) / 400 (510)
  / 620 for intensity 6 / 7 (7.5) / 8 (8.5) / 9; the design (fortification) level is
  the basic design acceleration 50 / 100 (150) / 200 (300) / 400. "7.5" and "8.5" stand
  for 7 and 8 degrees with 0.15 g and 0.30 g design acceleration (the bracketed values).
* Table 5.1.4-1, alpha_max: frequent 0.04 / 0.08 (0.12) / 0.16 (0.24) / 0.32, rare
  0.28 / 0.50 (0.72) / 0.90 (1.20) / 1.40. The 2010 table has no design-level row;
  used here: the customary basic-intensity values 0.12 / 0.23 (0.34) / 0.45 (0.68) /
  0.90 (about 2.8 x frequent, as in the performance-based design practice of the code).
* Table 5.1.4-2, characteristic period Tg [s] by site class I0, I1, II, III, IV and
  design group 1, 2, 3; increased by 0.05 s for rare earthquakes (clause 5.1.4).
* Clause 5.1.5, damping adjustment: gamma = 0.9 + (0.05 - z)/(0.3 + 6 z),
  eta1 = 0.02 + (0.05 - z)/(4 + 32 z) >= 0, eta2 = 1 + (0.05 - z)/(0.08 + 1.6 z) >= 0.55.

The paper's "minor", "medium" and "major" earthquakes are the frequent, design and rare
levels.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from rtdsst.constants import GAL, STANDARD_GRAVITY
from rtdsst.errors import ConfigError

INTENSITIES = ("6", "7", "7.5", "8", "8.5", "9")
LEVELS = ("frequent", "design", "rare")
SITE_CLASSES = ("I0", "I1", "II", "III", "IV")
DESIGN_GROUPS = (1, 2, 3)

#: Spellings of each level (lower case).
LEVEL_ALIASES = {
    "frequent": "frequent", "minor": "frequent", "small": "frequent", "sle": "frequent",
    "design": "design", "medium": "design", "moderate": "design", "basic": "design", "fortification": "design",
    "rare": "rare", "major": "rare", "severe": "rare", "large": "rare",
}

# Table 5.1.2-2 [cm/s^2].
_PGA_GAL = {
    "frequent": {"6": 18, "7": 35, "7.5": 55, "8": 70, "8.5": 110, "9": 140},
    "design": {"6": 50, "7": 100, "7.5": 150, "8": 200, "8.5": 300, "9": 400},
    "rare": {"6": 125, "7": 220, "7.5": 310, "8": 400, "8.5": 510, "9": 620},
}
# Table 5.1.4-1 (design row: see the module docstring).
_ALPHA_MAX = {
    "frequent": {"6": 0.04, "7": 0.08, "7.5": 0.12, "8": 0.16, "8.5": 0.24, "9": 0.32},
    "design": {"6": 0.12, "7": 0.23, "7.5": 0.34, "8": 0.45, "8.5": 0.68, "9": 0.90},
    "rare": {"6": 0.28, "7": 0.50, "7.5": 0.72, "8": 0.90, "8.5": 1.20, "9": 1.40},
}
# Table 5.1.4-2 [s], rows design group 1..3, columns site class I0..IV.
_TG = {
    1: (0.20, 0.25, 0.35, 0.45, 0.65),
    2: (0.25, 0.30, 0.40, 0.55, 0.75),
    3: (0.30, 0.35, 0.45, 0.65, 0.90),
}
RARE_TG_INCREMENT = 0.05

#: Upper end of the code spectrum [s].
SPECTRUM_MAX_PERIOD = 6.0


def normalise_intensity(value: str | float | int) -> str:
    """Intensity as a table key (``8`` -> ``"8"``, ``"VIII"`` -> ``"8"``, ``8.5`` -> ``"8.5"``)."""
    text = str(value).strip().upper()
    roman = {"VI": "6", "VII": "7", "VIII": "8", "IX": "9"}
    text = roman.get(text, text)
    try:
        number = float(text)
    except ValueError:
        raise ConfigError(f"intensity {value!r} unknown; expected one of {', '.join(INTENSITIES)}") from None
    key = f"{number:g}"
    if key not in INTENSITIES:
        raise ConfigError(f"intensity {value!r} unknown; expected one of {', '.join(INTENSITIES)}")
    return key


def normalise_level(value: str) -> str:
    """Level name (frequent/design/rare) from it or an alias (minor/medium/major ...)."""
    key = LEVEL_ALIASES.get(str(value).strip().lower())
    if key is None:
        raise ConfigError(
            f"earthquake level {value!r} unknown; expected frequent, design or rare "
            "(or minor, medium, major)"
        )
    return key


def normalise_site(value: str) -> str:
    """Site class key (``"iii"`` -> ``"III"``, ``"3"`` -> ``"III"``)."""
    text = str(value).strip().upper().replace("_", "")
    text = {"0": "I0", "1": "I1", "2": "II", "3": "III", "4": "IV", "I": "I1"}.get(text, text)
    if text not in SITE_CLASSES:
        raise ConfigError(f"site class {value!r} unknown; expected one of {', '.join(SITE_CLASSES)}")
    return text


def normalise_group(value: str | int) -> int:
    """Design earthquake group 1, 2 or 3."""
    try:
        group = int(str(value).strip())
    except ValueError:
        group = -1
    if group not in DESIGN_GROUPS:
        raise ConfigError(f"design group {value!r} unknown; expected 1, 2 or 3")
    return group


def parse_level(text: str, default_intensity: str = "8") -> tuple[str, str]:
    """Read a preset like ``8-frequent``, ``8:design``, ``8.5 rare`` or ``minor``.

    Parameters
    ----------
    text : str
        The preset: an intensity and a level in either order, or a level alone.
    default_intensity : str
        The intensity of a preset that names only the level.

    Returns
    -------
    (intensity, level)
        The intensity defaults to ``default_intensity`` (the paper's 8) when the text
        names only the level.
    """
    parts = [p for p in re.split(r"[\s:/_-]+", str(text).strip()) if p]
    if len(parts) == 1:
        return normalise_intensity(default_intensity), normalise_level(parts[0])
    if len(parts) == 2:
        try:
            return normalise_intensity(parts[0]), normalise_level(parts[1])
        except ConfigError:
            pass
        try:
            return normalise_intensity(parts[1]), normalise_level(parts[0])
        except ConfigError:
            pass
    raise ConfigError(
        f"--level {text!r}: expected INTENSITY-LEVEL such as 8-frequent, 8:design, 7.5-rare, "
        "or a level alone (frequent, design, rare, minor, medium, major)"
    )


def preset_pga(intensity: str | float, level: str) -> float:
    """Peak acceleration for time-history analysis [m/s^2] (Table 5.1.2-2).

    Parameters
    ----------
    intensity : str or float
        Seismic fortification intensity (6, 7, 7.5, 8, 8.5, 9 or roman VI to IX).
    level : str
        Earthquake level: frequent, design or rare (or an alias: minor, medium, major).

    Returns
    -------
    float
        The peak acceleration [m/s^2].
    """
    # Divide by 1/GAL (= 100 exactly) so 70 gal reads 0.7, not 0.7000000000000001.
    return _PGA_GAL[normalise_level(level)][normalise_intensity(intensity)] / (1.0 / GAL)


def alpha_max(intensity: str | float, level: str) -> float:
    """Maximum seismic influence coefficient alpha_max [-] (Table 5.1.4-1).

    Parameters
    ----------
    intensity, level : str or float, str
        Seismic fortification intensity and earthquake level, as for :func:`preset_pga`.

    Returns
    -------
    float
        alpha_max [-].
    """
    return _ALPHA_MAX[normalise_level(level)][normalise_intensity(intensity)]


def characteristic_period(site: str, group: int | str, level: str = "frequent") -> float:
    """Characteristic period Tg [s] (Table 5.1.4-2), plus 0.05 s for the rare level.

    Parameters
    ----------
    site : str
        Site class: I0, I1, II, III or IV (or 0 to 4).
    group : int or str
        Design earthquake group: 1, 2 or 3.
    level : str
        Earthquake level: frequent, design or rare (or an alias).

    Returns
    -------
    float
        Tg [s].
    """
    tg = _TG[normalise_group(group)][SITE_CLASSES.index(normalise_site(site))]
    return tg + (RARE_TG_INCREMENT if normalise_level(level) == "rare" else 0.0)


def damping_factors(damping: float) -> tuple[float, float, float]:
    """(gamma, eta1, eta2) of clause 5.1.5 for the damping ratio ``damping``."""
    z = float(damping)
    if not 0.0 < z < 1.0:
        raise ConfigError(f"damping ratio {damping!r}: expected a fraction between 0 and 1 (e.g. 0.05)")
    gamma = 0.9 + (0.05 - z) / (0.3 + 6.0 * z)
    eta1 = max(0.02 + (0.05 - z) / (4.0 + 32.0 * z), 0.0)
    eta2 = max(1.0 + (0.05 - z) / (0.08 + 1.6 * z), 0.55)
    return gamma, eta1, eta2


def design_alpha(period, a_max: float, tg: float, damping: float = 0.05) -> np.ndarray:
    """Seismic influence coefficient alpha(T) [-] of clause 5.1.5 (Sa = alpha * g).

    Rising line from 0.45 alpha_max at T = 0 to eta2 alpha_max at 0.1 s, plateau to Tg,
    curve (Tg/T)^gamma eta2 alpha_max to 5 Tg, then the line
    [eta2 0.2^gamma - eta1 (T - 5 Tg)] alpha_max to 6 s. Beyond 6 s the code gives
    nothing; the line is continued (flagged by callers that plot it).
    """
    t = np.asarray(period, dtype=float)
    gamma, eta1, eta2 = damping_factors(damping)
    alpha = np.empty_like(t)
    rise = t < 0.1
    plateau = (t >= 0.1) & (t <= tg)
    curve = (t > tg) & (t <= 5.0 * tg)
    tail = t > 5.0 * tg
    alpha[rise] = 0.45 + 10.0 * (eta2 - 0.45) * t[rise]
    alpha[plateau] = eta2
    alpha[curve] = (tg / t[curve]) ** gamma * eta2
    alpha[tail] = eta2 * 0.2**gamma - eta1 * (t[tail] - 5.0 * tg)
    return np.maximum(alpha, 0.0) * a_max


@dataclass(frozen=True)
class DesignSpectrum:
    """A GB 50011 design spectrum.

    The attributes are the normalised parameters and the derived ``alpha_max``, ``tg`` [s]
    and ``pga`` (the Table 5.1.2-2 time-history peak [m/s^2]).

    Parameters
    ----------
    site : str
        Site class: I0, I1, II, III or IV (or 0 to 4).
    group : int
        Design earthquake group: 1, 2 or 3.
    intensity : str
        Seismic fortification intensity (6, 7, 7.5, 8, 8.5, 9 or roman VI to IX).
    level : str
        Earthquake level: frequent, design or rare (or an alias: minor, medium, major).
    damping : float
        Damping ratio, between 0 and 1.
    """

    site: str = "III"
    group: int = 1
    intensity: str = "8"
    level: str = "frequent"
    damping: float = 0.05

    def __post_init__(self) -> None:
        object.__setattr__(self, "site", normalise_site(self.site))
        object.__setattr__(self, "group", normalise_group(self.group))
        object.__setattr__(self, "intensity", normalise_intensity(self.intensity))
        object.__setattr__(self, "level", normalise_level(self.level))
        damping_factors(self.damping)  # validates
        object.__setattr__(self, "damping", float(self.damping))

    @property
    def alpha_max(self) -> float:
        return alpha_max(self.intensity, self.level)

    @property
    def tg(self) -> float:
        return characteristic_period(self.site, self.group, self.level)

    @property
    def pga(self) -> float:
        return preset_pga(self.intensity, self.level)

    def pseudo_acceleration(self, period) -> np.ndarray:
        """Target pseudo-spectral acceleration Sa(T) = alpha(T) g [m/s^2]."""
        return design_alpha(period, self.alpha_max, self.tg, self.damping) * STANDARD_GRAVITY

    def label(self) -> str:
        return (
            f"GB 50011 site {self.site}, group {self.group}, intensity {self.intensity}, {self.level} "
            f"(alpha_max {self.alpha_max:g}, Tg {self.tg:.2f} s, zeta {self.damping:g})"
        )
