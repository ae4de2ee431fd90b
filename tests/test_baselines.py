"""The baselines (controllers/baselines.py) and the dualized DFMPC, each against its own cvxpy/scipy
formulation of the same small problem (tests/independent.py: explicit x_i, u_i, o_i; the robust
rows dualized here against the lifted admissible set).

The toy here is tests/toy.py with a follower behind the ego (``x_1 >= o``) that may close in by
0.25 per step and fall back by 0.1; the cost weighs the input (R = 10), so that the robust rows
bind where the nominal ones do not.
"""

from __future__ import annotations

import numpy as np
import pytest
from dfmpc.controllers.baselines import ClairvoyantMPC, MultistageMPC, NominalMPC
from dfmpc.controllers.dfmpc import DFMPC
from dfmpc.core.scenario import load_scenario
from independent import RobustLP, disturbance_to_state, rows_along, sequence_cost, sequence_qp, worst_case_rows
from toy import binding_toy_config

O = np.array([-2.0])
STATES = [np.array([-2.0, 0.0]), np.array([-1.5, -0.5])]
V_VERTICES = (-0.1, 0.25)


@pytest.fixture(scope="module")
def sc():
    return load_scenario(binding_toy_config())


def test_nominal_mpc_is_the_qp_along_the_zero_input_and_is_not_robust(sc):
    """The nominal environment is the admissible w of least norm: w = 0 (o stays at -2, inside
    [-5, -0.5], and 0 is in V), so the nominal MPC is the QP along w = 0."""
    N = sc.N
    for x in STATES:
        sol = NominalMPC(sc).solve(x, O, 0)
        status, value, u = sequence_qp(sc, x, O, np.zeros(N))
        assert sol.feasible and status == "optimal"
        assert sol.objective == pytest.approx(value, rel=1e-5)
        assert sol.u0[0] == pytest.approx(float(u[0][0]), abs=1e-4)
        plan = np.array([u[t] for t in range(N)]).ravel()
        assert np.allclose(sol.mu, plan, atol=1e-4)
    # at (-2, 0) the nominal plan needs the follower to stay put: it is not robust
    sol = NominalMPC(sc).solve(STATES[0], O, 0)
    worst = worst_case_rows(sc, sc.terminal.X_f, np.asarray(sol.mu), np.zeros((N, N + 1)), STATES[0], O, 0)
    assert np.max(worst) > 0.1


def test_clairvoyant_is_the_qp_along_the_true_future_and_costs_at_most_the_dfmpc(sc):
    w = np.array([0.25, 0.25, -0.1, 0.25, 0.0])  # admissible: o = -2, -1.75, -1.5, -1.6, -1.35, -1.35
    for x in STATES:
        sol = ClairvoyantMPC(sc, future=lambda k: w).solve(x, O, 0)
        status, value, u = sequence_qp(sc, x, O, w)
        assert sol.feasible and status == "optimal"
        assert sol.objective == pytest.approx(value, rel=1e-5)
        assert sol.u0[0] == pytest.approx(float(u[0][0]), abs=1e-4)
        # its plan keeps every row along the true future (rows recomputed by simulation here)
        assert np.max(rows_along(sc, x, O, w, sol.mu)) <= 1e-9
        assert sequence_cost(sc, x, sol.mu) == pytest.approx(sol.objective, rel=1e-6)
        # the DFMPC's policy along the same future is one feasible sequence of that QP: its cost
        # there bounds the clairvoyant's from above
        d = DFMPC(sc).solve(x, O, 0)
        u_d = np.asarray(d.mu) + np.asarray(d.M) @ w
        assert np.max(rows_along(sc, x, O, w, u_d)) <= 1e-9
        assert sol.objective <= sequence_cost(sc, x, u_d) + 1e-6
    # the bound is not trivially slack: from (-2, 0) knowing the future pays
    x = STATES[0]
    d = DFMPC(sc).solve(x, O, 0)
    clair = ClairvoyantMPC(sc, future=lambda k: w).solve(x, O, 0)
    assert clair.objective < 0.99 * sequence_cost(sc, x, np.asarray(d.mu) + np.asarray(d.M) @ w)


@pytest.mark.parametrize("n_robust", [1, 2])
def test_multistage_is_the_scenario_tree_qp_and_its_branches_keep_the_rows(sc, n_robust):
    """The tree branches on the vertices of V = [-0.1, 0.25] for n_robust steps, then holds the last
    vertex; u_t is shared by the branches that agree on their first min(t, n_robust) choices.  Every
    branch trajectory is admissible here (o from -2 within [-2.5, -0.75]), so the projection onto
    W_0 leaves it alone.  The tree QP is written here with cvxpy."""
    import itertools

    N = sc.N
    branches = []
    for b in itertools.product(range(2), repeat=n_robust):
        w = np.array([V_VERTICES[b[min(t, n_robust - 1)]] for t in range(N)])
        branches.append((w, lambda t, b=b: (t, b[: min(t, n_robust)])))
    for x in STATES:
        sol = MultistageMPC(sc, n_robust=n_robust).solve(x, O, 0)
        status, value, u = sequence_qp(sc, x, O, None, branches=branches)
        assert sol.feasible and status == "optimal"
        assert sol.objective == pytest.approx(value, rel=1e-5)
        assert sol.u0[0] == pytest.approx(float(u[(0, ())][0]), abs=1e-4)
        # the reported plan is branch 0 (the vertex -0.1 held): it keeps every row along it
        w0 = branches[0][0]
        assert np.allclose(sol.w_hat, w0)
        assert np.max(rows_along(sc, x, O, w0, sol.mu)) <= 1e-9
        assert np.allclose(sol.mu, [u[branches[0][1](t)][0] for t in range(N)], atol=1e-4)
    # branching is not the DFMPC: from (-1.5, -0.5) the tree's held vertices cost more
    x = STATES[1]
    assert MultistageMPC(sc).solve(x, O, 0).objective > 1.01 * DFMPC(sc).solve(x, O, 0).objective


@pytest.mark.parametrize("method", ["rowgen", "dualized"])
def test_dfmpc_methods_reach_the_independent_robust_optimum(sc, method):
    """Both solve methods give the optimum of the robust OCP dualized here (every row against the
    lifted admissible set, cvxpy + Clarabel), and their policies are robustly feasible (every row
    maximised over the lifted set by its own LP)."""
    N = sc.N
    for x in STATES:
        sol = DFMPC(sc, method=method).solve(x, O, 0)
        assert sol.feasible
        value, u, _ = RobustLP(sc, x, O, 0).min_cost(np.vstack([O] * (N + 1)))  # along w_hat = 0
        assert sol.objective == pytest.approx(value, rel=1e-5)
        assert sol.u0[0] == pytest.approx(u[0], abs=1e-4)
        c, K = disturbance_to_state(sc, sol.mu, sol.M)
        worst = worst_case_rows(sc, sc.terminal.X_f, c, K, x, O, 0)
        assert np.max(worst) <= 1e-6
        assert np.max(worst) >= -1e-4  # some robust row is active: the rows shape the answer


def test_dfmpc_methods_agree_on_the_paper_at_k0():
    """Both methods reach the same optimum at the paper's start.  Found by this test: the dualized
    reference's policy had no back-off and missed the row check by 9e-9 (numerical_check_failed)."""
    paper = load_scenario("paper")
    a = DFMPC(paper).solve(paper.x0, paper.o0, 0)
    b = DFMPC(paper, method="dualized").solve(paper.x0, paper.o0, 0)
    assert b.info["method"] == "dualized" and a.info["method"] == "rowgen"
    assert b.objective == pytest.approx(a.objective, rel=1e-6)
