"""The state-level call ``SafetyFilter.certify_action(x, o, k, u)``: a loop without Gymnasium.

The humans' steps are drawn here, inside the prediction sets, by tests/independent.py's LPs; every
certificate's plan is checked row by row by separate LPs, its first input against the applied one,
and the shifted candidate's verdict against the paper's candidate formulas (eqs. candidate_c and
candidate_K written out), maximised over the admissible set by the same separate LPs.
"""

from __future__ import annotations

import re

import numpy as np
import pytest
from dfmpc.core.errors import ValidationError
from dfmpc.ocp.candidate import paper_candidate
from independent import disturbance_to_state, random_admissible_lifted, worst_case_rows

from dfmpc import Certificate, SafetyFilter

#: An applied plan's rows may reach this (the row back-off is 1e-6; round-off of the LPs).
ROW_TOL = 1e-7
#: What counts as a change of the proposal [m/s^2] (the documented threshold, written here).
CHANGED = 1e-6


def rows_of(scenario, plan, x, o, k) -> np.ndarray:
    c, K = disturbance_to_state(scenario, *plan)
    return worst_case_rows(scenario, scenario.terminal.X_f, c, K, np.asarray(x, float), np.asarray(o, float), k)


def humans_step(scenario, k, o, rng) -> np.ndarray:
    """The environment's next state, drawn from an admissible trajectory from ``o`` (inside the sets)."""
    o_traj, _ = random_admissible_lifted(scenario, k, o, rng)
    return o_traj[1]


@pytest.mark.parametrize("mode", ["certified", "exact"])
def test_a_loop_without_gymnasium_gets_safe_certified_inputs(paper, paper_start_interval, mode):
    """Six steps of proposals drawn in U = [-6, 4] m/s² (and one safe one: the candidate's own input):
    each answer is the first input of its plan, the plan keeps every robust row, a change is reported
    exactly when the input differs from the proposal, the first answer lies in the exact safe interval,
    and from k = 1 on the candidate's verdict is that of the separate LPs on the paper's candidate."""
    flt = SafetyFilter(paper, mode=mode)
    flt.reset()
    rng = np.random.default_rng(5)
    x, o = np.array(paper.x0, float), np.array(paper.o0, float)
    lo, hi = paper_start_interval
    m, n_o = paper.m, paper.n_o
    previous = None
    for k in range(6):
        if k == 3:  # a proposal the candidate certifies: it passes unchanged
            c_new, K_new = paper_candidate(flt.structure, *disturbance_to_state(paper, *previous[0]), *previous[1])
            proposal = c_new[:m] + K_new[:m, :n_o] @ o
        else:
            proposal = rng.uniform(-6.0, 4.0, size=m)
        cert = flt.certify_action(x, o, k, u=proposal)
        assert isinstance(cert, Certificate) and cert.certified and cert.fallback_kind == ""
        assert np.array_equal(cert.proposed, proposal)
        mu, M = cert.plan
        assert np.array_equal(mu[:m], cert.u)
        assert np.max(rows_of(paper, cert.plan, x, o, k)) <= ROW_TOL
        correction = float(np.linalg.norm(cert.u - proposal))
        assert cert.correction == pytest.approx(correction, abs=1e-15)
        assert cert.changed == (correction > CHANGED)
        if k == 0:
            assert cert.candidate_feasible is None  # nothing to shift at an episode's first step
            assert lo - 1e-7 <= cert.u[0] <= hi + 1e-7
            # in the exact mode, the projection onto the exact interval
            if mode == "exact":
                assert cert.u[0] == pytest.approx(min(max(proposal[0], lo), hi), abs=1e-5)
        else:
            c_new, K_new = paper_candidate(flt.structure, *disturbance_to_state(paper, *previous[0]), *previous[1])
            worst = np.max(worst_case_rows(paper, paper.terminal.X_f, c_new, K_new, x, o, k))
            assert cert.candidate_feasible == bool(worst <= 1e-7)
            assert cert.candidate_feasible  # Proposition 2: the humans kept the sets
        if k == 3:
            assert not cert.changed and np.allclose(cert.u, proposal, atol=1e-9)
        previous = ((mu, M), (x, o))
        x = paper.A @ x + paper.B @ cert.u
        o = humans_step(paper, k, o, rng)


def test_reset_starts_an_episode_and_the_answer_depends_on_the_state_only(paper):
    """After a reset the same start and proposal get the same answer, bit for bit, as from a new
    filter (an episode's answers do not depend on what ran before), and a step that does not follow
    the last one is certified from the OCP alone (nothing to shift; its plan still keeps every row)."""
    x, o = np.array(paper.x0, float), np.array(paper.o0, float)
    used = SafetyFilter(paper)
    used.reset()
    first = used.certify_action(x, o, 0, u=[3.0])
    x1 = paper.A @ x + paper.B @ first.u
    o1 = humans_step(paper, 0, o, np.random.default_rng(1))
    second = used.certify_action(x1, o1, 1, u=[-1.0])
    x2 = paper.A @ x1 + paper.B @ second.u
    o2 = humans_step(paper, 1, o1, np.random.default_rng(2))
    used.reset()
    again = used.certify_action(x, o, 0, u=[3.0])
    fresh = SafetyFilter(paper)
    fresh.reset()
    alone = fresh.certify_action(x, o, 0, u=[3.0])
    assert again.u.tobytes() == alone.u.tobytes() == first.u.tobytes()
    # k = 2 right after k = 0: no plan of step 1 to shift, so nothing was checked
    skip = fresh.certify_action(x2, o2, 2, u=[-1.0])
    assert skip.candidate_feasible is None and skip.certified and skip.fallback_kind == ""
    assert np.max(rows_of(paper, skip.plan, x2, o2, 2)) <= ROW_TOL


@pytest.mark.parametrize(
    "u, expected",
    [(None, "proposed input"), ("fast", "finite input"), ([1.0, 2.0], "shape (1,)"), ([np.nan], "finite")],
)
def test_a_bad_input_names_the_field_u(paper, u, expected):
    flt = SafetyFilter(paper)
    with pytest.raises(ValidationError, match=rf"u: expected .*{re.escape(expected)}") as err:
        flt.certify_action(paper.x0, paper.o0, 0, u=u)
    assert err.value.field == "u"


def test_the_shield_applies_what_certify_action_answers(paper):
    """DFMPCShield is built on the state-level call: along an episode of random proposals its applied
    inputs equal, bit for bit, those of a separate filter certifying the same states and proposals."""
    import gymnasium as gym
    from dfmpc.agents.shield import DFMPCShield

    env = DFMPCShield(gym.make("dfmpc/Platoon-v0", driver="adversarial", episode_steps=5))
    # the shield's filter: its start box (the env's initial range) and its recovery setting
    flt = SafetyFilter(paper, start_box=env.controller.start_box, control=env.controller.dfmpc.control)
    flt.reset()
    env.reset(seed=4)
    rng = np.random.default_rng(9)
    done = False
    while not done:
        x, o, k = env.unwrapped.state
        action = rng.uniform(-1, 1, size=1)
        _, _, term, trunc, info = env.step(action)
        cert = flt.certify_action(x, o, k, u=info["shield"]["proposed"])
        assert np.asarray(info["shield"]["applied"]).tobytes() == cert.u.tobytes()
        assert info["shield"]["intervened"] == cert.changed
        done = term or trunc
