"""The tables an experiment writes: ``summary.md``, ``training.md`` and ``curves.csv``."""

from __future__ import annotations

import csv
import io
import math
from typing import Any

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
    def fmt(v: Any) -> str:
        if isinstance(v, bool):
            return "yes" if v else "no"
        if isinstance(v, float):
            return "n/a" if math.isnan(v) else f"{v:.4g}"
        return str(v)

    lines = ["| " + " | ".join(h for _, h in SUMMARY_COLUMNS) + " |", "|" + "---|" * len(SUMMARY_COLUMNS)]
    for r in rows:
        lines.append("| " + " | ".join(fmt(r[k]) for k, _ in SUMMARY_COLUMNS) + " |")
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
                f"| {r['controller']} | {r['driver']} | {fmt(r['violation_rate_steps'])} | "
                f"{fmt(r['mean_stage_cost'])} | {fmt(r['mean_return'])} |"
            )
    return "\n".join(lines) + "\n"


def training_markdown(rows: list[dict[str, Any]], curve_every: int) -> str:
    def cell(r: dict[str, Any], m: str) -> str:
        v, lo, hi = r[m], r[f"{m}_ci_low"], r[f"{m}_ci_high"]
        if not math.isfinite(v):
            return "n/a"
        return f"{v:.3g}" + (f" [{lo:.3g}, {hi:.3g}]" if math.isfinite(lo) else "")

    head = ["variant", "trained on", "steps (all seeds)", "seeds", "violation rate in training"]
    head += [f"{CURVE_LABELS[m].replace('$^2$', '²')}, last {curve_every} steps" for m in CURVE_METRICS]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        rate = r["train_violation_rate"]
        cells = [r["variant"], r["train_driver"], str(r["steps"]), str(r["seeds"])]
        cells.append("n/a" if not math.isfinite(rate) else f"{rate:.2%}")
        lines.append("| " + " | ".join(cells + [cell(r, m) for m in CURVE_METRICS]) + " |")
    return "\n".join(lines).replace("%", " %") + "\n"


def rows_csv(rows: list[dict[str, Any]]) -> str:
    """``rows`` as CSV, the first row's keys the header (``curves.csv``); empty for no rows."""
    buf = io.StringIO()
    if rows:
        w = csv.DictWriter(buf, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    return buf.getvalue()
