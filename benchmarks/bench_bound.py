"""How fast can an exact DFMPC step be with this formulation and PIQP?  A practical lower bound.

Every exact method that dualizes the robust rows (row generation included) has to solve at least
one master QP that contains the rows *active at the optimum*, each with its multipliers over the
admissible set ``W_k``.  This script runs DFMPC closed loops (``uniform`` environments, paper
scenario), and at every visited state

1. takes the optimum ``theta*`` that the controller found and the exact worst case of every robust
   row at ``theta*`` (one HiGHS LP per row, independent of the solver);
2. solves the master QP with **only the active rows** (margin <= ``--active-tol``), i.e. the row
   generation with a perfect guess of the working set, no certification and no second round;
3. records its time (assembly + PIQP, best of ``--repeat``), PIQP's own solve time and iterations,
   and its objective against ``J(theta*)`` (it is a relaxation, so it is lower or equal).

It prints p50 / p95 of those times next to the controller's end-to-end step.  When the lower
bound's p95 is above a target, no working-set strategy for this formulation reaches that target
with PIQP on this machine; the gap has to come from the QP itself (fewer multipliers per row, a
different KKT factorization, or a different formulation).

``--kkt`` also solves the first ``--kkt-sample`` full masters of the controller (every robust row,
every multiplier) with each of PIQP's sparse KKT backends (the multistage ones are left out: they
did not finish 3 masters in about 10 minutes).

Usage::

    python benchmarks/bench_bound.py --out benchmarks/results            # about 2 minutes
    python benchmarks/bench_bound.py --episodes 2 --steps 10 --kkt --out results/bound

Prints a table and writes ``bench_bound.json`` to ``--out``.  It records figures; it asserts none.
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path
from typing import Any

import numpy as np
from dfmpc.core.files import write_json
from dfmpc.experiments.bench import percentiles, print_timing_rows


def run(
    episodes: int, steps: int, seed: int, active_tol: float, repeat: int, kkt: bool, kkt_sample: int
) -> dict[str, Any]:
    from dfmpc.controllers.dfmpc import DFMPCController
    from dfmpc.core.scenario import load_scenario
    from dfmpc.core.worstcase import exact_row_maxima
    from dfmpc.experiments.bench import closed_loop, machine
    from dfmpc.ocp.qp import KKT_SOLVERS
    from dfmpc.ocp.rowgen import RowGenerationOCP

    sc = load_scenario("paper")
    rng = np.random.default_rng(seed)
    ctrl = DFMPCController(sc)
    st = ctrl.structure
    bound_ocp = RowGenerationOCP(sc)  # only its master assembly is used: no warm start, no cache
    robust = np.flatnonzero(st.robust)
    rows: list[dict[str, Any]] = []
    full_masters: list[tuple[Any, ...]] = []
    for _ep, k, x, o, res in closed_loop(sc, ctrl, episodes, steps, rng):
        sol = res.solution
        if sol.feasible and not res.fallback:
            assert sol.mu is not None and sol.M is not None and sol.w_hat is not None
            theta = st.join(sol.mu, sol.M)
            W = sc.admissible.build(k, o)
            Hc, fc, c0 = st.cost(x, sol.w_hat)
            scale = 1.0 / max(1.0, c0)
            d = st.d(x, o)
            A, b = st.rows_at(theta, x, o)
            worst = exact_row_maxima(W, A[robust], b[robust])
            active = robust[worst >= -active_tol]
            Wrows = bound_ocp.multiplier_rows(W)
            best, qp = np.inf, None
            for _r in range(repeat):
                t0 = time.perf_counter()
                qp = bound_ocp._master(active, W, Wrows, d, Hc, fc, scale)
                best = min(best, time.perf_counter() - t0)
            assert qp is not None
            J_star = float(theta @ Hc @ theta + 2 * fc @ theta + c0)
            J_bound = np.nan
            if qp.ok:
                assert qp.x is not None
                th = qp.x[: st.n_theta]
                J_bound = float(th @ Hc @ th + 2 * fc @ th + c0)
            rows.append(
                {
                    "k": k,
                    "step_s": res.solve_time,
                    "step_qp_s": float(sol.info.get("qp_time", np.nan)),
                    "working_rows": int(sol.info.get("working_rows", -1)),
                    "active_rows": int(active.size),
                    "multipliers": int(active.size * Wrows.size),
                    "bound_s": best,
                    "bound_qp_s": qp.solver_time,
                    "bound_iterations": qp.iterations,
                    "bound_status": qp.status,
                    "objective_rel_gap": (J_star - J_bound) / max(abs(J_star), 1e-3),
                }
            )
            if kkt and len(full_masters) < kkt_sample:
                full_masters.append((robust, W, Wrows, d, Hc, fc, scale))
    ok = [r for r in rows if r["bound_status"] == "optimal"]
    early = [r for r in ok if r["k"] < 5]
    late = [r for r in ok if r["k"] >= 5]
    out: dict[str, Any] = {
        "machine": machine(),
        "episodes": episodes,
        "steps": steps,
        "seed": seed,
        "active_tol": active_tol,
        "states": len(rows),
        "bound_unsolved": len(rows) - len(ok),
        "controller_step": percentiles([r["step_s"] for r in rows]),
        "controller_step_qp": percentiles([r["step_qp_s"] for r in rows]),
        "bound": percentiles([r["bound_s"] for r in ok]),
        "bound_qp": percentiles([r["bound_qp_s"] for r in ok]),
        "bound_early_k_lt_5": percentiles([r["bound_s"] for r in early]) if early else None,
        "bound_late_k_ge_5": percentiles([r["bound_s"] for r in late]) if late else None,
        "bound_iterations_mean": float(np.mean([r["bound_iterations"] for r in ok])),
        "active_rows_mean": float(np.mean([r["active_rows"] for r in rows])),
        "working_rows_mean": float(np.mean([r["working_rows"] for r in rows])),
        "objective_rel_gap_max": float(np.max(np.abs([r["objective_rel_gap"] for r in ok]))),
        "rows": rows,
    }
    if kkt:
        table = {}
        for name in KKT_SOLVERS:
            if name.startswith("sparse_multistage"):
                # did not finish 3 full masters in about 10 minutes (2026-12-15): left out
                continue
            s = dataclasses.replace(bound_ocp.settings.qp, kkt_solver=name, fallbacks=(), confirm_infeasible=False)
            times, its, solved = [], [], 0
            t_all = time.perf_counter()
            for R, W, Wrows, d, Hc, fc, scale in full_masters:
                t0 = time.perf_counter()
                qp = bound_ocp._master(R, W, Wrows, d, Hc, fc, scale, settings=s)
                times.append(time.perf_counter() - t0)
                its.append(qp.iterations)
                solved += qp.ok
            table[name] = {
                **percentiles(times),
                "total_s": time.perf_counter() - t_all,
                "iterations_mean": float(np.mean(its)),
                "solved": solved,
                "problems": len(full_masters),
            }
            print(
                f"  KKT {name:<22s} total {table[name]['total_s']:7.2f} s  p50 {table[name]['p50_ms']:7.1f} ms  "
                f"iterations {table[name]['iterations_mean']:5.1f}  solved {solved}/{len(full_masters)}",
                flush=True,
            )
        out["kkt_full_masters"] = table
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--episodes", type=int, default=4)
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--active-tol",
        type=float,
        default=1e-5,
        help="a row is active when its worst margin is at most this (the master backs every row off by 1e-6)",
    )
    ap.add_argument("--repeat", type=int, default=3, help="timed solves of each lower-bound master (the best counts)")
    ap.add_argument("--kkt", action="store_true", help="also compare PIQP's sparse KKT backends on full masters")
    ap.add_argument("--kkt-sample", type=int, default=8, help="full masters for --kkt")
    ap.add_argument("--out", type=Path, required=True)
    a = ap.parse_args(argv)
    a.out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    res = run(a.episodes, a.steps, a.seed, a.active_tol, a.repeat, a.kkt, a.kkt_sample)
    res["wall_time_s"] = time.perf_counter() - t0

    print(
        f"bench_bound on {res['machine'].get('cpu', '?')}, {res['machine']['cpus']} cores; paper scenario, "
        f"{res['states']} closed-loop states"
    )
    labels = {
        "controller_step": "controller step, end to end",
        "controller_step_qp": "controller step, PIQP time (all rounds)",
        "bound": "lower bound: master with only the active rows (wall)",
        "bound_qp": "lower bound: PIQP time",
        "bound_early_k_lt_5": "lower bound, steps k < 5",
        "bound_late_k_ge_5": "lower bound, steps k >= 5",
    }
    print_timing_rows([(label, res[key]) for key, label in labels.items()], width=58)
    print(
        f"  active rows {res['active_rows_mean']:.1f} per state (working set {res['working_rows_mean']:.1f}); "
        f"lower-bound PIQP iterations {res['bound_iterations_mean']:.1f}; unsolved {res['bound_unsolved']}; "
        f"max relative objective gap {res['objective_rel_gap_max']:.1e}"
    )
    path = write_json(a.out / "bench_bound.json", res)
    print(f"wrote {path} ({res['wall_time_s']:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
