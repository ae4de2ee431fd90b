"""A leader that leaves V: what the shield and the DFMPC do (docs/assumptions.md).

``python benchmarks/bench_assumption.py [--episodes 6] [--controller shield|dfmpc]
[--recovery resolve|none] [--standstill]``: a random policy behind the shield (or the DFMPC alone),
the ``uniform`` driver, and a leader braking at -3 m/s^2 at steps 3..8 (the paper's V allows -2).
Without ``--standstill`` the leader keeps braking into reverse (the double integrator allows it);
with it, it brakes to standstill.  Prints the counts of docs/assumptions.md's tables as JSON,
among them ``collision_steps``: steps with the ego past its leader or the follower past the ego.
"""

from __future__ import annotations

import argparse
import collections
import json
import logging

import gymnasium as gym
import numpy as np
from dfmpc.agents.shield import DFMPCShield
from dfmpc.controllers.dfmpc import DFMPCController
from dfmpc.controllers.settings import ControllerSettings


def main(episodes: int = 6, controller: str = "shield", recovery: str = "resolve", standstill: bool = False) -> dict:
    logging.disable(logging.WARNING)
    stats: collections.Counter[str] = collections.Counter()
    for ep in range(episodes):
        raw = gym.make("dfmpc/Platoon-v0", driver="uniform")
        env = DFMPCShield(raw, recovery=recovery) if controller == "shield" else raw
        env.reset(seed=100 + ep)
        base = env.unwrapped
        inside = base.driver.act

        def reckless(k, o, x, u, inside=inside, dt=base.scenario.dt):  # type: ignore[no-untyped-def]
            v = np.array(inside(k, o, x, u), float)
            if 3 <= k <= 8:
                v[0] = max(-3.0, -o[1] / dt) if standstill else -3.0
            return v

        base.driver.act = reckless
        mpc = None
        if controller != "shield":
            mpc = DFMPCController(base.scenario, control=ControllerSettings(recovery=recovery))
        rng = np.random.default_rng(ep)
        done = False
        while not done:
            if mpc is None:
                _, _, term, trunc, info = env.step(rng.uniform(-1, 1, 1).astype(np.float32))
                sh = info["shield"]
                kind, status = sh["fallback_kind"], sh["status"]
            else:
                x, o, k = base.state
                res = mpc.act(x, o, k)
                _, _, term, trunc, info = env.step(base.physical_to_action(res.u))
                kind, status = res.fallback_kind, res.status
            x, o, _ = base.state
            stats["steps"] += 1
            stats["violating_steps"] += int(info["cost"] > 0)
            stats["collision_steps"] += int(o[0] < x[0] or x[0] < o[2])
            stats["assumption_failures"] += int(info["assumption_violation"] > 1e-9)
            stats["fallback_" + (kind or "none")] += 1
            stats["status_" + status] += 1
            done = term or trunc
    return dict(stats)


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=6)
    p.add_argument("--controller", choices=["shield", "dfmpc"], default="shield")
    p.add_argument("--recovery", choices=["resolve", "none"], default="resolve")
    p.add_argument("--standstill", action="store_true")
    a = p.parse_args()
    print(json.dumps(main(a.episodes, a.controller, a.recovery, a.standstill), indent=2))
