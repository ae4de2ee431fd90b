"""The DFMPC on the task rewards, with its weights and tuned for each task: the baseline an agent
behind the shield has to beat.

``python benchmarks/task_baselines.py [--train 6] [--heldout 10] [--r 1,3,10,30,100] [--rate 0,10,100]
[--tasks ...] [--write-docs]``

For each task (a scenario and a named reward, :mod:`dfmpc.envs.rewards`), ``dfmpc evaluate``'s
episodes (the ``uniform`` driver, random starts): the DFMPC planning with ``R`` scaled by each value
of ``--r`` (``dfmpc:plan.cost.R=...``; the env's reward and rows unchanged) and, for a reward with a
jerk term, with each input-rate weight of ``--rate`` (``plan.cost.R_rate``, the jerk's expressible
part), on ``--train`` training
episodes (seed 0), the best mean return chosen, then the DFMPC with its own weights and the tuned
one on ``--heldout`` held-out episodes (seed 1000), next to ``task-clairvoyant`` (the episode planned
for the task's reward with the humans' true future: the return an agent behind the shield could at
best approach).  Recorded: every cell's mean return, the held-out means with 95 % Student-t intervals
over episodes, and the paired differences (the tuning's gain, the clairvoyant's lead).  The table goes to the block
``task-baselines`` of docs/tasks.md (``--write-docs``).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "tasks.md"
#: the reference that plans the episode for the task's reward with the humans' true future
CLAIRVOYANT = "task-clairvoyant"
#: (task, scenario, reward)
TASKS = [
    ("platoon comfort", "paper", "comfort"),
    ("platoon energy", "paper", "energy"),
    ("light crossing", "light", "crossing"),
    ("cut-in comfort", "cut-in", "comfort"),
]


def _diagonal(value: float, m: int) -> str:
    return "[" + ",".join("[" + ",".join(str(value if i == j else 0.0) for j in range(m)) + "]" for i in range(m)) + "]"


def spec(r: float, m: int = 1, rate: float = 0.0) -> str:
    """The DFMPC planning with ``R`` scaled by ``r`` and, with ``rate > 0``, the input-rate term
    ``rate (u_i - u_(i-1))^2`` per input (``cost.R_rate``: the expressible part of a jerk reward)."""
    options = ([f"plan.cost.R={_diagonal(r, m)}"] if r != 1.0 else []) + (
        [f"plan.cost.R_rate={_diagonal(rate, m)}"] if rate > 0 else []
    )
    return ":".join(["dfmpc", *options])


def has_jerk(reward: str) -> bool:
    from dfmpc.envs.rewards import REWARDS

    return "jerk" in REWARDS[reward]


def returns(controllers: list[str], scenario: str, reward: str, episodes: int, seed: int, out: Path) -> dict[str, Any]:
    from dfmpc.experiments.evaluate import evaluate

    evaluate(
        controllers,
        ["uniform"],
        episodes,
        seed,
        out,
        scenario=scenario,
        reward=reward,
        random_start=True,
        resume=out.exists(),
        progress=True,
        quiet=True,
    )
    import json

    rows = [json.loads(line) for line in (out / "episodes.jsonl").read_text().splitlines() if line.strip()]
    by: dict[str, list[float]] = {}
    for r in sorted(rows, key=lambda r: r["episode"]):  # paired: episode i has the same seed for each
        by.setdefault(r["controller"], []).append(float(r["ret"]))
    return {c: by[c] for c in controllers}


def interval(values: list[float]) -> tuple[float, float, float]:
    from scipy.stats import t

    a = np.asarray(values, float)
    half = float(t.ppf(0.975, a.size - 1) * a.std(ddof=1) / math.sqrt(a.size)) if a.size > 1 else float("nan")
    return float(a.mean()), float(a.mean() - half), float(a.mean() + half)


def measure(args: argparse.Namespace) -> list[dict[str, Any]]:
    work = args.work
    scales = [float(v) for v in args.r.split(",")]
    rates = [float(v) for v in args.rate.split(",")] if args.rate else [0.0]
    out = []
    wanted = [t.strip() for t in args.tasks.split(",")] if args.tasks else [t for t, _, _ in TASKS]
    for task, scenario, reward in (t for t in TASKS if t[0] in wanted):
        from dfmpc.core.scenario import load_scenario

        m = load_scenario(scenario).m
        grid = [(r, q) for r in scales for q in (rates if has_jerk(reward) else [0.0])]
        if (1.0, 0.0) not in grid:
            grid.insert(0, (1.0, 0.0))  # the DFMPC's own weights come first
        grid.sort(key=lambda g: g != (1.0, 0.0))
        specs = [spec(r, m, q) for r, q in grid]
        folder = work / task.replace(" ", "-")
        train = returns(specs, scenario, reward, args.train, 0, folder / "train")
        means = {s: float(np.mean(v)) for s, v in train.items()}
        best = max(specs, key=lambda s: means[s])
        held = returns(
            sorted({specs[0], best}) + [CLAIRVOYANT], scenario, reward, args.heldout, 1000, folder / "heldout"
        )
        reference = held.pop(CLAIRVOYANT)
        out.append(
            {
                "task": task,
                "scenario": scenario,
                "reward": reward,
                "grid": [
                    {"R": r, "R_rate": q, "controller": s, "train_return": means[s]} for (r, q), s in zip(grid, specs)
                ],
                "best_R": grid[specs.index(best)][0],
                "best_R_rate": grid[specs.index(best)][1],
                "heldout": {
                    ("tuned" if s == best and s != specs[0] else "default"): interval(v) for s, v in held.items()
                },
                "episodes": {"train": args.train, "heldout": args.heldout},
            }
        )
        if best == specs[0]:
            out[-1]["heldout"]["tuned"] = out[-1]["heldout"]["default"]
            out[-1]["heldout"]["gain"] = (0.0, 0.0, 0.0)
        else:
            out[-1]["heldout"]["gain"] = interval(list(np.subtract(held[best], held[specs[0]])))
        out[-1]["heldout"]["clairvoyant"] = interval(reference)
        out[-1]["heldout"]["gap"] = interval(list(np.subtract(reference, held[best])))
    return out


def table(records: list[dict[str, Any]], commit: str) -> str:
    lines = [
        f"DFMPC baselines on the task rewards (`python benchmarks/task_baselines.py`, commit `{commit}`; "
        "the `uniform` driver, random starts; training episodes seed 0, held-out seed 1000):",
        "",
        "| task | best of the grid (R scale, R_rate: training return) | best | held-out: own weights | tuned | "
        "tuned - own | clairvoyant | clairvoyant - tuned |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in records:
        top = sorted(r["grid"], key=lambda g: -g["train_return"])[:3]
        grid = ", ".join(f"({g['R']:g}, {g.get('R_rate', 0.0):g}): {g['train_return']:.2f}" for g in top)
        grid += f"; own: {r['grid'][0]['train_return']:.2f} ({len(r['grid'])} cells)"
        h = r["heldout"]
        cells = [f"{v[0]:.2f} [{v[1]:.2f}, {v[2]:.2f}]" for v in (h["default"], h["tuned"])]
        cells.append(f"{h['gain'][0]:+.2f} [{h['gain'][1]:+.2f}, {h['gain'][2]:+.2f}]")
        cells.append(f"{h['clairvoyant'][0]:.2f} [{h['clairvoyant'][1]:.2f}, {h['clairvoyant'][2]:.2f}]")
        cells.append(f"{h['gap'][0]:+.2f} [{h['gap'][1]:+.2f}, {h['gap'][2]:+.2f}]")
        lines.append(
            f"| {r['task']} (`{r['scenario']}`, `{r['reward']}`) | {grid} | "
            f"R x {r['best_R']:g}, R_rate {r.get('best_R_rate', 0.0):g} | " + " | ".join(cells) + " |"
        )
    n = records[0]["episodes"] if records else {"train": 0, "heldout": 0}
    lines += [
        "",
        f"{n['train']} training and {n['heldout']} held-out episodes per cell; 95 % Student-t intervals, the "
        "differences paired by episode. The clairvoyant plans each episode for the task's reward with the "
        "humans' true future (`task-clairvoyant`: a global optimum but for `energy`, a local one by IPOPT).",
    ]
    return "\n".join(lines)


def main() -> None:
    from dfmpc.experiments.bench import record_command

    def arguments(ap: argparse.ArgumentParser) -> None:
        ap.add_argument("--train", type=int, default=6)
        ap.add_argument("--heldout", type=int, default=10)
        ap.add_argument("--r", default="1,3,10,30,100", help="the R scales of the grid (1: the DFMPC's own)")
        ap.add_argument(
            "--rate",
            default="0,10,100",
            help="the input-rate weights R_rate of the grid, for rewards with a jerk term (0: none)",
        )
        ap.add_argument("--tasks", default="", help="comma-separated task names (default: all)")
        ap.add_argument("--work", type=Path, default=ROOT / "build" / "task-baselines", help="evaluate's folders")

    record_command(
        __doc__.splitlines()[0],
        ROOT / "docs" / "bench" / "tasks" / "dfmpc.json",
        DOC,
        "task-baselines",
        measure,
        table,
        arguments,
    )


if __name__ == "__main__":
    main()
