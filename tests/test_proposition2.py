"""Proposition 2 in floating point, checked with separate LPs along closed loops.

The shifted candidate of a plan that keeps every row with margin ``m`` over ``W_k`` keeps every
state and input row with margin at least ``m`` over ``W_(k+1)`` (in exact arithmetic: the realized
input drops out of the rows, and ``W_(k+1)`` is ``W_k`` given it).  Here every candidate of several
closed loops is maximised row by row over the admissible set written independently in lifted
coordinates (tests/independent.py), and compared with the plan it comes from.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from dfmpc.agents.shield import DFMPCShield
from dfmpc.controllers.dfmpc import DFMPCController
from dfmpc.experiments.evaluate import EpisodeRunner, episode_seed, parse_controller
from independent import disturbance_to_state, worst_case_rows

import dfmpc  # noqa: F401  (registers the environment)

#: How much of a plan's margin on a row its candidate may lose here, relative to ``1 + |margin|``: the
#: round-off of the lifted LPs of this check (72 variables with equality constraints, scipy's
#: HiGHS), which measure up to 2e-8 on the time-to-collision rows.  The project's own LPs in ``W_k`` coordinates measure
#: it below 1e-13 on the same closed loops (docs/reliability.md).
LOSS_TOL = 5e-8
BACKOFF = 1e-6


def _rows(scenario, mu, M, x, o, k) -> np.ndarray:
    c, K = disturbance_to_state(scenario, mu, M)
    return worst_case_rows(scenario, scenario.terminal.X_f, c, K, x, o, k)


def _closed_loop(kind: str, driver: str, seed: int, steps: int):
    """``(x, o, k, plan)`` before every step of one episode from a random start (``plan``: the
    policy applied at that step), for the DFMPC (``"dfmpc"``) or a random policy behind the shield
    (``"certified"`` / ``"exact"``)."""
    env = gym.make("dfmpc/Platoon-v0", driver=driver, randomize_initial_state=True)
    rng = np.random.default_rng(seed)
    if kind == "dfmpc":
        base = env.unwrapped
        ctrl = DFMPCController(base.scenario)
        base.reset(seed=seed)
        for _ in range(steps):
            x, o, k = base.state
            res = ctrl.act(x, o, k)
            yield x, o, k, ctrl.plan
            base.step(base.physical_to_action(res.u, exact=True))
        return
    shield = DFMPCShield(env, mode=kind)
    base = shield.unwrapped
    shield.reset(seed=seed)
    for _ in range(steps):
        x, o, k = base.state
        shield.step(rng.uniform(-1, 1, size=1))
        yield x, o, k, shield.controller.plan


@pytest.mark.slow
@pytest.mark.parametrize(
    "kind,driver", [("dfmpc", "uniform"), ("certified", "adversarial"), ("exact", "vertex"), ("certified", "uniform")]
)
def test_the_candidate_keeps_the_plans_margin_along_closed_loops(paper, kind, driver):
    """13 steps (k = 0..12: the last prediction steps reach the target region O(N) and the first
    steps leave it behind), every plan and every candidate row by row.

    * Every applied plan keeps the back-off, to HiGHS's primal feasibility tolerance (1e-7) of the
      slice LPs that place it.
    * The candidate's state and input rows that the plan had (the same constraint, one step later)
      keep the plan's margin to ``LOSS_TOL``: in exact arithmetic they keep it exactly, so what is
      lost is the LPs' round-off.
    * Its other rows (the terminal set and the appended last step, which rest on the invariance of
      ``X_f`` and on Assumption 3, not on the plan's margin) are feasible.
    """
    from dfmpc.ocp.candidate import shift_disturbance_policy
    from dfmpc.ocp.structure import OCPStructure

    struct = OCPStructure(paper)
    prev = None
    lost = 0.0
    for x, o, k, plan in _closed_loop(kind, driver, 40 + len(driver), steps=13):
        rows = _rows(paper, *plan, x, o, k)
        assert rows.max() <= -BACKOFF + 1e-7, (k, rows.max())
        if prev is not None:
            x_p, o_p, k_p, (mu_p, M_p), rows_p = prev
            v = np.linalg.pinv(paper.S) @ (o - paper.T @ o_p)
            cand = _rows(paper, *shift_disturbance_policy(struct, mu_p, M_p, x_p, v), x, o, k)
            before = dict(zip(struct.labels(k_p), rows_p))
            for label, info, value in zip(struct.labels(k), struct.info, cand):
                if info.group != "terminal" and label in before:
                    lost = max(lost, (value - before[label]) / (1.0 + abs(before[label])))
                    assert value <= before[label] + LOSS_TOL * (1.0 + abs(before[label])), (
                        k,
                        label,
                        value,
                        before[label],
                    )
                else:
                    assert value <= LOSS_TOL, (k, label, value)
        prev = (x, o, k, (np.array(plan[0]), np.array(plan[1])), rows)
    assert lost <= LOSS_TOL


def test_evaluate_applies_the_controllers_input_exactly():
    """Regression: evaluate's runner sent the DFMPC's input through a float32 action, which moved
    it by up to 3e-7 m/s^2; over a few steps that ate the 1e-6 back-off of the plan, and the shifted
    candidate of episode 12 of ``--seed 777 --random-start`` (uniform) was infeasible at one step
    (worst row 1.5e-7).  With the input applied exactly, every checked candidate is feasible."""
    seed = episode_seed(777, "uniform", 12)
    assert seed == 941190334
    rec = EpisodeRunner("paper", None, True).run(parse_controller("dfmpc"), "uniform", 12, seed)
    assert rec["candidate_checked"] == 29 and rec["candidate_feasible"] == 29
    assert rec["violations"] == 0 and rec["fallbacks"] == 0
    env = gym.make("dfmpc/Platoon-v0").unwrapped
    u = np.array([2.7512345678901234])
    assert env.action_to_physical(env.physical_to_action(u, exact=True))[0] == pytest.approx(u[0], abs=1e-15)
    assert abs(float(env.action_to_physical(env.physical_to_action(u))[0]) - u[0]) > 1e-8  # the float32 trip


def test_exact_lp_margins_are_never_optimistic(paper):
    """The oracle's "exact" row values are HiGHS maxima certified from above (weak duality with its
    multipliers): a margin computed from them is at most the true margin, which a separate LP with
    tight tolerances computes here, over the admissible sets of random states and random rows."""
    from dfmpc.core.worstcase import WorstCaseOracle
    from scipy.optimize import linprog

    rng = np.random.default_rng(4)
    oracle = WorstCaseOracle(tol=1e-9)
    for trial in range(6):
        o = paper.o0 + rng.uniform(-0.3, 0.3, size=paper.o0.shape)
        k = int(rng.integers(0, 4))
        W = paper.admissible.build(k, o)
        for _ in range(5):
            a = rng.normal(size=W.dim) * rng.uniform(0.1, 10.0)
            b = float(rng.normal())
            got = oracle.exact_row(W, a, b, key=("t", trial))
            assert got is not None
            tight = linprog(
                -a,
                A_ub=W.P,
                b_ub=W.q,
                bounds=(None, None),
                method="highs-ds",
                options={"primal_feasibility_tolerance": 1e-10, "dual_feasibility_tolerance": 1e-10},
            )
            assert tight.status == 0
            assert got[0] <= b + tight.fun + 1e-9 * (1 + abs(tight.fun)), (got[0], b + tight.fun)


@pytest.mark.slow
@pytest.mark.parametrize("driver, seed", [("vertex", 3103), ("paper-A", 1677)])
def test_the_soaks_infeasible_candidate_is_gone(driver, seed):
    """Episodes of the 5,040-episode soak at 7693118 (docs/soak-both-modes/before-fix-7693118): in
    (shield:exact, vertex, 3103) a shifted candidate was infeasible by 2.0e-7 (above the 1e-7
    tolerance), in (paper-A, 1677) one kept only 1.2e-7 of its 1e-6 back-off; both from plans built
    on HiGHS maxima that were short of the true ones.  With maxima certified from above, every
    candidate keeps at least half the back-off."""
    from dfmpc.experiments import soak as soak_module

    rec = soak_module._episode(("shield:exact", driver, seed, 0.0, None, True, "paper"))
    assert rec["violations"] == 0 and rec["candidate_feasible"] == rec["candidate_checked"] == 29
    assert rec["max_candidate_violation"] <= -5e-7


@pytest.mark.slow
def test_the_exact_shields_plans_keep_the_back_off_in_the_soaks_closest_episode():
    """Episode (shield:exact, paper-B, seed 2723) of the 5,040-episode soak: its plan at k = 8 lost the
    whole 1e-6 back-off (a row at +2.4e-9 by the independent lifted LP, the next candidate's worst row
    -6.65e-10), because HiGHS's "exact" maximum of that row was 1.0e-6 short and the slice moved onto
    it.  With maxima certified from above every applied plan keeps at least half the back-off."""
    from dfmpc.experiments import soak as soak_module

    rec = soak_module._episode(("shield:exact", "paper-B", 2723, 0.0, None, True, "paper"))
    assert rec["violations"] == 0 and rec["candidate_feasible"] == rec["candidate_checked"] == 29
    assert rec["max_candidate_violation"] <= -5e-7
    env, _, _, warm = soak_module._CACHE[("shield:exact", "paper-B", 0.0, None, True, "paper")]
    loop = env.controller
    loop.reset()
    loop.set_warm_state(warm)
    env.reset(seed=2723)
    rng = np.random.default_rng(2723 + 1)
    sc = env.unwrapped.scenario
    worst = []
    for _ in range(12):
        x, o, k = env.unwrapped.state
        env.step(rng.uniform(-1.0, 1.0, size=1))
        mu, M = loop._plan.mu, loop._plan.M
        c, K = disturbance_to_state(sc, mu, M)
        worst.append(float(np.max(worst_case_rows(sc, sc.terminal.X_f, c, K, x, o, k))))
    assert max(worst) <= -5e-7, worst
