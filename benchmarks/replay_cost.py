"""What replayable episodes cost: shielded steps per second with ``replayable=True`` and ``False``.

``python benchmarks/replay_cost.py [--episodes 20] [--rounds 3] [--seed 0] [--out FILE]`` runs the
same episodes (driver ``uniform``, random proposals, random and fixed starts) behind the shield in both
modes, and the DFMPC controller on them, once with the warm starts forgotten at every reset
(``replayable=True``, the default) and once with them kept across episodes.  The two settings
alternate in rounds in one process, so that both see the same machine load; each round builds new
controllers (the first-step policies come from the disk cache, read before the clock starts).
Prints steps per second per setting and their ratio as JSON (also written to ``--out``, with the
commit and the machine).
"""

from __future__ import annotations

import argparse
import json
import logging
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from dfmpc.agents.shield import DFMPCShield
from dfmpc.controllers.dfmpc import DFMPCController
from dfmpc.core.files import write_atomic
from dfmpc.experiments.bench import machine
from dfmpc.experiments.provenance import source_commit

CASES = (("certified", True), ("exact", True), ("certified", False), ("exact", False), ("controller", True))


def episodes_per_second(case: tuple[str, bool], replayable: bool, episodes: int, seed: int) -> tuple[int, float]:
    """(steps, seconds) of ``episodes`` episodes of one case; only the steps are timed."""
    who, randomize = case
    env: Any = gym.make("dfmpc/Platoon-v0", driver="uniform", randomize_initial_state=randomize)
    ctrl = None
    if who == "controller":
        ctrl = DFMPCController(env.unwrapped.scenario, replayable=replayable)
    else:
        env = DFMPCShield(env, mode=who, replayable=replayable)  # type: ignore[arg-type]
        env.controller.first_step_policies  # noqa: B018  (read from the disk cache before the clock)
    rng = np.random.default_rng(seed)
    steps, seconds = 0, 0.0
    for ep in range(episodes):
        env.reset(seed=seed + ep)
        if ctrl is not None:
            ctrl.reset()
        done = False
        while not done:
            t0 = time.perf_counter()
            if ctrl is not None:
                x, o, k = env.unwrapped.state
                action = env.unwrapped.physical_to_action(ctrl.act(x, o, k).u, exact=True)
            else:
                action = rng.uniform(-1, 1, size=1)
            *_, term, trunc, _ = env.step(action)
            seconds += time.perf_counter() - t0
            steps += 1
            done = term or trunc
    return steps, seconds


def run(episodes: int, rounds: int, seed: int) -> dict[str, Any]:
    logging.disable(logging.WARNING)
    rows = []
    for case in CASES:
        totals = {True: [0, 0.0], False: [0, 0.0]}
        for r in range(rounds):
            for replayable in (True, False) if r % 2 == 0 else (False, True):
                steps, seconds = episodes_per_second(case, replayable, episodes, seed)
                totals[replayable][0] += steps
                totals[replayable][1] += seconds
        on, off = (totals[v][0] / totals[v][1] for v in (True, False))
        who, randomize = case
        rows.append(
            {
                "what": who if who == "controller" else f"shield ({who})",
                "start": "random" if randomize else "fixed",
                "steps_per_s_replayable": on,
                "steps_per_s_warm_across_episodes": off,
                "ratio": on / off,
            }
        )
        print(json.dumps(rows[-1]))
    return {
        "episodes_per_round": episodes,
        "rounds": rounds,
        "seed": seed,
        "driver": "uniform",
        "proposals": "random (shield); the controller's own input (controller)",
        "rows": rows,
        "commit": source_commit(),
        "machine": machine(),
        "date": time.strftime("%Y-%m-%d"),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=20, help="episodes per round and setting")
    ap.add_argument("--rounds", type=int, default=3, help="rounds; the settings alternate in each")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=None, help="also write the JSON here")
    args = ap.parse_args()
    record = run(args.episodes, args.rounds, args.seed)
    if args.out is not None:  # the record, then where it went
        args.out.parent.mkdir(parents=True, exist_ok=True)
        write_atomic(args.out, json.dumps(record, indent=1) + "\n")
        print(f"-> {args.out}")


if __name__ == "__main__":
    main()
