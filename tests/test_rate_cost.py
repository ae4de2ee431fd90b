"""The DFMPC with an input-rate term (``cost.R_rate``): the expressible part of a jerk reward.

The term ``sum_i (u_i - u_(i-1))' R_rate (u_i - u_(i-1))`` on the planned nominal inputs, with
``u_(-1)`` the input applied before the solve, changes the objective only: the rows, hence the
certificate and Proposition 2's candidate, stay the paper's.  Checked here independently: the
objective against a hand sum along the nominal trajectory (the terminal weight by scipy's DARE), the
policy's rows by one LP each over the lifted admissible set, the two formulations (row generation and
the dualized cvxpy reference) against each other, and the closed loop's jerk against the DFMPC's.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from dfmpc.controllers.dfmpc import DFMPC, DFMPCController
from dfmpc.core.config import replace_path
from dfmpc.core.errors import ValidationError
from dfmpc.core.scenario import Scenario, load_scenario
from independent import disturbance_to_state, sequence_cost, worst_case_rows

import dfmpc  # noqa: F401  (registers the environments)


def with_rate(name: str, weight: float) -> Scenario:
    sc = load_scenario(name)
    return Scenario.from_config(replace_path(sc.config, "cost.R_rate", ((weight,),)))


@pytest.fixture(scope="module")
def paper_rate() -> Scenario:
    return with_rate("paper", 5.0)


@pytest.mark.parametrize("u_prev", [0.0, 3.0, -2.0])
def test_the_objective_is_the_stage_cost_and_the_rate_term_along_the_nominal_plan(paper_rate, u_prev):
    sc = paper_rate
    sol = DFMPC(sc).solve(sc.x0, sc.o0, 0, previous_input=[u_prev])
    assert sol.status == "optimal"
    u = sol.u_hat[:, 0]
    rate = np.diff(np.concatenate([[u_prev], u]))
    expected = sequence_cost(sc, sc.x0, u) + 5.0 * float(rate @ rate)
    assert sol.objective == pytest.approx(expected, rel=1e-6)
    # the policy is robustly feasible: every row maximized over the admissible set by its own LP
    c, K = disturbance_to_state(sc, sol.mu, sol.M)
    assert float(np.max(worst_case_rows(sc, sc.terminal.X_f, c, K, sc.x0, sc.o0, 0))) <= 1e-7


def test_row_generation_and_the_dualized_reference_agree_with_the_rate_term(paper_rate):
    sc = paper_rate
    fast, reference = DFMPC(sc), DFMPC(sc, method="dualized")
    for u_prev in (0.0, 3.0, -2.0):
        a = fast.solve(sc.x0, sc.o0, 0, previous_input=[u_prev])
        b = reference.solve(sc.x0, sc.o0, 0, previous_input=[u_prev])
        assert a.objective == pytest.approx(b.objective, rel=1e-5)
        assert a.u0[0] == pytest.approx(b.u0[0], abs=1e-4)


def test_the_rate_term_trades_the_plans_rate_for_cost_as_its_weight_grows():
    """Without the term the paper's numbers (J* = 10968.9, u_0 = 2.75), also with R_rate = 0.  For
    optimal plans of ``J + w Rate``, the plan's rate sum cannot grow with ``w`` (exchange argument),
    and the first input moves from the robust bound 2.75 towards ``u_(-1)`` = 1."""
    zero = with_rate("paper", 0.0)
    sol = DFMPC(zero).solve(zero.x0, zero.o0, 0, previous_input=[1.0])
    assert sol.objective == pytest.approx(10968.9, abs=0.05) and sol.u0[0] == pytest.approx(2.75, abs=1e-3)
    rates, firsts = [], []
    for weight in (0.1, 3.0, 10.0, 100.0, 1e4):
        sc = with_rate("paper", weight)
        plan = DFMPC(sc).solve(sc.x0, sc.o0, 0, previous_input=[1.0]).u_hat[:, 0]
        step = np.diff(np.concatenate([[1.0], plan]))
        rates.append(float(step @ step))
        firsts.append(float(plan[0]))
    assert all(a >= b - 1e-6 for a, b in zip(rates, rates[1:])) and rates[-1] < 0.2 * rates[0]
    assert firsts[0] == pytest.approx(2.75, abs=1e-3)  # the row bound is active: a small weight keeps it
    assert all(a >= b - 1e-6 for a, b in zip(firsts, firsts[1:])) and abs(firsts[3] - 1.0) < 0.15


def test_a_bad_rate_weight_names_its_field():
    sc = load_scenario("paper")
    with pytest.raises(ValidationError) as info:
        Scenario.from_config(replace_path(sc.config, "cost.R_rate", ((-1.0,),)))
    assert info.value.field == "cost.R_rate"
    with pytest.raises(ValidationError) as info:
        DFMPC(with_rate("paper", 1.0)).solve(sc.x0, sc.o0, 0, previous_input=[np.nan])
    assert info.value.field == "previous_input"


def jerk_of_episode(controller, env_id: str, seed: int, steps: int) -> tuple[float, float]:
    env = gym.make(env_id, reward="comfort", randomize_initial_state=True, episode_steps=steps)
    obs, _ = env.reset(seed=seed)
    base = env.unwrapped
    controller.reset()
    jerk, worst = 0.0, np.inf
    for _ in range(base.episode_steps):
        x, o, k = base.state
        res = controller.act(x, o, k)
        _, _, term, trunc, info = env.step(base.physical_to_action(res.u, exact=True))
        jerk += info["reward_terms"]["jerk"]
        worst = min(worst, float(np.min(info["margins"])))
        if term or trunc:
            break
    return jerk, worst


@pytest.mark.parametrize(
    ("name", "env_id", "seed", "steps"),
    [
        ("paper", "dfmpc/Platoon-v0", 0, 15),
        pytest.param("light", "dfmpc/UncertainLight-v0", 1, 30, marks=pytest.mark.slow),
        pytest.param("light", "dfmpc/UncertainLight-v0", 2, 30, marks=pytest.mark.slow),
    ],
)
def test_in_closed_loop_the_rate_term_lowers_the_jerk_and_keeps_every_row(name, env_id, seed, steps):
    """From random starts (and the light's switching steps), the DFMPC planning with R_rate = 1 gives
    less squared jerk than the paper's cost, and no row is violated."""
    j_plain, m_plain = jerk_of_episode(DFMPCController(load_scenario(name)), env_id, seed, steps)
    j_rate, m_rate = jerk_of_episode(DFMPCController(with_rate(name, 1.0)), env_id, seed, steps)
    assert m_plain >= -1e-7 and m_rate >= -1e-7
    assert j_rate > j_plain  # both negative: the rate term's loop has less jerk
