"""Tests of the human drivers (envs/drivers.py).

Membership of every input in ``V`` and every state in ``O(t)`` is checked with the set math
directly (``Polytope.contains`` on ``scenario.V`` and ``scenario.O(t)``) along states integrated
here, never with the driver's bookkeeping.  Optimality claims (paper extremes, adversarial
worst case) are checked with separate scipy LPs over the core's ``episode_set``.
"""

from __future__ import annotations

import numpy as np
import pytest
from dfmpc.core.errors import ConfigError, ValidationError
from dfmpc.core.polytope import Polytope
from dfmpc.core.scenario import load_scenario
from dfmpc.core.trajectories import episode_set, planning_steps, state_functional
from dfmpc.envs.drivers import admissible_set
from dfmpc.envs.registry import DRIVERS, make_driver
from scipy.optimize import linprog

EPISODE = 30


@pytest.fixture(scope="module")
def scenario():
    return load_scenario("paper")


@pytest.fixture(scope="module")
def horizon(scenario):
    return planning_steps(scenario, EPISODE)


_STARTS: dict[int, np.ndarray] = {}


def initial_environment_state(scenario, horizon, seed, randomize):
    """The paper's ``o(0)``, or a random one near it from which an admissible trajectory exists."""
    if not randomize:
        return np.array(scenario.o0)
    if seed not in _STARTS:
        rng = np.random.default_rng([seed, 99])
        while True:
            o = scenario.o0 + rng.uniform(-1, 1, 4) * [2.0, 1.0, 2.0, 1.0]
            if not scenario.O(0).contains(o):
                continue
            W = admissible_set(scenario, horizon, o)  # equal to episode_set (tested below); feasibility LP
            res = linprog(np.zeros(W.dim), A_ub=W.P, b_ub=W.q - 1e-3, bounds=(None, None), method="highs")
            if res.status == 0:
                _STARTS[seed] = o
                break
    return _STARTS[seed].copy()


def roll_driver(scenario, horizon, driver, seed, randomize, before_step=None):
    """One episode of the driver alone, with a random ego; returns inputs and states (integrated here).
    ``before_step(t)`` runs before the driver's step ``t``."""
    rng = np.random.default_rng(seed)
    o = initial_environment_state(scenario, horizon, seed, randomize)
    x = np.array(scenario.x0)
    driver.reset(rng, scenario, o, horizon)
    inputs, states = [], [o]
    for t in range(EPISODE):
        if before_step is not None:
            before_step(t)
        u = rng.uniform(-6.0, 4.0, size=1)
        v = driver.act(t, o, x, u)
        x = scenario.A @ x + scenario.B @ u
        o = scenario.T @ o + scenario.S @ v
        inputs.append(v)
        states.append(o)
    return np.array(inputs), np.array(states)


def assert_admissible(scenario, inputs, states, start=0):
    V = scenario.V
    for i, v in enumerate(inputs):
        assert V.contains(v), (i, v)
    for t, o in enumerate(states):
        if t + start == 0:
            continue
        assert scenario.O(t + start).contains(o), (t + start, o, scenario.O(t + start).margins(o))


def check_episodes(scenario, horizon, name, episodes):
    driver = make_driver(name)
    for seed in range(episodes):
        inputs, states = roll_driver(scenario, horizon, driver, seed, randomize=seed % 2 == 1)
        assert_admissible(scenario, inputs, states)
        if driver.plan is not None:  # the whole planned horizon (episode + N) too
            plan = driver.plan
            o = states[0]
            planned_states = [o]
            for v in plan:
                o = scenario.T @ o + scenario.S @ v
                planned_states.append(o)
            assert np.array_equal(plan[:EPISODE], inputs)
            assert_admissible(scenario, plan, planned_states)


# ----------------------------------------------------------------------------- drivers stay in their sets
@pytest.mark.parametrize("name", ["uniform", "paper-A", "paper-B", "vertex", "idm", "adversarial"])
def test_every_in_set_driver_stays_in_its_sets_10_episodes(scenario, horizon, name):
    check_episodes(scenario, horizon, name, 10)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["uniform", "paper-A", "paper-B", "vertex"])
def test_planned_drivers_stay_in_sets_500_episodes(scenario, horizon, name):
    check_episodes(scenario, horizon, name, 500)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["idm", "adversarial"])
def test_reactive_drivers_stay_in_sets_50_episodes(scenario, horizon, name):
    check_episodes(scenario, horizon, name, 50)


@pytest.mark.sweep
@pytest.mark.parametrize("name", ["idm", "adversarial"])
def test_reactive_drivers_stay_in_sets_500_episodes(scenario, horizon, name):
    check_episodes(scenario, horizon, name, 500)


def test_every_driver_is_registered():
    assert set(DRIVERS) == {"uniform", "paper-A", "paper-B", "idm", "adversarial", "vertex", "sumo", "replay"}


# ----------------------------------------------------------------------------- the admissible sets used
def test_cached_sets_equal_the_core_episode_set(scenario, horizon):
    o = scenario.o0 + np.array([0.5, -0.2, 0.1, 0.3])
    for t0, steps in ((0, horizon), (7, horizon - 7)):
        mine, core = admissible_set(scenario, steps, o, t0), episode_set(scenario, steps, o, t0)
        assert np.array_equal(mine.P, core.P) and np.array_equal(mine.q, core.q)


def test_sets_follow_the_scenario_object(scenario, horizon):
    """A new scenario with other sets never gets the matrices cached for another one."""
    for tau in (1.5, 2.0, 1.5, 2.0):
        other = scenario.with_overrides(**{"platoon.tau": tau})
        core = episode_set(other, horizon, other.o0)
        mine = admissible_set(other, horizon, other.o0)
        rebuilt = type(other).from_config(other.config)
        fresh = admissible_set(rebuilt, horizon, rebuilt.o0)
        assert np.array_equal(mine.P, fresh.P) and mine.P.shape == core.P.shape
        del other, rebuilt


# ----------------------------------------------------------------------------- paper environments
def paper_states(scenario, horizon, name):
    driver = make_driver(name)
    driver.reset(np.random.default_rng(0), scenario, scenario.o0, horizon)
    W = episode_set(scenario, horizon, scenario.o0)
    return W, driver.plan.ravel(), W.states(driver.plan.ravel())


def test_paper_environments_are_the_extremes(scenario, horizon):
    W, w_a, states_a = paper_states(scenario, horizon, "paper-A")
    _, w_b, states_b = paper_states(scenario, horizon, "paper-B")
    # A: follower as far ahead as admissible at k = 5 ; B: leader as far back as admissible
    for _w, c, index, states in (
        (w_a, -state_functional(W, 5, 2), 2, states_a),
        (w_b, state_functional(W, 5, 0), 0, states_b),
    ):
        res = linprog(c, A_ub=W.P, b_ub=W.q, bounds=(None, None), method="highs")
        assert res.status == 0
        best = W.states(res.x)[5, index]
        assert states[5, index] == pytest.approx(best, abs=1e-6)
    assert states_a[5, 2] > states_b[5, 2] and states_b[5, 0] < states_a[5, 0]


def test_paper_A_and_B_constraint_sets_at_k5_are_disjoint(scenario, horizon):
    _, _, states_a = paper_states(scenario, horizon, "paper-A")
    _, _, states_b = paper_states(scenario, horizon, "paper-B")
    X_a, X_b = scenario.X(states_a[5]), scenario.X(states_b[5])
    assert not X_a.is_empty() and not X_b.is_empty()
    both = X_a.intersect(X_b)
    assert both.is_empty()
    res = linprog(np.zeros(2), A_ub=both.H, b_ub=both.h, bounds=(None, None), method="highs")
    assert res.status == 2  # infeasible: the intersection polytope is empty


# ----------------------------------------------------------------------------- uniform: real spread
def test_uniform_driver_has_real_spread(scenario, horizon):
    driver = make_driver("uniform")
    W = episode_set(scenario, horizon, scenario.o0)
    features = []
    for seed in range(150):
        driver.reset(np.random.default_rng(seed), scenario, scenario.o0, horizon)
        states = W.states(driver.plan.ravel())
        features.append([states[5, 0], states[5, 2], states[12, 0], driver.plan[0, 0], driver.plan[0, 1]])
    features = np.array(features)
    # compare with the admissible range of each feature (separate LPs)
    for j, (step, index) in enumerate([(5, 0), (5, 2), (12, 0)]):
        c = state_functional(W, step, index)
        hi = -linprog(-c, A_ub=W.P, b_ub=W.q, bounds=(None, None), method="highs").fun
        lo = linprog(c, A_ub=W.P, b_ub=W.q, bounds=(None, None), method="highs").fun
        spread = np.ptp(features[:, j]) / (hi - lo)
        assert spread > 0.3, (step, index, spread)
        assert features[:, j].std() > 0.05 * (hi - lo)
    for j in (3, 4):  # first accelerations cover a good part of V = [-2, 1]
        assert np.ptp(features[:, j]) > 1.5
    assert len({tuple(np.round(f, 9)) for f in features}) == len(features)


def test_vertex_driver_is_a_vertex(scenario, horizon):
    driver = make_driver("vertex")
    driver.reset(np.random.default_rng(1), scenario, scenario.o0, horizon)
    W = episode_set(scenario, horizon, scenario.o0)
    w = driver.plan.ravel()
    active = W.P[W.q - W.P @ w < 1e-7]
    assert np.linalg.matrix_rank(active) == W.dim
    assert W.contains(w, tol=0.0)


# ----------------------------------------------------------------------------- idm
def test_idm_driver_calls_highway_env(scenario, horizon, monkeypatch):
    from highway_env.vehicle.behavior import IDMVehicle

    calls = []
    original = IDMVehicle.acceleration

    def spy(self, ego_vehicle, front_vehicle=None, rear_vehicle=None):
        value = original(self, ego_vehicle=ego_vehicle, front_vehicle=front_vehicle, rear_vehicle=rear_vehicle)
        front = None if front_vehicle is None else float(front_vehicle.position[0])
        calls.append((ego_vehicle, front_vehicle, value, front))
        return value

    monkeypatch.setattr(IDMVehicle, "acceleration", spy)
    driver = make_driver("idm")
    inputs, states = roll_driver(scenario, horizon, driver, seed=0, randomize=False)
    assert len(calls) == 2 * EPISODE
    assert all(isinstance(c[0], IDMVehicle) for c in calls)
    # the follower's front vehicle is the ego, at the ego's position; the leader drives freely
    assert all(c[1] is None for c in calls[0::2]) and all(c[1] is not None for c in calls[1::2])
    assert calls[1][3] == scenario.x0[0]
    # the applied input is the viable input closest to the IDM one (L1), by a separate LP
    idm = np.array([[calls[2 * t][2], calls[2 * t + 1][2]] for t in range(EPISODE)])
    for t in range(0, EPISODE, 3):
        W = episode_set(scenario, horizon - t, states[t], t0=t)
        n = W.dim
        # variables (w, s): minimise s1 + s2 with s >= |w[:2] - idm[t]|
        E = np.zeros((2, n + 2))
        E[:, :2], E[:, n:] = np.eye(2), -np.eye(2)
        F = E.copy()
        F[:, :2] = -np.eye(2)
        A = np.vstack([np.hstack([W.P, np.zeros((W.P.shape[0], 2))]), E, F])
        b = np.concatenate([W.q, idm[t], -idm[t]])
        res = linprog(np.r_[np.zeros(n), 1.0, 1.0], A_ub=A, b_ub=b, bounds=(None, None), method="highs")
        assert res.status == 0
        assert np.abs(inputs[t] - idm[t]).sum() == pytest.approx(res.fun, abs=1e-4), t
    leader_free = np.abs(inputs[:, 0] - idm[:, 0]) < 1e-6
    assert leader_free.any()  # where the leader's IDM acceleration is viable, it is applied unchanged
    assert_admissible(scenario, inputs, states)


def test_idm_projection_of_wild_accelerations(scenario, horizon, monkeypatch):
    from highway_env.vehicle.behavior import IDMVehicle

    monkeypatch.setattr(
        IDMVehicle, "acceleration", lambda self, ego_vehicle, front_vehicle=None, rear_vehicle=None: 50.0
    )
    inputs, states = roll_driver(scenario, horizon, make_driver("idm"), seed=1, randomize=False)
    assert_admissible(scenario, inputs, states)


# ----------------------------------------------------------------------------- adversarial
def test_adversarial_driver_minimises_the_next_margin(scenario, horizon):
    rng = np.random.default_rng(5)
    driver = make_driver("adversarial")
    o, x = np.array(scenario.o0), np.array(scenario.x0)
    driver.reset(rng, scenario, o, horizon)
    for t in range(12):
        u = rng.uniform(-6.0, 4.0, size=1)
        v = driver.act(t, o, x, u)
        x_next = scenario.A @ x + scenario.B @ u
        o_next = scenario.T @ o + scenario.S @ v
        achieved = float(np.min(scenario.g - scenario.F @ x_next - scenario.G @ o_next))
        # independent worst case: min over viable v of the smallest margin, one LP per row
        W = episode_set(scenario, horizon - t, o, t0=t)
        worst = np.inf
        for r in range(scenario.n_rows):
            d = np.zeros(W.dim)
            d[:2] = scenario.G[r] @ scenario.S
            res = linprog(-d, A_ub=W.P, b_ub=W.q, bounds=(None, None), method="highs")
            margin_r = scenario.g[r] - scenario.F[r] @ x_next - scenario.G[r] @ (scenario.T @ o) + res.fun
            worst = min(worst, margin_r)
        assert achieved == pytest.approx(worst, abs=1e-4), t
        o, x = o_next, x_next


# ----------------------------------------------------------------------------- construction and randomness
def test_make_driver_errors():
    with pytest.raises(ValidationError) as excinfo:
        make_driver("human")
    assert excinfo.value.field == "driver"
    with pytest.raises(ConfigError) as excinfo:
        make_driver("uniform", burnin=3)
    assert excinfo.value.field == "driver_options.burnin"
    with pytest.raises(ConfigError) as excinfo:
        make_driver("vertex", margin=0.1)
    assert excinfo.value.field == "driver_options.margin"
    with pytest.raises(ValidationError):
        make_driver("uniform", burn_in=-1)
    with pytest.raises(ValidationError):
        make_driver("idm", leader_target_speed=0.0)
    assert make_driver("uniform", burn_in=10).options.burn_in == 10


@pytest.mark.parametrize("name", ["uniform", "vertex"])
def test_randomness_comes_from_the_generator_only(scenario, horizon, name):
    plans = []
    for global_seed in (0, 1):
        np.random.seed(global_seed)  # the global generator must not matter
        driver = make_driver(name)
        driver.reset(np.random.default_rng(42), scenario, scenario.o0, horizon)
        plans.append(driver.plan.copy())
    assert np.array_equal(plans[0], plans[1])
    driver.reset(np.random.default_rng(43), scenario, scenario.o0, horizon)
    assert not np.array_equal(driver.plan, plans[0])


def test_empty_admissible_set_is_reported(scenario, horizon):
    o = np.array([0.0, 12.0, -20.0, 12.0])  # in O(0), but the follower cannot stop before -13 m
    W = episode_set(scenario, horizon, o)
    assert Polytope(W.P, W.q).is_empty()
    for name in ("uniform", "vertex", "idm"):
        with pytest.raises(ValidationError) as excinfo:
            make_driver(name).reset(np.random.default_rng(0), scenario, o, horizon)
        assert excinfo.value.field == "o0"


@pytest.mark.parametrize("failure", ["no answer", "an answer just outside W"])
def test_a_reactive_driver_whose_lps_fail_follows_its_last_plan_inside_the_sets(scenario, horizon, failure):
    """When the driver's LPs give no point of ``W_rem`` (none, or one that breaks a row by 1e-3), it
    applies the continuation of its last solution for as many steps as they keep failing: the inputs
    are that plan's, step by step, and the humans stay in ``V`` and ``O(t)`` (checked here)."""
    driver = make_driver("adversarial")
    real = driver._choose
    plans = []

    def kept(W, *args):  # noqa: ANN001, ANN202  (the real LP, its point kept)
        w = real(W, *args)
        plans.append(w)
        return w

    def none(W, *args):  # noqa: ANN001, ANN202
        return None

    def outside(W, *args):  # noqa: ANN001, ANN202  (the LP's point, moved 1e-3 beyond its tightest row)
        w = real(W, *args)
        row = int(np.argmax(W.P @ w - W.q))
        return w + W.P[row] * (W.q[row] - W.P[row] @ w + 1e-3) / float(W.P[row] @ W.P[row])

    def before_step(t: int) -> None:  # from step 3 on the LPs fail
        driver._choose = kept if t < 3 else none if failure == "no answer" else outside  # type: ignore[method-assign]

    inputs, states = roll_driver(scenario, horizon, driver, 0, False, before_step=before_step)
    m_o = scenario.m_o
    last = plans[-1]  # the plan of step 2: the steps after it follow it
    for i, t in enumerate(range(3, EPISODE)):
        np.testing.assert_array_equal(inputs[t], np.clip(last[(i + 1) * m_o : (i + 2) * m_o], *_v_box(scenario)))
    assert_admissible(scenario, inputs, states)


def _v_box(scenario):
    box = scenario.V.bounding_box()
    return np.asarray(box[0], float), np.asarray(box[1], float)


@pytest.mark.parametrize("excess, kept", [(1e-9, True), (2e-9, False)])
def test_a_reactive_driver_keeps_a_choice_within_the_lps_tolerance_and_not_beyond(
    scenario, horizon, monkeypatch, excess, kept
):
    """A choice that breaks a row of ``W_rem`` by at most 1e-9 (HiGHS's tolerance) is applied; one that
    breaks it by more is replaced by the continuation of the last plan.  The set here is
    ``{w : w <= 0}``, so the excess is exact."""
    from types import SimpleNamespace

    import dfmpc.envs.drivers as drivers

    driver = make_driver("adversarial")
    driver.reset(np.random.default_rng(0), scenario, np.array(scenario.o0), horizon)
    tail, m_o = driver._tail.copy(), scenario.m_o
    box = SimpleNamespace(P=np.eye(tail.size), q=np.zeros(tail.size), dim=tail.size, m_o=m_o)
    monkeypatch.setattr(drivers, "admissible_set", lambda *args, **kw: box)
    monkeypatch.setattr(driver, "_choose", lambda *args: np.full(tail.size, excess))
    v = driver.act(0, np.array(scenario.o0), np.array(scenario.x0), np.zeros(1))
    expected = np.full(m_o, excess) if kept else tail[:m_o]
    np.testing.assert_array_equal(v, np.clip(expected, *_v_box(scenario)))


class _FakeSumo:
    """SUMO's API as the sumo driver uses it, for two humans that follow a fixed acceleration schedule:
    every ``simulationStep`` moves them on by one step of it (counted)."""

    def __init__(self, schedule: np.ndarray, dt: float) -> None:
        self.schedule, self.dt, self.steps = schedule, dt, 0
        self.speed: dict[str, float] = {}
        self.vehicle = self

    def moveTo(self, vid, lane, pos):  # noqa: ANN001, ANN201, N802
        pass

    def setPreviousSpeed(self, vid, speed):  # noqa: ANN001, ANN201, N802
        self.speed[vid] = float(speed)

    def setSpeed(self, vid, speed):  # noqa: ANN001, ANN201, N802
        self.speed[vid] = float(speed)

    def setStop(self, *args, **kw):  # noqa: ANN002, ANN003, ANN201, N802
        pass

    def getSpeed(self, vid):  # noqa: ANN001, ANN201, N802
        return self.speed[vid]

    def simulationStep(self):  # noqa: ANN201, N802
        for i, vid in enumerate(("leader", "follower")):
            self.speed[vid] += self.dt * float(self.schedule[self.steps, i])
        self.steps += 1


def test_the_projected_sumo_driver_steps_sumo_once_per_step_and_applies_that_steps_accelerations(scenario, horizon):
    """``driver_options.project``: at every step the sumo driver advances SUMO once (here a stand-in
    whose humans follow a schedule of small accelerations) and applies that step's accelerations,
    which are viable here, never those of an earlier step; the humans stay in ``V`` and ``O(t)``."""
    from dfmpc.envs.drivers import ReactiveDriver

    schedule = np.array([[0.2, -0.1], [-0.3, 0.2], [0.1, -0.25], [-0.15, 0.05]])
    driver = make_driver("sumo", project=True, red_light=False)
    o, x = np.array(scenario.o0, float), np.array(scenario.x0, float)
    ReactiveDriver.reset(driver, np.random.default_rng(0), scenario, o, horizon)  # no SUMO process
    driver._conn, driver._dt, driver._offset = _FakeSumo(schedule, float(scenario.dt)), float(scenario.dt), 5000.0
    inputs, states = [], [o]
    for t in range(len(schedule)):
        v = driver.act(t, o, x, np.zeros(1))
        assert driver._conn.steps == t + 1
        np.testing.assert_allclose(v, schedule[t], rtol=0, atol=1e-7)
        x = scenario.A @ x
        o = scenario.T @ o + scenario.S @ v
        inputs.append(v)
        states.append(o)
    assert_admissible(scenario, inputs, states)


@pytest.mark.parametrize("name", ["uniform", "vertex", "paper-A"])
def test_a_planned_driver_has_no_plan_before_its_first_reset(scenario, horizon, name):
    """Before the first reset a planned driver knows no inputs (``plan`` and ``future_inputs`` are
    ``None``); after it, the plan covers the planning steps and ``future_inputs`` is its window."""
    driver = make_driver(name)
    assert driver.plan is None and driver.future_inputs(0, scenario.N) is None
    driver.reset(np.random.default_rng(0), scenario, np.array(scenario.o0), horizon)
    assert driver.plan.shape == (horizon, scenario.m_o)
    np.testing.assert_array_equal(driver.future_inputs(2, scenario.N), driver.plan[2 : 2 + scenario.N].ravel())
