"""Whole-episode environment trajectories that stay inside the prediction sets.

The controller's guarantees rest on the standing assumption ``v(t) in V`` and ``o(t) in O(t)``.
A trajectory that satisfies it must stay *viable*: a vehicle that drives fast early may be unable
to reach the target region at ``t = N``.  Planning over the whole episode with the admissible-set
machinery handles this exactly: the episode set

    W_ep = { (v_0, ..., v_{H-1}) : v_t in V, o_t in O(t) for t = 1..H }

(:func:`episode_set`) is the set of all viable trajectories, and every sampler here returns a
point of it.  This module serves both the environment's human drivers and the tests.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import EmptySetError, ValidationError
from .polytope import lp_max
from .prediction import AbsoluteTimeSets, AdmissibleSet, AdmissibleSetBuilder, least_distance_point
from .scenario import Scenario


def planning_steps(scenario: Scenario, episode_steps: int) -> int:
    """Steps a driver plans: the episode plus one horizon, so every prediction made during the
    episode concerns planned (admissible) states."""
    return int(episode_steps) + scenario.N


def episode_set(scenario: Scenario, steps: int, o0: np.ndarray | None = None, t0: int = 0) -> AdmissibleSet:
    """The admissible set of all environment input sequences over ``steps`` steps from ``o0`` at ``t0``."""
    if steps < 1:
        raise ValidationError("steps", "an integer >= 1", steps)
    o0 = scenario.o0 if o0 is None else np.asarray(o0, float)
    sets = AbsoluteTimeSets(scenario.V, scenario.prediction.windows, steps)
    builder = _builders.get((id(scenario), steps))
    if builder is None:
        builder = AdmissibleSetBuilder(scenario.T, scenario.S, sets)
        _builders[(id(scenario), steps)] = builder
    W = builder.build(t0, o0)
    return W


_builders: dict[tuple[int, int], AdmissibleSetBuilder] = {}


def states_of(W: AdmissibleSet, w: np.ndarray) -> np.ndarray:
    """Environment states ``(o_0, ..., o_H)`` of the input sequence ``w``."""
    return W.states(w)


def extreme_point(W: AdmissibleSet, c: np.ndarray, margin: float = 0.0) -> np.ndarray:
    """Maximise ``c @ w`` over ``W``; among the maximisers (up to ``margin``) take the least-norm one.

    The second stage makes the answer unique and keeps the rest of the trajectory away from
    needless extremes.  With ``margin > 0`` the point is ``margin`` short of the optimum, which
    keeps later admissible sets full-dimensional.
    """
    status, value, x = lp_max(np.asarray(c, float), W.P, W.q)
    if status != "optimal" or x is None:
        raise EmptySetError(f"W_{W.k}", "a non-empty, bounded admissible set", status)
    P = np.vstack([W.P, -np.asarray(c, float)[None, :]])
    q = np.concatenate([W.q, [-(value - margin)]])
    return least_distance_point(P, q, field="extreme trajectory")


def state_functional(W: AdmissibleSet, step: int, index: int) -> np.ndarray:
    """Row vector ``c`` with ``c @ w = o_step[index] - (constant)`` (the input-dependent part)."""
    n_o = W.n_o
    return W.Sbar[step * n_o + index].copy()


def paper_environment(scenario: Scenario, which: str, steps: int | None = None, at: int = 5,
                      margin: float = 0.0) -> np.ndarray:
    """Input sequence of SCENARIO.md's environment ``"A"`` or ``"B"``.

    * A: the follower (vehicle 2) as far ahead as admissible at ``k = at`` (default 5);
    * B: the leader (vehicle 1) as far back as admissible at ``k = at``.

    The rest of the trajectory is the least-norm admissible continuation (see :func:`extreme_point`).
    Works for platoon scenarios only (``o = (p_o1, v_o1, p_o2, v_o2)``).
    """
    if not scenario.is_platoon:
        raise ValidationError("scenario", "a platoon scenario for the paper environments", scenario.name)
    steps = planning_steps(scenario, scenario.config.episode_steps) if steps is None else steps
    W = episode_set(scenario, steps)
    if which.upper() == "A":
        c = state_functional(W, at, 2)  # maximise p_o2(at)
    elif which.upper() == "B":
        c = -state_functional(W, at, 0)  # minimise p_o1(at)
    else:
        raise ValidationError("environment", "'A' or 'B'", which)
    return extreme_point(W, c, margin=margin)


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


def uniform_sampler(W: AdmissibleSet, burn_in: int = 300) -> HitAndRun:
    """A hit-and-run sampler of ``W`` started at its Chebyshev centre."""
    center, radius = W.chebyshev()
    if center is None or not np.isfinite(radius):
        raise EmptySetError(f"W_{W.k}", "a bounded admissible set with an interior", radius)
    return HitAndRun(W.P, W.q, center, burn_in=burn_in)


def random_trajectory(scenario: Scenario, rng: np.random.Generator, steps: int | None = None,
                      o0: np.ndarray | None = None, burn_in: int = 300) -> np.ndarray:
    """A random admissible input sequence over ``steps`` (hit-and-run, uniform in the limit)."""
    steps = planning_steps(scenario, scenario.config.episode_steps) if steps is None else steps
    W = episode_set(scenario, steps, o0)
    return uniform_sampler(W, burn_in).sample(rng)


def vertex_trajectory(scenario: Scenario, rng: np.random.Generator, steps: int | None = None,
                      o0: np.ndarray | None = None) -> np.ndarray:
    """An extreme admissible trajectory: the LP maximiser of a random direction (a vertex of W_ep).

    Such trajectories can make later admissible sets lower-dimensional (SCENARIO.md); they are the
    degenerate test cases of the controller.
    """
    steps = planning_steps(scenario, scenario.config.episode_steps) if steps is None else steps
    W = episode_set(scenario, steps, o0)
    c = rng.standard_normal(W.dim)
    status, _, x = lp_max(c, W.P, W.q)
    if status != "optimal" or x is None:
        raise EmptySetError("W_episode", "a non-empty bounded set", status)
    return x
