"""Swappable shaking-table compensators (``compensator.method``) and their tracking study."""

from rtdsst.compensation.base import Compensator, available_methods, make_compensator, register_compensator

__all__ = ["Compensator", "available_methods", "make_compensator", "register_compensator"]
