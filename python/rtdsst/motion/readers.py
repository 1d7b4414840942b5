"""Readers of ground-motion files: PEER NGA ``.AT2``, FEMA P695, two-column, single-column, CSV.

Every problem with a file is reported as one :class:`~rtdsst.errors.MotionFileError`
that names the file, the line where it can, what was found and what was expected.

Formats (picked from the content unless ``fmt`` is given):

``at2``
    PEER NGA: header lines ending with the one that holds ``NPTS= n, DT= dt`` (or the
    older ``n dt NPTS, DT``), then the values, any number per line. Units are read from
    the header (``UNITS OF G``, ``units are (g)``); PEER records without such a line
    are in g.
``fema-p695``
    The text exports of the FEMA P695 record sets: a header (``#`` comment lines, or
    plain text as in an AT2 file) whose last line holds ``NPTS= n  DT= dt``, then lines
    of ``time acceleration``. The acceleration is in g unless the header declares
    another unit; the time column must be spaced by DT and hold NPTS rows.
``two-column``
    Lines of ``time acceleration`` (blanks, tabs or commas between). The time step is
    the uniform spacing of the time column.
``single-column``
    One acceleration value per line; the time step must be given (``dt=`` option, on
    the command line ``--record-dt``, or a ``# dt = 0.01`` comment line).
``csv``
    A header line naming the columns (e.g. ``time,acc (g)``), then rows. The
    acceleration column is the one whose name contains ``acc`` (or the only non-time
    column); the unit may be in brackets in its name. Without a time column the time
    step must be given.

In every text format lines starting with ``#`` are comments; ``# dt = 0.01``,
``# units = g`` and ``# npts = 1000`` comment lines (or one ``# NPTS= n, DT= dt``
line) declare those values, and the reader checks the data against them.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rtdsst.errors import ConfigError, MotionFileError
from rtdsst.motion.record import GroundMotion
from rtdsst.motion.units import KNOWN_UNITS, normalise_unit, unit_factor

FORMATS = ("auto", "at2", "fema-p695", "two-column", "single-column", "csv")

#: Largest relative deviation of a time step from the mean step still taken as uniform.
#: Covers times printed with few digits; a dropped or doubled sample (100 %) fails.
TIME_STEP_TOLERANCE = 0.01

_NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eEdD][-+]?\d+)?"
_NUMBER_RE = re.compile(_NUMBER)
_NUMBERS_RUN_RE = re.compile(rf"(?:{_NUMBER})+")
_AT2_NEW_RE = re.compile(rf"NPTS\s*=\s*(\d+)\s*,?\s*DT\s*=\s*({_NUMBER})", re.IGNORECASE)
_AT2_OLD_RE = re.compile(rf"^\s*(\d+)\s+({_NUMBER})\s+NPTS", re.IGNORECASE)
_UNITS_OF_RE = re.compile(r"UNITS\s+OF\s+([A-Za-z/^*0-9]+)", re.IGNORECASE)
_UNITS_ARE_RE = re.compile(r"units?\s*(?:are|is|:|=)\s*\(?\s*([A-Za-z/^*0-9]+)\s*\)?", re.IGNORECASE)
_COMMENT_KV_RE = re.compile(r"^[#%]\s*([A-Za-z_]+)\s*[:=]\s*(.+?)\s*$")
_BRACKET_RE = re.compile(r"[\(\[]\s*([^\)\]]+?)\s*[\)\]]")
#: "acceleration in g", "Acceleration (g)" in a FEMA P695 header
_IN_UNIT_RE = re.compile(r"acc\w*\s*(?:in|\[|\()\s*(g|m/s\^?2|cm/s\^?2|gal)\b", re.IGNORECASE)


@dataclass(frozen=True)
class _Declared:
    """Values a file declares for itself (None if it does not)."""

    units: str | None = None
    dt: float | None = None
    npts: int | None = None
    units_line: int | None = None
    dt_line: int | None = None
    npts_line: int | None = None


def read_motion(
    path: str | Path,
    *,
    units: str | None = None,
    dt: float | None = None,
    fmt: str = "auto",
    name: str | None = None,
) -> GroundMotion:
    """Read a ground-motion file into a :class:`GroundMotion` (acceleration in m/s^2).

    Parameters
    ----------
    path : str or Path
        The file.
    units : str, optional
        Acceleration unit of the values (``g``, ``m/s^2``, ``cm/s^2``/``gal``,
        ``mm/s^2``) when the file does not declare it. If the file declares a
        different one, the file is refused (which one is right cannot be guessed).
    dt : float, optional
        Time step [s] for files without a time column or header; must agree with
        the file's own value if it has one.
    fmt : str
        One of :data:`FORMATS`; ``"auto"`` looks at the content.
    name : str, optional
        Label of the motion; default the file name without extension.

    Returns
    -------
    GroundMotion
        The record, acceleration in m/s^2.

    Raises
    ------
    MotionFileError
        On any problem with the file or its values.
    """
    path = Path(path)
    if fmt not in FORMATS:
        raise ConfigError(f"motion format {fmt!r} unknown; expected one of {', '.join(FORMATS)}")
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise MotionFileError(f"{path}: no such ground-motion file") from None
    except IsADirectoryError:
        raise MotionFileError(f"{path}: is a directory, expected a ground-motion file") from None
    except OSError as exc:
        raise MotionFileError(f"{path}: cannot be read ({exc.strerror or exc})") from None
    if b"\x00" in raw:
        raise MotionFileError(f"{path}: binary content; expected a text ground-motion file")
    lines = raw.decode("utf-8", errors="replace").splitlines()
    if not any(line.strip() for line in lines):
        raise MotionFileError(f"{path}: the file is empty; expected a ground-motion record")
    if dt is not None and not (math.isfinite(float(dt)) and float(dt) > 0):
        raise ConfigError(f"motion time step dt must be a finite number > 0 s, got {dt!r}")

    reader = _Reader(path, lines, units=units, dt=None if dt is None else float(dt))
    chosen = reader.detect() if fmt == "auto" else fmt
    acc_raw, step, meta = {
        "at2": reader.read_at2,
        "fema-p695": reader.read_fema,
        "two-column": reader.read_two_column,
        "single-column": reader.read_single_column,
        "csv": reader.read_csv,
    }[chosen]()
    unit, unit_source = meta.pop("_unit")
    try:
        factor = unit_factor(unit)
    except ConfigError:
        raise MotionFileError(f"{path}: unknown acceleration unit {unit!r}; "
                              f"expected one of {', '.join(KNOWN_UNITS)}") from None
    meta.update(format=chosen, file=str(path), units=normalise_unit(unit), unit_source=unit_source)
    if acc_raw.size < 2:
        raise MotionFileError(f"{path}: holds {acc_raw.size} acceleration value(s); expected at least 2")
    return GroundMotion(
        dt=step,
        acceleration=acc_raw * factor,
        name=name or path.stem,
        source=str(path),
        metadata=meta,
    )


class _Reader:
    """Parses the lines of one file; each method returns (values, dt, metadata)."""

    def __init__(self, path: Path, lines: list[str], *, units: str | None, dt: float | None) -> None:
        self.path = path
        self.lines = lines
        self.units_option = units
        self.dt_option = dt
        if units is not None and normalise_unit(units) is None:
            raise ConfigError(f"unknown acceleration unit {units!r} (units option); "
                              f"expected one of {', '.join(KNOWN_UNITS)}")

    # --- helpers ------------------------------------------------------------------
    def fail(self, message: str, line: int | None = None) -> MotionFileError:
        where = f"{self.path}, line {line}" if line is not None else f"{self.path}"
        return MotionFileError(f"{where}: {message}")

    def content(self, start: int = 0) -> list[tuple[int, str]]:
        """(1-based line number, stripped text) of non-blank, non-comment lines."""
        out = []
        for i in range(start, len(self.lines)):
            text = self.lines[i].strip()
            if text and not text.startswith(("#", "%")):
                out.append((i + 1, text))
        return out

    def declared(self) -> _Declared:
        """Values declared in ``# key = value`` comment lines (or a ``# NPTS= n, DT= dt`` one)."""
        units = dt = npts = units_line = dt_line = npts_line = None
        for i, line in enumerate(self.lines):
            text = line.strip()
            if not text.startswith(("#", "%")):
                continue
            header = _AT2_NEW_RE.search(text)
            if header:
                npts, npts_line = int(header.group(1)), i + 1
                dt, dt_line = self.positive_dt(header.group(2), i + 1), i + 1
                continue
            match = _COMMENT_KV_RE.match(text)
            if not match:
                continue
            key, value = match.group(1).lower(), match.group(2)
            if key in ("units", "unit"):
                units, units_line = value, i + 1
            elif key == "dt":
                dt, dt_line = self.positive_dt(value.split()[0], i + 1), i + 1
            elif key == "npts":
                try:
                    npts, npts_line = int(value), i + 1
                except ValueError:
                    raise self.fail(f"declared npts = {value!r}; expected a whole number", i + 1) from None
        return _Declared(units=units, dt=dt, npts=npts, units_line=units_line, dt_line=dt_line, npts_line=npts_line)

    def positive_dt(self, token: str, line: int) -> float:
        dt = self.number(token, line, "a time step dt [s]")
        if not dt > 0:
            raise self.fail(f"declared time step dt = {token!r}; expected a number > 0 s", line)
        return dt

    def number(self, token: str, line: int, expected: str = "a number") -> float:
        try:
            value = float(token.replace("D", "E").replace("d", "e"))
        except ValueError:
            if re.search(r"nan|inf", token, re.IGNORECASE):
                raise self.fail(f"value {token!r} is not finite; expected {expected}", line) from None
            raise self.fail(f"cannot read {token!r}; expected {expected}", line) from None
        if not math.isfinite(value):
            raise self.fail(f"value {token!r} is not finite; expected {expected}", line)
        return value

    def numbers(self, text: str, line: int, sep: str | None = None) -> list[float]:
        """All numbers on a line; run-together fixed-width fields are split."""
        out: list[float] = []
        for token in (text.replace(",", " ").split() if sep is None else [t.strip() for t in text.split(sep)]):
            if token == "" and sep is not None:
                raise self.fail(f"empty field in {text!r}; expected a number", line)
            try:
                out.append(self.number(token, line))
            except MotionFileError:
                # 8F10.5 fields of large negative values touch: "-0.12345-0.23456".
                if sep is None and _NUMBERS_RUN_RE.fullmatch(token) and token.lower() not in ("nan", "inf"):
                    out.extend(self.number(t, line) for t in _NUMBER_RE.findall(token))
                else:
                    raise
        return out

    def resolve_units(self, declared: str | None, where: str, line: int | None) -> tuple[str, str]:
        """Pick the unit from the file and the option; refuse conflicts and unknowns."""
        if declared is not None and normalise_unit(declared) is None:
            raise self.fail(f"unknown acceleration unit {declared!r} ({where}); "
                            f"expected one of {', '.join(KNOWN_UNITS)}", line)
        option = self.units_option
        if declared is not None and option is not None and normalise_unit(declared) != normalise_unit(option):
            raise self.fail(
                f"the file declares units {declared!r} ({where}) but the units option says {option!r}; "
                "remove the option or fix the file",
                line,
            )
        if declared is not None:
            return declared, "file"
        if option is not None:
            return option, "option"
        raise self.fail(f"acceleration units not declared; give the units option (one of {', '.join(KNOWN_UNITS)}) "
                        "or a '# units = g' line")

    def resolve_dt(self, from_file: float | None, where: str, line: int | None = None) -> float:
        option = self.dt_option
        if from_file is not None and option is not None and not math.isclose(from_file, option, rel_tol=1e-6):
            raise self.fail(f"the file gives dt = {from_file:g} s ({where}) but the dt option says {option:g} s; "
                            "expected the same time step (remove the option or fix the file)", line)
        if from_file is not None:
            return from_file
        if option is not None:
            return option
        raise self.fail("no time step: the file has no time column and declares no dt; expected the dt option "
                        "(--record-dt on the command line) or a '# dt = 0.01' line")

    def check_declared_dt(self, declared: _Declared, step: float, where: str) -> None:
        """A time column must agree with a declared dt (DT header or ``# dt`` comment)."""
        if declared.dt is not None and abs(step - declared.dt) > TIME_STEP_TOLERANCE * declared.dt:
            raise self.fail(f"the header declares dt = {declared.dt:g} s but the {where} is spaced by {step:g} s; "
                            "expected the same time step", declared.dt_line)

    def check_npts(self, expected: int | None, values: np.ndarray, where: str, line: int | None,
                   rows: str = "values") -> None:
        if expected is None or expected == values.size:
            return
        hint = "is the record truncated, or the header wrong?"
        if rows == "values" and values.size == 2 * expected:
            hint = ("the file holds twice as many numbers: if its lines are time and acceleration pairs, "
                    "read it with the fema-p695 or two-column format")
        raise self.fail(f"{where} says NPTS = {expected} but the file holds {values.size} {rows}; "
                        f"expected {expected} {rows} ({hint})", line)

    # --- format detection -----------------------------------------------------------
    def detect(self) -> str:
        for i, line in enumerate(self.lines[:40]):
            if _AT2_NEW_RE.search(line) or (i < 12 and _AT2_OLD_RE.search(line)):
                return "fema-p695" if self.pairs_follow(i) else "at2"
        content = self.content()
        if not content:
            raise self.fail("holds only comments; expected acceleration values")
        first_line, first = content[0]
        if re.search(r"[A-Za-z_]", first) and not _looks_numeric(first):
            return "csv"
        columns = len(first.replace(",", " ").split())
        if columns == 1:
            return "single-column"
        if columns == 2:
            return "two-column"
        raise self.fail(
            f"found {columns} columns and no header; expected 1 (acceleration) or 2 (time, acceleration) "
            "columns, a CSV header line, or a PEER .AT2 header with NPTS and DT",
            first_line,
        )

    def pairs_follow(self, header: int) -> bool:
        """True if the lines after an NPTS/DT header are (time, value) rows: a FEMA P695 export.

        An AT2 file has any number of values per line; the FEMA P695 exports have two,
        the first of which (the time) advances by DT.
        """
        match = _AT2_NEW_RE.search(self.lines[header]) or _AT2_OLD_RE.search(self.lines[header])
        try:
            dt = float(match.group(2).replace("D", "E").replace("d", "e"))
            rows = []
            for _line_no, text in self.content(header + 1)[:3]:
                values = text.replace(",", " ").split()
                if len(values) != 2:
                    return False
                rows.append(float(values[0].replace("D", "E").replace("d", "e")))
        except ValueError:
            return False
        if len(rows) < 2 or not dt > 0:
            return False
        steps = np.diff(rows)
        return bool(np.all(np.abs(steps - dt) <= TIME_STEP_TOLERANCE * dt))

    # --- formats --------------------------------------------------------------------
    def npts_header(self, expected: str) -> tuple[int, int, float]:
        """(0-based line index, NPTS, DT) of the ``NPTS= n, DT= dt`` line of an AT2 or FEMA P695 header."""
        for i, line in enumerate(self.lines[:40]):
            match = _AT2_NEW_RE.search(line) or _AT2_OLD_RE.search(line)
            if match:
                return i, int(match.group(1)), self.positive_dt(match.group(2), i + 1)
        raise self.fail(f"no 'NPTS= n, DT= dt' header line in the first 40 lines; expected {expected}")

    def header_unit(self, header_end: int, convention: str, where: str) -> tuple[str, str]:
        """The unit a header declares (``UNITS OF G``, ``units are (g)``, ``acceleration in g``), else g."""
        for i in range(header_end + 1):
            line = self.lines[i]
            found = _UNITS_OF_RE.search(line) or _UNITS_ARE_RE.search(line) or _IN_UNIT_RE.search(line)
            if found:
                return self.resolve_units(found.group(1), where, i + 1)
        if self.units_option is None:
            return "g", convention
        return self.resolve_units(None, where, None)

    def read_at2(self):
        header_end, npts, dt_file = self.npts_header("a PEER .AT2 file")
        unit, source = self.header_unit(header_end, "AT2 convention (PEER records are in g)", "AT2 header")
        values: list[float] = []
        for line_no, text in self.content(header_end + 1):
            values.extend(self.numbers(text, line_no))
        acc = np.asarray(values, dtype=float)
        if acc.size == 0:
            raise self.fail(f"the header announces NPTS = {npts} but no values follow; expected {npts} values after it",
                            header_end + 1)
        self.check_npts(npts, acc, "the AT2 header", header_end + 1)
        step = self.resolve_dt(dt_file, "AT2 header", header_end + 1)
        header = [line.strip() for line in self.lines[:header_end + 1]]
        return acc, step, {"_unit": (unit, source), "header": header}

    def read_two_column(self):
        declared = self.declared()
        a, step, t0, line = self.time_value_rows(self.content())
        self.check_declared_dt(declared, step, "time column")
        self.check_npts(declared.npts, a, "the npts declaration", declared.npts_line)
        unit = self.resolve_units(declared.units, "units comment", declared.units_line)
        return a, self.resolve_dt(step, "time column", line), {"_unit": unit, "start_time": t0}

    def time_value_rows(self, content: list[tuple[int, str]]) -> tuple[np.ndarray, float, float, int | None]:
        """(acceleration, dt, start time, first data line) of ``time acceleration`` rows."""
        time, acc, lines = [], [], []
        for line_no, text in content:
            row = self.numbers(text, line_no)
            if len(row) != 2:
                raise self.fail(f"found {len(row)} values; expected 2 (time [s], acceleration)", line_no)
            time.append(row[0])
            acc.append(row[1])
            lines.append(line_no)
        step, t0 = self.check_time(np.asarray(time), lines)
        return np.asarray(acc), step, t0, lines[0] if lines else None

    def read_fema(self):
        """FEMA P695: an NPTS/DT header (commented or not), then (time [s], acceleration) rows."""
        header_end, npts, dt_file = self.npts_header("a FEMA P695 record (NPTS/DT header, then time and "
                                                     "acceleration columns)")
        rows = self.content(header_end + 1)
        if not rows:
            raise self.fail(f"the header announces NPTS = {npts} but no rows follow; expected {npts} lines of "
                            "time [s] and acceleration", header_end + 1)
        a, step, t0, _first = self.time_value_rows(rows)
        if abs(step - dt_file) > TIME_STEP_TOLERANCE * dt_file:
            raise self.fail(f"the header declares DT = {dt_file:g} s but the time column is spaced by {step:g} s; "
                            "expected the same time step", header_end + 1)
        self.check_npts(npts, a, "the FEMA P695 header", header_end + 1, rows="rows of time and acceleration")
        unit, source = self.header_unit(header_end, "FEMA P695 convention (accelerations in g)", "FEMA P695 header")
        header = [line.strip() for line in self.lines[:header_end + 1]]
        return a, self.resolve_dt(dt_file, "FEMA P695 header", header_end + 1), \
            {"_unit": (unit, source), "header": header, "start_time": t0}

    def read_single_column(self):
        declared = self.declared()
        values = []
        for line_no, text in self.content():
            row = self.numbers(text, line_no)
            if len(row) != 1:
                raise self.fail(f"found {len(row)} values; expected 1 acceleration value per line", line_no)
            values.append(row[0])
        a = np.asarray(values)
        self.check_npts(declared.npts, a, "the npts declaration", declared.npts_line)
        step = self.resolve_dt(declared.dt, "dt comment", declared.dt_line)
        unit = self.resolve_units(declared.units, "units comment", declared.units_line)
        return a, step, {"_unit": unit}

    def read_csv(self):
        declared = self.declared()
        content = self.content()
        header_line, header = content[0]
        sep = "," if "," in header else (";" if ";" in header else None)
        names = [n.strip().strip('"').strip("'") for n in (header.split(sep) if sep else header.split())]
        lowered = [n.lower() for n in names]
        time_col = next((i for i, n in enumerate(lowered) if re.match(r"^t(ime)?\b", n) or n.startswith("time")), None)
        acc_cols = [i for i, n in enumerate(lowered) if "acc" in n]
        others = [i for i in range(len(names)) if i != time_col]
        if len(acc_cols) == 1:
            acc_col = acc_cols[0]
        elif len(others) == 1:
            acc_col = others[0]
        else:
            raise self.fail(
                f"cannot tell the acceleration column among {names}; expected one column whose name contains 'acc'",
                header_line,
            )
        unit_match = _BRACKET_RE.search(names[acc_col])
        declared_unit = unit_match.group(1) if unit_match else declared.units
        unit_where = "CSV header" if unit_match else "units comment"
        unit_line = header_line if unit_match else declared.units_line
        if time_col is not None:
            t_unit = _BRACKET_RE.search(names[time_col])
            if t_unit and t_unit.group(1).lower() not in ("s", "sec", "second", "seconds"):
                raise self.fail(f"time column unit {t_unit.group(1)!r}; expected seconds (s)", header_line)
        rows = []
        lines = []
        for line_no, text in content[1:]:
            row = self.numbers(text, line_no, sep)
            if len(row) != len(names):
                raise self.fail(f"found {len(row)} fields; expected {len(names)} as in the header {names}", line_no)
            rows.append(row)
            lines.append(line_no)
        if not rows:
            raise self.fail("has a header but no data rows; expected acceleration values", header_line)
        data = np.asarray(rows, dtype=float)
        a = data[:, acc_col]
        meta = {}
        if time_col is not None:
            step, t0 = self.check_time(data[:, time_col], lines)
            self.check_declared_dt(declared, step, "time column")
            step = self.resolve_dt(step, "time column", lines[0])
            meta["start_time"] = t0
        else:
            step = self.resolve_dt(declared.dt, "dt comment", declared.dt_line)
        self.check_npts(declared.npts, a, "the npts declaration", declared.npts_line)
        unit = self.resolve_units(declared_unit, unit_where, unit_line)
        meta.update(_unit=unit, columns=names)
        return a, step, meta

    def check_time(self, t: np.ndarray, lines: list[int]) -> tuple[float, float]:
        """Check a time column is increasing and uniform; return (dt, start time)."""
        if t.size < 2:
            raise self.fail(f"holds {t.size} sample(s); expected at least 2", lines[0] if lines else None)
        steps = np.diff(t)
        bad = np.flatnonzero(steps <= 0)
        if bad.size:
            i = int(bad[0]) + 1
            raise self.fail(
                f"time {t[i]:g} s does not increase from the previous {t[i - 1]:g} s; "
                "expected strictly increasing times",
                lines[i],
            )
        step = float((t[-1] - t[0]) / (t.size - 1))
        # Each step and the drift from the uniform grid must stay within the tolerance.
        step_dev = np.abs(steps - step)
        grid_dev = np.abs(t - (t[0] + step * np.arange(t.size)))
        limit = TIME_STEP_TOLERANCE * step
        if step_dev.max() > limit or grid_dev.max() > limit:
            i = int(np.argmax(step_dev)) + 1 if step_dev.max() > limit else int(np.argmax(grid_dev))
            raise self.fail(
                f"time step {t[i] - t[i - 1] if i > 0 else steps[0]:g} s at t = {t[i]:g} s differs from the mean "
                f"step {step:g} s by more than {TIME_STEP_TOLERANCE:.0%}; expected uniformly spaced times",
                lines[i],
            )
        return step, float(t[0])


def _looks_numeric(text: str) -> bool:
    """True if every field of ``text`` reads as a number (also nan/inf, caught later)."""
    for token in text.replace(",", " ").replace(";", " ").split():
        try:
            float(token.replace("D", "E").replace("d", "e"))
        except ValueError:
            return False
    return True
