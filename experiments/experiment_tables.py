"""The tables an experiment writes: ``summary.md``, ``training.md`` and ``curves.csv``."""

from __future__ import annotations

import csv
import io
from typing import Any

from .cells import cell
from .curves import CURVE_LABELS, CURVE_METRICS

SUMMARY_COLUMNS = [
    ("variant", "variant"),
    ("train_driver", "trained on"),
    ("train_violation_rate", "violation rate in training"),
    ("eval_shield", "evaluated with shield"),
    ("eval_driver", "driver"),
    ("seeds", "seeds"),
    ("violation_rate", "violation rate"),
    ("intervention_rate", "intervention rate"),
    ("mean_stage_cost", "stage cost"),
    ("stage_cost_to_dfmpc", "stage cost / DFMPC"),
    ("mean_return", "return"),
]


def summary_markdown(rows: list[dict[str, Any]], refs: list[dict[str, Any]]) -> str:
    """``summary.md``: the summary rows (:data:`SUMMARY_COLUMNS`), then the references' result rows."""
    lines = ["| " + " | ".join(h for _, h in SUMMARY_COLUMNS) + " |", "|" + "---|" * len(SUMMARY_COLUMNS)]
    for r in rows:
        lines.append("| " + " | ".join(cell(r[k]) for k, _ in SUMMARY_COLUMNS) + " |")
    if refs:
        lines += [
            "",
            "References (same evaluation seeds):",
            "",
            "| controller | driver | violation rate | stage cost | return |",
        ]
        lines.append("|---|---|---|---|---|")
        for r in refs:
            lines.append(
                f"| {r['controller']} | {r['driver']} | {cell(r['violation_rate_steps'])} | "
                f"{cell(r['mean_stage_cost'])} | {cell(r['mean_return'])} |"
            )
    return "\n".join(lines) + "\n"


def training_markdown(rows: list[dict[str, Any]], curve_every: int) -> str:
    """``training.md``: per (variant, training driver), the steps trained, the violation rate in training
    and the curve metrics over the last ``curve_every`` steps (mean [95 % interval over seeds])."""
    head = ["variant", "trained on", "steps (all seeds)", "seeds", "violation rate in training"]
    head += [f"{CURVE_LABELS[m].replace('$^2$', '²')}, last {curve_every} steps" for m in CURVE_METRICS]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        cells = [r["variant"], r["train_driver"], str(r["steps"]), str(r["seeds"])]
        cells.append(cell(r["train_violation_rate"], ".2f", percent=True))
        cells += [cell(r[m], ".3g", low=r[f"{m}_ci_low"], high=r[f"{m}_ci_high"]) for m in CURVE_METRICS]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def rows_csv(rows: list[dict[str, Any]]) -> str:
    """``rows`` as CSV, the first row's keys the header (``curves.csv``); empty for no rows."""
    buf = io.StringIO()
    if rows:
        w = csv.DictWriter(buf, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    return buf.getvalue()
