"""Reliability: solver faults, degenerate admissible sets, numerical honesty."""

from __future__ import annotations

import logging

import gymnasium as gym
import numpy as np
import pytest
from dfmpc.agents.shield import DFMPCShield
from dfmpc.controllers import rollout
from dfmpc.controllers.dfmpc import DFMPCController
from dfmpc.core.trajectories import episode_set, extreme_point, random_trajectory, state_functional
from shifted import KeepsCandidates, worst_row

import dfmpc  # noqa: F401

STEPS = 20
#: Proposition 2 makes the shifted candidate feasible in exact arithmetic: only round-off is allowed
ROUND_OFF = 1e-7


def closed_loop(scenario, ctrl, o_traj, steps=STEPS):
    loop = rollout.run(scenario, ctrl, o_traj, steps)
    worst = 0.0
    for step in loop.steps:
        worst = max(worst, float(np.max(scenario.F @ step.x + scenario.G @ step.o - scenario.g, initial=0.0)))
        assert np.all(np.isfinite(step.result.u)) and scenario.U.contains(step.result.u, tol=1e-9)
    return loop.x[-1], loop.results, worst


def test_fault_injection_is_seeded_and_logged(paper, caplog):
    ctrl = DFMPCController(paper, fault_rate=0.2, fault_seed=7)
    H = STEPS + paper.N
    o_traj = episode_set(paper, H).states(random_trajectory(paper, np.random.default_rng(1), steps=H))
    keep = KeepsCandidates(ctrl, range(STEPS))
    with caplog.at_level(logging.INFO, logger="dfmpc.controllers"):
        x, results, worst = closed_loop(paper, keep, o_traj)
    faults = [r for r in results if r.status == "injected_fault"]
    assert 1 <= len(faults) <= STEPS // 2
    assert all(r.fallback and r.fallback_kind == "candidate" for r in faults)
    assert sum("applying the shifted candidate" in m for m in caplog.messages) == len(faults)
    assert worst == 0.0
    # each fault applied the shifted candidate, and that candidate is in Pi_k by separate LPs (its
    # recorded worst row, a certified upper bound, is not below theirs)
    for r in faults:
        policy, xk, ok = keep.kept[r.k]
        assert float(r.u[0]) == policy[0][0]
        lp = worst_row(paper, policy, xk, ok, r.k)
        assert lp <= ROUND_OFF and r.candidate_violation >= lp - ROUND_OFF, (r.k, lp, r.candidate_violation)
    # the same seed injects the same faults
    ctrl2 = DFMPCController(paper, fault_rate=0.2, fault_seed=7)
    _, results2, _ = closed_loop(paper, ctrl2, o_traj)
    assert [r.status for r in results2] == [r.status for r in results]


def test_every_solve_failing_after_the_first_step_is_still_safe_and_converges(paper):
    """The chain of candidates alone (Proposition 2, applied repeatedly) keeps the loop safe."""
    ctrl = DFMPCController(paper, fault_rate=1.0, fault_after=1)
    H = 30 + paper.N
    W = episode_set(paper, H)
    for seed in (0, 1):
        ctrl.reset()
        ctrl.dfmpc.faults.calls = 0  # fault_after counts from the first solve of the episode
        o_traj = W.states(random_trajectory(paper, np.random.default_rng(seed), steps=H))
        # the first candidate (the optimal plan shifted) and the last of the chain, each by separate LPs
        keep = KeepsCandidates(ctrl, (1, 29))
        x, results, worst = closed_loop(paper, keep, o_traj, steps=30)
        assert results[0].status == "optimal"
        assert all(r.fallback_kind == "candidate" for r in results[1:])
        assert worst == 0.0 and sorted(keep.kept) == [1, 29]
        for k, (policy, xk, ok) in keep.kept.items():
            assert float(results[k].u[0]) == policy[0][0]  # the applied input is this candidate's
            assert worst_row(paper, policy, xk, ok, k) <= ROUND_OFF, k
        # the candidate ends in the LQR law on X_f: the state converges to the origin
        assert np.linalg.norm(x) < 1e-2


def vertex_like(paper, step, index, sign):
    """An extreme admissible trajectory: vehicle coordinate `index` at `step` pushed to its LP limit."""
    H = STEPS + paper.N
    W = episode_set(paper, H)
    w = extreme_point(W, sign * state_functional(W, step, index))
    return W.states(w)


@pytest.mark.parametrize("step", [3, 10])
@pytest.mark.parametrize("index,sign", [(0, 1), (0, -1), (2, 1), (2, -1)])  # leader / follower, ahead / back
def test_degenerate_admissible_sets_do_not_crash_or_violate(paper, step, index, sign):
    o_traj = vertex_like(paper, step, index, sign)
    # the candidate at the extreme step (o(k) on the face of O(k): W_k can lose its interior), by LPs
    keep = KeepsCandidates(DFMPCController(paper), (step,))
    x, results, worst = closed_loop(paper, keep, o_traj)
    assert worst == 0.0
    assert all(r.status == "optimal" or r.fallback_kind == "candidate" for r in results)
    assert list(keep.kept) == [step]
    for k, (policy, xk, ok) in keep.kept.items():
        lp = worst_row(paper, policy, xk, ok, k)
        assert results[k].candidate_checked and lp <= ROUND_OFF, (k, lp)
        assert results[k].candidate_violation >= lp - ROUND_OFF, (k, lp, results[k].candidate_violation)


def test_extreme_trajectories_make_later_sets_degenerate(paper):
    """The degenerate case is really exercised: some W_k along an extreme trajectory has no interior."""
    radii = []
    for index, sign in [(0, -1), (2, 1)]:
        o_traj = vertex_like(paper, 10, index, sign)
        for k in range(4, 12):
            radii.append(paper.admissible.build(k, o_traj[k]).chebyshev()[1])
    assert min(radii) < 1e-6


def test_degenerate_set_failure_is_retried_then_falls_back_safely(paper, monkeypatch):
    """Force the solver to fail on a degenerate W_k: the OCP retries robustly on the inflated set
    (a policy robust over W + eps is robust over W), and if that fails too the controller applies
    the candidate.  Either way: no crash, no violation, and the degenerate case is recorded.  (Two
    failures: a master that fails on part of the rows is first retried on every row.)"""
    from dfmpc.core.worstcase import exact_row_maxima
    from dfmpc.ocp import rowgen

    found = None
    for index, sign in [(0, -1), (2, 1)]:
        o_traj = vertex_like(paper, 10, index, sign)
        for k in range(4, 12):
            if paper.admissible.build(k, o_traj[k]).chebyshev()[1] < 1e-6:
                found = (o_traj, k)
                break
        if found:
            break
    assert found is not None
    o_traj, k_fail = found
    ctrl = DFMPCController(paper)
    real = rowgen.solve_qp
    state = {"k": -1, "failed": 0}

    def flaky(*args, **kwargs):
        if state["k"] == k_fail and state["failed"] < 2:
            state["failed"] += 1
            return rowgen.QPResult("solver_error", None, 0, 0.0, "PIQP", ["PIQP: solver_error"])
        return real(*args, **kwargs)

    monkeypatch.setattr(rowgen, "solve_qp", flaky)
    x = np.array(paper.x0)
    for k in range(STEPS):
        state["k"] = k
        o = o_traj[k]
        assert np.max(paper.F @ x + paper.G @ o - paper.g) <= 0.0
        res = ctrl.act(x, o, k)
        if k == k_fail:
            info = res.solution.info
            assert info.get("degenerate") and info.get("first_status") == "solver_error"
            assert info["chebyshev_radius"] < 1e-6
            if res.solution.feasible:  # the retry's policy is robust over the true W_k (independent LPs)
                st = ctrl.structure
                A, b = st.rows_at(st.join(res.solution.mu, res.solution.M), x, o)
                assert np.max(exact_row_maxima(paper.admissible.build(k, o), A, b)) <= 1e-9
            else:
                assert res.fallback_kind == "candidate" and res.candidate_feasible
        x = paper.A @ x + paper.B @ res.u
    assert state["failed"] == 2


def test_an_optimal_status_that_fails_the_lp_check_becomes_a_failure(paper, monkeypatch):
    """Numerical honesty: a solver answer that violates a robust row is not reported as optimal."""
    from dfmpc.ocp import rowgen

    real = rowgen.solve_qp

    def lying(*args, **kwargs):
        res = real(*args, **kwargs)
        if res.x is not None:
            res.x = res.x.copy()
            res.x[0] += 3.0  # u_0 far outside what is safe
        return res

    monkeypatch.setattr(rowgen, "solve_qp", lying)
    sol = dfmpc.DFMPC(paper).solve(paper.x0, paper.o0, 0)
    assert not sol.feasible and sol.status == "numerical_check_failed"


@pytest.mark.parametrize("driver", ["uniform", "adversarial", "vertex"])
def test_shield_with_injected_faults_stays_safe(driver):
    env = DFMPCShield(gym.make("dfmpc/Platoon-v0", driver=driver, episode_steps=STEPS), fault_rate=0.2, fault_seed=3)
    rng = np.random.default_rng(0)
    fallbacks = 0
    for seed in range(2):
        env.reset(seed=seed)
        done = False
        while not done:
            _, _, term, trunc, info = env.step(rng.uniform(-1, 1, size=1))
            assert info["cost"] == 0.0
            fallbacks += info["shield"]["fallback"]
            done = term or trunc
        ep = info["shield_episode"]
        assert ep["violations"] == 0 and ep["candidate_feasible_all"]
    assert fallbacks > 0


@pytest.mark.sweep
def test_two_hundred_episodes_with_twenty_percent_faults():
    """20 % injected failures, DFMPC and the shield, 200 episodes across drivers: 0 violations."""
    from dfmpc.experiments.soak import soak

    summary = soak(
        episodes=200,
        drivers=["uniform", "idm", "adversarial", "vertex"],
        fault_rate=0.2,
        seed=0,
        jobs=2,
        controller="both",
        steps=STEPS,
        progress=False,
    )
    assert summary["episodes"] == 200
    assert summary["violations"] == 0
    assert summary["fallbacks"] > 0 and summary["fallbacks"] == summary["logged_fallbacks"]


def test_interrupted_soak_resumes_without_losing_or_repeating_episodes(tmp_path):
    """The soak appends one line per finished episode; a resumed run (after a torn last line)
    ends with the same episodes and totals as one uninterrupted run."""
    import json

    from dfmpc.experiments.soak import soak

    kw = dict(drivers=["uniform", "vertex"], seed=3, steps=4, progress=False)
    full = soak(episodes=6, out=tmp_path / "full", **kw)
    part = tmp_path / "part"
    soak(episodes=3, out=part, **kw)  # the first three tasks are the same as in the full run
    with open(part / "episodes.jsonl", "a") as fh:
        fh.write('{"mode": "shield", "driv')  # killed in the middle of a write
    resumed = soak(episodes=6, out=part, resume=True, **kw)
    assert resumed["resumed_episodes"] == 3
    lines = [json.loads(s) for s in (part / "episodes.jsonl").read_text().splitlines()]
    key = lambda r: (r["mode"], r["driver"], r["seed"])  # noqa: E731
    assert sorted(map(key, lines)) == sorted(
        map(key, (json.loads(s) for s in (tmp_path / "full" / "episodes.jsonl").read_text().splitlines()))
    )
    for field in ("episodes", "steps", "violations", "fallbacks", "solver_failures"):
        assert resumed[field] == full[field], field
    # the candidate's worst row is recorded per episode: feasible (Proposition 2) up to round-off
    assert full["candidate_infeasible_steps"] == 0 and full["candidate_infeasible_episodes"] == []
    assert all(r["max_candidate_violation"] is None or r["max_candidate_violation"] <= 1e-7 for r in lines)
    assert full["max_candidate_violation"] is not None and full["max_candidate_violation"] <= 1e-7
    written = json.loads((part / "soak.json").read_text())
    assert written["episodes"] == 6
    # the wall time is that of the two calls, each recorded once (not the episodes' per-worker time)
    assert [inv["episodes"] for inv in written["invocations"]] == [3, 3]
    assert written["wall_time_s"] == pytest.approx(sum(inv["wall_time_s"] for inv in written["invocations"]))
    assert written["unrecorded_episodes"] == 0
    # a soak.json without invocation records (an older version): its episodes are reported as unrecorded
    (part / "soak.json").write_text(json.dumps({"episodes": 6}))
    again = soak(episodes=6, out=part, resume=True, **kw)
    assert again["unrecorded_episodes"] == 6 and again["unrecorded_episode_seconds"] > 0
    assert [inv["episodes"] for inv in again["invocations"]] == [0]
