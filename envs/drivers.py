"""Human drivers of the platoon: environment inputs that satisfy the paper's standing assumption.

The controller's guarantees (paper, section 2.1, eqs. (v_tube), (outer_tube) and the admissible
trajectories (O_pred)) rest on the environment obeying its prediction sets: ``v(t) in V`` and
``o(t) in O(t)`` for every ``t``.  Section 4 fills the environment with two human-driven vehicles;
this module decides what those humans do.  Every driver here produces inputs inside ``V`` and
states inside ``O(t)`` for the whole episode, including the target region from ``t = N`` on.

Viability is handled exactly with the admissible-set machinery of :mod:`dfmpc.core.prediction`
and :mod:`dfmpc.core.trajectories` (the episode sets, their cache and the samplers): a driver must
keep the *remaining* admissible set non-empty, so it works over the whole planning
horizon ``H = episode + N`` (:func:`dfmpc.core.trajectories.planning_steps`)::

    W_rem(t, o_t) = { (v_t, ..., v_{H-1}) : v_s in V, o_s in O(s) for s = t+1..H }.

* **Planned drivers** (``uniform``, ``paper-A``, ``paper-B``, ``vertex``) pick one point of
  ``W_ep = W_rem(0, o_0)`` at reset and replay it; ``future_inputs`` reveals the plan.
* **Reactive drivers** (``idm``, ``adversarial``) choose ``v_t`` at every step among the *viable*
  inputs, the projection of ``W_rem(t, o_t)`` on its first input, with one LP per choice.

All randomness comes from the generator passed to :meth:`Driver.reset` (the environment's
``np_random``).  Units: positions [m], speeds [m/s], accelerations [m/s^2], time [steps of dt s].
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from dfmpc.core.errors import ValidationError
from dfmpc.core.prediction import AdmissibleSet
from dfmpc.core.scenario import Scenario
from dfmpc.core.trajectories import (
    UNIFORM_BURN_IN,
    chebyshev_center,
    episode_set,
    lp_over,
    paper_environment,
    sample_admissible,
    scenario_cache,
    state_key,
    vertex_trajectory,
)

__all__ = [
    "AdversarialDriver",
    "Driver",
    "IDMDriver",
    "PaperADriver",
    "PaperBDriver",
    "UniformDriver",
    "VertexDriver",
    "admissible_set",
    "closest_viable",
]

# ----------------------------------------------------------------------------- set math (from the core)
#: ``W_rem(t0, o)`` of the module docstring: the core's episode set (builders cached per scenario).
admissible_set = episode_set
# The core's per-scenario cache (``scenario_cache``, imported above) also keeps the environment's set
# boxes; the environment imports it and ``chebyshev_center`` from this module.


def _box_of(scenario: Scenario) -> tuple[np.ndarray, np.ndarray] | None:
    """``(lower, upper)`` when ``V`` is an axis-aligned box (then inputs can be clipped exactly)."""

    def compute() -> tuple[np.ndarray, np.ndarray] | None:
        V = scenario.V
        if V.dim > 10:
            return None
        lower, upper = V.bounding_box()
        if not (np.all(np.isfinite(lower)) and np.all(np.isfinite(upper))):
            return None
        # V always lies in its bounding box; it equals it when every corner of the box is in V
        corners = np.array(np.meshgrid(*zip(lower, upper))).reshape(V.dim, -1).T
        if all(V.contains(c, tol=1e-12) for c in corners):
            return lower, upper
        return None

    return scenario_cache(scenario).memo(("V-box",), compute, per_state=False)  # type: ignore[no-any-return]


# ----------------------------------------------------------------------------- base classes
@dataclass(frozen=True)
class NoOptions:
    """A driver without options."""


class Driver:
    """A model of the human drivers: produces the environment input ``v_t`` [m/s^2] at every step.

    Subclasses set :attr:`name`, :attr:`Options` (a frozen dataclass of keyword options) and
    implement :meth:`reset` and :meth:`act`.  ``act`` is called after the ego's action of the
    same step is known, so a driver can react to it.
    """

    name: ClassVar[str] = ""
    Options: ClassVar[type] = NoOptions
    #: True when the whole input sequence is fixed at reset (``future_inputs`` is available).
    planned: ClassVar[bool] = False

    def __init__(self, options: Any = None) -> None:
        self.options = self.Options() if options is None else options
        self.scenario: Scenario | None = None
        self.steps = 0
        self.o0: np.ndarray | None = None

    def reset(self, rng: np.random.Generator, scenario: Scenario, o0: np.ndarray, steps: int) -> None:
        """Start an episode from ``o0`` at ``t = 0``; inputs must stay admissible for ``steps`` steps.

        The environment passes ``steps = planning_steps(scenario, episode_steps)`` (episode + N).
        Raises :class:`ValidationError` (field ``o0``) when no admissible trajectory starts at ``o0``.
        """
        self.scenario = scenario
        self.steps = int(steps)
        self.o0 = np.asarray(o0, float).copy()

    def act(self, t: int, o: np.ndarray, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Environment input ``v_t`` for time ``t``, state ``o_t``, ego state ``x_t`` and ego input ``u_t``."""
        raise NotImplementedError

    def initial_state(
        self, rng: np.random.Generator, scenario: Scenario, episode_steps: int
    ) -> tuple[np.ndarray, np.ndarray] | None:
        """The episode's initial ``(x0, o0)`` when the driver fixes it (a recording), else ``None``
        (the environment chooses).  The environment calls it at every reset, before :meth:`reset`."""
        return None

    def close(self) -> None:
        """Release what the driver holds (a simulator connection); the environment's ``close()`` calls it."""

    @property
    def plan(self) -> np.ndarray | None:
        """The planned inputs ``(v_0, ..., v_{H-1})``, shape ``(H, m_o)``, or ``None`` (reactive)."""
        return None

    def future_inputs(self, k: int, N: int) -> np.ndarray | None:
        """The true inputs ``v(k), ..., v(k+N-1)`` flattened to shape ``(N m_o,)``, or ``None``."""
        plan = self.plan
        if plan is None:
            return None
        if not (0 <= k and k + N <= plan.shape[0]):
            raise ValidationError(
                "k", f"a time index in [0, {plan.shape[0] - N}] (the plan covers {plan.shape[0]} steps)", k
            )
        return plan[k : k + N].ravel().copy()

    def _check_time(self, t: int) -> None:
        if self.scenario is None:
            raise RuntimeError(f"driver {self.name!r}: call reset() before act()")
        if not (0 <= t < self.steps):
            raise ValidationError("t", f"a time index in [0, {self.steps - 1}]", t)

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.options})"


class PlannedDriver(Driver):
    """A driver that draws one admissible trajectory ``w in W_ep`` at reset and replays it."""

    planned = True

    def __init__(self, options: Any = None) -> None:
        super().__init__(options)
        self._plan: np.ndarray | None = None

    def reset(self, rng: np.random.Generator, scenario: Scenario, o0: np.ndarray, steps: int) -> None:
        super().reset(rng, scenario, o0, steps)
        assert self.o0 is not None
        W = admissible_set(scenario, self.steps, self.o0)
        w = self._draw(rng, W)
        plan = np.asarray(w, float).reshape(self.steps, scenario.m_o)
        plan.setflags(write=False)
        self._plan = plan

    def _draw(self, rng: np.random.Generator, W: AdmissibleSet) -> np.ndarray:
        raise NotImplementedError

    def act(self, t: int, o: np.ndarray, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        self._check_time(t)
        assert self._plan is not None
        return self._plan[t].copy()

    @property
    def plan(self) -> np.ndarray | None:
        return self._plan


# ----------------------------------------------------------------------------- planned drivers
@dataclass(frozen=True)
class UniformOptions:
    """Options of the ``uniform`` driver."""

    burn_in: int = UNIFORM_BURN_IN  # hit-and-run steps per episode after the random start

    def __post_init__(self) -> None:
        if self.burn_in < 0:
            raise ValidationError("driver_options.burn_in", "an integer >= 0", self.burn_in)


class UniformDriver(PlannedDriver):
    """Random admissible trajectories spread over the whole admissible set ``W_ep``.

    The draw of :func:`dfmpc.core.trajectories.sample_admissible` (all draws from the
    environment's generator), approximately uniform on ``W_ep``:

    1. ``e``: a vertex of ``W_ep``, the LP maximiser of a standard Gaussian direction;
    2. start ``w_0 = a + lam (e - a)`` with ``lam ~ U(0, 1)`` and ``a`` the analytic centre of ``W_ep``
       (for an initial state other than the scenario's, its first-order prediction);
    3. ``burn_in`` steps of hit-and-run (Smith 1984) from ``w_0``, with Gaussian directions of
       covariance ``H^-1``, ``H`` the Hessian of the log-barrier at the analytic centre of the
       nominal ``W_ep`` (its Dikin ellipsoid).  This is hit-and-run in affinely rounded
       coordinates, so its stationary distribution is uniform on ``W_ep``.

    ``W_ep`` is thin (its Chebyshev radius is about 0.04 m/s^2 at the paper's initial state) and
    84-dimensional, so a chain from one fixed start does not mix in a few hundred steps and
    stays near its start; the random start along a centre-vertex segment is what spreads the
    samples.  The result is not exactly uniform: it puts somewhat more mass towards the vertices
    than the uniform distribution (see docs/environment.md for the measured spread).
    """

    name = "uniform"
    Options = UniformOptions

    def _draw(self, rng: np.random.Generator, W: AdmissibleSet) -> np.ndarray:
        assert self.scenario is not None and self.o0 is not None
        return sample_admissible(self.scenario, self.steps, rng, self.o0, burn_in=self.options.burn_in)


@dataclass(frozen=True)
class PaperOptions:
    """Options of the ``paper-A`` and ``paper-B`` drivers."""

    at: int = 5  # the step k at which the extreme is taken [steps]
    margin: float = 0.0  # stop this far short of the extreme (keeps later sets full-dimensional)

    def __post_init__(self) -> None:
        if self.at < 1:
            raise ValidationError("driver_options.at", "an integer >= 1", self.at)
        if not (np.isfinite(self.margin) and self.margin >= 0):
            raise ValidationError("driver_options.margin", "a finite number >= 0", self.margin)


class _PaperDriver(PlannedDriver):
    """The environments A and B of docs/scenario.md (:func:`dfmpc.core.trajectories.paper_environment`).

    The rest of the trajectory is the least-norm continuation; plans are cached per scenario and
    initial state, since they involve no randomness.
    """

    Options = PaperOptions
    which = ""

    def _draw(self, rng: np.random.Generator, W: AdmissibleSet) -> np.ndarray:
        assert self.scenario is not None and self.o0 is not None
        scenario, steps, options, o0 = self.scenario, self.steps, self.options, self.o0
        if not scenario.is_platoon:
            raise ValidationError("driver", "a platoon scenario for the paper environments", scenario.name)
        if options.at > steps:
            raise ValidationError("driver_options.at", f"a step <= {steps} (the planning horizon)", options.at)

        def compute() -> np.ndarray:
            w = paper_environment(scenario, self.which, steps=steps, at=options.at, margin=options.margin, o0=o0)
            w.setflags(write=False)
            return w

        key = ("paper", self.which, steps, options.at, options.margin, state_key(o0))
        return scenario_cache(scenario).memo(key, compute)  # type: ignore[no-any-return]


class PaperADriver(_PaperDriver):
    """Environment A: the follower as far ahead as admissible at ``k = at`` (default 5)."""

    name = "paper-A"
    which = "A"


class PaperBDriver(_PaperDriver):
    """Environment B: the leader as far back as admissible at ``k = at`` (default 5)."""

    name = "paper-B"
    which = "B"


class VertexDriver(PlannedDriver):
    """An extreme admissible trajectory: the LP maximiser over ``W_ep`` of a standard Gaussian direction.

    The draw of :func:`dfmpc.core.trajectories.vertex_trajectory` (a vertex of ``W_ep``).
    Such trajectories can make the admissible sets of later steps lower-dimensional, the
    degenerate case a controller must survive (docs/scenario.md).  HiGHS round-off (about 1e-12) is
    removed by moving towards the Chebyshev centre just enough to satisfy every row.
    """

    name = "vertex"

    def _draw(self, rng: np.random.Generator, W: AdmissibleSet) -> np.ndarray:
        assert self.scenario is not None and self.o0 is not None
        return vertex_trajectory(self.scenario, rng, self.steps, self.o0)


# ----------------------------------------------------------------------------- reactive drivers
class ReactiveDriver(Driver):
    """A driver that picks ``v_t`` among the viable inputs at every step (one or a few LPs).

    The viable inputs at ``(t, o_t)`` are the first inputs of ``W_rem(t, o_t)``.  Each LP is solved
    with the state rows of ``W_rem`` tightened by the option ``shrink`` (1e-6), so that HiGHS'
    tolerances never put a state outside ``O(t)``; inputs are clipped to ``V`` exactly.  The tail
    of each solution is kept as a fallback plan: it is viable for the next step by construction,
    whatever the solver reports then.
    """

    def __init__(self, options: Any = None) -> None:
        super().__init__(options)
        self._tail: np.ndarray | None = None
        self._V_box: tuple[np.ndarray, np.ndarray] | None = None

    def reset(self, rng: np.random.Generator, scenario: Scenario, o0: np.ndarray, steps: int) -> None:
        super().reset(rng, scenario, o0, steps)
        assert self.o0 is not None
        center, radius = chebyshev_center(scenario, self.steps, self.o0)
        if center is None or not np.isfinite(radius) or radius < 0:
            raise ValidationError(
                "o0",
                "an environment state from which an admissible trajectory exists (non-empty W_ep)",
                self.o0,
                f"Chebyshev radius {radius}",
            )
        self._tail = np.asarray(center, float).copy()
        self._V_box = _box_of(scenario)

    def act(self, t: int, o: np.ndarray, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        self._check_time(t)
        assert self.scenario is not None and self._tail is not None
        m_o = self.scenario.m_o
        W = admissible_set(self.scenario, self.steps - t, o, t0=t)
        w = None
        for shrink in (self.options.shrink, 0.0):
            w = self._choose(W, shrink, t, np.asarray(o, float), np.asarray(x, float), np.atleast_1d(u))
            if w is not None:
                break
        if w is None or w.shape[0] != W.dim or np.min(W.q - W.P @ w) < -1e-9:
            w = self._tail  # the previous solution's continuation: viable by construction
            if w.shape[0] != W.dim:
                raise RuntimeError(f"driver {self.name!r}: no viable input at t = {t} (steps must follow each other)")
        v = np.array(w[:m_o], float)
        if self._V_box is not None:
            v = np.clip(v, *self._V_box)
        self._tail = np.asarray(w[m_o:], float).copy()
        return v

    def _choose(
        self, W: AdmissibleSet, shrink: float, t: int, o: np.ndarray, x: np.ndarray, u: np.ndarray
    ) -> np.ndarray | None:
        """A point of ``W`` (state rows tightened by ``shrink``) whose first input is the choice, or ``None``."""
        raise NotImplementedError


@dataclass(frozen=True)
class IDMOptions:
    """Options of the ``idm`` driver (highway-env's Intelligent Driver Model)."""

    leader_target_speed: float = 10.0  # [m/s]
    follower_target_speed: float = 10.0  # [m/s]
    shrink: float = 1e-6  # LP rows tightened by this much (numerical safety) [row units]

    def __post_init__(self) -> None:
        for name in ("leader_target_speed", "follower_target_speed"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValidationError(f"driver_options.{name}", "a positive speed [m/s]", value)
        if not (np.isfinite(self.shrink) and 0 <= self.shrink <= 1e-3):
            raise ValidationError("driver_options.shrink", "a number in [0, 1e-3]", self.shrink)


class IDMDriver(ReactiveDriver):
    """The human-driven cars follow highway-env's IDM, projected onto the viable accelerations.

    At each step, real highway-env vehicles are placed on a straight one-lane road at the current
    positions and speeds: an :class:`highway_env.vehicle.behavior.IDMVehicle` for every human of the
    scenario's lane (the platoon's leader and follower) and a plain
    :class:`highway_env.vehicle.kinematics.Vehicle` for every automated car.
    ``IDMVehicle.acceleration`` gives each human's desired acceleration behind the car ahead of it
    (free road for the first; a car of the next lane follows the leader it may cut in behind).
    Humans with no automated car ahead of them (the platoon's leader) aim at ``leader_target_speed``,
    the others at ``follower_target_speed``.  The applied input is
    the viable input closest to them in the L1 norm (one LP over ``W_rem``), so the trajectory
    stays admissible to the end of the planning horizon.
    """

    name = "idm"
    Options = IDMOptions

    def __init__(self, options: Any = None) -> None:
        super().__init__(options)
        self._road: Any = None
        self.last_idm_acceleration: np.ndarray | None = None

    def reset(self, rng: np.random.Generator, scenario: Scenario, o0: np.ndarray, steps: int) -> None:
        if scenario.lane is None:
            raise ValidationError(
                "scenario", "a platoon or lane scenario for the idm driver (it places cars on a road)", scenario.name
            )
        super().reset(rng, scenario, o0, steps)
        self._build_road(rng)
        self.last_idm_acceleration = None

    def _build_road(self, rng: np.random.Generator | None = None) -> None:
        from highway_env.road.road import Road, RoadNetwork
        from highway_env.vehicle.behavior import IDMVehicle
        from highway_env.vehicle.kinematics import Vehicle

        assert self.scenario is not None and self.scenario.lane is not None
        speed_limit = 2.0 * max(self.options.leader_target_speed, self.options.follower_target_speed)
        network = RoadNetwork.straight_road_network(lanes=1, start=-1e5, length=2e5, speed_limit=speed_limit)
        # highway-env's own generator is never drawn from here; it is seeded from the episode's anyway
        seed = 0 if rng is None else int(rng.integers(2**31))
        road = Road(network=network, np_random=np.random.RandomState(seed), record_history=False)
        cars = []
        for i, v in enumerate(self.scenario.lane.vehicles):
            if v.role == "automated":
                cars.append(Vehicle(road, [0.0, 0.0], speed=0.0))
                continue
            leads = not self.scenario.lane.behind_automated(i)
            target = self.options.leader_target_speed if leads else self.options.follower_target_speed
            cars.append(IDMVehicle(road, [0.0, 0.0], speed=0.0, target_speed=target, enable_lane_change=False))
        road.vehicles = list(reversed(cars))
        self._road = (road, cars)

    def idm_accelerations(self, o: np.ndarray, x: np.ndarray) -> np.ndarray:
        """IDM accelerations [m/s^2] of the humans, front to back (the platoon's ``(a_o1, a_o2)``), not
        projected."""
        if self._road is None:
            if self.scenario is None:
                raise RuntimeError("driver 'idm': call reset() before act()")
            self._build_road()  # after unpickling
        assert self.scenario is not None and self.scenario.lane is not None
        lane = self.scenario.lane
        _, cars = self._road
        for car, position, speed in zip(cars, lane.positions(x, o), lane.speeds(x, o)):
            car.position[0] = float(position)
            car.speed = float(speed)
        out = []
        for i, v in enumerate(lane.vehicles):
            if v.role == "human":
                ahead = lane.ahead(i)  # a car of the next lane follows the leader it may cut in behind
                front = cars[ahead] if ahead is not None else None
                rear = cars[i + 1] if i + 1 < len(cars) else None
                out.append(cars[i].acceleration(ego_vehicle=cars[i], front_vehicle=front, rear_vehicle=rear))
        return np.nan_to_num(np.array(out, float), nan=0.0, posinf=1e3, neginf=-1e3)

    def _choose(
        self, W: AdmissibleSet, shrink: float, t: int, o: np.ndarray, x: np.ndarray, u: np.ndarray
    ) -> np.ndarray | None:
        target = self.idm_accelerations(o, x)
        self.last_idm_acceleration = target
        return closest_viable(W, target, shrink)


def closest_viable(W: AdmissibleSet, target: np.ndarray, shrink: float) -> np.ndarray | None:
    """The point of ``W`` (state rows tightened by ``shrink``) whose first input is closest to
    ``target`` in the L1 norm (one LP), or ``None`` when the LP fails."""
    n, m = W.dim, W.m_o
    # minimise sum(s) with s >= |w[:m] - target| : variables (w, s)
    first = np.zeros((m, n + m))
    first[:, :m] = np.eye(m)
    first[:, n:] = -np.eye(m)
    second = first.copy()
    second[:, :m] = -np.eye(m)
    c = np.concatenate([np.zeros(n), -np.ones(m)])
    status, _, z = lp_over(
        W,
        c,
        shrink,
        extra_columns=m,
        extra_A=np.vstack([first, second]),
        extra_b=np.concatenate([target, -target]),
        extra_bounds=(0.0, None),
    )
    if status != "optimal" or z is None:
        return None
    return z[:n]


@dataclass(frozen=True)
class AdversarialOptions:
    """Options of the ``adversarial`` driver."""

    shrink: float = 1e-6  # LP rows tightened by this much (numerical safety) [row units]

    def __post_init__(self) -> None:
        if not (np.isfinite(self.shrink) and 0 <= self.shrink <= 1e-3):
            raise ValidationError("driver_options.shrink", "a number in [0, 1e-3]", self.shrink)


class AdversarialDriver(ReactiveDriver):
    """At each step, the viable input that minimises the ego's smallest constraint margin at the next step.

    The margin of row ``r`` at ``t + 1`` is ``g_r - F_r x_{t+1} - G_r T o_t - (G_r S) v_t`` with
    ``x_{t+1} = A x_t + B u_t`` known (the adversary sees the ego's action).  Its minimum over the
    viable inputs is ``c_r - |G_r S| max u_r . v_t`` with ``u_r`` the unit direction of ``G_r S``:
    one LP per distinct direction (two for the platoon: the leader braking and the follower
    accelerating), exact.  Among the minimisers, the smallest margin of the other directions is
    minimised next (lexicographic, one more LP at most), so both humans are adversarial.
    """

    name = "adversarial"
    Options = AdversarialOptions

    def reset(self, rng: np.random.Generator, scenario: Scenario, o0: np.ndarray, steps: int) -> None:
        super().reset(rng, scenario, o0, steps)
        D = scenario.G @ scenario.S  # effect of v_t on every row at t + 1
        norms = np.linalg.norm(D, axis=1)
        directions: list[np.ndarray] = []
        group = np.full(D.shape[0], -1)
        for r in np.flatnonzero(norms > 1e-12):
            unit = D[r] / norms[r]
            for j, known in enumerate(directions):
                if np.allclose(unit, known, atol=1e-12):
                    group[r] = j
                    break
            else:
                directions.append(unit)
                group[r] = len(directions) - 1
        self._directions = directions
        self._group = group
        self._norms = norms
        self.last_margins: np.ndarray | None = None

    def _choose(
        self, W: AdmissibleSet, shrink: float, t: int, o: np.ndarray, x: np.ndarray, u: np.ndarray
    ) -> np.ndarray | None:
        s = self.scenario
        assert s is not None
        x_next = s.A @ x + s.B @ u
        constant = s.g - s.F @ x_next - s.G @ (s.T @ o)
        if not self._directions:
            status, _, w = lp_over(W, np.zeros(W.dim), shrink)
            return w if status == "optimal" else None
        first_stage = self._first_stage(W, shrink)
        if first_stage is None:
            return None
        solutions, best = first_stage
        first = self._record_margins(constant, best)
        if len(self._directions) == 1:
            return solutions[first]
        return self._second_stage(W, shrink, constant, solutions, best, first)

    @staticmethod
    def _objective(W: AdmissibleSet, unit: np.ndarray) -> np.ndarray:
        """The LP objective over ``w`` of the direction ``unit``: ``unit . v_0``."""
        c = np.zeros(W.dim)
        c[: W.m_o] = unit
        return c

    def _first_stage(self, W: AdmissibleSet, shrink: float) -> tuple[list[np.ndarray], list[float]] | None:
        """For every direction, the ``w`` that maximises it over ``W`` and the maximum (``None`` if an LP fails)."""
        solutions: list[np.ndarray] = []
        best: list[float] = []
        for unit in self._directions:
            status, value, w = lp_over(W, self._objective(W, unit), shrink)
            if status != "optimal" or w is None:
                return None
            solutions.append(w)
            best.append(value)
        return solutions, best

    def _record_margins(self, constant: np.ndarray, best: list[float]) -> int:
        """Store the lowest next-step margin of every row in ``last_margins``; the direction of the row
        with the smallest."""
        rows = np.flatnonzero(self._group >= 0)
        lowest = constant[rows] - self._norms[rows] * np.array([best[j] for j in self._group[rows]])
        margins = constant.copy()
        margins[rows] = lowest
        self.last_margins = margins
        return int(self._group[rows[np.argmin(lowest)]])

    def _second_stage(
        self,
        W: AdmissibleSet,
        shrink: float,
        constant: np.ndarray,
        solutions: list[np.ndarray],
        best: list[float],
        first: int,
    ) -> np.ndarray:
        """Lexicographic second stage: with direction ``first`` kept at its maximum, the ``w`` that
        minimises the smallest margin of the other directions (the first stage's maximiser of
        ``first`` when no other LP solves)."""
        tol = 1e-9 * (1.0 + abs(best[first]))
        chosen = solutions[first]
        keep = self._objective(W, self._directions[first])
        worst_value = np.inf
        result = chosen
        others = [j for j in range(len(self._directions)) if j != first]
        for j in others:
            if keep @ solutions[j] >= best[first] - tol:
                value, candidate = best[j], solutions[j]  # already optimal for both stages
            elif self._objective(W, self._directions[j]) @ chosen >= best[j] - tol:
                value, candidate = best[j], chosen
            else:
                status, value, solution = lp_over(
                    W,
                    self._objective(W, self._directions[j]),
                    shrink,
                    extra_A=-keep[None, :],
                    extra_b=np.array([-(best[first] - tol)]),
                )
                if status != "optimal" or solution is None:
                    continue
                candidate = solution
            in_group = self._group == j
            margin = float(np.min(constant[in_group] - self._norms[in_group] * value))
            if margin < worst_value:
                worst_value, result = margin, candidate
        return result
