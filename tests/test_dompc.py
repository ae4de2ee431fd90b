"""do-mpc's solve of the scenario tree (controllers/dompc.py, the extra ``[dompc]``) against the tree
QP written here with cvxpy (tests/independent.py), on the paper's platoon: the same first input, the
same branch plans and cost, every branch's rows kept along its own environment trajectory
(simulated here), and a failed solve reported as a status with the baselines' fallback."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("do_mpc")

from dfmpc.controllers.baselines import BaselineController, MultistageMPC  # noqa: E402
from dfmpc.controllers.dompc import DompcMultistageMPC  # noqa: E402
from dfmpc.controllers.factory import make_controller  # noqa: E402
from dfmpc.core.errors import ValidationError  # noqa: E402
from independent import rows_along, sequence_cost, sequence_qp  # noqa: E402

pytestmark = pytest.mark.filterwarnings("ignore::FutureWarning")


@pytest.fixture(scope="module")
def dompc(paper):
    return DompcMultistageMPC(paper)


def _states(paper):
    """The paper's initial state, and states that the project's tree visits in closed loop with the
    uniform driver from two random starts (k = 3 and 8)."""
    import gymnasium as gym

    out = [(paper.x0, paper.o0, 0)]
    ctrl = make_controller("multistage", paper)
    for seed in (11, 12):
        env = gym.make("dfmpc/Platoon-v0", driver="uniform", randomize_initial_state=True)
        env.reset(seed=seed)
        base = env.unwrapped
        for k in range(9):
            x, o, _ = base.state
            if k in (3, 8):
                out.append((np.array(x), np.array(o), k))
            env.step(base.physical_to_action(ctrl.act(x, o, k).u, exact=True))
    return out


def test_dompc_solves_the_tree_qp_and_every_branch_keeps_its_rows(paper, dompc):
    tree = MultistageMPC(paper)
    for x, o, k in _states(paper):
        ws = tree.branch_inputs(paper.admissible.build(k, o))
        assert len(ws) == 4
        branches = [(w, lambda t, b=b: (t, b if t > 0 else None)) for b, w in enumerate(ws)]
        status, value, u = sequence_qp(paper, x, o, None, branches=branches)
        assert status == "optimal"
        sol = dompc.solve(x, o, k)
        assert sol.feasible and sol.info["solver"] == "do-mpc/IPOPT"
        assert sol.u0[0] == pytest.approx(float(u[(0, None)][0]), abs=1e-4)
        assert sol.objective == pytest.approx(value, rel=1e-6)
        plans = dompc.branch_plans()
        for b, (w, key) in enumerate(branches):
            expected = np.concatenate([u[key(t)] for t in range(paper.N)])
            assert np.allclose(plans[b], expected, atol=1e-3)
            assert np.max(rows_along(paper, x, o, w, plans[b])) <= 1e-6
        # the cost is the branches' mean, each recomputed by simulation here
        assert sol.objective == pytest.approx(np.mean([sequence_cost(paper, x, p) for p in plans]), rel=1e-9)
        # and do-mpc agrees with the project's own tree (PIQP)
        assert np.allclose(sol.mu, tree.solve(x, o, k).mu, atol=1e-3)


def test_a_failed_dompc_solve_is_a_status_and_the_closed_loop_falls_back(paper):
    """1.5 m behind the leader at 4 m/s more: the first state row (6 m gap) cannot hold."""
    ctrl = make_controller("multistage-dompc", paper)
    assert isinstance(ctrl, BaselineController)
    first = ctrl.act(paper.x0, paper.o0, 0)
    assert not first.fallback and first.status == "optimal"
    x, o = np.array([-47.0, 12.0]), np.array([-45.5, 8.0, -75.5, 8.0])
    step = ctrl.act(x, o, 1)
    assert step.status in ("infeasible", "solver_error") and step.fallback
    assert step.fallback_kind == "previous-plan"
    assert step.u[0] == pytest.approx(first.solution.mu[1], abs=1e-9)  # the plan's next input
    # and the next solve starts afresh: back at a feasible state it solves again
    again = ctrl.act(paper.x0, paper.o0, 0)
    assert again.status == "optimal" and again.u[0] == pytest.approx(first.u[0], abs=1e-4)


def test_dompc_options_are_checked(paper):
    with pytest.raises(ValidationError, match="tol"):
        DompcMultistageMPC(paper, tol=2.0)


def test_reset_makes_an_episode_independent_of_the_ones_before(paper):
    """After reset() the first solve starts from do-mpc's initial guess again: the same IPOPT
    iterations and the same input bit for bit as on a fresh controller, whatever was solved before."""
    fresh = DompcMultistageMPC(paper)
    first = fresh.solve(paper.x0, paper.o0, 0)
    for x, o, k in _states(paper)[1:]:
        fresh.solve(x, o, k)
    fresh.reset()
    again = fresh.solve(paper.x0, paper.o0, 0)
    assert again.info["iterations"] == first.info["iterations"]
    assert again.u0[0] == first.u0[0] and np.array_equal(again.mu, first.mu)
