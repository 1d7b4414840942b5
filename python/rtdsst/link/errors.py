"""What the link to a table controller raises: bad settings, faults of a running link, a refused arming."""

from __future__ import annotations

from rtdsst.errors import RtdsstError
from rtdsst.safety.faults import Fault


class LinkError(RtdsstError, OSError):
    """The link cannot be opened as configured (a port in use, an address that cannot be reached).

    The message names the ``[table.link]`` key to change; the command line turns it into
    one line and exit code 2.
    """


class LinkFault(Fault):
    """A running link that cannot go on: the controller silent, samples held too long, a tripped controller.

    A :class:`rtdsst.safety.faults.Fault`: the node announces it and goes to its safe
    state; the message starts with ``link`` and names the controller's address.

    Parameters
    ----------
    cause : AbortCause
        Category, sent on the ``abort`` key.
    message : str
        Plain text for the lab engineer, starting with ``link``.
    step : int
        Control step at which it was seen (-1: unknown).
    node : str
        The failed process (default: the one that raises).
    """


class SensorCheckError(RtdsstError, ValueError):
    """The dry run's sensor check refuses to arm: a channel is dead, saturated or not a number."""
