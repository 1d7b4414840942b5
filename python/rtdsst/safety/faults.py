"""The one exception a node raises for a fault: what happened, where, and at which step."""

from __future__ import annotations

from rtdsst.bridge.wire import AbortCause


class Fault(RuntimeError):
    """A fault that aborts the test (every node then goes to its safe state).

    Parameters
    ----------
    cause : AbortCause
        Category (limit, divergence, peer lost, ...), sent on the ``abort`` key.
    message : str
        Plain text for the lab engineer: which process, which value, what was expected.
    step : int
        Control step at which it was seen (-1: unknown).
    node : str
        The failed process (default: the one that raises).
    """

    def __init__(self, cause: AbortCause, message: str, step: int = -1, node: str = ""):
        super().__init__(message)
        self.cause = AbortCause(cause)
        self.step = int(step)
        self.node = node

    def describe(self) -> str:
        """``<cause>: <message>`` for logs and events."""
        return f"{self.cause.name.lower().replace('_', ' ')}: {self}"
