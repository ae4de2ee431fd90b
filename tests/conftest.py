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


@pytest.fixture(scope="session")
def paper_start_interval(paper):
    """The exact safe first inputs ``(lo, hi)`` at the paper's start, by tests/independent.py's LPs."""
    from independent import RobustLP

    return RobustLP(paper, np.array(paper.x0, float), np.array(paper.o0, float), 0).first_input_range()


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
