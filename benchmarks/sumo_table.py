"""The SUMO table of docs/assumptions.md from ``dfmpc evaluate`` folders (paired episodes).

``python benchmarks/sumo_table.py DIR [DIR ...]`` reads every folder's ``episodes.jsonl(.gz)``
and prints, per SUMO driver and controller, the violation rate of the steps (Wilson 95 % CI),
the fallback rate, the intervention rate and the assumption-failure rate.  ``--episodes N`` keeps
episodes ``0..N-1`` only, so that controllers evaluated over different numbers of episodes are
compared on the same seeds (``dfmpc evaluate`` pairs episode ``i`` of a driver across controllers).
"""

from __future__ import annotations

import argparse
from fractions import Fraction
from pathlib import Path

from dfmpc.experiments.cells import cell
from dfmpc.experiments.evaluate import read_records, wilson_interval


def records(folder: Path) -> list[dict]:
    """A folder's episode records: its running ``episodes.jsonl`` or its committed ``.gz``."""
    plain = folder / "episodes.jsonl"
    return read_records(plain if plain.exists() else folder / "episodes.jsonl.gz")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("folders", type=Path, nargs="+")
    ap.add_argument("--episodes", type=int, default=None, help="keep episodes 0..N-1 of every cell")
    args = ap.parse_args()
    cells: dict[tuple[str, str], dict[int, dict]] = {}
    for folder in args.folders:
        for r in records(folder):
            if args.episodes is None or r["episode"] < args.episodes:
                cells.setdefault((r["driver"], r["controller"]), {})[r["episode"]] = r
    print(
        "| driver (SUMO) | controller | episodes | violations [95 % CI] | fallbacks | interventions "
        "| assumption failures |"
    )
    print("|---|---|---|---|---|---|---|")
    drivers = list(dict.fromkeys(d for d, _ in cells))
    controllers = list(dict.fromkeys(c for _, c in cells))
    pooled = "all drivers"
    for d in [*drivers, pooled]:
        name = d.removeprefix("sumo:").replace("model=", "").replace(":sigma=", " σ=")
        for c in controllers:
            if d == pooled:
                eps = [r for dd in drivers for r in cells.get((dd, c), {}).values()]
            else:
                eps = list(cells.get((d, c), {}).values())
            if not eps:
                continue
            steps = sum(r["steps"] for r in eps)
            v = sum(r["violations"] for r in eps)
            lo, hi = wilson_interval(v, steps)
            fb = sum(r["fallbacks"] for r in eps) / steps
            iv = sum(r["interventions"] for r in eps) / steps
            af = sum(r.get("assumption_failures", 0) for r in eps) / steps
            rate = cell(Fraction(v, steps), ".1f", percent=True, low=lo, high=hi)
            rest = " | ".join(cell(x, ".1f", percent=True) for x in (fb, iv, af))
            print(f"| {name} | {c} | {len(eps)} | {rate} | {rest} |")


if __name__ == "__main__":
    main()
