"""Print the scenario family's tables from a ``bench.json`` with a ``family`` part
(``dfmpc bench --include family --out DIR``).

``--short``: the README's table (the shipped members only); without it, every lane measured
(docs/scenarios.md).  With ``--readme FILE`` / ``--doc FILE`` the table goes between the
``<!-- family:begin -->`` / ``<!-- family:end -->`` (``family-full``) markers of that file.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from dfmpc.core.files import print_or_replace_block
from dfmpc.experiments.cells import cell

#: The shipped members: their ids by the lane's (cars, automated cars).
SHIPPED = {(3, 1): "dfmpc/Platoon-v0", (5, 1): "dfmpc/Lane5-v0", (5, 2): "dfmpc/Lane5TwoAutomated-v0"}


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


def short_table(bench: dict) -> str:
    lines = [
        _head(bench, short=True),
        "",
        "| id | cars (automated) | policy variables | DFMPC step p50 / p95 / mean [ms] | shield steps/s |",
        "|---|---|---|---|---|",
    ]
    for row in bench["family"]:
        env_id = SHIPPED.get((row["cars"], row["automated"]))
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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("bench", type=Path)
    ap.add_argument("--readme", type=Path)
    ap.add_argument("--doc", type=Path)
    args = ap.parse_args()
    bench = json.loads(args.bench.read_text())
    print_or_replace_block(short_table(bench), args.readme, "family")
    if args.doc is not None:
        print_or_replace_block(full_table(bench), args.doc, "family-full")


if __name__ == "__main__":
    main()
