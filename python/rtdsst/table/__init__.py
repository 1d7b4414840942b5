"""Shaking-table models: the nominal G(s) and the emulated "true" table (limits, delay, noise)."""

from rtdsst.table.discrete import ZohBlock
from rtdsst.table.emulated import EmulatedTable
from rtdsst.table.limits import CommandGovernor
from rtdsst.table.model import TableModel
from rtdsst.table.nominal import NominalTable

__all__ = ["CommandGovernor", "EmulatedTable", "NominalTable", "TableModel", "ZohBlock"]
