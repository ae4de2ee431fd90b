"""The DFMPC OCP on the paper scenario, checked against independent mathematics."""

from __future__ import annotations

import numpy as np
import pytest
from dfmpc.controllers.baselines import OpenLoopRobustMPC
from dfmpc.controllers.dfmpc import DFMPC, DFMPCController
from dfmpc.controllers.settings import ControllerSettings
from dfmpc.ocp.candidate import check_candidate, paper_candidate, realized_input, shift_disturbance_policy
from dfmpc.ocp.dualized import DualizedOCP
from dfmpc.ocp.structure import disturbance_from_state_feedback, state_feedback_from_disturbance
from independent import disturbance_to_state, random_admissible_lifted, worst_case_rows


@pytest.fixture(scope="module")
def timed_sol0(paper_dfmpc, paper):
    """The solve at k = 0 and the seconds it took by a clock outside the solver."""
    import time

    t0 = time.perf_counter()
    sol = paper_dfmpc.solve(paper.x0, paper.o0, 0)
    return sol, time.perf_counter() - t0


@pytest.fixture(scope="module")
def sol0(timed_sol0):
    return timed_sol0[0]


def test_dfmpc_feasible_and_open_loop_infeasible_at_k0(paper, sol0):
    assert sol0.status == "optimal" and sol0.feasible
    assert np.isfinite(sol0.objective) and sol0.objective > 0
    ol = OpenLoopRobustMPC(paper).solve(paper.x0, paper.o0, 0)
    assert ol.status == "infeasible" and not ol.feasible
    assert np.all(np.isnan(ol.u0))


def test_solution_is_robustly_feasible_by_independent_lp(paper, sol0):
    """Every row of Pi_0, maximised over the lifted admissible set with its own LP, is <= g."""
    c, K = disturbance_to_state(paper, sol0.mu, sol0.M)
    worst = worst_case_rows(paper, paper.terminal.X_f, c, K, paper.x0, paper.o0, 0)
    assert worst.size == 6 * (paper.N - 1) + 2 * paper.N + paper.terminal.X_f.n_rows
    assert np.max(worst) <= 1e-6
    # the solution is not trivially slack: some robust rows are active
    assert np.sum(worst > -1e-5) >= 5


def test_state_form_solution_matches_its_disturbance_form(paper):
    sol = DFMPC(paper, policy="state").solve(paper.x0, paper.o0, 0)
    assert sol.feasible and sol.c is not None and sol.K is not None
    # K is block lower triangular (blocks K_(i,l), l <= i) with a zero last block column
    N, n_o = paper.N, paper.n_o
    for i in range(N):
        assert np.all(sol.K[i, (i + 1) * n_o :] == 0)
    # the two forms give the same inputs on random admissible trajectories
    rng = np.random.default_rng(3)
    for _ in range(5):
        o, v = random_admissible_lifted(paper, 0, paper.o0, rng)
        u_dist = sol.mu + sol.M @ v.ravel()
        u_state = sol.c + sol.K @ o.ravel()
        assert np.allclose(u_dist, u_state, atol=1e-8)
    worst = worst_case_rows(paper, paper.terminal.X_f, sol.c, sol.K, paper.x0, paper.o0, 0)
    assert np.max(worst) <= 1e-6


def test_conversion_roundtrip(paper, sol0, paper_dfmpc):
    st = paper_dfmpc.structure
    c, K = state_feedback_from_disturbance(st, sol0.mu, sol0.M)
    mu, M = disturbance_from_state_feedback(st, c, K, paper.o0)
    assert np.allclose(mu, sol0.mu, atol=1e-9) and np.allclose(M, sol0.M, atol=1e-9)


@pytest.mark.slow
def test_reference_parameterisations_agree_and_match_fast_solver(paper, sol0):
    """The literal cvxpy OCP in both parameterisations and the row-generation solver agree."""
    values = {}
    for policy in ("state", "disturbance"):
        ref = DualizedOCP(paper, policy=policy)
        assert ref.is_dpp
        out = ref.solve(paper.x0, paper.o0, 0)
        assert out["status"] == "optimal"
        values[policy] = out["objective"]
    rel = lambda a, b: abs(a - b) / abs(b)  # noqa: E731
    assert rel(values["state"], values["disturbance"]) <= 1e-6
    assert rel(sol0.objective, values["disturbance"]) <= 1e-6


def test_reference_is_dpp_and_built_once(paper):
    ref = DualizedOCP(paper, policy="disturbance")
    assert ref.is_dpp
    names = {p.name() for p in ref.problem.parameters()}
    assert {"x", "o", "P", "q", "w_hat"} <= names


def test_paper_candidate_equals_disturbance_shift(paper, sol0, paper_dfmpc):
    """Eqs. (candidate_c)/(candidate_K) and the disturbance-form shift define the same policy."""
    st = paper_dfmpc.structure
    rng = np.random.default_rng(7)
    o_traj, v_traj = random_admissible_lifted(paper, 0, paper.o0, rng)
    o1 = o_traj[1]
    c, K = disturbance_to_state(paper, sol0.mu, sol0.M)
    c_new, K_new = paper_candidate(st, c, K, paper.x0, paper.o0)
    v0 = realized_input(st, paper.o0, o1)
    assert np.allclose(v0, v_traj[0], atol=1e-9)
    mu_new, M_new = shift_disturbance_policy(st, sol0.mu, sol0.M, paper.x0, v0)
    # compare on admissible continuations from o(1)
    for _ in range(4):
        o_next, v_next = random_admissible_lifted(paper, 1, o1, rng)
        u_paper = c_new + K_new @ o_next.ravel()
        u_shift = mu_new + M_new @ v_next.ravel()
        assert np.allclose(u_paper, u_shift, atol=1e-7)


def test_candidate_is_feasible_by_independent_lp(paper, sol0, paper_dfmpc):
    """Proposition 2: the shifted candidate is feasible at k+1 (independent lifted LPs)."""
    st = paper_dfmpc.structure
    rng = np.random.default_rng(11)
    for _ in range(3):
        o_traj, _ = random_admissible_lifted(paper, 0, paper.o0, rng)
        o1 = o_traj[1]
        x1 = paper.A @ paper.x0 + paper.B @ sol0.u0
        v0 = realized_input(st, paper.o0, o1)
        mu_new, M_new = shift_disturbance_policy(st, sol0.mu, sol0.M, paper.x0, v0)
        c, K = disturbance_to_state(paper, mu_new, M_new)
        worst = worst_case_rows(paper, paper.terminal.X_f, c, K, x1, o1, 1)
        assert np.max(worst) <= 1e-6
        # the library's own check agrees, with plain LPs and with the certificate cache
        W1 = paper.admissible.build(1, o1)
        plain = check_candidate(st, mu_new, M_new, x1, o1, W1, oracle=None)
        cached = check_candidate(
            st, mu_new, M_new, x1, o1, W1, oracle=paper_dfmpc.ocp.oracle, labels=paper_dfmpc.ocp.labels(1)
        )
        assert plain.feasible and cached.feasible
        assert abs(plain.max_violation - np.max(worst)) <= 1e-6


def test_candidate_check_detects_an_infeasible_policy(paper, sol0, paper_dfmpc):
    """A policy that is feasible at k = 0 but perturbed to break a row is rejected."""
    st = paper_dfmpc.structure
    W0 = paper.admissible.build(0, paper.o0)
    bad_mu = np.array(sol0.mu)
    bad_mu[3] += 3.0  # accelerate hard at step 3
    chk = check_candidate(st, bad_mu, sol0.M, paper.x0, paper.o0, W0, oracle=None)
    c, K = disturbance_to_state(paper, bad_mu, sol0.M)
    worst = worst_case_rows(paper, paper.terminal.X_f, c, K, paper.x0, paper.o0, 0)
    assert not chk.feasible
    assert np.max(worst) > 1e-3
    assert abs(chk.max_violation - np.max(worst)) <= 1e-6


def test_solution_fields(sol0, timed_sol0, paper):
    N = paper.N
    assert sol0.x_hat.shape == (N + 1, 2) and sol0.u_hat.shape == (N, 1) and sol0.o_hat.shape == (N + 1, 4)
    assert np.allclose(sol0.x_hat[0], paper.x0)
    assert sol0.mu.shape == (N,) and sol0.M.shape == (N, 2 * N)
    for t in range(N):  # strictly block lower triangular
        assert np.all(sol0.M[t, 2 * t :] == 0)
    with pytest.raises(ValueError, match="read-only"):
        sol0.u0[0] = 1.0  # frozen arrays
    # the nominal trajectory follows the dynamics
    for i in range(N):
        assert np.allclose(sol0.x_hat[i + 1], paper.A @ sol0.x_hat[i] + paper.B @ sol0.u_hat[i])
    # the reported time is a part of the call's, as measured around it
    assert 0 < sol0.solve_time <= timed_sol0[1]


def test_solver_choice_clarabel_agrees(paper, sol0):
    sol = DFMPC(paper, solver="CLARABEL").solve(paper.x0, paper.o0, 0)
    assert sol.feasible
    assert abs(sol.objective - sol0.objective) / sol0.objective <= 1e-5


def test_bad_inputs_name_the_field(paper_dfmpc, paper):
    from dfmpc.core.errors import ValidationError

    with pytest.raises(ValidationError, match="^x:"):
        paper_dfmpc.solve([1.0, np.nan], paper.o0, 0)
    with pytest.raises(ValidationError, match="^o:"):
        paper_dfmpc.solve(paper.x0, [1.0, 2.0], 0)
    with pytest.raises(ValidationError, match="^k:"):
        paper_dfmpc.solve(paper.x0, paper.o0, -1)
    with pytest.raises(ValidationError, match="^policy:"):
        DFMPC(paper, policy="feedback")
    with pytest.raises(ValidationError, match="^solver:"):
        DFMPC(paper, solver="GUROBI_PLUS")


def test_state_outside_constraints_is_a_status_not_an_exception(paper):
    x_bad = np.array([-47.0, 8.0])  # ahead of the leader: violates the leader gap
    sol = DFMPC(paper, control=ControllerSettings(recovery="none")).solve(x_bad, paper.o0, 0)
    assert sol.status == "invalid_state" and not sol.feasible
    # with recovery (the default) it solves from the measured state and says so: 4.5 m inside the
    # leader's gap no robust policy exists even then (the QP's verdict, not the state check's)
    sol = DFMPC(paper).solve(x_bad, paper.o0, 0)
    assert sol.status == "infeasible" and not sol.feasible and np.isnan(sol.u0).all()
    assert sol.info["method"] == "rowgen" and sol.info["rounds"] >= 1
    # by how much: the leader is 1.5 m ahead, the paper asks for 6 m
    assert sol.info["recovery"]["invalid_state"] == pytest.approx(6.0 - (paper.o0[0] - x_bad[0]))


@pytest.mark.slow
def test_fast_and_reference_agree_on_thirty_states_including_infeasible(paper):
    """The optimized solver and the straightforward exact formulation (every robust row
    dualized against the whole admissible set, cvxpy + PIQP with tight tolerances) agree on the
    verdict and on the objective (1e-6 relative) on 30 states, some of them infeasible; every
    optimized solution passes the independent LP check of every robust row."""
    from dfmpc.controllers.dfmpc import DFMPCController
    from dfmpc.core.trajectories import episode_set, random_trajectory

    rng = np.random.default_rng(7)
    H = 16 + paper.N
    W = episode_set(paper, H)
    states = []
    ctrl = DFMPCController(paper)
    for _ in range(2):  # closed loops along random admissible environments: feasible states at many k
        o_traj = W.states(random_trajectory(paper, rng, steps=H))
        ctrl.reset()
        x = np.array(paper.x0, float)
        for k in range(16):
            states.append((x.copy(), o_traj[k].copy(), k))
            x = paper.A @ x + paper.B @ ctrl.act(x, o_traj[k], k).u
    picked = [states[i] for i in rng.choice(len(states), size=20, replace=False)]
    for x, o, k in [states[i] for i in rng.choice(len(states), size=10, replace=False)]:
        picked.append((x + rng.normal(0.0, [8.0, 3.0]), o, k))  # pushed around: often infeasible
    ref = DualizedOCP(paper, policy="disturbance")
    # the paper's OCP (an x(k) outside X(o(k)) is infeasible): without the recovery of
    # ControllerSettings, which solves from such states (tests/test_recovery.py)
    fast = DFMPC(paper, control=ControllerSettings(recovery="none"))
    tight = {"eps_abs": 1e-11, "eps_rel": 1e-12, "eps_duality_gap_abs": 1e-11, "eps_duality_gap_rel": 1e-12}
    verdicts, genuine = [], 0
    for x, o, k in picked:
        out = ref.solve(x, o, k, **tight)
        assert out["status"] in ("optimal", "infeasible"), out["status"]
        fast.ocp.forget()
        sol = fast.solve(x, o, k)
        assert sol.feasible == (out["status"] == "optimal"), (x, o, k, sol.status, out["status"])
        verdicts.append(sol.feasible)
        genuine += out["status"] == "infeasible" and "reason" not in out  # the QP itself, not x(k) outside X(k)
        if sol.feasible:
            assert abs(sol.objective - out["objective"]) <= 1e-6 * abs(out["objective"]), (sol.objective, out)
            c, K = disturbance_to_state(paper, sol.mu, sol.M)
            worst = worst_case_rows(paper, paper.terminal.X_f, c, K, x, o, k)
            assert np.max(worst) <= 1e-6
    assert 3 <= sum(not v for v in verdicts) and sum(verdicts) >= 20 and genuine >= 1, (verdicts, genuine)


def test_unconstrained_shortcut_is_the_exact_optimum(paper):
    """Steps answered without a QP (no robust row active; see DFMPC._unconstrained) are checked
    independently: every row by its own LP over the lifted admissible set, and the objective
    against the straightforward dualized formulation at the same state.  The same step solved
    with the shortcut turned off (same previous plan, same state) gives the same input."""
    from dfmpc.core.trajectories import episode_set, random_trajectory

    ref = DualizedOCP(paper, policy="disturbance")
    ctrl = DFMPCController(paper)
    plain = DFMPCController(paper)
    plain.dfmpc.control = ControllerSettings(unconstrained_shortcut=False)
    rng = np.random.default_rng(11)
    steps = 16
    o_traj = episode_set(paper, steps + paper.N).states(random_trajectory(paper, rng, steps=steps + paper.N))
    x = np.array(paper.x0)
    taken = 0
    for k in range(steps):
        o = o_traj[k]
        plain._plan = ctrl._plan if k else None
        res = ctrl.act(x, o, k)
        sol = res.solution
        if sol.info.get("method") == "unconstrained" and taken < 4:
            taken += 1
            c, K = disturbance_to_state(paper, sol.mu, sol.M)
            assert np.max(worst_case_rows(paper, paper.terminal.X_f, c, K, x, o, k)) <= 1e-7
            out = ref.solve(x, o, k, eps_abs=1e-11, eps_rel=1e-12, eps_duality_gap_abs=1e-11, eps_duality_gap_rel=1e-12)
            assert out["status"] == "optimal"
            assert abs(sol.objective - out["objective"]) <= 1e-6 * max(abs(out["objective"]), 1e-3)
            again = plain.act(x, o, k)
            assert again.solution.info.get("method") == "rowgen"
            assert abs(again.solution.objective - sol.objective) <= 1e-6 * max(abs(sol.objective), 1e-3)
            assert np.allclose(again.u, res.u, atol=1e-5)
        x = paper.A @ x + paper.B @ res.u
    assert taken == 4  # the shortcut is the common case once the ego has converged


def test_feasibility_lp_decides_both_ways():
    """``confirm_infeasible`` on systems whose answer is known by construction: equalities and
    inequalities through a chosen point (feasible), and the same with one inequality cut off by
    a combination of the equalities that contradicts it (infeasible)."""
    from dfmpc.ocp.qp import confirm_infeasible

    rng = np.random.default_rng(5)
    n = 40
    x0 = rng.uniform(-1.0, 1.0, n)
    A = rng.normal(size=(10, n))
    b = A @ x0
    G = rng.normal(size=(30, n))
    h = G @ x0 + rng.uniform(0.1, 1.0, 30)
    lo, hi = np.full(n, -2.0), np.full(n, 2.0)
    assert not confirm_infeasible(A, b, G, h, lo, hi)
    # y^T A x = y^T b on the equalities; ask for y^T A x <= y^T b - 1: a Farkas certificate by hand
    y = rng.normal(size=10)
    G_bad = np.vstack([G, y @ A])
    h_bad = np.append(h, y @ b - 1.0)
    assert confirm_infeasible(A, b, G_bad, h_bad, lo, hi)
    # a bound that excludes the equalities' only point on one coordinate
    assert confirm_infeasible(np.eye(n)[:1], np.array([3.0]), G, h, lo, hi)


def test_an_empty_admissible_set_is_proved_empty_once(paper, sol0, paper_dfmpc):
    """Over an empty W every row's maximum is -inf: the oracle stops at the first infeasible LP
    (1 LP instead of one per row), and its verdict agrees with one plain LP per row and with an
    independent emptiness test of {P w <= q}."""
    from dfmpc.core.polytope import Polytope
    from dfmpc.core.worstcase import WorstCaseOracle, exact_row_maxima

    o = np.array([0.0, 12.0, -20.0, 12.0])  # the follower cannot stop before -13 m: W_0 is empty
    W = paper.admissible.build(0, o)
    assert Polytope(W.P, W.q).is_empty()
    st = paper_dfmpc.structure
    A, b = st.rows_at(st.join(sol0.mu, sol0.M), paper.x0, o)
    robust = np.flatnonzero(st.robust)
    oracle = WorstCaseOracle()
    chk = oracle.check(W, A[robust], b[robust])
    unsettled = np.flatnonzero(np.maximum(A[robust] * W.lower, A[robust] * W.upper).sum(axis=1) - b[robust] > 1e-6)
    assert unsettled.size > 1  # more than one row needed an LP before
    assert chk.lp_calls == 1 and chk.all_ok
    assert np.all(chk.value == -np.inf) and np.all(chk.exact) and set(chk.method) == {"empty"}
    assert np.all(exact_row_maxima(W, A[robust], b[robust]) == -np.inf)
    # the candidate check reports it as the controller expects (every margin +inf)
    cand = check_candidate(st, sol0.mu, sol0.M, paper.x0, o, W, oracle=oracle, labels=paper_dfmpc.ocp.labels(0))
    assert np.any(np.isposinf(cand.margins)) and np.all(np.isposinf(cand.margins[robust]))


def _converged(paper, steps=16, seed=11):
    """A closed loop of the DFMPC along a random admissible environment, run until the ego has
    converged (no robust row near active): the final (x, o, k)."""
    from dfmpc.core.trajectories import episode_set, random_trajectory

    rng = np.random.default_rng(seed)
    o_traj = episode_set(paper, steps + paper.N).states(random_trajectory(paper, rng, steps=steps + paper.N))
    ctrl = DFMPCController(paper)
    x = np.array(paper.x0, float)
    for k in range(steps):
        x = paper.A @ x + paper.B @ ctrl.act(x, o_traj[k], k).u
    return x, o_traj[steps], steps


def test_a_warm_start_with_no_active_row_starts_from_no_dualized_row(paper):
    """When the previous solve found no row near active, the next master dualizes no row (the
    unconstrained optimum, certified) instead of every row.  Both answers are checked on their
    own: every row by its own LP over the lifted admissible set, the objective against the
    straightforward dualized formulation."""
    x, o, k = _converged(paper)
    d = DFMPC(paper)
    cold = d.solve(x, o, k)  # nothing known: every robust row dualized
    n_robust = int(np.count_nonzero(d.structure.robust))
    assert cold.info["warm_rows"] == n_robust and cold.info["active_rows"] == 0
    warm = d.solve(x, o, k)  # informed: no row was near active
    assert warm.info["warm_rows"] == 0 and warm.info["rounds"] == 1 and warm.info["working_rows"] == 0
    out = DualizedOCP(paper, policy="disturbance").solve(
        x, o, k, eps_abs=1e-11, eps_rel=1e-12, eps_duality_gap_abs=1e-11, eps_duality_gap_rel=1e-12
    )
    assert out["status"] == "optimal"
    for sol in (cold, warm):
        assert sol.status == "optimal"
        assert abs(sol.objective - out["objective"]) <= 1e-6 * max(abs(out["objective"]), 1e-3)
        c, K = disturbance_to_state(paper, sol.mu, sol.M)
        assert np.max(worst_case_rows(paper, paper.terminal.X_f, c, K, x, o, k)) <= 1e-7
    # the safety filter keeps starting from every row (its unconstrained optimum is the raw proposal)
    filt = d.solve(x, o, k, objective="filter", proposal=np.array([3.0]))
    assert filt.info["warm_rows"] == n_robust


def test_a_failed_master_on_part_of_the_rows_is_retried_on_all_rows(paper):
    """A numerical failure of a master on a partial working set is retried once with every row
    dualized: the step is solved (same optimum as without the failure), and the retry is reported."""
    d = DFMPC(paper)
    first = d.solve(paper.x0, paper.o0, 0)
    n_robust = int(np.count_nonzero(d.structure.robust))
    calls = []

    def fail_first() -> bool:
        calls.append(1)
        return len(calls) == 1

    d.ocp.settings.qp.fault = fail_first
    try:
        again = d.solve(paper.x0, paper.o0, 0)  # warm: part of the rows
    finally:
        d.ocp.settings.qp.fault = None
    assert 0 < again.info["warm_rows"] < n_robust
    assert again.status == "optimal" and again.info["retried_on_all_rows"] == "injected_fault"
    assert again.info["working_rows"] == n_robust
    assert abs(again.objective - first.objective) <= 1e-6 * abs(first.objective)
    c, K = disturbance_to_state(paper, again.mu, again.M)
    assert np.max(worst_case_rows(paper, paper.terminal.X_f, c, K, paper.x0, paper.o0, 0)) <= 1e-6
