"""Tests of the whole-episode trajectories and their set math (core/trajectories.py) and of the
picklability of the error types (core/errors.py).

Admissibility is checked independently of the episode set: states are integrated here with
``o_{t+1} = T o_t + S v_t`` and checked with ``scenario.V.contains`` and ``scenario.O(t).contains``.
Optimality and ranges are checked with separate scipy LPs; cached matrices are compared with a
freshly built :class:`AdmissibleSetBuilder`.
"""

from __future__ import annotations

import copy
import dataclasses
import gc
import multiprocessing
import pickle
import weakref
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest
from dfmpc.core import trajectories
from dfmpc.core.errors import AssumptionError, ConfigError, EmptySetError, ValidationError, as_vector
from dfmpc.core.polytope import Polytope
from dfmpc.core.prediction import AbsoluteTimeSets, AdmissibleSetBuilder
from dfmpc.core.scenario import Scenario, load_scenario
from dfmpc.core.trajectories import (
    ScenarioCache,
    analytic_center,
    chebyshev_center,
    episode_set,
    extreme_point,
    lp_over,
    paper_environment,
    planning_steps,
    pull_inside,
    random_trajectory,
    sample_admissible,
    scenario_cache,
    state_functional,
    vertex_trajectory,
)
from scipy.optimize import linprog

EPISODE = 30
#: An admissible initial environment state other than the paper's (W_ep has an interior there).
O_SHIFT = np.array([0.5, -0.2, 0.1, 0.3])


@pytest.fixture(scope="module")
def horizon(paper):
    return planning_steps(paper, EPISODE)


@pytest.fixture(scope="module")
def W(paper, horizon):
    return episode_set(paper, horizon)


def integrate(scenario, o0, w):
    """States ``o_0 .. o_H`` of the inputs ``w`` (flattened ``(H, m_o)``), integrated step by step."""
    inputs = np.asarray(w, float).reshape(-1, scenario.m_o)
    states = [np.asarray(o0, float)]
    for v in inputs:
        states.append(scenario.T @ states[-1] + scenario.S @ v)
    return inputs, np.array(states)


def assert_admissible(scenario, o0, w, tol=1e-9):
    """Every input in ``V`` and every state ``o_t`` (t >= 1) in ``O(t)``, by the polytopes themselves."""
    inputs, states = integrate(scenario, o0, w)
    for t, v in enumerate(inputs):
        assert scenario.V.contains(v, tol=tol), (t, v)
    for t in range(1, states.shape[0]):
        O = scenario.O(t)
        assert O.contains(states[t], tol=tol), (t, states[t], O.margins(states[t]))


def lp_range(W, c):
    """``(min, max)`` of ``c @ w`` over ``{P w <= q}`` with scipy directly."""
    lo = linprog(c, A_ub=W.P, b_ub=W.q, bounds=(None, None), method="highs")
    hi = linprog(-c, A_ub=W.P, b_ub=W.q, bounds=(None, None), method="highs")
    assert lo.status == 0 and hi.status == 0
    return lo.fun, -hi.fun


# ----------------------------------------------------------------------------- errors pickle and copy
ERRORS = [
    ValidationError("system.A", "a 2-D matrix", np.arange(3.0), "got 1 dimension"),
    ValidationError("steps", "an integer >= 1", 0),
    ConfigError("driver_options.burnin", "one of ['burn_in']", "burnin", "unknown key"),
    EmptySetError("W_ep", "a non-empty admissible set", "an empty set"),
    AssumptionError("Assumption 7", "the admissible set has no interior", report={"radius": 0.0}),
]


@pytest.mark.parametrize("error", ERRORS, ids=lambda e: type(e).__name__)
@pytest.mark.parametrize("how", ["pickle", "copy", "deepcopy"])
def test_errors_round_trip_with_message_and_fields(error, how):
    error.extra = "set after construction"  # any attribute survives, not only the __init__ arguments
    clone = {"pickle": lambda e: pickle.loads(pickle.dumps(e)), "copy": copy.copy, "deepcopy": copy.deepcopy}[how](
        error
    )
    assert type(clone) is type(error) and clone is not error
    assert str(clone) == str(error) and clone.args == error.args
    fields = (
        ("field", "expected", "received", "hint")
        if isinstance(error, ValidationError)
        else ("assumption", "detail", "report")
    )
    for name in (*fields, "extra"):
        a, b = getattr(error, name), getattr(clone, name)
        assert np.array_equal(a, b) if isinstance(a, np.ndarray) else a == b, name
    with pytest.raises(type(error)) as excinfo:
        raise clone
    assert isinstance(excinfo.value, ValueError)


def test_validation_error_from_a_worker_process():
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=1, mp_context=context) as pool:
        future = pool.submit(as_vector, [1.0, np.nan], "initial.o")
        with pytest.raises(ValidationError) as excinfo:
            future.result(timeout=120)
    assert excinfo.value.field == "initial.o" and "finite values" in str(excinfo.value)


# ----------------------------------------------------------------------------- the episode-set cache
def fresh_set(scenario, steps, o0=None, t0=0):
    sets = AbsoluteTimeSets(scenario.V, scenario.prediction.windows, steps)
    return AdmissibleSetBuilder(scenario.T, scenario.S, sets).build(t0, scenario.o0 if o0 is None else o0)


def test_episode_set_cache_follows_short_lived_scenarios(horizon):
    """Scenarios created and destroyed in sequence each get their own matrices, and the cache shrinks."""
    entries = len(trajectories._CACHES)
    previous = None
    for gap in (18.0, 22.0, 18.0, 24.0):
        scenario = load_scenario("paper", **{"platoon.driving.gap": gap})
        W = episode_set(scenario, horizon)
        fresh = fresh_set(scenario, horizon)
        assert np.array_equal(W.P, fresh.P) and np.array_equal(W.q, fresh.q), gap
        if previous is not None:  # a different gap: other O(t), other set
            assert W.P.shape == previous[0].shape
            assert not (np.array_equal(W.P, previous[0]) and np.array_equal(W.q, previous[1]))
        previous = (W.P.copy(), W.q.copy())
        alive = weakref.ref(scenario)
        del scenario, W, fresh
        gc.collect()
        assert alive() is None  # the cache does not keep its scenario alive
        assert len(trajectories._CACHES) == entries  # ... and forgets it


def test_episode_set_cache_with_a_reused_id(horizon):
    """A new scenario at the address (``id``) of a dead one gets its own matrices, not the dead one's."""
    A = load_scenario("paper", **{"platoon.driving.gap": 18.0})
    B_config = load_scenario("paper", **{"platoon.driving.gap": 22.0})
    fields = {f.name: getattr(B_config, f.name) for f in dataclasses.fields(Scenario)}
    W_A = episode_set(A, horizon)
    dead = id(A)
    del A
    gc.collect()
    spare, B = [], None
    for _ in range(100_000):  # CPython hands the freed memory to a new object of the same type soon
        candidate = Scenario.__new__(Scenario)
        if id(candidate) == dead:
            B = candidate
            break
        spare.append(candidate)
    del spare
    if B is None:
        pytest.skip("CPython did not reuse the dead scenario's address")
    Scenario.__init__(B, **fields)  # B: the 22 m scenario, at A's address
    W_B = episode_set(B, horizon)
    fresh = fresh_set(B, horizon)
    assert np.array_equal(W_B.P, fresh.P) and np.array_equal(W_B.q, fresh.q)
    assert not np.array_equal(W_B.q, W_A.q)


def test_episode_set_cache_hits_build_nothing(horizon, monkeypatch):
    scenario = load_scenario("paper", **{"platoon.driving.gap": 21.0})
    built = []
    original = trajectories.AbsoluteTimeSets

    def counting(*args, **kwargs):
        built.append(args)
        return original(*args, **kwargs)

    monkeypatch.setattr(trajectories, "AbsoluteTimeSets", counting)
    first = episode_set(scenario, horizon)
    o = scenario.o0 + O_SHIFT
    for t0, steps in ((0, horizon), (7, horizon), (0, horizon)):
        W = episode_set(scenario, steps, o, t0)
        fresh = fresh_set(scenario, steps, o, t0)
        assert np.array_equal(W.P, fresh.P) and np.array_equal(W.q, fresh.q)
    assert len(built) == 1  # one set of windows per scenario and number of steps
    assert np.array_equal(episode_set(scenario, horizon).q, first.q)
    with pytest.raises(ValidationError) as excinfo:
        episode_set(scenario, 0)
    assert excinfo.value.field == "steps"


def test_per_state_results_are_bounded():
    cache = ScenarioCache()
    for i in range(3 * ScenarioCache.MAX_ENTRIES):
        cache.memo(("state", i), lambda i=i: i)
    cache.memo(("fixed",), lambda: "kept", per_state=False)
    assert len(cache.recent) == ScenarioCache.MAX_ENTRIES
    assert (
        cache.memo(("state", 3 * ScenarioCache.MAX_ENTRIES - 1), lambda: "recomputed")
        == 3 * ScenarioCache.MAX_ENTRIES - 1
    )
    assert cache.memo(("fixed",), lambda: "recomputed", per_state=False) == "kept"


# ----------------------------------------------------------------------------- set math
def test_chebyshev_and_analytic_centres(paper, horizon, W):
    center, radius = chebyshev_center(paper, horizon)
    assert chebyshev_center(paper, horizon, paper.o0)[0] is center  # cached
    # the largest ball: a separate LP gives the same radius, and the ball is inside
    _, reference = Polytope(W.P, W.q).chebyshev()
    assert radius == pytest.approx(reference, rel=1e-6) and radius > 0.01
    assert np.all(W.q - W.P @ center >= radius * np.linalg.norm(W.P, axis=1) - 1e-9)
    a = analytic_center(W.P, W.q, center)
    slack = W.q - W.P @ a
    assert np.all(slack > 0)
    gradient, hessian = W.P.T @ (1.0 / slack), (W.P.T * slack**-2.0) @ W.P
    assert gradient @ np.linalg.solve(hessian, gradient) < 1e-7  # Newton decrement: the barrier's maximiser
    empty = np.array([0.0, 12.0, -20.0, 12.0])  # in O(0), but the follower cannot stop before -13 m
    assert chebyshev_center(paper, horizon, empty) == (None, -np.inf)


def test_lp_over_matches_a_plain_lp(W):
    rng = np.random.default_rng(7)
    for _ in range(5):
        c = rng.standard_normal(W.dim)
        status, value, w = lp_over(W, c)
        assert status == "optimal"
        assert value == pytest.approx(lp_range(W, c)[1], abs=1e-7) and c @ w == pytest.approx(value, abs=1e-9)
        assert W.contains(w, tol=1e-9)


def test_pull_inside_moves_only_as_far_as_needed(W, paper, horizon):
    center, _ = chebyshev_center(paper, horizon)
    inside = center + 1e-3 * np.ones(W.dim) / np.sqrt(W.dim)
    assert np.array_equal(pull_inside(W.P, W.q, inside, center), inside)
    outside = center + 10.0 * np.ones(W.dim)
    z = pull_inside(W.P, W.q, outside, center, slack=1e-9)
    assert np.min(W.q - W.P @ z) >= 1e-9
    lam = np.linalg.norm(z - outside) / np.linalg.norm(center - outside)
    assert np.min(W.q - W.P @ (outside + 0.99 * lam * (center - outside))) < 1e-9  # not much further


# ----------------------------------------------------------------------------- samplers
def test_random_trajectory_is_admissible_with_real_spread(paper, horizon, W):
    rng = np.random.default_rng(2024)
    samples = np.array([random_trajectory(paper, rng) for _ in range(200)])
    assert samples.shape == (200, horizon * paper.m_o)
    polytope = Polytope(W.P, W.q)
    for w in samples:
        assert W.contains(w, tol=0.0) and polytope.contains(w, tol=0.0)
        assert_admissible(paper, paper.o0, w)
    p_o1 = np.array([W.states(w)[5, 0] for w in samples])
    # over 200 samples: std about 3.6 m here (the range of p_o1(5) over W_ep is 33 m); the former
    # Chebyshev-start sampler (300 hit-and-run steps) stayed near the centre: std about 0.35 m
    assert p_o1.std() > 1.0
    low, high = lp_range(W, state_functional(W, 5, 0))
    assert np.ptp(p_o1) > 0.3 * (high - low)
    assert np.ptp(samples[:, 0]) > 1.5  # the leader's first acceleration covers much of V = [-2, 1]
    assert len({tuple(np.round(w, 9)) for w in samples}) == len(samples)


def test_random_trajectory_from_another_initial_state(paper, horizon):
    o0 = paper.o0 + O_SHIFT
    rng = np.random.default_rng(3)
    W = episode_set(paper, horizon, o0)
    samples = np.array([random_trajectory(paper, rng, o0=o0) for _ in range(20)])
    for w in samples:
        assert W.contains(w, tol=0.0)
        assert_admissible(paper, o0, w)
    assert np.array([W.states(w)[5, 0] for w in samples]).std() > 1.0


def test_random_trajectory_is_the_uniform_drivers_draw(paper, horizon):
    from dfmpc.envs.registry import make_driver

    driver = make_driver("uniform")
    for seed, o0 in ((0, paper.o0), (1, paper.o0 + O_SHIFT)):
        driver.reset(np.random.default_rng(seed), paper, o0, horizon)
        w = random_trajectory(paper, np.random.default_rng(seed), steps=horizon, o0=o0)
        assert np.array_equal(driver.plan.ravel(), w)
    short = random_trajectory(paper, np.random.default_rng(0), steps=EPISODE, burn_in=0)
    assert short.shape == (EPISODE * paper.m_o,)
    assert_admissible(paper, paper.o0, short)


def test_samplers_report_empty_sets(paper, horizon):
    empty = np.array([0.0, 12.0, -20.0, 12.0])
    for sample in (
        lambda: sample_admissible(paper, horizon, np.random.default_rng(0), empty),
        lambda: vertex_trajectory(paper, np.random.default_rng(0), horizon, empty),
        lambda: paper_environment(paper, "A", steps=horizon, o0=empty),
    ):
        with pytest.raises(ValidationError) as excinfo:
            sample()
        assert excinfo.value.field == "o0"
    with pytest.raises(ValidationError) as excinfo:
        sample_admissible(paper, horizon, np.random.default_rng(0), burn_in=-1)
    assert excinfo.value.field == "burn_in"


def test_vertex_trajectory_is_an_admissible_vertex(paper, horizon, W):
    w = vertex_trajectory(paper, np.random.default_rng(1))
    assert W.contains(w, tol=0.0)
    assert_admissible(paper, paper.o0, w)
    active = W.P[W.q - W.P @ w < 1e-7]
    assert np.linalg.matrix_rank(active) == W.dim


# ----------------------------------------------------------------------------- extremes and the paper environments
def test_extreme_point_is_inside_and_optimal(paper, horizon, W):
    rng = np.random.default_rng(11)
    directions = [
        state_functional(W, step, index) * sign for step in (3, 5, 12, 20) for index in (0, 2) for sign in (1, -1)
    ]
    directions += [rng.standard_normal(W.dim) for _ in range(4)]
    for c in directions:
        best = lp_range(W, c)[1]
        for margin in (0.0, 0.5):
            w = extreme_point(W, c, margin=margin)
            assert np.all(W.P @ w <= W.q), np.max(W.P @ w - W.q)  # exactly inside, no tolerance
            assert c @ w == pytest.approx(best - margin, abs=1e-6)


def test_paper_environment_default_and_explicit_o0(paper, horizon):
    for which in ("A", "B"):
        default = paper_environment(paper, which)
        assert np.array_equal(default, paper_environment(paper, which, steps=horizon, o0=paper.o0))
        assert episode_set(paper, horizon).contains(default, tol=0.0)
        assert_admissible(paper, paper.o0, default)


def test_paper_environment_from_another_initial_state(paper, horizon):
    o0 = paper.o0 + O_SHIFT
    W = episode_set(paper, horizon, o0)
    plans = {which: paper_environment(paper, which, o0=o0) for which in ("A", "B")}
    for which, index, sign in (("A", 2, 1.0), ("B", 0, -1.0)):
        w = plans[which]
        assert W.contains(w, tol=0.0)
        assert_admissible(paper, o0, w)
        _, states = integrate(paper, o0, w)
        c = sign * state_functional(W, 5, index)
        best = lp_range(W, c)[1] + sign * (W.Tbar @ o0)[5 * paper.n_o + index]  # the LP's extreme of the state
        assert sign * states[5, index] == pytest.approx(best, abs=1e-6), which
    _, states_a = integrate(paper, o0, plans["A"])
    _, states_b = integrate(paper, o0, plans["B"])
    assert states_a[5, 2] > states_b[5, 2] and states_b[5, 0] < states_a[5, 0]
    # the paper drivers replay exactly these plans
    from dfmpc.envs.registry import make_driver

    for which in ("A", "B"):
        driver = make_driver(f"paper-{which}")
        driver.reset(np.random.default_rng(0), paper, o0, horizon)
        assert np.array_equal(driver.plan.ravel(), plans[which])
    with pytest.raises(ValidationError) as excinfo:
        paper_environment(paper, "C")
    assert excinfo.value.field == "environment"
    with pytest.raises(ValidationError) as excinfo:
        paper_environment(paper, "A", at=horizon + 1)
    assert excinfo.value.field == "at"


def test_scenario_cache_is_the_drivers_cache(paper):
    from dfmpc.envs import drivers

    assert drivers.scenario_cache(paper) is scenario_cache(paper)
    assert drivers.chebyshev_center is chebyshev_center
