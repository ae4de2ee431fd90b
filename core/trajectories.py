"""Whole-episode environment trajectories that stay inside the prediction sets.

The controller's guarantees rest on the standing assumption ``v(t) in V`` and ``o(t) in O(t)``
(paper, section 2.1).  A trajectory that satisfies it must stay *viable*: a vehicle that drives
fast early may be unable to reach the target region at ``t = N``.  Planning over the whole
episode with the admissible-set machinery handles this exactly: the episode set

    W_ep = { (v_0, ..., v_{H-1}) : v_t in V, o_t in O(t) for t = 1..H }

(:func:`episode_set`) is the set of all viable trajectories, and every sampler here returns a
point of it.  This module serves the environment's human drivers (:mod:`dfmpc.envs.drivers`),
the benchmarks and the tests, so that all of them draw from the same distributions:

* :func:`random_trajectory` / :func:`sample_admissible`: approximately uniform on ``W_ep``;
* :func:`vertex_trajectory`: a random vertex of ``W_ep``;
* :func:`paper_environment`: the extreme environments A and B of docs/scenario.md.

The set math the samplers need is public here too: :func:`chebyshev_center`,
:func:`analytic_center`, :func:`pull_inside` and :func:`lp_over`, with a per-scenario cache
(:func:`scenario_cache`) of the admissible-set builders and of results that are costly to
recompute.  numpy and scipy only.
"""

from __future__ import annotations

import weakref
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.linalg import cholesky, solve_triangular
from scipy.optimize import linprog

from .errors import EmptySetError, ValidationError
from .events import event_inputs
from .polytope import lp_max
from .prediction import AbsoluteTimeSets, AdmissibleSet, AdmissibleSetBuilder, least_distance_point
from .scenario import Scenario

#: Chebyshev radius below which an admissible set is treated as having no interior [m/s^2].
MIN_RADIUS = 1e-9

#: Default number of hit-and-run steps of :func:`sample_admissible` (the ``uniform`` driver's).
UNIFORM_BURN_IN = 100


def planning_steps(scenario: Scenario, episode_steps: int) -> int:
    """Steps a driver plans: the episode plus one horizon, so every prediction made during the
    episode concerns planned (admissible) states."""
    return int(episode_steps) + scenario.N


# ----------------------------------------------------------------------------- per-scenario cache
class ScenarioCache:
    """Per-scenario caches: admissible-set builders, per-scenario results and a few per-state ones.

    One instance per :class:`Scenario`, kept in a :class:`weakref.WeakKeyDictionary`
    (:func:`scenario_cache`), so a cache dies with its scenario.  A cache keyed by
    ``id(scenario)`` would hand a new scenario that reuses a dead one's id the stale matrices of
    the dead one, and would never shrink.  Results that depend on an initial state live in a
    small LRU (:attr:`MAX_ENTRIES`), so randomized initial states can neither grow it without
    bound nor evict the per-scenario results.  Cached values must not refer to the scenario
    itself (the entry would then never die).
    """

    #: Size of the LRU of per-state results.
    MAX_ENTRIES = 32

    def __init__(self) -> None:
        #: ``steps -> builder`` of the episode sets (their matrices depend on the windows only).
        self.builders: dict[int, AdmissibleSetBuilder] = {}
        self.fixed: dict[tuple[Any, ...], Any] = {}
        self.recent: OrderedDict[tuple[Any, ...], Any] = OrderedDict()

    def memo(self, key: tuple[Any, ...], compute: Callable[[], Any], per_state: bool = True) -> Any:
        """``compute()``, cached under ``key``: in the LRU when ``per_state``, for good otherwise."""
        if not per_state:
            if key not in self.fixed:
                self.fixed[key] = compute()
            return self.fixed[key]
        if key in self.recent:
            self.recent.move_to_end(key)
            return self.recent[key]
        value = compute()
        self.recent[key] = value
        if len(self.recent) > self.MAX_ENTRIES:
            self.recent.popitem(last=False)
        return value


_CACHES: weakref.WeakKeyDictionary[Scenario, ScenarioCache] = weakref.WeakKeyDictionary()


def scenario_cache(scenario: Scenario) -> ScenarioCache:
    """The :class:`ScenarioCache` of ``scenario`` (created on first use, dropped with the scenario)."""
    cache = _CACHES.get(scenario)
    if cache is None:
        cache = ScenarioCache()
        _CACHES[scenario] = cache
    return cache


def state_key(o: np.ndarray) -> bytes:
    """Exact, hashable key of a state vector for :meth:`ScenarioCache.memo`."""
    return np.ascontiguousarray(o, dtype=float).tobytes()


# ----------------------------------------------------------------------------- the episode set
def episode_set(scenario: Scenario, steps: int, o0: np.ndarray | None = None, t0: int = 0) -> AdmissibleSet:
    """``W_rem(t0, o0)``: all admissible environment input sequences over ``steps`` steps from
    ``o0`` (default: the scenario's) at time ``t0``::

        W = { (v_t0, ..., v_{t0+steps-1}) : v_s in V, o_s in O(s) for s = t0+1..t0+steps }.

    The builder is cached per scenario and number of steps: its matrices depend on the pattern of
    windows only, ``q`` being affine in ``o0``, so a cache hit costs one matrix-vector product.
    """
    if not steps >= 1:
        raise ValidationError("steps", "an integer >= 1", steps)
    steps = int(steps)
    o0 = scenario.o0 if o0 is None else np.asarray(o0, float)
    cache = scenario_cache(scenario)
    builder = cache.builders.get(steps)
    if builder is None:
        sets = AbsoluteTimeSets(scenario.V, scenario.prediction.windows, steps)
        builder = AdmissibleSetBuilder(scenario.T, scenario.S, sets)
        cache.builders[steps] = builder
    return builder.build(int(t0), o0)


def state_functional(W: AdmissibleSet, step: int, index: int) -> np.ndarray:
    """Row vector ``c`` with ``c @ w = o_step[index] - (constant)`` (the input-dependent part)."""
    n_o = W.n_o
    return W.Sbar[step * n_o + index].copy()


# ----------------------------------------------------------------------------- set math
def _chebyshev(W: AdmissibleSet) -> tuple[np.ndarray | None, float]:
    """The LP of :meth:`dfmpc.core.polytope.Polytope.chebyshev`, without HiGHS' presolve."""
    norms = np.linalg.norm(W.P, axis=1)
    if np.any(W.q[norms == 0] < 0):
        return None, -np.inf
    rows = norms > 0
    A = np.hstack([W.P[rows], norms[rows, None]])
    c = np.zeros(W.dim + 1)
    c[-1] = -1.0
    bounds = [(None, None)] * W.dim + [(0, None)]
    res = linprog(c, A_ub=A, b_ub=W.q[rows], bounds=bounds, method="highs", options={"presolve": False})
    if res.status != 0:
        return W.chebyshev()  # the core's version decides infeasible / unbounded / errors
    return np.asarray(res.x[:-1]), float(res.x[-1])


def chebyshev_center(
    scenario: Scenario, steps: int, o0: np.ndarray | None = None, t0: int = 0
) -> tuple[np.ndarray | None, float]:
    """Chebyshev centre and radius [m/s^2] of :func:`episode_set` ``(scenario, steps, o0, t0)``.

    The largest Euclidean ball in ``W`` (the LP of :meth:`dfmpc.core.polytope.Polytope.chebyshev`,
    ``max r`` s.t. ``P w + |P_i| r <= q``, solved without HiGHS' presolve, which costs more than
    it saves here).  The radius is ``-inf`` (centre ``None``) when ``W`` is empty.  Cached per
    scenario in the LRU of per-state results; the centre is read-only.
    """
    o0 = scenario.o0 if o0 is None else np.asarray(o0, float)

    def compute() -> tuple[np.ndarray | None, float]:
        center, radius = _chebyshev(episode_set(scenario, steps, o0, t0))
        if center is not None:
            center.setflags(write=False)
        return center, radius

    key = ("chebyshev", int(steps), int(t0), state_key(o0))
    return scenario_cache(scenario).memo(key, compute)  # type: ignore[no-any-return]


def analytic_center(P: np.ndarray, q: np.ndarray, start: np.ndarray, iterations: int = 100) -> np.ndarray:
    """Maximiser of ``sum log(q - P w)`` by damped Newton steps from a strictly interior ``start``.

    The analytic centre of ``{w : P w <= q}`` (Boyd & Vandenberghe, *Convex Optimization*,
    section 8.5.3); each step is cut to stay strictly inside.
    """
    w = np.asarray(start, float).copy()
    for _ in range(iterations):
        slack = q - P @ w
        inverse = 1.0 / slack
        gradient = P.T @ inverse
        hessian = (P.T * inverse**2) @ P
        step = -np.linalg.solve(hessian, gradient)
        decrement = float(-gradient @ step)
        if decrement < 1e-8:
            break
        length = 1.0 / (1.0 + np.sqrt(decrement)) if decrement > 0.25 else 1.0
        growth = P @ step
        up = growth > 0
        if np.any(up):
            length = min(length, 0.99 * float(np.min(slack[up] / growth[up])))
        w = w + length * step
    return w


def pull_inside(P: np.ndarray, q: np.ndarray, w: np.ndarray, anchor: np.ndarray, slack: float = 0.0) -> np.ndarray:
    """The point of the segment ``[w, anchor]`` closest to ``w`` with ``q - P z >= slack`` in every row.

    ``anchor`` must satisfy the rows with more than ``slack``.  The step is computed exactly per
    row (the slack is affine along the segment), so a point that is already inside is returned
    unchanged and a vertex moves by the round-off it had, no more.
    """
    w = np.asarray(w, float)
    s_w = q - P @ w
    if np.min(s_w) >= slack:
        return w
    s_a = q - P @ anchor
    short = s_w < slack
    lam = float(np.max((slack - s_w[short]) / np.maximum(s_a[short] - s_w[short], 1e-300)))
    for _ in range(8):
        lam = min(1.0, lam)
        z = w + lam * (anchor - w)
        if np.min(q - P @ z) >= slack or lam >= 1.0:
            return z
        lam = 2.0 * lam + 1e-15
    return np.array(anchor, float)  # a copy: anchors are often cached, read-only arrays


def lp_over(
    W: AdmissibleSet,
    c: np.ndarray,
    shrink: float = 0.0,
    extra_columns: int = 0,
    extra_A: np.ndarray | None = None,
    extra_b: np.ndarray | None = None,
    extra_bounds: tuple[float | None, float | None] = (None, None),
) -> tuple[str, float, np.ndarray | None]:
    """Maximise ``c @ z`` over ``z = (w, extra)`` with ``w in W`` (state rows tightened by ``shrink``).

    The same LP as :func:`dfmpc.core.polytope.lp_max` on ``(W.P, W.q)``, written for speed: ``W``
    lies in the box of its input sets, so that box becomes variable bounds and every row the box
    already implies (the input rows of a box ``V`` and many state rows) is dropped, exactly; HiGHS'
    presolve, which costs more than it saves on these small dense LPs, is off.  When that solve
    does not report an optimum, the plain LP is tried before giving up.

    ``extra_columns`` variables (bounds ``extra_bounds``) and rows ``extra_A z <= extra_b`` can be
    appended.  Returns ``(status, value, argmax)`` like :func:`~dfmpc.core.polytope.lp_max`.
    """
    P, q = W.P, W.q
    implied = np.maximum(P * W.lower, P * W.upper).sum(axis=1) <= q
    rows, rhs = P[~implied], q[~implied] - shrink
    n = W.dim
    if extra_columns:
        rows = np.hstack([rows, np.zeros((rows.shape[0], extra_columns))])
    if extra_A is not None and extra_b is not None:
        rows, rhs = np.vstack([rows, extra_A]), np.concatenate([rhs, extra_b])
    bounds = np.empty((n + extra_columns, 2))
    bounds[:n, 0], bounds[:n, 1] = W.lower, W.upper
    bounds[n:, 0] = -np.inf if extra_bounds[0] is None else extra_bounds[0]
    bounds[n:, 1] = np.inf if extra_bounds[1] is None else extra_bounds[1]
    cost = -np.asarray(c, float)
    res = linprog(cost, A_ub=rows, b_ub=rhs, bounds=bounds, method="highs-ds", options={"presolve": False})
    if res.status != 0:
        res = linprog(cost, A_ub=rows, b_ub=rhs, bounds=bounds, method="highs")
    if res.status == 0:
        return "optimal", float(-res.fun), np.asarray(res.x)
    return ("infeasible" if res.status == 2 else "unbounded" if res.status == 3 else "error"), np.nan, None


def _interior(scenario: Scenario, steps: int, o0: np.ndarray, full: bool = False) -> np.ndarray:
    """The Chebyshev centre of ``W_ep(o0)``, or a ValidationError naming ``o0`` when ``W_ep`` is empty
    (``full``: when its Chebyshev radius is at most :data:`MIN_RADIUS`, no interior)."""
    center, radius = chebyshev_center(scenario, steps, o0)
    if center is None or not np.isfinite(radius) or radius < 0 or (full and radius <= MIN_RADIUS):
        expected = (
            "an environment state whose admissible set W_ep has an interior (uniform sampling)"
            if full
            else "an environment state from which an admissible trajectory exists (non-empty W_ep)"
        )
        raise ValidationError("o0", expected, o0, f"Chebyshev radius {radius}")
    return center


# ----------------------------------------------------------------------------- samplers
@dataclass
class HitAndRun:
    """Hit-and-run sampler of a bounded polytope ``{w : P w <= q}`` (Smith, 1984).

    From a start point strictly inside, each step picks a uniformly random direction, computes the
    chord through the current point and moves to a uniform point on it.  The chain's stationary
    distribution is uniform on the polytope; ``burn_in`` steps are run per sample.  All randomness
    comes from the generator passed in.
    """

    P: np.ndarray
    q: np.ndarray
    start: np.ndarray
    burn_in: int = 300
    shrink: float = 1e-9

    def __post_init__(self) -> None:
        self.P = np.asarray(self.P, float)
        self.q = np.asarray(self.q, float)
        self.start = np.asarray(self.start, float)

    def sample(self, rng: np.random.Generator, steps: int | None = None) -> np.ndarray:
        steps = self.burn_in if steps is None else steps
        n = self.P.shape[1]
        w = self.start.copy()
        slack = self.q - self.P @ w
        if np.min(slack) < -1e-9:
            raise EmptySetError("sampler.start", "a start point inside the polytope", float(np.min(slack)))
        slack = np.maximum(slack, 0.0)
        D = rng.standard_normal((steps, n))
        PD = D @ self.P.T  # (steps, rows): P d for every direction at once
        U = rng.random(steps)
        for s in range(steps):
            pd = PD[s]
            pos = pd > 1e-12
            neg = pd < -1e-12
            t_hi = np.min(slack[pos] / pd[pos]) if np.any(pos) else np.inf
            t_lo = np.max(slack[neg] / pd[neg]) if np.any(neg) else -np.inf
            if not (np.isfinite(t_hi) and np.isfinite(t_lo)):
                raise ValidationError("sampler", "a bounded polytope", "an unbounded direction")
            span = t_hi - t_lo
            t = t_lo + (self.shrink + (1 - 2 * self.shrink) * U[s]) * span
            w = w + t * D[s]
            slack = slack - t * pd
        return w


def _rounding(scenario: Scenario, steps: int) -> dict[str, np.ndarray]:
    """Per-scenario data of :func:`sample_admissible`, at the scenario's own ``o0`` (cached for good).

    ``a``: the analytic centre of the nominal ``W_ep``; ``R``, ``P_rounded``: ``R' R`` the
    log-barrier Hessian there and ``P R^-1``; ``J``: the derivative of the analytic centre with
    respect to ``o0`` (``q`` is affine in ``o0``), for other initial states.  Depending on the
    nominal set only, none of it depends on the episode history.
    """

    def compute() -> dict[str, np.ndarray]:
        o0 = np.asarray(scenario.o0, float)
        W = episode_set(scenario, steps, o0)
        center, radius = chebyshev_center(scenario, steps, o0)
        if center is None or not np.isfinite(radius) or radius <= MIN_RADIUS:
            raise ValidationError(
                "initial.o",
                "an environment state whose admissible set W_ep has an interior (uniform sampling)",
                o0,
                f"Chebyshev radius {radius}",
            )
        a = analytic_center(W.P, W.q, center)
        slack = W.q - W.P @ a
        hessian = (W.P.T * slack**-2.0) @ W.P
        R = cholesky(hessian, lower=False)
        P_rounded = solve_triangular(R, W.P.T, trans="T").T
        dq = np.column_stack([episode_set(scenario, steps, o0 + e).q - W.q for e in np.eye(o0.size)])
        # optimality P' (1/slack) = 0 differentiated: P' S^-2 (dq do - P da) = 0
        J = np.linalg.solve(hessian, (W.P.T * slack**-2.0) @ dq)
        out = {"a": a, "R": R, "P_rounded": P_rounded, "J": J}
        for value in out.values():
            value.setflags(write=False)
        return out

    return scenario_cache(scenario).memo(("rounding", int(steps)), compute, per_state=False)  # type: ignore[no-any-return]


def _anchor(scenario: Scenario, steps: int, o0: np.ndarray, W: AdmissibleSet) -> np.ndarray:
    """The analytic centre of ``W_ep(o0)``: exact at the scenario's ``o0``; otherwise its first-order
    prediction ``a + J (o0 - scenario.o0)``, moved towards the Chebyshev centre where needed to keep
    half of that centre's smallest slack (a few matrix products, no Newton iterations)."""
    nominal = _rounding(scenario, steps)
    delta = np.asarray(o0, float) - scenario.o0
    if not np.any(delta):
        return nominal["a"]
    center = _interior(scenario, steps, o0, full=True)
    predicted = nominal["a"] + nominal["J"] @ delta
    target = 0.5 * float(np.min(W.q - W.P @ center))
    return pull_inside(W.P, W.q, predicted, center, slack=target)


def sample_admissible(
    scenario: Scenario,
    steps: int,
    rng: np.random.Generator,
    o0: np.ndarray | None = None,
    burn_in: int = UNIFORM_BURN_IN,
) -> np.ndarray:
    """A random point of ``W_ep = episode_set(scenario, steps, o0)``, approximately uniform.

    The distribution (every draw from ``rng``, in this order):

    1. ``e``: a vertex of ``W_ep``, the LP maximiser of a standard Gaussian direction;
    2. the start ``w_0 = a + lam (e - a)``, ``lam ~ U(0, 1)``, with ``a`` the analytic centre of
       ``W_ep`` (for an ``o0`` other than the scenario's, its first-order prediction);
    3. ``burn_in`` steps of hit-and-run (Smith 1984) from ``w_0`` with Gaussian directions of
       covariance ``H^-1``, ``H`` the log-barrier Hessian at the analytic centre of the nominal
       ``W_ep`` (its Dikin ellipsoid): hit-and-run in affinely rounded coordinates, whose
       stationary distribution is uniform on ``W_ep``.

    Approximately uniform: ``W_ep`` is thin (Chebyshev radius about 0.04 m/s^2 at the paper's
    initial state) and 84-dimensional, so a chain from one fixed start does not mix in a few
    hundred steps; the random start on a centre-vertex segment is what spreads the samples over
    the whole set, and it puts somewhat more mass towards the vertices than the uniform
    distribution.  The result satisfies every row of ``W_ep`` with slack ``>= 1e-12``.

    Raises :class:`ValidationError` naming ``o0`` when ``W_ep`` has no interior (``initial.o``
    when that is so at the scenario's own initial state).
    """
    if isinstance(burn_in, bool) or not (np.isfinite(burn_in) and burn_in >= 0 and int(burn_in) == burn_in):
        raise ValidationError("burn_in", "an integer >= 0 (hit-and-run steps)", burn_in)
    o0 = np.asarray(scenario.o0 if o0 is None else o0, float)
    W = episode_set(scenario, steps, o0)
    a = _anchor(scenario, steps, o0, W)
    direction = rng.standard_normal(W.dim)
    status, _, vertex = lp_over(W, direction)
    if status != "optimal" or vertex is None:
        raise EmptySetError("W_ep", "a non-empty bounded admissible set", status)
    start = a + rng.random() * (vertex - a)
    start = pull_inside(W.P, W.q, start, a, slack=1e-12)
    w = start
    if burn_in > 0:
        nominal = _rounding(scenario, steps)
        R, P_rounded = nominal["R"], nominal["P_rounded"]
        chain = HitAndRun(P_rounded, W.q, R @ start, burn_in=int(burn_in))
        w = solve_triangular(R, chain.sample(rng))
    return pull_inside(W.P, W.q, w, a, slack=1e-12)


def random_trajectory(
    scenario: Scenario,
    rng: np.random.Generator,
    steps: int | None = None,
    o0: np.ndarray | None = None,
    burn_in: int = UNIFORM_BURN_IN,
) -> np.ndarray:
    """A random admissible input sequence over ``steps`` (default: episode + N) from ``o0``.

    Approximately uniform on the episode set: the distribution of :func:`sample_admissible`
    (a random point of a centre-vertex segment, then ``burn_in`` rounded hit-and-run steps), the
    same as the environment's ``uniform`` driver with the same generator state.
    """
    steps = planning_steps(scenario, scenario.config.episode_steps) if steps is None else steps
    if not scenario.events:
        return sample_admissible(scenario, steps, rng, o0, burn_in=burn_in)
    # events (dfmpc.core.events): the humans' inputs drawn on the scenario without them, then each
    # event's switching step uniformly from its window, as the environment draws them
    humans = scenario.without_events
    o_h = None if o0 is None else np.asarray(o0, float)[: humans.n_o]
    w = sample_admissible(humans, steps, rng, o_h, burn_in=burn_in).reshape(steps, humans.m_o)
    events = scenario.events
    return np.hstack([w, event_inputs(events, steps, [e.draw(rng) for e in events])]).ravel()


def vertex_trajectory(
    scenario: Scenario, rng: np.random.Generator, steps: int | None = None, o0: np.ndarray | None = None
) -> np.ndarray:
    """An extreme admissible trajectory: the LP maximiser of a standard Gaussian direction (a vertex of W_ep).

    Such trajectories can make later admissible sets lower-dimensional (docs/scenario.md); they are the
    degenerate test cases of the controller.  HiGHS round-off (about 1e-12) is removed by moving
    towards the Chebyshev centre just enough to satisfy every row (:func:`pull_inside`).  The
    environment's ``vertex`` driver draws exactly this.
    """
    steps = planning_steps(scenario, scenario.config.episode_steps) if steps is None else steps
    o0 = np.asarray(scenario.o0 if o0 is None else o0, float)
    W = episode_set(scenario, steps, o0)
    direction = rng.standard_normal(W.dim)
    status, _, w = lp_over(W, direction)
    if status != "optimal" or w is None:
        _interior(scenario, steps, o0)  # raises the ValidationError naming o0 when W_ep is empty
        raise EmptySetError("W_ep", "a bounded admissible set", status)
    if np.min(W.q - W.P @ w) < 0:
        w = pull_inside(W.P, W.q, w, _interior(scenario, steps, o0), slack=0.0)
    return w


def extreme_point(W: AdmissibleSet, c: np.ndarray, margin: float = 0.0, anchor: np.ndarray | None = None) -> np.ndarray:
    """Maximise ``c @ w`` over ``W``; among the maximisers (up to ``margin``) take the least-norm one.

    The second stage makes the answer unique and keeps the rest of the trajectory away from
    needless extremes.  With ``margin > 0`` the point is ``margin`` short of the optimum, which
    keeps later admissible sets full-dimensional.  The least-distance solution can violate rows
    of ``W`` by round-off (1e-12 to 1e-9); it is moved towards ``anchor`` (a point strictly inside
    ``W``, default its Chebyshev centre) just enough to satisfy every row exactly
    (:func:`pull_inside`), so the result is in ``W``.
    """
    c = np.asarray(c, float)
    status, value, x = lp_max(c, W.P, W.q)
    if status != "optimal" or x is None:
        raise EmptySetError(f"W_{W.k}", "a non-empty, bounded admissible set", status)
    P = np.vstack([W.P, -c[None, :]])
    q = np.concatenate([W.q, [-(value - margin)]])
    w = least_distance_point(P, q, field="extreme trajectory")
    if np.min(W.q - W.P @ w) < 0:
        if anchor is None:
            anchor, radius = _chebyshev(W)
            if anchor is None or not np.isfinite(radius):
                raise EmptySetError(f"W_{W.k}", "a bounded admissible set with an interior", radius)
        w = pull_inside(W.P, W.q, w, anchor, slack=0.0)
    return w


def paper_environment(
    scenario: Scenario,
    which: str,
    steps: int | None = None,
    at: int = 5,
    margin: float = 0.0,
    o0: np.ndarray | None = None,
) -> np.ndarray:
    """Input sequence of docs/scenario.md's environment ``"A"`` or ``"B"`` from ``o0`` (default: the scenario's).

    * A: the follower (vehicle 2) as far ahead as admissible at ``k = at`` (default 5);
    * B: the leader (vehicle 1) as far back as admissible at ``k = at``.

    The rest of the trajectory is the least-norm admissible continuation (see :func:`extreme_point`,
    pulled inside towards the Chebyshev centre of the episode set).  Works for platoon scenarios
    only (``o = (p_o1, v_o1, p_o2, v_o2)``).  The environment's ``paper-A`` / ``paper-B`` drivers
    replay exactly this.
    """
    if not scenario.is_platoon:
        raise ValidationError("scenario", "a platoon scenario for the paper environments", scenario.name)
    steps = planning_steps(scenario, scenario.config.episode_steps) if steps is None else int(steps)
    if not 1 <= at <= steps:
        raise ValidationError("at", f"a step in [1, {steps}] (the planning horizon)", at)
    kind = which.upper() if isinstance(which, str) else which
    if kind not in ("A", "B"):
        raise ValidationError("environment", "'A' or 'B'", which)
    o0 = np.asarray(scenario.o0 if o0 is None else o0, float)
    W = episode_set(scenario, steps, o0)
    center = _interior(scenario, steps, o0)  # raises the ValidationError naming o0 when W_ep is empty
    if kind == "A":
        c = state_functional(W, at, 2)  # maximise p_o2(at)
    else:
        c = -state_functional(W, at, 0)  # minimise p_o1(at)
    return extreme_point(W, c, margin=margin, anchor=center)
