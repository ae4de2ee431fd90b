"""Wall time of whole evaluation episodes, with their records, for before/after comparisons.

``dfmpc evaluate`` runs the same episodes, but in worker processes and without a wall clock per
episode.  This script runs episodes one by one in this process, exactly as evaluate's workers
do (same seeds, same warm-up episode, same random starts), and prints one JSON line per episode:
its record (violations, fallbacks, stage cost, ...) and its wall time.  Run it at two commits and
compare both the times and the records.

Usage::

    python benchmarks/bench_episodes.py --cells dfmpc@sumo:model=IDM:sigma=0.0 --episodes 3 --out before.json
    python benchmarks/bench_episodes.py --compare before.json after.json

``--cells`` takes ``controller@driver`` items separated by ``;``; ``--seed`` and ``--random-start``
(on by default) are evaluate's.  docs/assumptions.md ("A warm start with no near-active row")
records a comparison made this way.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path
from typing import Any

OUTCOME = ("violations", "fallbacks", "infeasible", "interventions", "assumption_failures", "candidate_feasible")


def run(cells: list[tuple[str, str]], episodes: int, seed: int, random_start: bool) -> list[dict[str, Any]]:
    from dfmpc.experiments.evaluate import EpisodeRunner, episode_seed, parse_controller

    runner = EpisodeRunner("paper", None, random_start)
    out = []
    for controller, driver in cells:
        spec = parse_controller(controller)
        runner.get(spec, driver)  # the warm-up episode, outside the timing
        for e in range(episodes):
            t0 = time.perf_counter()
            rec = runner.run(spec, driver, e, episode_seed(seed, driver, e))
            rec["wall"] = time.perf_counter() - t0
            rec.pop("solve_times", None)
            out.append(rec)
            print(json.dumps({k: rec[k] for k in ("controller", "driver", "episode", "wall", *OUTCOME)}), flush=True)
    return out


def compare(before: list[dict[str, Any]], after: list[dict[str, Any]]) -> dict[str, Any]:
    """Per episode: the outcome fields that differ, the relative stage-cost difference, both walls."""
    old = {(r["controller"], r["driver"], r["episode"]): r for r in before}
    rows = []
    for r in after:
        o = old.get((r["controller"], r["driver"], r["episode"]))
        if o is None:
            continue
        rows.append(
            {
                "controller": r["controller"],
                "driver": r["driver"],
                "episode": r["episode"],
                "differs": {k: [o[k], r[k]] for k in OUTCOME if o.get(k) != r.get(k)},
                "stage_cost_rel": abs(o["stage_cost"] - r["stage_cost"]) / max(abs(o["stage_cost"]), 1e-12),
                "max_violation_abs": abs(o["max_violation"] - r["max_violation"]),
                "wall_before": o["wall"],
                "wall_after": r["wall"],
            }
        )
    by_controller: dict[str, list[float]] = {}
    for row in rows:
        w = by_controller.setdefault(row["controller"], [0.0, 0.0])
        w[0] += row["wall_before"]
        w[1] += row["wall_after"]
    return {
        "episodes": rows,
        "wall": {
            c: {"before": b, "after": a, "ratio": b / a if a else float("nan")} for c, (b, a) in by_controller.items()
        },
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cells", default="dfmpc@sumo:model=IDM:sigma=0.0", help="controller@driver items, ';'-separated")
    ap.add_argument("--episodes", type=int, default=3)
    ap.add_argument("--seed", type=int, default=16)
    ap.add_argument("--fixed-start", action="store_true", help="evaluate's default start instead of --random-start")
    ap.add_argument("--out", type=Path, default=None, help="write the records and the machine as JSON here")
    ap.add_argument("--compare", type=Path, nargs=2, metavar=("BEFORE", "AFTER"), default=None)
    args = ap.parse_args()
    if args.compare:
        before, after = (json.loads(p.read_text())["records"] for p in args.compare)
        print(json.dumps(compare(before, after), indent=2))
        return
    os.environ.setdefault("SDL_VIDEODRIVER", "offscreen")
    cells = []
    for item in args.cells.split(";"):
        controller, sep, driver = item.partition("@")
        if not sep or not controller or not driver:
            raise SystemExit(f"--cells: expected controller@driver items separated by ';', received {item!r}")
        cells.append((controller, driver))
    records = run(cells, args.episodes, args.seed, not args.fixed_start)
    if args.out:
        from dfmpc.experiments.provenance import source_commit

        doc = {
            "commit": source_commit(),
            "machine": {"cpu": platform.processor() or platform.machine(), "cores": os.cpu_count()},
            "cells": args.cells,
            "episodes": args.episodes,
            "seed": args.seed,
            "random_start": not args.fixed_start,
            "records": records,
        }
        args.out.write_text(json.dumps(doc, indent=2, default=float))


if __name__ == "__main__":
    main()
