"""Every Python block of the README and of the pages it sends a user to for code (docs/state-api.md)
runs as pasted, each in a fresh interpreter."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
BLOCKS = re.findall(r"```python\n(.*?)```", README.read_text(), re.S)
STATE_API = re.findall(r"```python\n(.*?)```", (ROOT / "docs" / "state-api.md").read_text(), re.S)


def test_the_readme_has_python_blocks():
    assert len(BLOCKS) >= 3


@pytest.mark.parametrize(
    "block",
    BLOCKS + STATE_API,
    ids=[f"block{i}" for i in range(len(BLOCKS))] + [f"state-api{i}" for i in range(len(STATE_API))],
)
def test_a_readme_block_runs_as_pasted(block, tmp_path):
    env = {**os.environ, "SDL_VIDEODRIVER": "offscreen", "DFMPC_CACHE_DIR": str(tmp_path / "cache")}
    done = subprocess.run(
        [sys.executable, "-c", block], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600
    )
    assert done.returncode == 0, done.stderr[-2000:]
