"""The README's task table from the task experiments' folders (``dfmpc experiment task-... --out DIR``).

``python benchmarks/task_table.py DIR [DIR ...] [--driver uniform] [--readme FILE]`` prints it, or
writes it between the ``<!-- tasks:begin -->`` / ``<!-- tasks:end -->`` markers of ``FILE``.

Per task (an experiment with a ``reward:``) and agent (a variant), on the held-out episodes of
``--driver``, behind the evaluation's shield: the return (mean over seeds and episodes), its
difference to the best DFMPC baseline among the experiment's references (the best on these held-out
episodes: the comparison that favours the baseline) and the share of the gap between that baseline
and the clairvoyant (``task-clairvoyant``) that it closes, each with a 95 % interval from a two-way
bootstrap (seeds and episodes resampled, the episodes paired: every controller sees the same episode
seeds); the violation rate without the shield and behind it, and the shield's intervention rate.
"""

from __future__ import annotations

import argparse
import gzip
import json
import re
from pathlib import Path
from typing import Any

import numpy as np
from dfmpc.core.files import print_or_replace_block

CLAIRVOYANT = "task-clairvoyant"
#: An agent of the evaluation, named relative to ``evaluation/`` (as ``dfmpc experiment`` does).
_AGENT = re.compile(r"^\w+:(?:.*/)?runs/(?P<variant>[^/]+)/[^/]+/seed(?P<seed>\d+)/model\.zip(?P<shield>\+shield\S*)?$")
#: bootstrap draws, and the generator's seed (the table is a function of the folders)
DRAWS, SEED = 4000, 0


def episodes(folder: Path) -> list[dict[str, Any]]:
    """The evaluation's episode records (``episodes.jsonl``, or its gzip as committed)."""
    plain = folder / "evaluation" / "episodes.jsonl"
    if plain.is_file():
        text = plain.read_text()
    else:
        with gzip.open(folder / "evaluation" / "episodes.jsonl.gz", "rt") as fh:
            text = fh.read()
    return [json.loads(line) for line in text.splitlines() if line.strip()]


def returns(records: list[dict[str, Any]], driver: str) -> tuple[dict[str, np.ndarray], dict]:
    """Per controller the returns by episode, and per (variant, shield) the returns (seeds x episodes)
    with the violation and intervention counts."""
    refs: dict[str, dict[int, float]] = {}
    agents: dict[tuple[str, bool], dict[int, dict[int, dict]]] = {}
    for r in records:
        if r["driver"] != driver or not r.get("applicable", True):
            continue
        m = _AGENT.search(r["controller"])
        if m is None:
            refs.setdefault(r["controller"], {})[int(r["episode"])] = float(r["ret"])
        else:
            agents.setdefault((m["variant"], bool(m["shield"])), {}).setdefault(int(m["seed"]), {})[
                int(r["episode"])
            ] = r
    ref_arrays = {c: np.array([v[e] for e in sorted(v)]) for c, v in refs.items()}
    return ref_arrays, agents


def _agent_matrix(by_seed: dict[int, dict[int, dict]], n: int, key: str) -> np.ndarray:
    return np.array([[float(by_seed[s][e][key]) for e in range(n)] for s in sorted(by_seed)])


def bootstrap(
    agent: np.ndarray, base: np.ndarray, top: np.ndarray, rng: np.random.Generator
) -> dict[str, tuple[float, float, float]]:
    """Mean and 95 % percentile interval of ``agent - base`` and of ``(agent - base) / (top - base)``
    (means over seeds and episodes), seeds and episodes resampled with replacement; ``agent`` is
    seeds x episodes, ``base`` and ``top`` are per episode."""
    n_s, n_e = agent.shape
    diffs, shares = np.empty(DRAWS), np.empty(DRAWS)
    for i in range(DRAWS):
        s = rng.integers(0, n_s, n_s)
        e = rng.integers(0, n_e, n_e)
        a = agent[np.ix_(s, e)].mean()
        b, t = base[e].mean(), top[e].mean()
        diffs[i], shares[i] = a - b, (a - b) / (t - b) if t != b else np.nan
    point_diff = float(agent.mean() - base.mean())
    gap = float(top.mean() - base.mean())
    point_share = point_diff / gap if gap != 0 else float("nan")

    def ci(v: np.ndarray, point: float) -> tuple[float, float, float]:
        lo, hi = np.nanpercentile(v, [2.5, 97.5])
        return point, float(lo), float(hi)

    return {"diff": ci(diffs, point_diff), "share": ci(shares, point_share)}


def task_rows(folder: Path, driver: str) -> tuple[str, list[str]]:
    """The line naming the task's baselines, and one table row per variant."""
    info = json.loads((folder / "experiment.json").read_text())
    cfg = info["config"]
    refs, agents = returns(episodes(folder), driver)
    mpcs = {c: v for c, v in refs.items() if c.split(":")[0] == "dfmpc"}
    if not mpcs or CLAIRVOYANT not in refs:
        raise ValueError(f"{folder}: the evaluation needs a DFMPC reference and {CLAIRVOYANT} on {driver}")
    best = max(mpcs, key=lambda c: mpcs[c].mean())
    base, top = mpcs[best], refs[CLAIRVOYANT]
    n = base.size
    rng = np.random.default_rng(SEED)
    task = f"`{cfg['name']}` (`{cfg['scenario']}`, `{cfg['reward']}`)"
    own = f", own weights {mpcs['dfmpc'].mean():.2f}" if "dfmpc" in mpcs and best != "dfmpc" else ""
    head = f"{task}: best DFMPC `{best}` {base.mean():.2f}{own}; clairvoyant {top.mean():.2f}"
    rows = []
    for variant in cfg["variants"]:
        on, off = agents.get((variant, True)), agents.get((variant, False))
        if not on:
            continue
        ret = _agent_matrix(on, n, "ret")
        b = bootstrap(ret, base, top, rng)
        steps = _agent_matrix(on, n, "steps").sum()
        viol_on = _agent_matrix(on, n, "violations").sum() / steps
        interventions = _agent_matrix(on, n, "interventions").sum() / steps
        viol_off = "-"
        if off:
            viol_off = f"{100 * _agent_matrix(off, n, 'violations').sum() / _agent_matrix(off, n, 'steps').sum():.1f} %"
        d, s = b["diff"], b["share"]
        rows.append(
            f"| {cfg['name'].removeprefix('task-')} | {variant} ({len(on)} seeds) | {ret.mean():.2f} | "
            f"{d[0]:+.2f} [{d[1]:+.2f}, {d[2]:+.2f}] | {100 * s[0]:.0f} % [{100 * s[1]:.0f}, {100 * s[2]:.0f}] | "
            f"{viol_off} | {100 * viol_on:.1f} % | {100 * interventions:.1f} % |"
        )
    return head, rows


def table(folders: list[Path], driver: str = "uniform") -> str:
    infos = [json.loads((f / "experiment.json").read_text()) for f in folders]
    ev = infos[0]["config"]["evaluation"]
    heads, rows = [], []
    for f in folders:
        h, r = task_rows(f, driver)
        heads.append(h)
        rows += r
    runs = "; ".join(f"`{i['config']['name']}` at `{i['commit']}`" for i in infos)
    lines = [
        f"{runs}: {ev['episodes']} held-out `{driver}` episodes"
        f"{', random starts' if ev.get('random_start') else ''}, {ev.get('shield_mode', 'certified')} shield; "
        "mean over seeds and episodes, against the best DFMPC and the share of its gap to the clairvoyant "
        "closed (95 % bootstrap over seeds and episodes).",
        "",
        "| task | agent | return | - best DFMPC | gap closed | violations: no shield | shield | interventions |",
        "|---|---|---|---|---|---|---|---|",
        *rows,
        "",
        *(f"- {h}" for h in heads),
    ]
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("folders", type=Path, nargs="+", help="task experiment folders")
    ap.add_argument("--driver", default="uniform")
    ap.add_argument("--readme", type=Path)
    args = ap.parse_args()
    print_or_replace_block(table(args.folders, args.driver), args.readme, "tasks")


if __name__ == "__main__":
    main()
