"""Print the scenario family's tables from a ``bench.json`` with a ``family`` part
(``dfmpc bench --include family --out DIR``), and for the README's table further benches of single
members (``dfmpc bench --include family --scenario light --out DIR2``: ``family_table.py DIR/bench.json
DIR2/bench.json --readme README.md``).

``--short``: the README's table (the shipped members only); without it, every lane measured
(docs/scenarios.md).  With ``--readme FILE`` / ``--doc FILE`` the table goes between the
``<!-- family:begin -->`` / ``<!-- family:end -->`` (``family-full``) markers of that file;
``--plot PNG`` draws the step time and the shield's speed against the number of cars.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from dfmpc.core.files import print_or_replace_block
from dfmpc.experiments.cells import cell

#: The shipped members: their ids by the measured scenario's name (``lane_mapping``'s for the lanes).
SHIPPED = {
    "lane-3": "dfmpc/Platoon-v0",
    "lane-5": "dfmpc/Lane5-v0",
    "lane-5-2": "dfmpc/Lane5TwoAutomated-v0",
    "light": "dfmpc/UncertainLight-v0",
    "cut-in": "dfmpc/CutIn-v0",
}


def _head(bench: dict, short: bool = False) -> str:
    m = bench["machine"]
    head = f"Commit `{m.get('commit', '?')}`, {m.get('cpu', '?')}, {m.get('cpus', '?')} cores"
    if short:
        return head + "; `uniform` driver, random proposals."
    return (
        f"{head}, {'quick' if bench.get('quick') else 'full'} run, seed {bench.get('seed')}: the DFMPC's "
        "closed-loop step and the certified shield (random proposals) on the `uniform` driver's environments."
    )


def _times(row: dict, digits: int = 1) -> str:
    st = row["dfmpc"]["step"]
    return " / ".join(cell(st[k], f".{digits}f") for k in ("p50_ms", "p95_ms", "mean_ms"))


def short_table(bench: dict, *others: dict) -> str:
    """The README's table: the shipped members of ``bench``, then those of ``others`` (benches of single
    members, ``dfmpc bench --include family --scenario S``), each other's commit named in the head by
    its scenario."""
    head = _head(bench, short=True)
    parts = []
    for other in others:
        ids = ", ".join(f"`{r['scenario']}`" for r in other["family"] if r["scenario"] in SHIPPED)
        parts.append(f"{ids}: `{other['machine'].get('commit', '?')}`")
    if parts:
        head = head.replace("; ", f" ({'; '.join(parts)}); ", 1)
    lines = [
        head,
        "",
        "| id | cars (automated) | policy variables | DFMPC step p50 / p95 / mean [ms] | shield steps/s |",
        "|---|---|---|---|---|",
    ]
    for row in [r for b in (bench, *others) for r in b["family"]]:
        env_id = SHIPPED.get(row["scenario"])
        if env_id is None:
            continue
        lines.append(
            f"| `{env_id}` | {row['cars']} ({row['automated']}) | {row['policy_variables']} | "
            f"{_times(row, 0)} | {cell(row['shield']['steps_per_s'], '.0f')} |"
        )
    return "\n".join(lines)


def full_table(bench: dict) -> str:
    lines = [
        _head(bench),
        "",
        "| lane | cars (automated) | states; environment states; rows | policy variables (full class) "
        "| DFMPC step p50 / p95 / mean [ms] | certified shield [steps/s]; first step p50 [ms] "
        "| first use [s] | cost over the full class (relative), max | violations; fallbacks |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for row in bench["family"]:
        sh, loss = row["shield"], row["loss"]
        excess = cell(loss["max_relative_excess"], ".1e")
        lines.append(
            f"| `{row['scenario']}` | {row['cars']} ({row['automated']}) | "
            f"{row['states']}; {row['environment_states']}; {row['rows']} | "
            f"{row['policy_variables']} ({row['policy_variables_full']}) | {_times(row)} | "
            f"{cell(sh['steps_per_s'], '.0f')}; {cell(sh['first_step_p50_ms'], '.0f')} | "
            f"{cell(row['first_use_s'], '.1f')} | {excess} ({loss['states']} states) | "
            f"{sh['violations']}; {sh['fallbacks'] + row['dfmpc']['fallbacks']} |"
        )
    return "\n".join(lines)


def plot(bench: dict, path: Path) -> None:
    """The DFMPC's step time (mean and p95) and the certified shield's steps per second against the
    number of cars, one line per number of automated cars."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (left, right) = plt.subplots(1, 2, figsize=(9, 3.4))
    for automated in sorted({r["automated"] for r in bench["family"]}):
        rows = sorted(
            (r for r in bench["family"] if r["automated"] == automated and r["scenario"].startswith("lane-")),
            key=lambda r: r["cars"],
        )
        cars = [r["cars"] for r in rows]
        label = f"{automated} automated"
        (line,) = left.plot(cars, [r["dfmpc"]["step"]["mean_ms"] for r in rows], "o-", label=f"{label}, mean")
        p95 = [r["dfmpc"]["step"]["p95_ms"] for r in rows]
        left.plot(cars, p95, "s--", color=line.get_color(), label=f"{label}, p95")
        right.plot(cars, [r["shield"]["steps_per_s"] for r in rows], "o-", color=line.get_color(), label=label)
    left.set(xlabel="cars in the lane", ylabel="DFMPC step [ms]", yscale="log", title="DFMPC closed-loop step")
    right.set(xlabel="cars in the lane", ylabel="steps/s", title="certified shield, random proposals")
    left.legend(fontsize=7)
    right.legend(fontsize=7)
    m = bench["machine"]
    fig.suptitle(f"commit {m.get('commit', '?')}, {m.get('cpu', '?')}, {m.get('cpus', '?')} cores", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("bench", type=Path)
    ap.add_argument("others", type=Path, nargs="*", help="benches of single members, added to the README's table")
    ap.add_argument("--readme", type=Path)
    ap.add_argument("--doc", type=Path)
    ap.add_argument("--plot", type=Path, help="write the plot of the cost's growth here (PNG)")
    args = ap.parse_args()
    bench = json.loads(args.bench.read_text())
    others = [json.loads(p.read_text()) for p in args.others]
    print_or_replace_block(short_table(bench, *others), args.readme, "family")
    if args.doc is not None:
        print_or_replace_block(full_table(bench), args.doc, "family-full")
    if args.plot is not None:
        plot(bench, args.plot)


if __name__ == "__main__":
    main()
