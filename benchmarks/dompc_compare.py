"""do-mpc's multi-stage MPC next to the project's scenario tree, on the same states (docs/dompc.md).

``python benchmarks/dompc_compare.py [--episodes 10] [--drivers uniform,idm,adversarial]
[--out docs/dompc/same-states]``: the project's tree (``multistage``, PIQP) drives the platoon from
random starts (the evaluation's episode seeds); at every visited state do-mpc (CasADi + IPOPT,
``multistage-dompc``) solves the same tree too.  Written to ``--out``: ``states.jsonl`` (one row per
state: both statuses, first inputs, objectives and solve times) and ``summary.json`` (per driver:
agreement of the statuses, the largest first-input and relative-cost differences, solve-time
percentiles), with the commit.  The closed loops of both controllers are in ``dfmpc evaluate``.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import platform
import time
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
from dfmpc.controllers.baselines import BaselineController, MultistageMPC
from dfmpc.controllers.dompc import DompcMultistageMPC
from dfmpc.core.files import write_atomic, write_json
from dfmpc.experiments.evaluate import episode_seed
from dfmpc.experiments.provenance import source_commit


def _row(driver: str, episode: int, k: int, ours, theirs) -> dict:  # type: ignore[no-untyped-def]
    both = ours.feasible and theirs.feasible
    return {
        "driver": driver,
        "episode": episode,
        "k": k,
        "project_status": ours.status,
        "dompc_status": theirs.status,
        "project_u0": float(ours.u0[0]),
        "dompc_u0": float(theirs.u0[0]),
        "u0_difference": abs(float(ours.u0[0]) - float(theirs.u0[0])) if both else None,
        "relative_cost_difference": abs(theirs.objective - ours.objective) / max(1.0, abs(ours.objective))
        if both
        else None,
        "project_solve_ms": 1e3 * ours.solve_time,
        "dompc_solve_ms": 1e3 * theirs.solve_time,
    }


def run(drivers: list[str], episodes: int, seed: int) -> list[dict]:
    rows = []
    for driver in drivers:
        for ep in range(episodes):
            env = gym.make("dfmpc/Platoon-v0", driver=driver, randomize_initial_state=True)
            env.reset(seed=episode_seed(seed, driver, ep))
            base = env.unwrapped
            tree = BaselineController(MultistageMPC(base.scenario))
            dompc = DompcMultistageMPC(base.scenario)
            done = False
            while not done:
                x, o, k = base.state
                step = tree.act(x, o, k)
                theirs = dompc.solve(x, o, k)
                rows.append(_row(driver, ep, k, step.solution, theirs))
                _, _, term, trunc, _ = env.step(base.physical_to_action(step.u, exact=True))
                done = term or trunc
            print(f"{driver} episode {ep}: {len(rows)} states", flush=True)
    return rows


def summarize(rows: list[dict], drivers: list[str]) -> dict:
    out = {}
    for driver in [*drivers, "all"]:
        sel = [r for r in rows if driver in ("all", r["driver"])]
        both = [r for r in sel if r["u0_difference"] is not None]
        ok = [(r["project_status"] == "optimal", r["dompc_status"] == "optimal") for r in sel]
        p, d = np.array([r["project_solve_ms"] for r in sel]), np.array([r["dompc_solve_ms"] for r in sel])
        out[driver] = {
            "states": len(sel),
            "both_optimal": len(both),
            "project_only_optimal": sum(a and not b for a, b in ok),
            "dompc_only_optimal": sum(b and not a for a, b in ok),
            "neither_optimal": sum(not a and not b for a, b in ok),
            "dompc_statuses": sorted({r["dompc_status"] for r in sel}),
            "max_u0_difference": max((r["u0_difference"] for r in both), default=None),
            "max_relative_cost_difference": max((r["relative_cost_difference"] for r in both), default=None),
            "project_solve_ms_p50": float(np.percentile(p, 50)),
            "project_solve_ms_p95": float(np.percentile(p, 95)),
            "dompc_solve_ms_p50": float(np.percentile(d, 50)),
            "dompc_solve_ms_p95": float(np.percentile(d, 95)),
        }
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=10, help="episodes per driver (default: 10)")
    ap.add_argument("--drivers", default="uniform,idm,adversarial")
    ap.add_argument("--seed", type=int, default=1000, help="the evaluation's seed (default: 1000)")
    ap.add_argument("--out", default="docs/dompc/same-states")
    args = ap.parse_args()
    logging.disable(logging.WARNING)
    warnings.filterwarnings("ignore", category=FutureWarning)
    drivers = [d.strip() for d in args.drivers.split(",") if d.strip()]
    t0 = time.perf_counter()
    rows = run(drivers, args.episodes, args.seed)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    write_atomic(out / "states.jsonl", "".join(json.dumps(r) + "\n" for r in rows))
    summary = {
        "commit": source_commit(),
        "command": f"python benchmarks/dompc_compare.py --episodes {args.episodes} --drivers {args.drivers} "
        f"--seed {args.seed} --out {args.out}",
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, {platform.python_version()}",
        "wall_time_s": time.perf_counter() - t0,
        "drivers": summarize(rows, drivers),
    }
    write_json(out / "summary.json", summary)
    print(json.dumps(summary["drivers"]["all"], indent=1))


if __name__ == "__main__":
    main()
