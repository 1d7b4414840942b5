"""Load and validate a test description (TOML) against the schema, once.

Every problem raises :class:`rtdsst.errors.ConfigError` with one message naming the
file, the key (dotted path, e.g. ``soil.layers[2].density``), what was found and
what was expected.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import re
import tomllib
import typing
from importlib import resources
from pathlib import Path
from typing import Any

from rtdsst.config.fields import bounds_text, check_bounds
from rtdsst.config.schema import TestConfig
from rtdsst.errors import ConfigError

DEFAULT_CONFIG_NAME = "paper_ess.toml"


def default_config_path() -> Path:
    """Path of the built-in default test description (the paper's system).

    Returns
    -------
    Path
        The TOML file shipped in the package.
    """
    return Path(str(resources.files("rtdsst") / "data" / DEFAULT_CONFIG_NAME))


def load_config(path: str | Path | None = None) -> TestConfig:
    """Read and validate a test description; ``None`` loads the built-in default.

    A ``.json`` file is the effective description a launch writes into its run
    directory (``RUN_DIR/config.json``, :func:`write_config_json`); anything else is TOML.

    Parameters
    ----------
    path : str or Path or None
        The test description file (TOML, or the JSON a launch wrote); None: the built-in default.

    Returns
    -------
    TestConfig
        The validated test description.
    """
    path = default_config_path() if path is None else Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such config file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: cannot be read ({exc})") from None
    if path.suffix == ".json":
        try:
            data = json.loads(text)
        except ValueError as exc:
            raise ConfigError(f"{path}: cannot read the JSON test description ({exc})") from None
        return config_from_dict(data, source=str(path))
    return parse_config(text, source=str(path), base_dir=path.parent)


def write_config_json(config: TestConfig, path: str | Path) -> Path:
    """Write the effective test description as JSON (read back by :func:`load_config`).

    Parameters
    ----------
    config : TestConfig
        The validated test description.
    path : str or Path
        The file to write (replaced if it exists).

    Returns
    -------
    Path
        The file written.
    """
    from rtdsst.errors import OutputError

    path = Path(path)
    try:
        path.write_text(json.dumps(config_to_dict(config), indent=2) + "\n", encoding="utf-8")
    except OSError as exc:
        raise OutputError(f"{path}: cannot write the effective test description ({exc})") from None
    return path


def parse_config(text: str, source: str = "<string>", base_dir: str | Path | None = None) -> TestConfig:
    """Validate TOML text into a :class:`TestConfig`.

    Parameters
    ----------
    text : str
        The test description as TOML.
    source : str
        What the text came from (a file name), named in error messages.
    base_dir : str or Path or None
        The folder relative file names (keys declared ``path``) are taken from
        (:func:`load_config`: the file's own folder); None: the working directory.

    Returns
    -------
    TestConfig
        The validated test description.
    """
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{source}: not valid TOML: {exc}") from None
    return config_from_dict(data, source=source, base_dir=base_dir)


def config_from_dict(data: dict[str, Any], source: str = "<dict>", base_dir: str | Path | None = None) -> TestConfig:
    """Validate a plain dict (as TOML gives it) into a :class:`TestConfig`.

    Parameters
    ----------
    data : dict
        The test description as nested tables.
    source : str
        What the data came from, named in error messages.
    base_dir : str or Path or None
        A relative file name (a key declared ``path``) is made absolute against this folder
        (None: the working directory), so the config names the same file wherever it is used.

    Returns
    -------
    TestConfig
        The validated test description.
    """
    data = _absolute_paths(TestConfig, data, Path(base_dir) if base_dir is not None else Path.cwd())
    config = _build(TestConfig, data, "", source)
    return config


def replace_in(config: TestConfig, dotted: str, value: Any, source: str = "override") -> TestConfig:
    """A copy of ``config`` with one value replaced, validated like the file.

    Parameters
    ----------
    config : TestConfig
        The test description to copy.
    dotted : str
        The key to replace, its tables joined by dots (``"loop.rate"``).
    value : object
        The new value, as TOML would give it.
    source : str
        What the value came from, named in error messages.

    Returns
    -------
    TestConfig
        The validated copy; ``config`` is unchanged.
    """
    data = config_to_dict(config)
    node = data
    *parents, last = dotted.split(".")
    for key in parents:
        node = node.setdefault(key, {})
    node[last] = value
    return config_from_dict(data, source=source)


def config_to_dict(config: Any) -> Any:
    """The config as plain TOML-like data (lists for tuples), e.g. for MCAP metadata.

    Parameters
    ----------
    config : object
        A :class:`TestConfig`, one of its sections or values.

    Returns
    -------
    object
        Dicts, lists and scalars only.
    """
    if dataclasses.is_dataclass(config):
        return {f.name: config_to_dict(getattr(config, f.name)) for f in dataclasses.fields(config)}
    if isinstance(config, tuple):
        return [config_to_dict(v) for v in config]
    if isinstance(config, dict):
        return {k: config_to_dict(v) for k, v in config.items()}
    return config


def config_digest(config: Any) -> str:
    """A stable hash of (part of) a config, used to key cached models.

    Parameters
    ----------
    config : object
        What :func:`config_to_dict` takes.

    Returns
    -------
    str
        16 hexadecimal digits of the SHA-256 of the config's JSON.
    """
    blob = json.dumps(config_to_dict(config), sort_keys=True, default=repr).encode()
    return hashlib.sha256(blob).hexdigest()[:16]


# ---------------------------------------------------------------------------


def _absolute_paths(cls: type, data: Any, base_dir: Path) -> Any:
    """A copy of ``data`` with the non-empty relative strings of ``path`` keys joined to ``base_dir``."""
    if not isinstance(data, dict):
        return data  # _build names the wrong type
    fields = {f.name: f for f in dataclasses.fields(cls)}
    hints = typing.get_type_hints(cls)
    out = dict(data)
    for name, value in data.items():
        if name not in fields:
            continue
        if dataclasses.is_dataclass(hints[name]):
            out[name] = _absolute_paths(hints[name], value, base_dir)
        elif fields[name].metadata.get("path") and isinstance(value, str) and value:
            out[name] = str((base_dir / Path(value).expanduser()).absolute())
    return out


def _where(path: str) -> str:
    return path or "(top level)"


def _fail(source: str, path: str, found: Any, expected: str) -> typing.NoReturn:
    raise ConfigError(f"{source}: [{_where(path)}] = {found!r}: expected {expected}")


def _build(cls: type, data: Any, path: str, source: str) -> Any:
    if not isinstance(data, dict):
        _fail(source, path, data, f"a table of {cls.__name__} keys")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        key = f"{path}.{unknown[0]}" if path else unknown[0]
        raise ConfigError(
            f"{source}: unknown key [{key}]; expected one of: {', '.join(sorted(fields))}"
        )
    values = {}
    for name, value in data.items():
        sub = f"{path}.{name}" if path else name
        values[name] = _convert(hints[name], value, fields[name].metadata, sub, source)
    try:
        obj = cls(**values)
    except TypeError as exc:  # a field without default left out
        raise ConfigError(f"{source}: [{_where(path)}]: {exc}") from None
    check = getattr(obj, "check", None)
    if check is not None:
        for key, expected in check():
            sub = f"{path}.{key}" if path else key
            found = obj
            for part in key.split("."):
                found = getattr(found, part, None)
            _fail(source, sub, found, expected)
    return obj


def _convert(hint: Any, value: Any, meta: Any, path: str, source: str) -> Any:
    origin = typing.get_origin(hint)
    if dataclasses.is_dataclass(hint):
        return _build(hint, value, path, source)
    if origin is tuple:
        (item_hint, _ellipsis) = typing.get_args(hint)
        if not isinstance(value, list):
            _fail(source, path, value, "a list")
        if meta.get("length") is not None and len(value) != meta["length"]:
            _fail(source, path, value, f"a list of {meta['length']} values")
        return tuple(
            _convert(item_hint, v, meta, f"{path}[{i}]", source) for i, v in enumerate(value)
        )
    if hint is dict or origin is dict:
        if not isinstance(value, dict):
            _fail(source, path, value, "a table")
        return dict(value)
    return _scalar(hint, value, meta, path, source)


def _scalar(hint: Any, value: Any, meta: Any, path: str, source: str) -> Any:
    unit = f" [{meta['unit']}]" if meta.get("unit") else ""
    if hint is bool:
        if not isinstance(value, bool):
            _fail(source, path, value, "true or false")
        return value
    if hint is str:
        if not isinstance(value, str):
            _fail(source, path, value, "a string")
        if meta.get("choices") and value not in meta["choices"]:
            _fail(source, path, value, "one of " + ", ".join(repr(c) for c in meta["choices"]))
        if meta.get("pattern") and not re.fullmatch(meta["pattern"][0], value):
            _fail(source, path, value, meta["pattern"][1])
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            _fail(source, path, value, f"an integer{unit}")
    elif hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            _fail(source, path, value, f"a number{unit}")
        value = float(value)
        if not math.isfinite(value):
            _fail(source, path, value, f"a finite number{unit}")
    else:  # pragma: no cover - schema error, not user error
        raise TypeError(f"unsupported schema type {hint!r} at {path}")
    if not check_bounds(value, meta):
        _fail(source, path, value, f"a value {bounds_text(meta)}{unit}")
    return value
