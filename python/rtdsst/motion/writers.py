"""Write a :class:`GroundMotion` as a text file that :func:`read_motion` reads back."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rtdsst.atomic import atomic_open
from rtdsst.errors import ConfigError, OutputError
from rtdsst.motion.record import GroundMotion

WRITE_FORMATS = ("csv", "two-column", "single-column")


def format_for_path(path: str | Path) -> str:
    """Default output format from the extension: ``.csv`` -> csv, else two-column."""
    return "csv" if Path(path).suffix.lower() == ".csv" else "two-column"


def write_motion(motion: GroundMotion, path: str | Path, fmt: str | None = None, digits: int = 12) -> Path:
    """Write ``motion`` (acceleration in m/s^2, ``digits`` significant digits: 17 reads back bit for bit).

    Parameters
    ----------
    motion : GroundMotion
        The record to write.
    path : str or Path
        Output file; its folder must exist.
    fmt : {"csv", "two-column", "single-column"}, optional
        Default from the extension (see :func:`format_for_path`). Every format
        declares its units (and dt where there is no time column), so the file
        reads back without options.
    digits : int
        Significant digits of the acceleration (17: the exact float64 values, as a
        run's ``motion.csv`` needs).

    Returns
    -------
    Path
        The file written.

    Raises
    ------
    OutputError
        If the file cannot be written.
    """
    path = Path(path)
    fmt = fmt or format_for_path(path)
    if fmt not in WRITE_FORMATS:
        raise ConfigError(f"output format {fmt!r} unknown; expected one of {', '.join(WRITE_FORMATS)}")
    comments = [
        f"# name = {motion.name}",
        f"# source = {motion.source}",
        "# units = m/s^2",
        f"# dt = {motion.dt!r}",
        f"# npts = {motion.npts}",
    ]
    t, a = motion.time, motion.acceleration
    if fmt == "csv":
        body = ["time (s),acc (m/s^2)"] + [f"{ti:.12g},{ai:.{digits}g}" for ti, ai in zip(t, a)]
    elif fmt == "two-column":
        body = [f"{ti:.12g} {ai:.{digits}g}" for ti, ai in zip(t, a)]
    else:
        body = [f"{ai:.{digits}g}" for ai in np.asarray(a)]
    try:
        with atomic_open(path, "w", encoding="utf-8") as fh:
            fh.write("\n".join(comments + body) + "\n")
    except OSError as exc:
        raise OutputError(f"{path}: cannot write the motion file ({exc.strerror or exc})") from None
    return path
