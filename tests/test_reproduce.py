"""``dfmpc reproduce`` on a reduced grid: the paper's claims and valid figures."""

from __future__ import annotations

import json

import numpy as np
import pytest


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """The reduced reproduction, and what it computed on the way: the closed loops of environments A
    and B (their ``x``, ``u``, ``o`` and the rollouts with every step's solution) and the grid of
    the feasible regions."""
    from types import SimpleNamespace

    from dfmpc.controllers import rollout
    from dfmpc.experiments import reproduce as command

    out = tmp_path_factory.mktemp("reproduce")
    kept = {"loops": {}, "rollouts": {}}
    real_loop, real_region = command.closed_loop, command.feasible_region

    def closed_loop(scenario, which, steps):
        kept["which"] = which
        kept["loops"][which] = real_loop(scenario, which, steps)
        return kept["loops"][which]

    def run_rollout(*args, **kwargs):
        kept["rollouts"][kept["which"]] = rollout.run(*args, **kwargs)
        return kept["rollouts"][kept["which"]]

    def feasible_region(scenario, grid):
        kept["region"] = real_region(scenario, grid)
        return kept["region"]

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(command, "closed_loop", closed_loop)
        mp.setattr(command, "rollout", SimpleNamespace(run=run_rollout))
        mp.setattr(command, "feasible_region", feasible_region)
        command.reproduce(out, grid=5, horizons=[4, 6, 8, 10, 12, 14], verbose=False)
    return out, kept


@pytest.fixture(scope="module")
def reproduced(run):
    return run[0]


def open_loop_policy_exists(paper, x, o, k):
    """Is there an open-loop policy (K = 0: one input sequence) in Pi_k?  The independent dualized LP
    of tests/independent.py with every gain held at 0 (HiGHS decides it in its presolve)."""
    from independent import RobustLP

    lp = RobustLP(paper, x, o, k)
    for i, (kind, _, _) in enumerate(lp.slots):
        if kind == "K":
            lp.bounds[i] = (0.0, 0.0)
    res = lp.lp(np.zeros(lp.n_y))
    assert res.status in (0, 2), res.message
    return res.status == 0


def test_summary_values_recomputed(reproduced, paper):
    """summary.json against separate computations: X(5) of the environments A and B are disjoint by
    a scipy LP on their states at k = 5 (simulated here from the environments' inputs), the first
    input at k = 0 lies in the safe interval of the independent robust LP (tests/independent.py),
    and each closed loop ran the scenario's episode length."""
    from dfmpc.core.trajectories import paper_environment
    from independent import RobustLP
    from scipy.optimize import linprog

    s = json.loads((reproduced / "summary.json").read_text())
    o5 = {}
    for which in ("A", "B"):
        v = np.asarray(paper_environment(paper, which)).reshape(-1, paper.m_o)
        o = np.asarray(paper.o0, float)
        for t in range(5):
            o = paper.T @ o + paper.S @ v[t]
        o5[which] = o
    A_ub = np.vstack([paper.F, paper.F])
    b_ub = np.concatenate([paper.g - paper.G @ o5["A"], paper.g - paper.G @ o5["B"]])
    lp = linprog(np.zeros(paper.n_x), A_ub=A_ub, b_ub=b_ub, bounds=(None, None), method="highs")
    assert lp.status == 2  # infeasible: no ego state in both sets
    assert s["constraint_sets_k5_disjoint"] is True
    lo, hi = RobustLP(paper, paper.x0, paper.o0, 0).first_input_range()
    assert lo - 1e-6 <= float(s["u0_k0"]) <= hi + 1e-6, (lo, hi, s["u0_k0"])
    assert set(s["closed_loop"]) == {"A", "B"}
    assert all(run["steps"] == paper.config.episode_steps for run in s["closed_loop"].values())
    assert set(s["feasible_region_area"]) == {"dfmpc", "open_loop_rmpc", "multistage"}


def test_paper_claims_hold(run, paper):
    """Each claim recomputed from what the run computed (the closed loops' trajectories, the grid, the
    problem sizes), the feasibility questions put to separate LPs (tests/independent.py), and
    compared with summary.json and claims.json."""
    from dfmpc.controllers.dfmpc import DFMPC
    from scipy.optimize import linprog
    from shifted import shifted, worst_row

    reproduced, kept = run
    dfmpc = DFMPC(paper)
    s = json.loads((reproduced / "summary.json").read_text())
    loops, rollouts = kept["loops"], kept["rollouts"]
    x0, o0 = np.asarray(paper.x0, float), np.asarray(paper.o0, float)
    # feasible at k = 0: the first step's policy is certified by every row's own LP; the open loop:
    # no K = 0 policy at all
    sol0 = rollouts["A"].results[0].solution
    assert np.array_equal(rollouts["A"].steps[0].x, x0) and np.array_equal(rollouts["A"].steps[0].o, o0)
    feasible_k0 = sol0.feasible and worst_row(paper, (sol0.mu, sol0.M), x0, o0, 0) <= 1e-6
    open_loop_k0 = open_loop_policy_exists(paper, x0, o0, 0)
    assert (s["feasible_k0"], s["open_loop_feasible_k0"]) == (feasible_k0, open_loop_k0) == (True, False)
    assert s["objective_k0"] == pytest.approx(10968.914, rel=1e-5)
    # X(5) of A and B: no ego state satisfies both (a scipy LP on the recorded o(5))
    A_ub = np.vstack([paper.F, paper.F])
    b_ub = np.concatenate([paper.g - paper.G @ loops[w]["o"][5] for w in "AB"])
    disjoint = linprog(np.zeros(paper.n_x), A_ub=A_ub, b_ub=b_ub, bounds=(None, None), method="highs").status == 2
    assert s["constraint_sets_k5_disjoint"] is disjoint is True
    solved = candidate = True
    violation = final = 0.0
    for which, data in loops.items():
        x, u, o = data["x"], data["u"], data["o"]
        rec, results = s["closed_loop"][which], rollouts[which].results
        steps = rec["steps"]
        assert len(u) == len(results) == steps == paper.config.episode_steps and len(x) == len(o) == steps + 1
        for k in range(steps):  # the recorded states follow the dynamics with the recorded inputs
            assert np.allclose(x[k + 1], paper.A @ x[k] + paper.B @ u[k], rtol=0, atol=1e-12)
        rows = [float(np.max(paper.F @ x[k] + paper.G @ o[k] - paper.g, initial=0.0)) for k in range(steps + 1)]
        assert rec["max_violation"] == pytest.approx(max(rows), abs=1e-12)
        assert rec["final_state_norm"] == pytest.approx(float(np.linalg.norm(x[-1])), abs=1e-12)
        violation, final = max(violation, max(rows)), max(final, float(np.linalg.norm(x[-1])))
        # the fallbacks recounted: steps whose input is not the first input of their own optimal solve
        own = [r.status == "optimal" and np.array_equal(u[r.k], r.solution.u0) for r in results]
        assert rec["fallbacks"] == own.count(False)
        solved = solved and all(own)
        # at k = 5, where A and B part: the plan of k = 4 shifted is in Pi_5 (each row by its own LP),
        # so the OCP of k = 5 has a solution
        plan4 = results[4].solution
        policy = shifted(dfmpc, (plan4.mu, plan4.M), x[4], o[4], o[5])
        candidate = candidate and worst_row(paper, policy, x[5], o[5], 5) <= 1e-7
        assert (rec["solved_every_step"], rec["candidate_feasible_every_step"]) == (solved, candidate)
    assert solved and candidate and violation <= 1e-6 and final <= 1e-2
    # the feasible regions: the areas are the grid's counts, every DFMPC point is in X(0), and the
    # DFMPC is feasible wherever the open loop is and at more points
    region = kept["region"]
    feas, p, v = region["feasible"], region["p"], region["v"]
    cell = (p[1] - p[0]) * (v[1] - v[0])
    for name, grid in feas.items():
        assert s["feasible_region_area"][name] == pytest.approx(grid.sum() * cell, rel=1e-12), name
    points = [np.array([p[j], v[i]]) for i, j in zip(*np.nonzero(feas["dfmpc"]))]
    assert all(np.all(paper.F @ xp + paper.G @ o0 <= paper.g + 1e-9) for xp in points)
    region_claim = (
        bool(np.all(feas["dfmpc"][feas["open_loop_rmpc"]])) and feas["dfmpc"].sum() > feas["open_loop_rmpc"].sum()
    )
    # one point where the DFMPC is feasible and the open loop is not, by the separate LPs
    only = list(zip(*np.nonzero(feas["dfmpc"] & ~feas["open_loop_rmpc"])))
    assert only
    i, j = only[len(only) // 2]
    xp = np.array([p[j], v[i]])
    sol = dfmpc.solve(xp, o0, 0)
    assert sol.feasible and worst_row(paper, (sol.mu, sol.M), xp, o0, 0) <= 1e-6
    assert not open_loop_policy_exists(paper, xp, o0, 0)
    # the fitted exponent of the multipliers, from the problem sizes claims.json lists
    claims = json.loads((reproduced / "claims.json").read_text())
    Ns = [r["horizon"] for r in claims["problem_sizes"]]
    exponent = np.polyfit(np.log(Ns), np.log([r["multipliers"] for r in claims["problem_sizes"]]), 1)[0]
    expected = [
        feasible_k0,
        not open_loop_k0,
        disjoint,
        solved,
        candidate,
        violation <= 1e-6,
        final <= 1e-2,
        region_claim,
        1.7 <= exponent <= 2.3,
    ]
    assert [c["holds"] for c in claims["claims"]] == expected == [True] * len(expected)
    assert claims["all_claims_hold"] is True


def test_figures_are_valid_non_blank_pngs(reproduced):
    import matplotlib.image as mpimg

    s = json.loads((reproduced / "summary.json").read_text())
    assert len(s["figures"]) == 6
    for name in s["figures"]:
        path = reproduced / name
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
        img = mpimg.imread(path)
        assert img.ndim == 3 and img.shape[0] > 200 and img.shape[1] > 200
        assert float(np.std(img[..., :3])) > 0.02, f"{name} looks blank"
