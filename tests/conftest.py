import os
import sys
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("SDL_VIDEODRIVER", "offscreen")
sys.path.insert(0, str(Path(__file__).parent))  # for tests/independent.py


@pytest.fixture(scope="session")
def paper():
    from dfmpc.core.scenario import load_scenario

    return load_scenario("paper")


@pytest.fixture(scope="session")
def paper_dfmpc(paper):
    from dfmpc.controllers.dfmpc import DFMPC

    return DFMPC(paper)


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
