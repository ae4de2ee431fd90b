"""Tests of the cut-in (core/events.py, core/lane.py, envs/): a car in the next lane that may merge
between the automated car and its leader at an uncertain step, or not at all.

The matrices and sets are checked against the rules written out by hand, the merge steps that the
sets allow by feasibility LPs of the lifted admissible set (tests/independent.py), the assumptions
by the separate LPs of independent.py, and the closed loops by the gaps to the merged car computed
from the cars' positions and by separate LPs of every applied policy over the admissible set.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from dfmpc.controllers.dfmpc import DFMPCController
from dfmpc.core.checks import check_assumptions
from dfmpc.core.errors import ValidationError
from dfmpc.core.scenario import load_scenario
from gymnasium.utils.env_checker import check_env
from independent import (
    assumption_numbers,
    assumptions_hold,
    checked_shield_steps,
    disturbance_to_state,
    feasible_with_inputs,
    hull_radius,
    lifted_admissible_set,
    worst_case_rows,
)
from scipy.optimize import linprog

FIRST, LAST = 2, 8  # the window of the merge step
NEAR, FAR, M = 6.0, 14.0, 114.0  # the car's band behind the leader, big M (far + 100) [m]
# o = (p_l, v_l, p_c, v_c, p_f, v_f, m, d), v = (a_l, a_c, a_f, v_m), x = (p, v) of the automated car
L, C, F, MERGED, BEFORE = 0, 2, 4, 6, 7


@pytest.fixture(scope="module")
def cut_in():
    return load_scenario("cut-in")


def _merged_gaps(x, o) -> tuple[float, float]:
    """The gap and the time-to-collision gap from the automated car to the car c, from positions."""
    return o[C] - x[0] - 6.0, (o[C] + 1.5 * o[C + 1]) - (x[0] + 1.5 * x[1]) - 5.0


def test_the_merge_is_an_indicator_and_its_rows_hold_once_merged(cut_in, rng):
    """m' = m + v_m, d' = m; the rows to c are the paper's gap and time-to-collision rows plus
    M (1 - m): they bind once merged and never before; the paper's six rows are unchanged."""
    assert cut_in.n_o == 8 and cut_in.m_o == 4
    assert cut_in.constraint_names[-2:] == ("merged_gap", "merged_ttc")
    A1, B1 = np.array([[1.0, 1.0], [0.0, 1.0]]), np.array([[0.5], [1.0]])
    T, S = np.zeros((8, 8)), np.zeros((8, 4))
    for j in range(3):
        T[2 * j : 2 * j + 2, 2 * j : 2 * j + 2] = A1
        S[2 * j : 2 * j + 2, j : j + 1] = B1
    T[MERGED, MERGED], T[BEFORE, MERGED], S[MERGED, 3] = 1.0, 1.0, 1.0
    assert np.array_equal(cut_in.T, T) and np.array_equal(cut_in.S, S)
    for _ in range(20):
        x, o = rng.uniform(-60, 20, 2), rng.uniform(-80, 20, 8)
        o[MERGED:] = rng.uniform(0, 1, 2)
        margins = np.asarray(cut_in.g) - cut_in.F @ x - cut_in.G @ o
        gap, ttc = _merged_gaps(x, o)
        assert margins[-2:] == pytest.approx([gap + M * (1 - o[MERGED]), ttc + M * (1 - o[MERGED])], abs=1e-9)
        p = x[0]
        paper = [o[L] - p - 6, p - o[F] - 6, 12 - x[1], x[1] + 0.05]
        paper += [(o[L] + 1.5 * o[L + 1]) - (p + 1.5 * x[1]) - 5, (p + 1.5 * x[1]) - (o[F] + 1.5 * o[F + 1]) - 5]
        assert np.allclose(margins[:6], paper, atol=1e-9)


def _support(P, c) -> float:
    """max c'o over P by its own LP (inf when unbounded)."""
    res = linprog(-np.asarray(c, float), A_ub=P.H, b_ub=P.h, bounds=(None, None), method="highs")
    assert res.status in (0, 3), res.message
    return np.inf if res.status == 3 else -float(res.fun)


def test_the_sets_hold_the_merge_window_the_band_and_the_room_behind(cut_in):
    """By LPs over O(t): m = 0 before the window, free in it, m = d after it (no merge after the last
    step); c drives 6 to 14 m behind the leader; the follower keeps 20 + 14 m from the leader; in the
    target region c is 12 m past the automated car's stop and 6 m behind the leader."""
    e = np.eye(8)
    for t in range(cut_in.N + 3):
        O = cut_in.O(t)
        assert _support(O, e[MERGED]) == pytest.approx(0.0 if t < FIRST else 1.0, abs=1e-9), t
        if t > LAST:  # settled: m = d (d's own bounds follow from the dynamics elsewhere)
            assert _support(O, e[MERGED] - e[BEFORE]) == pytest.approx(0.0, abs=1e-9), t
            assert _support(O, e[BEFORE] - e[MERGED]) == pytest.approx(0.0, abs=1e-9), t
        elif t >= FIRST:
            assert _support(O, e[MERGED] - e[BEFORE]) >= 1.0 - 1e-9, t
        if t < cut_in.N:
            assert _support(O, e[L] - e[C]) == pytest.approx(FAR) and _support(O, e[C] - e[L]) == pytest.approx(-NEAR)
            assert _support(O, e[F] - e[L]) == pytest.approx(-(20.0 + FAR))
        else:
            assert _support(O, -e[C]) == pytest.approx(-12.0) and _support(O, e[C] - e[L]) == pytest.approx(-6.0)


def _feasible_with(scenario, merge_inputs) -> bool:
    return feasible_with_inputs(scenario, 0, scenario.o0, 3, merge_inputs)


def test_the_sets_allow_exactly_a_merge_in_the_window_or_none(cut_in, rng):
    """From k = 0: a merge at 2..8 and no merge are admissible; one earlier or later is not, nor a
    car that merges and leaves again; an LP's vertex over the merge inputs is one of those."""
    N = cut_in.N
    for step in range(1, N + 1):
        v = np.zeros(N)
        v[step - 1] = 1.0
        assert _feasible_with(cut_in, v) == (FIRST <= step <= LAST), step
    assert _feasible_with(cut_in, np.zeros(N))
    back = np.zeros(N)
    back[[2, 4]] = 1.0, -1.0
    assert not _feasible_with(cut_in, back)
    A_eq, b_eq, A_ub, b_ub, n_o, m_o, N = lifted_admissible_set(cut_in, 0, cut_in.o0)
    cols = [N * n_o + i * m_o + 3 for i in range(N)]
    seen = set()
    for _ in range(12):
        c = np.zeros(A_eq.shape[1])
        c[cols] = rng.normal(size=N)
        res = linprog(c, A_ub=A_ub, b_ub=b_ub, A_eq=A_eq, b_eq=b_eq, bounds=(None, None), method="highs-ds")
        v = res.x[cols]
        assert np.allclose(v, np.round(v), atol=1e-9) and np.round(v).sum() in (0.0, 1.0)
        step = int(np.argmax(v)) + 1 if np.round(v).sum() else None
        assert step is None or FIRST <= step <= LAST
        seen.add(step)
    assert len(seen) > 1


def test_the_cut_in_keeps_every_assumption_with_the_ball_in_the_affine_hull(cut_in):
    """Assumptions 2, 3 and 6 by the separate LPs; Assumption 7 in the affine hull, with the radius
    and dimension of an independent computation: of the 48 input coordinates, 5 are fixed (the merge
    input before step 2, and the four after the window's last step)."""
    verdicts = assumptions_hold(assumption_numbers(cut_in))
    assert verdicts["2"] and verdicts["3"] and verdicts["6"]
    radius, dim = hull_radius(cut_in, 0, cut_in.o0)
    assert dim == cut_in.N * cut_in.m_o - 5 and radius > 1e-3
    report = check_assumptions(cut_in)
    assert report.holds, report.format()
    assert report.reports[-1].numbers["min_radius"] == pytest.approx(radius, rel=1e-6)


def _worst(scenario, mu, M, x, o, k) -> float:
    c, K = disturbance_to_state(scenario, np.asarray(mu, float), np.asarray(M, float))
    return float(np.max(worst_case_rows(scenario, scenario.terminal.X_f, c, K, x, o, k)))


@pytest.mark.slow
@pytest.mark.parametrize("merge", [*range(FIRST, LAST + 1), None])
def test_for_every_merge_step_the_dfmpc_keeps_its_gaps_to_the_merged_car(cut_in, merge):
    """A closed loop with c merging at ``merge`` (or never): every applied policy keeps every row over
    W_k (separate LPs); from the merge on, the gap and the time-to-collision gap to c, computed from
    the positions, hold at every step; the automated car reaches its stop."""
    env = gym.make("dfmpc/CutIn-v0", driver="uniform", event_steps={"cut_in": merge}, episode_steps=22)
    base = env.unwrapped
    controller = DFMPCController(cut_in)
    env.reset(seed=5)
    for _ in range(22):
        x, o, k = base.state
        step = controller.act(x, o, k)
        assert step.status == "optimal" and not step.fallback
        if k <= LAST + 1:
            assert _worst(cut_in, step.solution.mu, step.solution.M, x, o, k) <= 1e-6
        _, _, _, _, info = env.step(base.physical_to_action(step.u, exact=True))
        assert info["cost"] == 0.0 and info["assumption_violation"] == 0.0
        merged = merge is not None and info["k"] >= merge
        assert info["events"]["cut_in"]["happened"] == float(merged)
        if merged:
            assert min(_merged_gaps(info["x"], info["o"])) >= -1e-6, info["k"]
    assert np.allclose(base.state[0], 0.0, atol=1e-3)


def test_the_environment_draws_a_merge_or_none_and_draws_the_next_lane(monkeypatch):
    monkeypatch.setenv("SDL_VIDEODRIVER", "offscreen")
    env = gym.make("dfmpc/CutIn-v0", render_mode="rgb_array", driver="uniform")
    check_env(env.unwrapped, skip_render_check=True)
    drawn = set()
    for seed in range(60):
        env.reset(seed=seed)
        drawn.add(env.unwrapped.events.switch["cut_in"])
    assert drawn == {*range(FIRST, LAST + 1), None}
    env.reset(seed=0, options={"event_steps": {"cut_in": 3}})
    future = env.unwrapped.future_inputs(0).reshape(12, 4)
    assert future[:, 3].tolist() == [0, 0, 1] + [0] * 9

    def rows_of(frame, color):
        return np.nonzero(np.all(frame == np.array(color, np.uint8), axis=-1).any(axis=1))[0].mean()

    offsets = []  # pixel rows of c (purple) below the automated car (green)
    for _ in range(4):
        frame = env.render()
        offsets.append(rows_of(frame, (190, 90, 255)) - rows_of(frame, (50, 200, 0)))
        env.step(np.zeros(1, np.float32))
    # in the next lane (above) at k = 0..2, in the lane from k = 3 on
    assert max(offsets[:3]) < -10 and abs(offsets[3]) < 3, offsets
    env.reset(seed=0, options={"event_steps": {"cut_in": None}})
    assert env.unwrapped.events.switch == {"cut_in": None}
    for bad in (1, 9, "3"):
        with pytest.raises(ValidationError) as err:
            env.reset(options={"event_steps": {"cut_in": bad}})
        assert err.value.field == "options.event_steps.cut_in"
    with pytest.raises(ValidationError) as err:  # a light always turns green: no "never"
        gym.make("dfmpc/UncertainLight-v0", event_steps={"light": None})
    assert err.value.field == "event_steps.light"


@pytest.mark.parametrize("driver", ["uniform", "vertex", "adversarial", "idm"])
def test_every_driver_keeps_the_humans_and_the_merge_in_their_sets(cut_in, driver):
    """Random starts and actions; each state and input is checked against O(t) and V, and the
    indicator against the drawn merge step."""
    env = gym.make("dfmpc/CutIn-v0", driver=driver, randomize_initial_state=True, episode_steps=10)
    rng = np.random.default_rng(3)
    env.reset(seed=3)
    merge = env.unwrapped.events.switch["cut_in"]
    assert merge is not None  # the seed's draw: a merge inside the episode
    for _ in range(10):
        _, _, _, _, info = env.step(rng.uniform(-1, 1, 1).astype(np.float32))
        k, o, v = info["k"], info["o"], info["v"]
        assert cut_in.O(k).contains(o, tol=1e-7) and cut_in.V.contains(v, tol=1e-9), (k, o, v)
        assert o[MERGED] == float(merge is not None and k >= merge)


def test_a_bad_cut_in_names_the_field():
    base = load_scenario("cut-in").to_dict()
    lane = base["lane"]
    event = lane["events"][0]
    vehicles = lane["vehicles"]

    def with_event(**change):
        return {**base, "lane": {**lane, "events": [{**event, **change}]}}

    def with_vehicle(i, **change):
        cars = [dict(v) for v in vehicles]
        cars[i].update(change)
        return {**base, "lane": {**lane, "vehicles": cars}}

    for mapping, field in (
        (with_event(vehicle="h1"), "lane.events[0].vehicle"),
        (with_event(vehicle="nobody"), "lane.events[0].vehicle"),
        (with_event(band=[8.0, 6.0]), "lane.events[0].band"),
        (with_event(big_m=0.0), "lane.events[0].big_m"),
        (with_event(window=[0, 3]), "lane.events[0].window"),
        (with_vehicle(2, lane=1), "lane.vehicles[2].lane"),
        (with_vehicle(0, lane=1), "lane.vehicles[0].lane"),
        (with_vehicle(0, lane=2), "lane.vehicles[0].lane"),
    ):
        with pytest.raises(ValidationError) as err:
            load_scenario(mapping)
        assert err.value.field == field, (mapping["lane"], err.value)


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["certified", "exact"])
def test_the_shield_keeps_the_gaps_to_the_merged_car(cut_in, mode, tmp_path_factory, monkeypatch):
    """Random proposals behind the shield, the adversarial driver, c merging at 3: every applied plan
    keeps every row over W_k by separate LPs and starts with the applied input; the gaps to c, from
    the positions, hold from the merge on."""
    from dfmpc.agents.shield import DFMPCShield

    monkeypatch.setenv("DFMPC_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "dfmpc-cache"))
    env = DFMPCShield(
        gym.make("dfmpc/CutIn-v0", driver="adversarial", episode_steps=7, event_steps={"cut_in": 3}), mode=mode
    )
    for _, _, _, info in checked_shield_steps(env, cut_in, 7, seed=4):
        if info["k"] >= 3:
            assert min(_merged_gaps(info["x"], info["o"])) >= -1e-6


def test_the_idm_car_of_the_next_lane_follows_the_leader(cut_in, monkeypatch):
    """highway-env's IDM is asked for c's acceleration behind the leader (not the car listed before it
    or the automated car), for the follower's behind the automated car, and the leader's on a free
    road; c aims at the leaders' target speed."""
    from highway_env.vehicle.behavior import IDMVehicle

    calls = []
    original = IDMVehicle.acceleration

    def spy(self, ego_vehicle, front_vehicle=None, rear_vehicle=None):
        calls.append(
            (float(ego_vehicle.position[0]), None if front_vehicle is None else float(front_vehicle.position[0]))
        )
        return original(self, ego_vehicle=ego_vehicle, front_vehicle=front_vehicle, rear_vehicle=rear_vehicle)

    monkeypatch.setattr(IDMVehicle, "acceleration", spy)
    speeds = {"leader_target_speed": 11.0, "follower_target_speed": 7.0}
    env = gym.make("dfmpc/CutIn-v0", driver="idm", driver_options=speeds, episode_steps=3)
    env.reset(seed=0)
    x, o, _ = env.unwrapped.state
    env.step(np.zeros(1, np.float32))
    assert calls[:3] == [(o[L], None), (o[C], o[L]), (o[F], x[0])]
    _, cars = env.unwrapped.driver._road
    assert [cars[i].target_speed for i in (0, 1, 3)] == [11.0, 11.0, 7.0]
