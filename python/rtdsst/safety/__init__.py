"""Fail-safe parts of the split test: faults, the table's ramp-down, watchdogs, sequence checks.

* :mod:`rtdsst.safety.faults`     -- :class:`Fault` (cause, node, step, message) every node raises;
* :mod:`rtdsst.safety.ramp`       -- :class:`RampDown`, a smooth trajectory from (x, v, a) to rest;
* :mod:`rtdsst.safety.kinematics` -- commanded table state and the command-path limiter;
* :mod:`rtdsst.safety.divergence` -- non-finite / out-of-bound checks;
* :mod:`rtdsst.safety.sequence`   -- gaps, duplicates and out-of-order messages, counted;
* :mod:`rtdsst.safety.watchdog`   -- heartbeats of the peers, with a silence limit.
"""

from rtdsst.safety.divergence import check_values
from rtdsst.safety.faults import Fault
from rtdsst.safety.kinematics import CommandedState, CommandLimiter
from rtdsst.safety.ramp import RampDown, plan_ramp
from rtdsst.safety.sequence import SequenceCounter
from rtdsst.safety.watchdog import PeerWatchdog

__all__ = ["CommandLimiter", "CommandedState", "Fault", "PeerWatchdog", "RampDown", "SequenceCounter",
           "check_values", "plan_ramp"]
