"""The shield's ``action="replace"`` step time: random proposals, ``uniform``, random starts.

``python benchmarks/bench_replace.py [--episodes 4]`` prints the p50 and mean step time and a checksum of
the applied inputs (two versions of the code that apply the same inputs print the same checksum).
Recorded in docs/shields.md.
"""

from __future__ import annotations

import argparse
import logging
import time

import gymnasium as gym
import numpy as np
from dfmpc.agents.shield import DFMPCShield


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=4)
    args = ap.parse_args()
    logging.disable(logging.WARNING)
    env = DFMPCShield(gym.make("dfmpc/Platoon-v0", driver="uniform", randomize_initial_state=True), action="replace")
    times, applied = [], []
    for ep in range(args.episodes):
        env.reset(seed=500 + ep)
        rng = np.random.default_rng(ep)
        done = False
        while not done:
            a = rng.uniform(-1, 1, 1).astype(np.float32)
            t0 = time.perf_counter()
            _, _, term, trunc, info = env.step(a)
            times.append(time.perf_counter() - t0)
            applied.append(float(info["shield"]["applied"][0]))
            done = term or trunc
    print(
        f"replace shield step: p50 {1e3 * np.median(times):.1f} ms, mean {1e3 * np.mean(times):.1f} ms over "
        f"{len(times)} steps; applied-input checksum {np.sum(applied):.6f}"
    )


if __name__ == "__main__":
    main()
