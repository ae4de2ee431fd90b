"""Shielded episodes as exact records, for the replay tests (tests/test_replay.py).

``python tests/replaying.py '{"mode": ..., "driver": ..., "seeds": [...]}'`` runs the episodes of
``seeds`` in a fresh process, one shielded env for all of them, and prints their records as JSON.
A record is every applied input (``float.hex``, so bit for bit), the input the environment applied,
and how the shield answered.
"""

from __future__ import annotations

import json
import sys
from typing import Any

import numpy as np


def make(mode: str, driver: str) -> Any:
    import gymnasium as gym
    from dfmpc.agents.shield import DFMPCShield

    import dfmpc  # noqa: F401  (registers the environment)

    return DFMPCShield(gym.make("dfmpc/Platoon-v0", driver=driver, randomize_initial_state=True), mode=mode)


def episode(env: Any, seed: int) -> dict[str, list[Any]]:
    """One episode from ``reset(seed=seed)`` with random proposals drawn from ``seed``."""
    env.reset(seed=seed)
    rng = np.random.default_rng(10_000 + seed)
    record: dict[str, list[Any]] = {"applied": [], "env_u": [], "path": []}
    done = False
    while not done:
        *_, term, trunc, info = env.step(rng.uniform(-1.0, 1.0, size=1))
        record["applied"].append(float(info["shield"]["applied"][0]).hex())
        record["env_u"].append(float(info["u"][0]).hex())
        record["path"].append(info["shield"]["path"])
        done = term or trunc
    return record


def episodes(mode: str, driver: str, seeds: list[int]) -> list[dict[str, list[Any]]]:
    env = make(mode, driver)
    return [episode(env, s) for s in seeds]


if __name__ == "__main__":
    import logging

    logging.disable(logging.WARNING)
    args = json.loads(sys.argv[1])
    print(json.dumps(episodes(args["mode"], args["driver"], args["seeds"])))
