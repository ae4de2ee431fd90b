"""The files of an evaluation: its records (``episodes.jsonl``, read back by :func:`read_records`) and
its result rows as ``results.csv``, ``results.json`` and ``results.md`` (:func:`write_results`, with
the figures of :mod:`~dfmpc.experiments.plots`)."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path
from typing import Any

from ..core.files import write_atomic
from .aggregate import RESULT_FIELDS
from .cells import cell
from .plots import plot_results


def read_records(path: Path) -> list[dict[str, Any]]:
    """Records of ``episodes.jsonl`` (or of a committed ``episodes.jsonl.gz``); a torn last line
    (interrupted write) is ignored."""
    out: list[dict[str, Any]] = []
    if not path.exists():
        return out
    if path.suffix == ".gz":
        import gzip

        text = gzip.decompress(path.read_bytes()).decode()
    else:
        text = path.read_text()
    for line in text.splitlines():
        line = line.strip()
        if not line:
            continue
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return out


#: The columns of the table ``dfmpc evaluate`` prints (results.md has them all).
SHORT_COLUMNS = (
    "controller",
    "driver",
    "episodes",
    "violation_rate_steps",
    "failure_rate_episodes",
    "fallback_rate",
    "intervention_rate",
    "mean_stage_cost",
    "solve_time_p50_ms",
)


#: Every column of results.md: (the row's key, the column's head).
COLUMNS = (
    ("controller", "controller"),
    ("driver", "driver"),
    ("episodes", "episodes"),
    ("steps", "steps"),
    ("violation_rate_steps", "violation rate (steps) [95% CI]"),
    ("failure_rate_episodes", "failure rate (episodes) [95% CI]"),
    ("mean_max_violation", "mean max violation [m]"),
    ("assumption_failure_rate", "assumption failure rate (steps)"),
    ("infeasible_rate", "infeasible rate (steps)"),
    ("fallback_rate", "fallback rate (steps)"),
    ("intervention_rate", "intervention rate (steps)"),
    ("mean_return", "return per episode (mean)"),
    ("mean_stage_cost", "stage cost per episode (mean)"),
    ("cost_ratio_to_clairvoyant", "stage cost / clairvoyant's (same episodes)"),
    ("solve_time_p50_ms", "solve p50 [ms]"),
    ("solve_time_p95_ms", "solve p95 [ms]"),
    ("candidate_feasible_rate", "candidate feasible (share of checked steps)"),
)

#: The first line of results.md (and of the printed table): what the columns count.
LEGEND = (
    "Rates are shares of all steps (steps) or of all episodes (episodes), with 95 % Wilson intervals in "
    "brackets; a violation is a step whose state breaks a constraint row, a failed episode has at least "
    "one; an assumption failure is a step where the humans left their prediction sets; a fallback is a "
    "step whose input is not that step's optimal one (candidate, anchor, stop or emergency input); an "
    "intervention is a step where a shield changed the proposed input; the stage cost is summed over "
    "each episode and averaged over the episodes; the clairvoyant ratio is the summed stage cost over the "
    "clairvoyant MPC's on the same episodes; solve times are per step."
)

#: The legend of the printed (short) table.
SHORT_LEGEND = (
    "Rates are shares of all steps (steps) or of all episodes (episodes), with 95 % Wilson intervals in "
    "brackets; the stage cost is summed over each episode and averaged over the episodes; results.md has "
    "every column and what each counts."
)


def _missing_reference(rows: list[dict[str, Any]]) -> list[str]:
    """Why the clairvoyant ratio is n/a on a driver where no row has it: the clairvoyant MPC was not
    evaluated there, or it is not applicable (a reactive driver: no planned future to know)."""
    import math

    notes = []
    for driver in dict.fromkeys(r["driver"] for r in rows):
        here = [r for r in rows if r["driver"] == driver]
        ratios = [r.get("cost_ratio_to_clairvoyant") for r in here]
        if any(isinstance(v, (int, float)) and not math.isnan(v) for v in ratios):
            continue
        clairvoyant = [r for r in here if r["controller"] == "clairvoyant"]
        why = (
            "the clairvoyant MPC is not applicable to this driver (no planned future)"
            if clairvoyant and not clairvoyant[0]["episodes"]
            else "clairvoyant was not evaluated on it (add it to --controllers)"
        )
        notes.append(f"- stage cost / clairvoyant's on {driver}: n/a, {why}")
    return notes


def results_markdown(rows: list[dict[str, Any]], short: bool = False) -> str:
    """The result rows as a Markdown table after its legend (:data:`LEGEND`), with its notes;
    ``short``: the columns of :data:`SHORT_COLUMNS`, without the notes (the command prints those as
    warnings)."""
    cols = [(key, head) for key, head in COLUMNS if not short or key in SHORT_COLUMNS]
    head = "| " + " | ".join(h for _, h in cols) + " |"
    lines = [SHORT_LEGEND if short else LEGEND, "", head, "|" + "---|" * len(cols)]
    for r in rows:
        cells = [
            cell(r[key], ".4f", low=r[key + "_ci_low"], high=r[key + "_ci_high"])
            if key in ("violation_rate_steps", "failure_rate_episodes")
            else cell(r[key])
            for key, _ in cols
        ]
        lines.append("| " + " | ".join(cells) + " |")
    notes = [f"- {r['controller']} on {r['driver']}: {r['note']}" for r in rows if r.get("note")]
    notes += _missing_reference(rows)
    if notes and not short:
        lines += ["", "Notes:", *notes]
    return "\n".join(lines) + "\n"


def write_results(out: Path, rows: list[dict[str, Any]], records: list[dict[str, Any]]) -> None:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=RESULT_FIELDS)
    w.writeheader()
    for r in rows:
        w.writerow({k: r.get(k, "") for k in RESULT_FIELDS})
    write_atomic(out / "results.csv", buf.getvalue())
    write_atomic(out / "results.json", json.dumps(rows, indent=2, default=float))
    write_atomic(out / "results.md", results_markdown(rows))
    plot_results(out, rows, records)
