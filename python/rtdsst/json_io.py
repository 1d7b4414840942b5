"""JSON output of result files (summary.json, campaign.json, benchmark results)."""

from __future__ import annotations

import numpy as np


def json_default(value):
    """``json.dumps(default=...)`` for numpy scalars and arrays; anything else as its ``str``."""
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    return str(value)
