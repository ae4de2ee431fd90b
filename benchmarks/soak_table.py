"""Print a soak's table per controller and driver from its folder (``dfmpc soak --out DIR``).

``python benchmarks/soak_table.py DIR [DIR ...]``: one row per (scenario, controller, driver) of
``DIR/episodes.jsonl`` (or ``.jsonl.gz``), with the commit and scenario of ``DIR/soak.json``.
"""

from __future__ import annotations

import argparse
import gzip
import json
from pathlib import Path
from typing import Any


def episodes(folder: Path) -> list[dict[str, Any]]:
    plain, packed = folder / "episodes.jsonl", folder / "episodes.jsonl.gz"
    text = plain.read_text() if plain.exists() else gzip.decompress(packed.read_bytes()).decode()
    return [json.loads(line) for line in text.splitlines() if line.strip()]


def rows(folder: Path) -> list[str]:
    summary = json.loads((folder / "soak.json").read_text())
    records = episodes(folder)
    out = []
    for mode in summary["modes"]:
        for driver in summary["drivers"]:
            rs = [r for r in records if r["mode"] == mode and r["driver"] == driver]
            if not rs:
                continue
            total = {k: sum(int(r[k]) for r in rs) for k in ("steps", "violations", "fallbacks", "solver_failures")}
            checked = sum(int(r["candidate_checked"]) for r in rs)
            infeasible = checked - sum(int(r["candidate_feasible"]) for r in rs)
            worst = max(float(r["max_candidate_violation"]) for r in rs)
            name = "DFMPC" if mode == "dfmpc" else f"random + shield ({mode.partition(':')[2]})"
            out.append(
                f"| `{summary.get('scenario', 'paper')}` | {name} | {driver} | {len(rs)} | {total['steps']} | "
                f"{total['violations']} | {total['fallbacks']} | {total['solver_failures']} | "
                f"{infeasible} of {checked} | {worst:.2e} |"
            )
    return out


def table(folders: list[Path]) -> str:
    commits = sorted({json.loads((f / "soak.json").read_text())["commit"] for f in folders})
    head = [
        f"Commit {', '.join(f'`{c}`' for c in commits)}; every episode from its own random start.",
        "",
        "| scenario | controller | driver | episodes | steps | violating steps | fallbacks | solver failures "
        "| infeasible candidates | largest worst row of a candidate |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    return "\n".join(head + [row for f in folders for row in rows(f)])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("folders", type=Path, nargs="+")
    print(table(ap.parse_args().folders))


if __name__ == "__main__":
    main()
