"""Where a result came from: the git commit of the code that produced it."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path


def source_commit() -> str:
    """The git commit of the code (``-dirty`` with uncommitted changes).

    ``DFMPC_COMMIT`` in the environment wins (for an installed copy of a commit, run outside its
    checkout: set it to that commit); ``"unknown"`` outside a checkout.
    """
    if os.environ.get("DFMPC_COMMIT"):
        return os.environ["DFMPC_COMMIT"]
    here = Path(__file__).resolve().parent
    try:
        out = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, timeout=5, cwd=here
        )
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            timeout=5,
            cwd=here,
        )
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    if out.returncode != 0:
        return "unknown"
    return out.stdout.strip() + ("-dirty" if dirty.stdout.strip() else "")
