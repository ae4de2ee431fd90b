"""The shields compared: tables from a ``dfmpc evaluate`` folder of shielded controllers.

``python benchmarks/shield_table.py DIR`` prints the full table (every driver and controller: the
violation rate of the steps with its Wilson 95 % interval, the episodes with a violation, the
interventions per step, the mean correction [m/s^2] and the stage cost against the DFMPC shield's on
the same paired episodes); ``--short`` prints the README's form (violation rate per driver, and
interventions, correction and stage cost on ``uniform``); ``--readme FILE`` writes the short form
between the ``<!-- shields:begin -->`` / ``<!-- shields:end -->`` markers, and ``--doc FILE`` the
full one between ``<!-- shields-full:begin -->`` / ``<!-- shields-full:end -->``.
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path
from typing import Any

from dfmpc.core.files import replace_block
from dfmpc.experiments.cells import cell
from dfmpc.experiments.evaluate import wilson_interval

#: What each controller spec of the comparison is called in the tables.
NAMES = {
    "random": "none",
    "random+shield": "DFMPC",
    "random+shield:mode=exact": "DFMPC exact",
    "random+shield:action=replace": "DFMPC replace",
    "random+shield:filter=nominal": "nominal PSF",
    "random+shield:filter=cbf": "robust CBF",
}
REFERENCE = "random+shield"
#: A trained agent of an experiment folder: ``ALGO:PATH/runs/VARIANT/DRIVER/seedK/model.zip``, ``PATH``
#: relative to the records' folder (``../../../experiments/GRID``) or a placeholder (``<lost>``).
_AGENT = re.compile(r"^\w+:(?:.*/)?runs/(?P<variant>[^/]+)/[^/]+/seed(?P<seed>\d+)/model\.zip$")


def _reference(controller: str) -> str:
    """The row a controller's stage cost is compared with: the same proposer behind the DFMPC shield."""
    return controller.partition("+")[0] + "+shield"


def _base_name(base: str) -> str:
    m = _AGENT.match(base)
    return f"{m['variant']} (seed {m['seed']})" if m else base


def _name(controller: str) -> str:
    if controller in NAMES:
        return NAMES[controller]
    base, _, shield = controller.partition("+")
    label = _base_name(base)
    return f"{label} + {NAMES.get('random+' + shield, shield)}" if shield else f"{label} (no shield)"


def _driver(driver: str) -> str:
    return driver.removeprefix("sumo:").replace("model=", "SUMO ").replace(":sigma=", " σ=")


def _pct(rate: float, lo: float | None = None, hi: float | None = None, digits: int = 2) -> str:
    return cell(rate, f".{digits}f", percent=True, low=lo, high=hi)


def load(*folders: Path) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """The rows of the folders' ``results.json`` and the settings of their ``run.json`` (with the
    commits); several folders must share the episodes, seed and start."""
    rows: list[dict[str, Any]] = []
    runs = [json.loads((f / "run.json").read_text()) for f in folders]
    for f in folders:
        rows += json.loads((f / "results.json").read_text())
    run = dict(runs[0])
    for other, f in zip(runs[1:], folders[1:]):
        for key in ("episodes", "seed", "random_start", "scenario_sha256"):
            if other.get(key) != run.get(key):
                raise SystemExit(f"{f}: {key} {other.get(key)!r}, the first folder's is {run.get(key)!r}")
    run["commit"] = ", ".join(dict.fromkeys(r["commit"] for r in runs))
    run["controllers"] = [c for r in runs for c in r["controllers"]]
    return rows, run


def _rate(row: dict[str, Any], key: str) -> str:
    return _pct(row[key], row[f"{key}_ci_low"], row[f"{key}_ci_high"])


def _interventions(row: dict[str, Any]) -> str:
    """The intervention rate of the steps with its Wilson interval (the count is rate x steps)."""
    count = round(row["intervention_rate"] * row["steps"])
    return _pct(row["intervention_rate"], *wilson_interval(count, row["steps"]))


def _cost_ratio(rows: list[dict[str, Any]], row: dict[str, Any]) -> str:
    name = _reference(row["controller"])
    ref = next((r for r in rows if r["controller"] == name and r["driver"] == row["driver"]), None)
    if ref is None or not ref["mean_stage_cost"]:
        return "-"
    return cell(row["mean_stage_cost"] / ref["mean_stage_cost"], ".2f")


def _caption(run: dict[str, Any]) -> str:
    start = "random starts" if run.get("random_start") else "the scenario's start"
    agents = any(_AGENT.match(c.partition("+")[0]) for c in run["controllers"])
    who = "a trained agent proposes" if agents else "a random policy proposes"
    return (
        f"`dfmpc evaluate` at commit `{run['commit']}`: {run['episodes']} paired episodes per cell (seed "
        f"{run['seed']}), {start}; {who}, the shield filters; stage cost against the same proposer behind "
        "the DFMPC shield."
    )


def full_table(rows: list[dict[str, Any]], run: dict[str, Any]) -> str:
    lines = [
        _caption(run),
        "",
        "| driver | shield | episodes | violations (steps) [95 % CI] | episodes with a violation [95 % CI] "
        "| interventions (steps) [95 % CI] | mean correction [m/s²] | stage cost / DFMPC shield's |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        lines.append(
            f"| {_driver(row['driver'])} | {_name(row['controller'])} | {row['episodes']} "
            f"| {_rate(row, 'violation_rate_steps')} | {_rate(row, 'failure_rate_episodes')} "
            f"| {_interventions(row)} | {cell(row['mean_correction'], '.3f')} | {_cost_ratio(rows, row)} |"
        )
    return "\n".join(lines)


def short_table(rows: list[dict[str, Any]], run: dict[str, Any], driver: str = "uniform") -> str:
    drivers = list(dict.fromkeys(r["driver"] for r in rows))
    controllers = list(dict.fromkeys(r["controller"] for r in rows))
    cell = {(r["controller"], r["driver"]): r for r in rows}
    head = " | ".join(_driver(d) for d in drivers)
    start = "random starts" if run.get("random_start") else "fixed start"
    lines = [
        f"Violating steps; interventions and stage cost (/ DFMPC shield's) on `{driver}`. Random "
        f"proposals, {run['episodes']} paired episodes, {start}, `{run['commit']}`.",
        "",
        f"| shield | {head} | interventions | stage cost |",
        "|---" * (len(drivers) + 3) + "|",
    ]
    for c in controllers:
        rates = " | ".join(
            _pct(cell[(c, d)]["violation_rate_steps"], digits=1) if (c, d) in cell else "-" for d in drivers
        )
        ref = cell.get((c, driver))
        inter = _pct(ref["intervention_rate"], digits=1) if ref else "-"
        lines.append(f"| {_name(c)} | {rates} | {inter} | {_cost_ratio(rows, ref) if ref else '-'} |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("folder", type=Path, nargs="+", help="dfmpc evaluate folders (one table)")
    ap.add_argument("--short", action="store_true", help="the README's form")
    ap.add_argument("--readme", type=Path, help="write the short form into this file's shields block")
    ap.add_argument("--doc", type=Path, help="write the full table into this file's shields-full block")
    ap.add_argument("--block", default="shields-full", help="the --doc block's name (default: shields-full)")
    args = ap.parse_args()
    rows, run = load(*args.folder)
    if args.readme is not None:
        replace_block(args.readme, "shields", short_table(rows, run))
    if args.doc is not None:
        replace_block(args.doc, args.block, full_table(rows, run))
    if args.readme is None and args.doc is None:
        print(short_table(rows, run) if args.short else full_table(rows, run))


if __name__ == "__main__":
    main()
