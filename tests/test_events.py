"""Tests of the events at uncertain steps (core/events.py, envs/events.py): the uncertain light.

The light's matrices and sets are checked against the rules written out by hand, the switching
times that the sets allow by feasibility LPs of the lifted admissible set (tests/independent.py),
Assumption 7 in the affine hull by a separate computation (a row is an implicit equality when its
own LP finds no slack), and the DFMPC's policies, for every switching time, row by row over the
admissible set by separate LPs along a closed loop.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from dfmpc.controllers.dfmpc import DFMPCController
from dfmpc.core.checks import check_assumptions
from dfmpc.core.errors import ValidationError
from dfmpc.core.polytope import Polytope
from dfmpc.core.scenario import load_scenario
from gymnasium.utils.env_checker import check_env
from independent import (
    assumption_numbers,
    assumptions_hold,
    checked_shield_steps,
    feasible_with_inputs,
    hull_radius,
    lifted_admissible_set,
)
from scipy.optimize import linprog

LINE, STOP, M = 0.0, 30.0, 130.0  # the stop line, the automated car's stop past it, big M (30 + 100) [m]
FIRST, LAST = 3, 8  # the window of the switching step


@pytest.fixture(scope="module")
def light():
    return load_scenario("light")


def test_the_light_is_an_indicator_with_monotone_dynamics_and_a_stop_line_row(light, rng):
    """o = (p_l, v_l, p_f, v_f, e, d), v = (a_l, a_f, v_e): e' = e + v_e, d' = e; the stop-line row
    p_ego <= LINE + M d, p_ego = x_0 + STOP; the paper's six rows unchanged."""
    assert light.n_o == 6 and light.m_o == 3 and light.constraint_names[-1] == "stop_line"
    A1, B1 = np.array([[1.0, 1.0], [0.0, 1.0]]), np.array([[0.5], [1.0]])
    T = np.zeros((6, 6))
    T[:2, :2] = T[2:4, 2:4] = A1
    T[4, 4], T[5, 4] = 1.0, 1.0
    S = np.zeros((6, 3))
    S[:2, 0:1] = S[2:4, 1:2] = B1
    S[4, 2] = 1.0
    assert np.array_equal(light.T, T) and np.array_equal(light.S, S)
    for _ in range(20):
        x, o = rng.uniform(-50, 40, 2), rng.uniform(-80, 40, 6)
        o[4:] = rng.uniform(0, 1, 2)
        p = x[0] + STOP
        margins = np.asarray(light.g) - light.F @ x - light.G @ o
        assert margins[-1] == pytest.approx(LINE + M * o[5] - p, abs=1e-9)
        paper_rows = [o[0] - p - 6, p - o[2] - 6, 12 - x[1], x[1] + 0.05]
        paper_rows += [(o[0] + 1.5 * o[1]) - (p + 1.5 * x[1]) - 5, (p + 1.5 * x[1]) - (o[2] + 1.5 * o[3]) - 5]
        assert np.allclose(margins[:6], paper_rows, atol=1e-9)
    e = np.eye(6)[4]
    for t in range(16):
        lo, hi = -light.O(t).support(-e), light.O(t).support(e)
        expected = (0.0, 0.0) if t < FIRST else (1.0, 1.0) if t >= LAST else (0.0, 1.0)
        assert (lo, hi) == pytest.approx(expected, abs=1e-12), t
    # the follower waits 13 m behind the line until the window's last step, and not after it
    f = np.eye(6)[2]
    assert light.O(LAST).support(f) == pytest.approx(LINE - 13.0) and light.O(LAST + 1).support(f) > 0


def _feasible_with(scenario, k, o_k, event_inputs) -> bool:
    """Whether the lifted admissible set at (k, o_k) holds a point whose light inputs are ``event_inputs``."""
    return feasible_with_inputs(scenario, k, o_k, 2, event_inputs)


def test_the_sets_allow_exactly_the_switching_steps_of_the_window_and_their_hull(light, rng):
    """From k = 0: the step sequences 0..0 1..1 that switch at 3..8 are admissible, those that switch
    earlier, later or never are not, nor is one that switches back; an LP's vertex over the light's
    inputs is such a step sequence (the set is integral)."""
    N, o0 = light.N, light.o0
    for switch in range(1, N + 1):
        v = np.zeros(N)
        v[switch - 1] = 1.0
        assert _feasible_with(light, 0, o0, v) == (FIRST <= switch <= LAST), switch
    assert not _feasible_with(light, 0, o0, np.zeros(N))
    back = np.zeros(N)
    back[[3, 5]] = 1.0, -1.0  # green at 4, red again at 6
    assert not _feasible_with(light, 0, o0, back)
    A_eq, b_eq, A_ub, b_ub, n_o, m_o, N = lifted_admissible_set(light, 0, o0)
    cols = [N * n_o + i * m_o + 2 for i in range(N)]
    for _ in range(10):
        c = np.zeros(A_eq.shape[1])
        c[cols] = rng.normal(size=N)
        res = linprog(c, A_ub=A_ub, b_ub=b_ub, A_eq=A_eq, b_eq=b_eq, bounds=(None, None), method="highs-ds")
        v = res.x[cols]
        assert np.allclose(v, np.round(v), atol=1e-9) and np.round(v).sum() == 1.0
        assert FIRST <= int(np.argmax(v)) + 1 <= LAST


def test_a_polytopes_affine_hull_and_its_relative_chebyshev_ball():
    """A square of side 2 in the plane z = 1 of R^3 (z <= 1, -z <= -1): one implicit equality pair,
    the hull's dimension 2 and the relative radius 1, where the full-dimensional radius is 0."""
    H = np.vstack([np.eye(3), -np.eye(3)])
    h = np.array([2.0, 2.0, 1.0, 0.0, 0.0, -1.0])
    P = Polytope(H, h)
    assert P.implicit_equalities().tolist() == [False, False, True, False, False, True]
    hull, x0, Z = P.in_affine_hull()
    assert Z.shape == (3, 2) and np.allclose(Z.T @ Z, np.eye(2)) and np.allclose(Z[2], 0.0)
    assert hull.chebyshev()[1] == pytest.approx(1.0) and P.chebyshev()[1] == pytest.approx(0.0, abs=1e-9)
    assert x0[2] == pytest.approx(1.0)


def test_the_light_keeps_every_assumption_with_the_ball_in_the_affine_hull(light):
    """Assumptions 1, 2, 3 and 6 by the separate LPs of independent.py; Assumption 7 holds in the
    affine hull, with the radius and dimension of an independent computation: of the 36 input
    coordinates, 7 are fixed (the light's inputs before step 2 and from step 8, and their sum)."""
    verdicts = assumptions_hold(assumption_numbers(light))
    assert verdicts["2"] and verdicts["3"] and verdicts["6"]
    radius, dim = hull_radius(light, 0, light.o0)
    assert dim == light.N * light.m_o - 7 and radius > 1e-3
    report = check_assumptions(light)
    assert report.holds, report.format()
    ball = report.reports[-1].numbers
    assert ball["min_radius"] == pytest.approx(radius, rel=1e-6) and ball["hull_dimensions"][0] == dim
    assert ball["full_dimensional_radii"][0] == pytest.approx(0.0, abs=1e-9)


def _worst(scenario, mu, M, x, o, k) -> float:
    from independent import disturbance_to_state, worst_case_rows

    c, K = disturbance_to_state(scenario, np.asarray(mu, float), np.asarray(M, float))
    return float(np.max(worst_case_rows(scenario, scenario.terminal.X_f, c, K, x, o, k)))


@pytest.mark.slow
@pytest.mark.parametrize("switch", range(FIRST, LAST + 1))
def test_for_every_switching_step_the_dfmpc_waits_for_green_and_keeps_every_row(light, switch):
    """A closed loop with the light green from ``switch``: every applied policy keeps every row over
    W_k (separate LPs); the car is behind the line at every step that follows a red one, and crosses
    in the first step of green (it may not earlier, and it does not wait longer)."""
    env = gym.make("dfmpc/UncertainLight-v0", driver="uniform", event_steps={"light": switch})
    base = env.unwrapped
    controller = DFMPCController(light)
    env.reset(seed=11)
    crossed = None
    for _ in range(switch + 3):
        x, o, k = base.state
        step = controller.act(x, o, k)
        assert step.status == "optimal" and not step.fallback
        assert _worst(light, step.solution.mu, step.solution.M, x, o, k) <= 1e-6
        _, _, _, _, info = env.step(base.physical_to_action(step.u, exact=True))
        assert info["cost"] == 0.0 and info["assumption_violation"] == 0.0
        p = info["x"][0] + STOP
        green_before = o[4] == 1.0  # the light during [k, k + 1)
        assert green_before == (k >= switch) and info["events"]["light"]["before"] == float(green_before)
        if p > LINE + 1e-9:
            assert green_before, (k, p)
            crossed = k if crossed is None else crossed
    assert crossed == switch


def test_the_environment_draws_the_switching_step_and_refuses_a_bad_one(monkeypatch):
    monkeypatch.setenv("SDL_VIDEODRIVER", "offscreen")
    env = gym.make("dfmpc/UncertainLight-v0", render_mode="rgb_array", driver="uniform")
    check_env(env.unwrapped, skip_render_check=True)
    drawn = set()
    for seed in range(40):
        env.reset(seed=seed)
        drawn.add(env.unwrapped.events.switch["light"])
    assert drawn == set(range(FIRST, LAST + 1))
    env.reset(seed=0, options={"event_steps": {"light": 4}})
    assert env.unwrapped.events.switch == {"light": 4}
    # the light's inputs are known to the environment: future_inputs holds them after the humans'
    future = env.unwrapped.future_inputs(0).reshape(12, 3)
    assert future[:, 2].tolist() == [0, 0, 0, 1] + [0] * 8
    red = np.all(env.render() == np.array([220, 0, 0], np.uint8), axis=-1).any()
    for _ in range(5):
        env.step(np.zeros(1, np.float32))
    green = np.all(env.render() == np.array([0, 200, 0], np.uint8), axis=-1).any()
    assert red and green
    for bad, field in (({"light": 9}, "event_steps.light"), ({"lights": 4}, "event_steps.lights")):
        with pytest.raises(ValidationError) as err:
            gym.make("dfmpc/UncertainLight-v0", event_steps=bad)
        assert err.value.field == field
    with pytest.raises(ValidationError) as err:
        env.reset(options={"event_steps": {"light": 2}})
    assert err.value.field == "options.event_steps.light"


@pytest.mark.parametrize("driver", ["uniform", "vertex", "adversarial", "idm"])
def test_every_driver_keeps_the_humans_and_the_light_in_their_sets(driver):
    """Random starts and actions; each state and input of the episode is checked against O(t) and V."""
    light = load_scenario("light")
    env = gym.make("dfmpc/UncertainLight-v0", driver=driver, randomize_initial_state=True, episode_steps=14)
    rng = np.random.default_rng(2)
    env.reset(seed=2)
    switch = env.unwrapped.events.switch["light"]
    for _ in range(14):
        _, _, _, _, info = env.step(rng.uniform(-1, 1, 1).astype(np.float32))
        k, o, v = info["k"], info["o"], info["v"]
        assert light.O(k).contains(o, tol=1e-7) and light.V.contains(v, tol=1e-9), (k, o, v)
        assert o[4] == float(k >= switch) and o[5] == float(k - 1 >= switch)


def test_a_bad_event_names_the_field():
    base = load_scenario("light").to_dict()
    for change, field in (
        ({"window": [0, 4]}, "lane.events[0].window"),
        ({"window": [3, 12]}, "lane.events[0].window"),
        ({"vehicles": ["h1"]}, "lane.events[0].vehicles"),
        ({"big_m": -1.0}, "lane.events[0].big_m"),
    ):
        mapping = {**base, "lane": {**base["lane"], "events": [{**base["lane"]["events"][0], **change}]}}
        with pytest.raises(ValidationError) as err:
            load_scenario(mapping)
        assert err.value.field == field, change


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["certified", "exact"])
def test_the_shield_keeps_the_light_with_every_applied_policy_certified(light, mode, tmp_path_factory, monkeypatch):
    """Random proposals behind the shield, the adversarial driver, the light green at 5: every applied
    plan keeps every row over W_k by separate LPs and starts with the applied input."""
    from dfmpc.agents.shield import DFMPCShield

    monkeypatch.setenv("DFMPC_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "dfmpc-cache"))
    env = DFMPCShield(
        gym.make("dfmpc/UncertainLight-v0", driver="adversarial", episode_steps=9, event_steps={"light": 5}),
        mode=mode,
    )
    for _, o, _, info in checked_shield_steps(env, light, 9, seed=4):
        if info["x"][0] + STOP > LINE + 1e-9:
            assert o[4] == 1.0


def test_the_humans_drivers_need_sets_that_do_not_couple_the_humans_and_the_light(light):
    """``without_events`` splits O(t) into the humans' part and the light's; a row that ties the
    follower's position to the light (a follower that waits only while red) is refused, naming it."""
    import dataclasses

    from dfmpc.core.prediction import AbsoluteTimeSets, TimeWindow

    humans = light.without_events
    assert humans.n_o == 4 and humans.m_o == 2 and np.array_equal(humans.o0, light.o0[:4])
    for t in (0, FIRST, LAST, LAST + 1, light.N):
        full, part = light.O(t), humans.O(t)
        for c in np.random.default_rng(t).normal(size=(6, 4)):  # the same projection on the humans
            assert part.support(c) == pytest.approx(full.support(np.r_[c, 0.0, 0.0]), rel=1e-9, abs=1e-9)
    w = light.prediction.windows[0]
    row = np.zeros((1, 6))
    row[0, 2], row[0, 4] = 1.0, -100.0  # p_f <= -13 + 100 e
    coupled = Polytope(np.vstack([w.set.H, row]), np.r_[w.set.h, -13.0], name=w.set.name)
    windows = [TimeWindow(w.start, w.stop, coupled), *light.prediction.windows[1:]]
    bad = dataclasses.replace(light, prediction=AbsoluteTimeSets(light.V, windows, light.N))
    with pytest.raises(ValidationError) as err:
        _ = bad.without_events
    assert err.value.field.startswith("lane.events")
