"""``dfmpc bench --include family``: how the cost grows with the lane (number of cars and of automated cars).

For every lane of :func:`~dfmpc.core.lane.lane_mapping` (3 to 9 cars with one automated car, 5 and 7
cars with two or three) and the uncertain light (``light``):

* ``size`` - the OCP's size (states, environment states, rows, policy variables) under the default
  ``support="rows"`` and the paper's full class;
* ``first_use_s`` - a new scenario's first use: its first-step policies computed and written to an
  empty cache directory;
* ``dfmpc`` - the DFMPC's closed-loop step (p50, p95, mean) on the ``uniform`` driver's environments,
  as in the ``dfmpc`` part;
* ``shield`` - certified-shield steps per second with random proposals, and its first step's p50;
* ``loss`` - the optimal cost of the default formulation against the full class (every environment
  input in the gains, every row of ``W_k`` in the duals) on the closed loop's states: what the
  restriction costs, measured.

Benchmarks print and record figures; they never assert them.
"""

from __future__ import annotations

import os
import tempfile
import time
from typing import Any

import numpy as np

from ..controllers.dfmpc import DFMPC, DFMPCConfig
from ..core.lane import lane_mapping
from ..core.scenario import Scenario, load_scenario
from ..ocp.rowgen import RowGenSettings
from ..ocp.structure import OCPStructure

#: (cars, automated cars) of :func:`~dfmpc.core.lane.lane_mapping`, or a built-in scenario's name, of
#: the full run and of ``--quick``.
LANES: tuple[tuple[int, int] | str, ...] = ((3, 1), (5, 1), (7, 1), (9, 1), (5, 2), (7, 2), (7, 3), "light")
QUICK_LANES: tuple[tuple[int, int] | str, ...] = ((3, 1), (5, 1), (5, 2), "light")


def lane_size(sc: Scenario) -> dict[str, Any]:
    rows = OCPStructure(sc, support="rows")
    full = OCPStructure(sc, support="full")
    return {
        "cars": len(sc.lane.vehicles) if sc.lane is not None else None,
        "automated": sc.m,
        "states": sc.n_x,
        "environment_states": sc.n_o,
        "rows": sc.n_rows,
        "policy_variables": rows.n_theta,
        "policy_variables_full": full.n_theta,
        "gains_on": [bool(b) for b in rows.inputs],
    }


def first_use(sc: Scenario) -> float:
    """Seconds to compute a new scenario's first-step policies and write them to an empty cache."""
    old = os.environ.get("DFMPC_CACHE_DIR")
    with tempfile.TemporaryDirectory() as tmp:
        os.environ["DFMPC_CACHE_DIR"] = tmp
        try:
            t0 = time.perf_counter()
            from ..controllers.filter import SafetyFilter

            SafetyFilter(sc).first_step_policies  # noqa: B018
            return time.perf_counter() - t0
        finally:
            if old is None:
                os.environ.pop("DFMPC_CACHE_DIR", None)
            else:
                os.environ["DFMPC_CACHE_DIR"] = old


def cost_loss(sc: Scenario, states: list, limit: int) -> dict[str, Any]:
    """The default formulation's optimal cost against the full class's at up to ``limit`` states."""
    rows = DFMPC(sc)
    full = DFMPC(sc, DFMPCConfig(rowgen=RowGenSettings(support="full")))
    ratios, both = [], 0
    for x, o, k in states[:limit]:
        a, b = rows.solve(x, o, k), full.solve(x, o, k)
        if a.feasible and b.feasible:
            both += 1
            ratios.append((a.objective - b.objective) / max(abs(b.objective), 1e-3))
    r = np.asarray(ratios)
    return {
        "states": both,
        "max_relative_excess": float(r.max()) if r.size else float("nan"),
        "mean_relative_excess": float(r.mean()) if r.size else float("nan"),
    }


def bench_family(
    quick: bool, seed: int, closed_loop_states: Any, bench_shield: Any, lanes: tuple[Any, ...] | None = None
) -> list[dict[str, Any]]:
    """Every lane's row (module docstring); the closed loop and the shielded episodes are those of the
    ``dfmpc`` and ``shield`` parts (:func:`~dfmpc.experiments.bench.closed_loop_states`,
    :func:`~dfmpc.experiments.bench.bench_shield`, passed in by ``run_bench``).  ``lanes``: these
    members instead of :data:`LANES` (``dfmpc bench --include family --scenario light``)."""
    out = []
    episodes, steps = (2, 20) if quick else (5, 30)
    for lane in lanes or (QUICK_LANES if quick else LANES):
        sc = load_scenario(lane if isinstance(lane, str) else lane_mapping(*lane))
        row: dict[str, Any] = {"scenario": sc.name, **lane_size(sc)}
        row["first_use_s"] = first_use(sc)
        states, stats = closed_loop_states(sc, episodes, steps, seed)
        row["dfmpc"] = {k: stats[k] for k in ("step", "first_step_s", "fallbacks", "unsolved_steps", "mean_rounds")}
        shield = bench_shield(episodes, seed, "random", False, True, "certified", scenario=sc)
        row["shield"] = {k: shield[k] for k in ("steps_per_s", "violations", "fallbacks", "intervention_rate")}
        row["shield"]["first_step_p50_ms"] = shield["first_step"]["p50_ms"]
        rng = np.random.default_rng(seed + 1)
        sample = [states[i] for i in rng.permutation(len(states))]
        row["loss"] = cost_loss(sc, sample, 6 if quick else 20)
        print_family_row(row)
        out.append(row)
    return out


def print_family_row(row: dict[str, Any]) -> None:
    st, sh, loss = row["dfmpc"]["step"], row["shield"], row["loss"]
    print(
        f"  {row['scenario']:<10} {row['cars']} cars, {row['automated']} automated: "
        f"{row['policy_variables']} policy variables (full {row['policy_variables_full']}); "
        f"DFMPC step p50 {st['p50_ms']:.1f} / p95 {st['p95_ms']:.0f} / mean {st['mean_ms']:.1f} ms; "
        f"certified shield {sh['steps_per_s']:.0f} steps/s (first step p50 {sh['first_step_p50_ms']:.0f} ms); "
        f"first use {row['first_use_s']:.1f} s; cost over the full class +{100 * loss['max_relative_excess']:.2g} % "
        f"at most ({loss['states']} states)"
    )
