"""A leader that leaves V: what the shield does (docs/assumptions.md).

``python benchmarks/bench_assumption.py [EPISODES]``: a random policy behind the shield, the
``uniform`` driver, and a leader braking at -3 m/s^2 at steps 3..8 (the paper's V allows -2).
Prints the counts of docs/assumptions.md's table as JSON."""

from __future__ import annotations

import collections
import json
import logging
import sys

import gymnasium as gym
import numpy as np
from dfmpc.agents.shield import DFMPCShield


def main(episodes: int = 6) -> dict[str, int]:
    logging.disable(logging.WARNING)
    stats: collections.Counter[str] = collections.Counter()
    for ep in range(episodes):
        env = DFMPCShield(gym.make("dfmpc/Platoon-v0", driver="uniform"))
        env.reset(seed=100 + ep)
        base = env.unwrapped
        inside = base.driver.act

        def reckless(k, o, x, u, inside=inside):  # type: ignore[no-untyped-def]
            v = np.array(inside(k, o, x, u), float)
            if 3 <= k <= 8:
                v[0] = -3.0
            return v

        base.driver.act = reckless
        rng = np.random.default_rng(ep)
        done = False
        while not done:
            _, _, term, trunc, info = env.step(rng.uniform(-1, 1, 1).astype(np.float32))
            sh = info["shield"]
            stats["steps"] += 1
            stats["violating_steps"] += int(info["cost"] > 0)
            stats["assumption_failures"] += int(info["assumption_violation"] > 1e-9)
            stats["fallback_" + (sh["fallback_kind"] or "none")] += 1
            stats["status_" + sh["status"]] += 1
            done = term or trunc
    return dict(stats)


if __name__ == "__main__":
    print(json.dumps(main(int(sys.argv[1]) if len(sys.argv) > 1 else 6), indent=2))
