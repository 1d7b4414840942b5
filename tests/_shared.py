"""The lab's shared material beside the checkout (``../shared``: the El Centro records and the paper).

The tests that read it skip when it is absent. ``RTDSST_SHARED_DIR`` points them at it from
anywhere else (a git worktree, a CI runner that mounts it elsewhere).
"""

from __future__ import annotations

import os
from pathlib import Path

SHARED = Path(os.environ.get("RTDSST_SHARED_DIR") or Path(__file__).resolve().parents[1].parent / "shared")
GROUNDMOTIONS = SHARED / "groundmotions"
PAPER_TEXT = SHARED / "paper" / "ess-rtdsst-shaking-table-paper.txt"
