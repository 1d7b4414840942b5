"""Physical constants, defined once for the whole package (SI units)."""

#: Standard gravity [m/s^2] (CGPM 1901), used for every g <-> m/s^2 conversion.
STANDARD_GRAVITY = 9.80665

#: 1 gal = 1 cm/s^2 [m/s^2].
GAL = 0.01
