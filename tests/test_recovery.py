"""When the humans leave the prediction sets: the DFMPC's recovery (``ControllerSettings.recovery``).

The least widening of an empty ``W_k`` is checked against its Farkas dual, solved here as a separate
LP; the recovered policies are certified row by row with separate scipy LPs over the widened set.
"""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest
from dfmpc.controllers.dfmpc import DFMPCController
from dfmpc.controllers.settings import ControllerSettings
from dfmpc.core.errors import ValidationError
from scipy.optimize import linprog


def reckless_env(seed=100, brake=-3.0, steps=(3, 8)):
    """The ``uniform`` driver with the leader braking at ``brake`` (outside V = [-2, 1]) at ``steps``,
    down to standstill (a real car does not reverse when it brakes)."""
    env = gym.make("dfmpc/Platoon-v0", driver="uniform")
    env.reset(seed=seed)
    base = env.unwrapped
    inside = base.driver.act

    def reckless(k, o, x, u):
        v = np.array(inside(k, o, x, u), float)
        if steps[0] <= k <= steps[1]:
            v[0] = max(brake, -o[1] / base.scenario.dt)
        return v

    base.driver.act = reckless
    return env


def empty_set(paper):
    """W_k at a state whose leader is 8 m behind where O(k) allows (found by the reckless run)."""
    o = np.array(paper.o0, float)
    W = paper.admissible.build(0, o)
    assert np.all(W.least_widening() == 0.0)  # the paper's start: non-empty, nothing moves
    o_bad = o + np.array([0.0, 0.0, 30.0, 0.0])  # follower 30 m ahead: leader-follower gap 0 < 20
    W_bad = paper.admissible.build(0, o_bad)
    assert W_bad.is_empty()
    return W_bad


def test_least_widening_equals_its_farkas_dual(paper):
    W = empty_set(paper)
    margin = 1e-3
    s = W.least_widening(margin)
    P, q = W.P, W.q
    norms = np.linalg.norm(P, axis=1)
    # the widened set is not empty: feasibility LP
    feas = linprog(np.zeros(P.shape[1]), A_ub=P, b_ub=q + s, bounds=(None, None), method="highs")
    assert feas.status == 0
    # optimal value (without the margin) = Farkas dual  max -q'y  s.t.  P'y = 0,  0 <= y <= 1/||P_r||
    bounds = list(zip(np.zeros(len(q)), 1 / norms))
    dual = linprog(q, A_eq=P.T, b_eq=np.zeros(P.shape[1]), bounds=bounds, method="highs")
    assert dual.status == 0
    primal = float(np.sum(np.where(s > 0, s - margin, 0.0) / norms))
    assert primal == pytest.approx(-dual.fun, rel=1e-7, abs=1e-9)
    assert primal > 1.0  # the follower's 20 m really had to move


def run(env, recovery, rng_seed=0):
    base = env.unwrapped
    ctrl = DFMPCController(base.scenario, control=ControllerSettings(recovery=recovery))
    ctrl.reset()
    out, done = [], False
    while not done:
        x, o, k = base.state
        res = ctrl.act(x, o, k)
        out.append((x.copy(), o.copy(), k, res, ctrl.dfmpc.admissible_set(k, o)))
        _, _, term, trunc, info = env.step(base.physical_to_action(res.u))
        done = term or trunc
    return out, info


@pytest.mark.slow
def test_recovery_solves_on_the_widened_set_and_certifies_every_row():
    none, _ = run(reckless_env(), "none")
    resolve, _ = run(reckless_env(), "resolve")
    statuses_none = {r.status for *_, r, _ in none}
    assert statuses_none & {"empty_admissible_set", "invalid_state"}
    recovered = 0
    for x, o, k, res, W in resolve:
        assert np.all(np.isfinite(res.u))
        rec = res.solution.info.get("recovery", {}) if res.solution is not None else {}
        if res.status != "recovered" or "widened" not in rec:
            continue
        recovered += 1
        st = DFMPCController("paper").structure
        assert W.is_empty() is False
        base_W = dataclasses.replace(W, q=W.q)  # the set the controller used (already widened)
        theta = st.join(res.solution.mu, res.solution.M)
        A, b = st.rows_at(theta, x, o)
        for j in np.flatnonzero(st.robust):
            lp = linprog(-A[j], A_ub=base_W.P, b_ub=base_W.q, bounds=(None, None), method="highs")
            assert lp.status == 0
            assert -lp.fun <= b[j] + 1e-7, (k, j, -lp.fun, b[j])
    assert recovered >= 1
    fallbacks_none = sum(r.fallback for *_, r, _ in none)
    fallbacks_resolve = sum(r.fallback for *_, r, _ in resolve)
    assert fallbacks_resolve < fallbacks_none


def test_fallback_input_stays_in_U_and_the_stop_never_reverses():
    """The candidate's gains react to inputs outside V: its input is projected onto U; with recovery,
    a step without a certified plan after an assumption failure brakes to standstill, never into
    reverse (``v + dt u >= -0.05``, the paper's speed row)."""
    stops = 0
    for recovery in ("none", "resolve"):
        steps, _ = run(reckless_env(brake=-6.0, steps=(3, 12)), recovery)
        for x, _o, _k, res, _W in steps:
            u = float(res.u[0])
            assert -6.0 - 1e-9 <= u <= 4.0 + 1e-9
            assert res.fallback_kind in ("", "candidate", "candidate-projected", "emergency", "stop")
            if res.fallback_kind == "stop":
                stops += 1
                assert recovery == "resolve"
                assert x[1] + u >= -0.05 - 1e-9  # dt = 1 s
                assert u <= 1e-12 or x[1] < 0  # it brakes
    assert stops >= 1


def overlaps(steps_info):
    """Steps at which the ego is past its leader or the follower past the ego (a collision)."""
    return sum(int(o[0] < x[0] or x[0] < o[2]) for x, o in steps_info)


@pytest.mark.slow
def test_recovery_halves_collisions_with_a_reckless_leader():
    """docs/assumptions.md's claim on its 6 episodes (seeds 100..105, a leader braking at -3 m/s^2
    to standstill, outside V): the re-solve on the widened set at least halves the DFMPC's
    collision steps (counted here from the states, not from the controller's records)."""
    counts = {}
    for recovery in ("none", "resolve"):
        n = 0
        for seed in range(100, 106):
            env = reckless_env(seed=seed)
            base = env.unwrapped
            ctrl = DFMPCController(base.scenario, control=ControllerSettings(recovery=recovery))
            states, done = [], False
            while not done:
                x, o, k = base.state
                _, _, term, trunc, _ = env.step(base.physical_to_action(ctrl.act(x, o, k).u))
                states.append(base.state[:2])
                done = term or trunc
            n += overlaps(states)
        counts[recovery] = n
    assert counts["none"] > 0 and 2 * counts["resolve"] <= counts["none"], counts


def test_recovery_setting_is_validated():
    with pytest.raises(ValidationError, match="recovery"):
        ControllerSettings(recovery="pray")


def test_margin_input_maximizes_the_smallest_next_margin():
    """In a moving frame (the car-following scenario) the minimal-risk input keeps the largest
    smallest margin of the next step's coupled rows with the humans at constant speed: checked
    against a fine grid over U, with the rows recomputed here."""
    from dfmpc.controllers.base import margin_input, stop_input
    from dfmpc.core.scenario import load_scenario

    s = load_scenario("car-following")
    coupled = np.any(s.G != 0, axis=1)
    ego = ~coupled
    grid = np.linspace(-6.0, 4.0, 20001)

    def smallest(u, x, o):
        x1 = s.A @ x + s.B @ np.atleast_1d(u)
        return float(np.min((s.g - s.F @ x1 - s.G @ (s.T @ o))[coupled]))

    cases = [
        (np.array([0.0, 0.0]), np.array([6.5, -2.0, -20.0, 0.0])),  # leader close and slower: brake
        (np.array([0.0, 0.0]), np.array([30.0, 0.0, -6.2, 2.0])),  # follower close and faster: accelerate
        (np.array([0.5, 1.0]), np.array([9.0, 0.0, -9.0, 0.0])),
    ]
    signs = []
    for x, o in cases:
        u = margin_input(s, x, o)
        keeps = [g for g in grid if np.all((s.g - s.F @ (s.A @ x + s.B @ np.array([g])))[ego] >= -1e-12)]
        best = max(smallest(g, x, o) for g in keeps)
        assert -6.0 - 1e-9 <= float(u[0]) <= 4.0 + 1e-9
        assert smallest(u, x, o) >= best - 1e-6
        assert np.allclose(stop_input(s, x, o), u)  # the moving frame's stop is this input
        signs.append(np.sign(u[0]))
    assert signs[0] < 0 < signs[1]
    # the road frame still brakes to standstill
    paper = load_scenario("paper")
    x = np.array([-20.0, 5.0])
    assert np.allclose(stop_input(paper, x, np.array(paper.o0)), [-5.0])
