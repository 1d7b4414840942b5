"""Small Markdown helpers: tables and number formatting."""

from __future__ import annotations

import math
from pathlib import Path

from rtdsst.errors import OutputError


def fmt(value, digits: int = 3, signed: bool = False) -> str:
    """A number for a table ('-' for None/NaN)."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    if isinstance(value, int):
        return str(value)
    return f"{value:+.{digits}f}" if signed else f"{value:.{digits}f}"


def table(headers: list[str], rows: list[list]) -> str:
    """A GitHub-flavoured Markdown table (cells converted with ``str``)."""
    head = "| " + " | ".join(headers) + " |"
    rule = "|" + "|".join("---" for _ in headers) + "|"
    body = ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join([head, rule, *body])


def image(alt: str, path: Path, relative_to: Path) -> str:
    return f"![{alt}]({path.relative_to(relative_to).as_posix()})"


def write_text(path: Path, text: str) -> Path:
    try:
        path.write_text(text, encoding="utf-8")
    except OSError as exc:
        raise OutputError(f"{path}: cannot be written ({exc.strerror or exc})") from None
    return path


def make_dir(path: Path) -> Path:
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"{path}: cannot create the output folder ({exc.strerror or exc})") from None
    return path
