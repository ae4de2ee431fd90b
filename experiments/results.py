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


def results_markdown(rows: list[dict[str, Any]], short: bool = False) -> str:
    """The result rows as a Markdown table with its notes; ``short``: the columns of
    :data:`SHORT_COLUMNS`, without the notes (the command prints those as warnings)."""
    cols = [
        ("controller", "controller"),
        ("driver", "driver"),
        ("episodes", "episodes"),
        ("steps", "steps"),
        ("violation_rate_steps", "violation rate (steps) [95% CI]"),
        ("failure_rate_episodes", "failure rate (episodes) [95% CI]"),
        ("mean_max_violation", "mean max violation [m]"),
        ("assumption_failure_rate", "assumption failures (steps)"),
        ("infeasible_rate", "infeasible"),
        ("fallback_rate", "fallback"),
        ("intervention_rate", "intervention"),
        ("mean_return", "mean return"),
        ("mean_stage_cost", "mean stage cost"),
        ("cost_ratio_to_clairvoyant", "stage cost / clairvoyant"),
        ("solve_time_p50_ms", "solve p50 [ms]"),
        ("solve_time_p95_ms", "solve p95 [ms]"),
        ("candidate_feasible_rate", "candidate feasible"),
    ]
    if short:
        cols = [(key, head) for key, head in cols if key in SHORT_COLUMNS]
    lines = ["| " + " | ".join(h for _, h in cols) + " |", "|" + "---|" * len(cols)]
    for r in rows:
        cells = [
            cell(r[key], ".4f", low=r[key + "_ci_low"], high=r[key + "_ci_high"])
            if key in ("violation_rate_steps", "failure_rate_episodes")
            else cell(r[key])
            for key, _ in cols
        ]
        lines.append("| " + " | ".join(cells) + " |")
    notes = [f"- {r['controller']} on {r['driver']}: {r['note']}" for r in rows if r.get("note")]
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
