"""Registers the built-in compensation methods with :func:`make_compensator`."""

from __future__ import annotations

from dataclasses import dataclass

from rtdsst.compensation.adaptive import make_adaptive
from rtdsst.compensation.base import parse_params, register_compensator
from rtdsst.compensation.idcs import make_idcs
from rtdsst.compensation.inverse_ff import make_inverse_ff
from rtdsst.compensation.none import NoCompensation
from rtdsst.compensation.polynomial import make_polynomial


@dataclass(frozen=True)
class _NoParams:
    """``none`` takes no parameters."""


def _make_none(spec, table, dt):
    parse_params("none", _NoParams, spec.params)
    return NoCompensation(dt)


register_compensator("none")(_make_none)
register_compensator("idcs")(make_idcs)
register_compensator("inverse_ff")(make_inverse_ff)
register_compensator("polynomial")(make_polynomial)
register_compensator("adaptive")(make_adaptive)
