"""Closed loop of the paper scenario: recursive feasibility and convergence (Propositions 2, 3)."""

from __future__ import annotations

import numpy as np
import pytest
from dfmpc.controllers import rollout
from dfmpc.controllers.dfmpc import DFMPCController
from dfmpc.core.trajectories import episode_set, paper_environment, random_trajectory
from shifted import KeepsCandidates, worst_row

STEPS = 22
#: Steps whose shifted candidate is checked by separate LPs: the first shift, the middle, the last
CHECKED = (1, STEPS // 2, STEPS - 1)


def run_closed_loop(scenario, controller, o_traj, steps=STEPS, checked=CHECKED):
    keep = KeepsCandidates(controller, checked)
    loop = rollout.run(scenario, keep, o_traj, steps)
    log = []
    for step in loop.steps:
        # the environment stays in its sets (independent check with the set math)
        assert scenario.O(step.k).contains(step.o, tol=1e-7)
        assert scenario.U.contains(step.result.u, tol=1e-7)
        margins = scenario.g - scenario.F @ step.x - scenario.G @ step.o  # recomputed here, not read back
        log.append((step.result, float(np.max(-margins, initial=0.0))))
    # Proposition 2: the shifted candidate is in Pi_k, each row maximised by its own scipy LP
    assert sorted(keep.kept) == sorted(checked)
    for k, (policy, x, o) in keep.kept.items():
        assert worst_row(scenario, policy, x, o, k) <= 1e-7, k
    return loop.x[-1], log


def assert_run(scenario, x_final, log):
    for res, viol in log:
        assert viol <= 1e-6, f"constraint violated by {viol} at k={res.k}"
        assert res.status == "optimal" or res.fallback_kind == "candidate"
    assert sum(r.candidate_checked for r, _ in log) == len(log) - 1
    assert np.linalg.norm(x_final) <= 1e-2


@pytest.fixture(scope="module")
def controller(paper):
    return DFMPCController(paper)


@pytest.mark.parametrize("which", ["A", "B"])
def test_paper_environments(paper, controller, which):
    w = paper_environment(paper, which, steps=STEPS + paper.N)
    o_traj = episode_set(paper, STEPS + paper.N).states(w)
    controller.reset()
    x, log = run_closed_loop(paper, controller, o_traj)
    assert_run(paper, x, log)
    assert all(r.status == "optimal" for r, _ in log)  # docs/scenario.md: solvable at every step


@pytest.mark.slow
def test_twenty_random_admissible_environments(paper, controller):
    rng = np.random.default_rng(2024)
    W = episode_set(paper, STEPS + paper.N)
    finals = []
    for _ in range(20):
        o_traj = W.states(random_trajectory(paper, rng, steps=STEPS + paper.N))
        controller.reset()
        x, log = run_closed_loop(paper, controller, o_traj, checked=(STEPS // 2,))
        assert_run(paper, x, log)
        finals.append(np.linalg.norm(x))
    assert max(finals) <= 1e-2
