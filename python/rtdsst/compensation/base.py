"""The compensator interface, its registry and the parameter parsing the methods share.

A compensator turns, once per control sample, the *reference* (the table acceleration the
soil model wants at this sample) and the *measured* table acceleration of the previous
sample (the loop's one-sample delay) into the table drive command. All are in m/s^2.
"""

from __future__ import annotations

import dataclasses
import math
from abc import ABC, abstractmethod
from collections.abc import Callable
from typing import Any

from rtdsst.errors import ConfigError


class Compensator(ABC):
    """A discrete-time table compensator, stepped once per control sample.

    Subclasses are built once (validated, immutable parameters); :meth:`step` allocates
    no arrays and raises nothing (a non-finite input is treated as 0).

    Parameters
    ----------
    dt : float
        Control sample time [s], > 0.
    """

    #: registry name (``compensator.method``)
    name: str = ""

    def __init__(self, dt: float) -> None:
        if not (math.isfinite(dt) and dt > 0.0):
            raise ConfigError(f"compensator: sample time must be positive, got dt={dt!r} s")
        self.dt = float(dt)

    @abstractmethod
    def reset(self) -> None:
        """Back to the initial (rest) state."""

    @abstractmethod
    def step(self, reference: float, measured: float) -> float:
        """One sample: reference and previous-sample measurement [m/s^2] -> command [m/s^2]."""

    def __repr__(self) -> str:
        params = getattr(self, "params", None)
        return f"{type(self).__name__}(dt={self.dt!r}, params={params!r})"


_Factory = Callable[[Any, Any, float], Compensator]
_REGISTRY: dict[str, _Factory] = {}


def register_compensator(name: str) -> Callable[[_Factory], _Factory]:
    """Decorator: register ``factory(spec, table_spec, dt) -> Compensator`` under ``name``.

    Parameters
    ----------
    name : str
        The method's name in ``compensator.method``.

    Returns
    -------
    callable
        The decorator; it returns the factory unchanged.
    """

    def decorate(factory: _Factory) -> _Factory:
        _REGISTRY[name] = factory
        return factory

    return decorate


def _load_builtin() -> None:
    import rtdsst.compensation.methods  # noqa: F401  (registers the built-in methods)


def available_methods() -> tuple[str, ...]:
    """Names accepted by ``compensator.method``.

    Returns
    -------
    tuple of str
        The registered method names, sorted.
    """
    _load_builtin()
    return tuple(sorted(_REGISTRY))


def make_compensator(spec, table, dt: float) -> Compensator:
    """Build the compensator selected by ``spec.method``.

    Parameters
    ----------
    spec : CompensatorSpec
        :class:`rtdsst.config.schema.CompensatorSpec` (``method``, ``feedback_gain``, ``params``).
    table : TableSpec
        :class:`rtdsst.config.schema.TableSpec`: the nominal model the method may use.
    dt : float
        Control sample time [s].

    Returns
    -------
    Compensator
        The method's compensator.

    Raises
    ------
    ConfigError
        Unknown method or bad method parameter.
    """
    _load_builtin()
    factory = _REGISTRY.get(spec.method)
    if factory is None:
        raise ConfigError(
            f"compensator.method: unknown method {spec.method!r}; expected one of {', '.join(available_methods())}"
        )
    return factory(spec, table, dt)


def parse_params(method: str, params_type: type, given: dict) -> Any:
    """Build the frozen params dataclass of ``method`` from ``compensator.params``.

    Unknown keys and values of the wrong kind raise :class:`ConfigError` naming
    ``compensator.params.<key>``.
    """
    fields = {f.name: f for f in dataclasses.fields(params_type)}
    values = {}
    for key, value in dict(given or {}).items():
        if key not in fields:
            raise ConfigError(
                f"compensator.params.{key}: not a parameter of method {method!r}; "
                f"expected one of {', '.join(sorted(fields)) or '(none)'}"
            )
        default = fields[key].default
        if isinstance(default, bool):
            if not isinstance(value, bool):
                raise ConfigError(f"compensator.params.{key}: expected true or false, found {value!r}")
        elif isinstance(default, (int, float)) or default is None:
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ConfigError(f"compensator.params.{key}: expected a finite number, found {value!r}")
            if isinstance(default, int) and not isinstance(default, bool):
                if float(value) != int(value):
                    raise ConfigError(f"compensator.params.{key}: expected an integer, found {value!r}")
                value = int(value)
            else:
                value = float(value)
        elif isinstance(default, str):
            if not isinstance(value, str):
                raise ConfigError(f"compensator.params.{key}: expected a string, found {value!r}")
        values[key] = value
    result = params_type(**values)
    check = getattr(result, "check", None)
    if check is not None:
        for key, expected in check():
            raise ConfigError(
                f"compensator.params.{key}: found {getattr(result, key)!r}, expected {expected}"
            )
    return result


def finite_or_zero(value: float) -> float:
    """The value, or 0.0 if it is NaN or infinite (a compensator never propagates NaN)."""
    return value if math.isfinite(value) else 0.0
