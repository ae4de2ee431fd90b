"""What the certified mode gives up against the exact one for a vector action (two automated cars).

``python benchmarks/vector_shield_gap.py [--episodes 4] [--steps 20] [--out docs/bench/lane-5-two/vector-gap.json]
[--write-docs]``

Closed loops of random proposals behind the certified shield on ``dfmpc/Lane5TwoAutomated-v0``
(``u in R^2``), the ``uniform`` and ``adversarial`` drivers, random starts.  At every state the exact
filter answers the same proposal from the same plan (so from the same shifted candidate): its answer
is the projection of the proposal onto the safe first inputs, the smallest correction.  Recorded per
step: the proposal ``a``, the certified input ``u_c`` (applied) and the exact one ``u_e``; the table
gives, over the steps where the exact mode corrects, the ratio ``|u_c - a| / |u_e - a|`` (Euclidean;
1 when the certified correction is minimal), the share of steps where ``u_c`` and ``u_e`` differ by
more than 1e-3 m/s^2, and the steps where the certified mode corrects a proposal that the exact mode
lets pass (a safe proposal that no continuation on the anchor's slice certifies).  The table goes to
the block ``vector-gap`` of docs/scenarios.md (``--write-docs``).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "scenarios.md"


def episode(driver: str, seed: int, steps: int) -> list[dict[str, Any]]:
    import gymnasium as gym
    from dfmpc.agents.shield import DFMPCShield
    from dfmpc.controllers.filter import SafetyFilter

    env = DFMPCShield(
        gym.make("dfmpc/Lane5TwoAutomated-v0", driver=driver, randomize_initial_state=True, episode_steps=steps)
    )
    cert, base = env.controller, env.unwrapped
    exact = SafetyFilter(base.scenario, mode="exact", start_box=cert.start_box)
    env.reset(seed=seed)
    exact.reset()
    rng = np.random.default_rng(seed)
    records = []
    for _ in range(steps):
        x, o, k = base.state
        action = rng.uniform(-1, 1, size=2)
        a = base.action_to_physical(action)
        state = cert.episode_state()
        exact.restore(state)
        t0 = time.perf_counter()
        u_e = np.asarray(exact.act(x, o, k, proposal=a).u, float)
        exact_s = time.perf_counter() - t0
        cert.restore(state)
        _, _, term, trunc, info = env.step(action.astype(np.float32))
        u_c = np.asarray(info["shield"]["applied"], float)
        records.append(
            {"driver": driver, "seed": seed, "k": k, "a": a.tolist(), "certified": u_c.tolist(), "exact": u_e.tolist()}
            | {"exact_s": exact_s, "fallback": bool(info["shield"]["fallback"]), "cost": float(info["cost"])}
        )
        if term or trunc:
            break
    env.close()
    return records


def table(records: list[dict[str, Any]], commit: str) -> str:
    episodes = len({(r["driver"], r["seed"]) for r in records})
    lines = [
        f"Commit `{commit}`; `python benchmarks/vector_shield_gap.py`; random proposals behind the certified "
        f"shield on `dfmpc/Lane5TwoAutomated-v0` from random starts, {episodes} episodes; the exact filter "
        "answers the same proposal from the same plan at every state.",
        "",
        "| driver | steps | exact corrects | correction certified / exact: p50 / p90 / max | "
        "certified differs from exact by > 1e-3 m/s² | certified corrects a proposal exact passes | violations |",
        "|---|---|---|---|---|---|---|",
    ]
    for driver in sorted({r["driver"] for r in records}, key=["uniform", "adversarial"].index):
        rs = [r for r in records if r["driver"] == driver]
        a, c, e = (np.array([r[key] for r in rs]) for key in ("a", "certified", "exact"))
        dc, de = np.linalg.norm(c - a, axis=1), np.linalg.norm(e - a, axis=1)
        corrects = de > 1e-6
        ratio = dc[corrects] / de[corrects]
        p50, p90, mx = (np.percentile(ratio, 50), np.percentile(ratio, 90), ratio.max()) if ratio.size else (1, 1, 1)
        differs = np.linalg.norm(c - e, axis=1) > 1e-3
        extra = int(np.sum(~corrects & (dc > 1e-6)))
        lines.append(
            f"| {driver} | {len(rs)} | {corrects.mean():.1%} | {p50:.3f} / {p90:.3f} / {mx:.3f} | "
            f"{differs.mean():.1%} | {extra} | {int(sum(r['cost'] > 0 for r in rs))} |"
        )
    return "\n".join(lines).replace("%", " %")


def measure(args: argparse.Namespace) -> list[dict[str, Any]]:
    import dfmpc  # noqa: F401  (registers the ids)

    records = []
    for driver in ("uniform", "adversarial"):
        for seed in range(args.episodes):
            records += episode(driver, seed, args.steps)
            print(driver, seed, len(records), flush=True)
    return records


def _arguments(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("--episodes", type=int, default=4, help="per driver")
    ap.add_argument("--steps", type=int, default=20)


def main() -> None:
    from dfmpc.experiments.bench import record_command

    out = ROOT / "docs" / "bench" / "lane-5-two" / "vector-gap.json"
    record_command(__doc__.splitlines()[0], out, DOC, "vector-gap", measure, table, _arguments)


if __name__ == "__main__":
    main()
