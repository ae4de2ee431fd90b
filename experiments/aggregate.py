"""The result rows of an evaluation: one per controller and driver, aggregated over its episodes'
records (rates of steps and of episodes with their intervals, solver and shield rates, costs against
the clairvoyant MPC's on the same episodes, solve times)."""

from __future__ import annotations

from typing import Any

import numpy as np

from .intervals import episode_bootstrap_interval, wilson_interval

RESULT_FIELDS = [
    "controller",
    "driver",
    "episodes",
    "steps",
    "violation_rate_steps",
    "violation_rate_steps_ci_low",
    "violation_rate_steps_ci_high",
    "violation_rate_steps_episode_ci_low",
    "violation_rate_steps_episode_ci_high",
    "failure_rate_episodes",
    "failure_rate_episodes_ci_low",
    "failure_rate_episodes_ci_high",
    "mean_max_violation",
    "assumption_failure_rate",
    "mean_max_assumption_violation",
    "infeasible_rate",
    "recovered_rate",
    "infeasible_definition",
    "fallback_rate",
    "intervention_rate",
    "mean_correction",
    "mean_stage_cost",
    "mean_return",
    "cost_ratio_to_clairvoyant",
    "solve_time_p50_ms",
    "solve_time_p95_ms",
    "candidate_feasible_rate",
    "identical_episodes",
    "note",
]


#: ``infeasible_definition`` of a result row (see :data:`~dfmpc.experiments.runner.TALLY_VERSION`).
INFEASIBLE_DEFINITIONS = {2: "not optimal or recovered", 1: "not optimal (recovered counted)"}


def aggregate(records: list[dict[str, Any]], controllers: list[str], drivers: list[str]) -> list[dict[str, Any]]:
    """One result row per controller and driver (in that order) over their applicable episodes; the
    stage costs are compared with the clairvoyant MPC's on the same episodes where it ran."""
    by_key: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for r in records:
        by_key.setdefault((r["controller"], r["driver"]), []).append(r)
    clair = {
        (r["driver"], r["episode"]): r for r in records if r["controller"] == "clairvoyant" and r.get("applicable")
    }
    rows = []
    for c in controllers:
        for d in drivers:
            eps = sorted([r for r in by_key.get((c, d), []) if r.get("applicable", True)], key=lambda r: r["episode"])
            paired = [
                (r["stage_cost"], clair[(d, r["episode"])]["stage_cost"]) for r in eps if (d, r["episode"]) in clair
            ]
            rows.append(_result_row(c, d, eps, paired))
    return rows


def _result_row(
    controller: str, driver: str, eps: list[dict[str, Any]], paired: list[tuple[float, float]]
) -> dict[str, Any]:
    """The result row of one controller on one driver from its episodes ``eps`` (``paired``: their
    stage costs next to the clairvoyant MPC's), with a note when there are none or all are alike."""
    n_ep = len(eps)
    row: dict[str, Any] = {
        "controller": controller,
        "driver": driver,
        "episodes": n_ep,
        "identical_episodes": False,
        "note": "",
    }
    if n_ep == 0:
        row.update({k: float("nan") for k in RESULT_FIELDS if k not in row})
        row["steps"] = 0
        row["note"] = "not applicable (no planned future)" if controller == "clairvoyant" else "no episodes"
        return row
    row.update({**_safety_rates(eps), **_solver_rates(eps), **_costs(eps, paired), **_solve_times(eps)})
    if n_ep >= 2 and len({_outcome(r) for r in eps}) == 1:
        row["identical_episodes"] = True
        row["note"] = (
            f"all {n_ep} episodes identical: one sample, not {n_ep} (a deterministic driver and "
            "controller from the fixed start; --random-start draws each episode's start)"
        )
    return row


def _safety_rates(eps: list[dict[str, Any]]) -> dict[str, Any]:
    """Violating steps and failing episodes (with their intervals) and the humans' assumption failures."""
    steps = sum(r["steps"] for r in eps)
    viol_steps = sum(r["violations"] for r in eps)
    failed = sum(r["violations"] > 0 for r in eps)
    lo, hi = wilson_interval(viol_steps, steps)
    flo, fhi = wilson_interval(failed, len(eps))
    blo, bhi = episode_bootstrap_interval([r["violations"] for r in eps], [r["steps"] for r in eps])
    return {
        "steps": steps,
        "violation_rate_steps": viol_steps / steps,
        "violation_rate_steps_ci_low": lo,
        "violation_rate_steps_ci_high": hi,
        "violation_rate_steps_episode_ci_low": blo,
        "violation_rate_steps_episode_ci_high": bhi,
        "failure_rate_episodes": failed / len(eps),
        "failure_rate_episodes_ci_low": flo,
        "failure_rate_episodes_ci_high": fhi,
        "mean_max_violation": float(np.mean([r["max_violation"] for r in eps])),
        # older records (before assumption monitoring) count as 0
        "assumption_failure_rate": sum(r.get("assumption_failures", 0) for r in eps) / steps,
        "mean_max_assumption_violation": float(np.mean([r.get("max_assumption_violation", 0.0) for r in eps])),
    }


def _solver_rates(eps: list[dict[str, Any]]) -> dict[str, Any]:
    """Per step: the infeasible and recovered solves (by the records' counting rules), the fallbacks,
    the shield's interventions and its mean correction."""
    steps = sum(r["steps"] for r in eps)
    versions = {int(r.get("tally", 1)) for r in eps}
    return {
        "infeasible_rate": sum(r["infeasible"] for r in eps) / steps,
        "recovered_rate": sum(r["recovered"] for r in eps) / steps if versions == {2} else float("nan"),
        "infeasible_definition": INFEASIBLE_DEFINITIONS[versions.pop()] if len(versions) == 1 else "mixed",
        "fallback_rate": sum(r["fallbacks"] for r in eps) / steps,
        "intervention_rate": sum(r["interventions"] for r in eps) / steps,
        "mean_correction": sum(r["correction"] for r in eps) / steps,
    }


def _costs(eps: list[dict[str, Any]], paired: list[tuple[float, float]]) -> dict[str, Any]:
    """Mean stage cost and return per episode; the summed stage cost over the clairvoyant MPC's."""
    return {
        "mean_stage_cost": float(np.mean([r["stage_cost"] for r in eps])),
        "mean_return": float(np.mean([r["ret"] for r in eps])),
        "cost_ratio_to_clairvoyant": (sum(a for a, _ in paired) / sum(b for _, b in paired))
        if paired
        else float("nan"),
    }


def _solve_times(eps: list[dict[str, Any]]) -> dict[str, Any]:
    """Solve-time percentiles over every step, and how often the shifted candidate was feasible where
    it was checked."""
    times = np.concatenate([np.asarray(r["solve_times"], float) for r in eps]) if eps else np.zeros(0)
    checked = sum(r["candidate_checked"] for r in eps)
    return {
        "solve_time_p50_ms": float(np.percentile(times, 50) * 1e3) if times.size else float("nan"),
        "solve_time_p95_ms": float(np.percentile(times, 95) * 1e3) if times.size else float("nan"),
        "candidate_feasible_rate": (sum(r["candidate_feasible"] for r in eps) / checked) if checked else float("nan"),
    }


def _outcome(record: dict[str, Any]) -> tuple[Any, ...]:
    """What distinguishes one episode's result from another's (for the repeated-episode note)."""
    keys = ("steps", "violations", "max_violation", "stage_cost", "assumption_failures", "interventions", "fallbacks")
    return tuple(record.get(k) for k in keys)
