"""What a residual agent starts from: the stage cost of its base input applied as it is, behind the shield.

``python benchmarks/residual_base_cost.py [--episodes 100] [--seed 1000] [--base candidate] [--mode certified]``
runs the zero correction (the base input proposed at every step, ``dfmpc.agents.residual``) behind the
shield (certified, as in training, or exact, as in the evaluation) on ``uniform`` from random starts, on
the evaluation's paired episode seeds, next to the DFMPC controller on the same episodes, and prints both
mean stage costs, their ratio, how many of the base's steps the shield corrected and the shield's
time per step as JSON (also written to ``--out FILE``, with the commit).
"""

from __future__ import annotations

import argparse
import json
import logging
import platform
from pathlib import Path

import gymnasium as gym
import numpy as np
from dfmpc.agents.residual import BaseInput
from dfmpc.agents.shield import DFMPCShield, Proposal
from dfmpc.controllers.dfmpc import DFMPCController
from dfmpc.experiments.evaluate import episode_seed
from dfmpc.experiments.provenance import source_commit


def _stage_cost(env, x, u) -> float:  # type: ignore[no-untyped-def]
    sc = env.unwrapped.scenario
    return float(x @ sc.Q @ x + u @ sc.R @ u)


def run(episodes: int, seed: int, base: str, mode: str = "certified") -> dict:
    logging.disable(logging.WARNING)
    shielded = DFMPCShield(gym.make("dfmpc/Platoon-v0", driver="uniform", randomize_initial_state=True), mode=mode)
    proposer = BaseInput(shielded, base)
    plain = gym.make("dfmpc/Platoon-v0", driver="uniform", randomize_initial_state=True)
    dfmpc = DFMPCController(plain.unwrapped.scenario)
    costs: dict[str, list[float]] = {"base": [], "dfmpc": []}
    violations = {"base": 0, "dfmpc": 0}
    steps = interventions = 0
    shield_times: list[float] = []
    for ep in range(episodes):
        s = episode_seed(seed, "uniform", ep)
        for name, env in (("base", shielded), ("dfmpc", plain)):
            env.reset(seed=s)
            proposer.reset()
            dfmpc.reset()
            total, done = 0.0, False
            while not done:
                x, o, k = env.unwrapped.state
                u, _, offer = proposer() if name == "base" else (dfmpc.act(x, o, k).u, 0.0, None)
                action = env.unwrapped.physical_to_action(u, exact=True)
                _, _, term, trunc, info = env.step(action if offer is None else Proposal(action, offer))
                applied = info["shield"]["applied"] if name == "base" else u  # what the shield let through
                total += _stage_cost(env, np.asarray(x, float), np.asarray(applied, float))
                violations[name] += int(info["cost"] > 0)
                if name == "base":
                    steps += 1
                    interventions += int(info["shield"]["intervened"])
                    shield_times.append(float(info["shield"]["solve_time"]))
                done = term or trunc
            costs[name].append(total)
    b, d = float(np.mean(costs["base"])), float(np.mean(costs["dfmpc"]))
    return {
        "episodes": episodes,
        "seed": seed,
        "base": base,
        "mode": mode,
        "base_cost": b,
        "dfmpc_cost": d,
        "ratio": b / d,
        "violating_steps": violations,
        "base_steps": steps,
        "base_steps_corrected": interventions,
        "shield_ms_p50": 1e3 * float(np.percentile(shield_times, 50)),
        "shield_ms_p95": 1e3 * float(np.percentile(shield_times, 95)),
        "commit": source_commit(),
        "machine": f"{platform.machine()}, {platform.processor() or platform.platform()}",
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--seed", type=int, default=1000)
    ap.add_argument("--base", default="candidate", choices=("candidate", "dfmpc"))
    ap.add_argument("--mode", default="certified", choices=("certified", "exact"), help="the shield's mode")
    ap.add_argument("--out", type=Path, default=None, help="also write the JSON here")
    args = ap.parse_args()
    text = json.dumps(run(args.episodes, args.seed, args.base, args.mode), indent=1)
    print(text)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text + "\n")


if __name__ == "__main__":
    main()
