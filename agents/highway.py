"""The shield on highway-env's ``highway-v0``: :class:`HighwayAdapter` says the env's state in a platoon
scenario's terms, :func:`highway_config` configures the env to match it.

**What is modelled.**  The ego (highway-env's controlled vehicle) keeps its lane and controls its
acceleration only (``ContinuousAction`` with ``longitudinal=True, lateral=False``).  The environment
``o = (p_L, v_L, p_F, v_F)`` is the nearest vehicle ahead (leader ``L``) and behind (follower ``F``) in
the ego's lane (``road.neighbour_vehicles``), highway-env's ``IDMVehicle`` objects, which follow IDM
and change lanes with MOBIL.  Positions are the cars' centres along the road (all highway-env cars are
5 m long, so a centre gap is a bumper-to-bumper gap plus 5 m), relative to a frame that starts at the
ego's position and moves at ``v_f``, the ego's initial speed less ``frame_lag``; speeds are relative
to ``v_f``.  So the ego's ``x = (p - p_0 - v_f k dt, v - v_f)`` and its target ``x = 0`` is to drive
a little slower than it started, where a car that left at that speed would be.  The lag keeps the
traffic ahead of that target: highway-env's IDM cars slow down behind the cars ahead of them, and a
leader that drifts back onto the ego's target leaves the target region of ``O(t)`` (docs/highway.md
measures how often).

**Matching the model.**  highway-env's ``Vehicle.step`` is the Euler update ``p+ = p + dt v``,
``v+ = v + dt a``: the scenario says ``discretization: euler``, and :func:`highway_config` runs one
simulation step per policy step of the scenario's ``dt`` and maps the action ``[-1, 1]`` onto ``U``
(``acceleration_range``), so the ego's next state is the model's exactly.  :class:`HighwayAdapter`
refuses an env configured otherwise, naming the config key.

**Missing neighbours.**  Where the lane has no vehicle ahead (behind), a virtual one stands still in
the frame ``far`` metres ahead (behind) of the frame's origin: a car that keeps its speed, inside
``V`` and ``O(t)``.  When a real car takes its place it is a jump of ``o``, as is a cut-in.

**The assumption, measured.**  After every step the adapter compares the new ``o`` with the model:
the humans' implied accelerations ``(v+ - v) / dt`` must lie in ``V``, their positions must follow
``p+ = p + dt v`` (a lane change moves a car across lanes, so the vehicle ahead or behind is then
another one: a *neighbour change*), and ``o(k+1)`` must lie in ``O(k+1)``.  The largest excess is
``info["assumption_violation"]`` (as for SUMO's drivers); highway-env's lateral controllers move
cars by round-off amounts (``speed dt (1 - cos(heading))``), so position residuals below
:data:`RESIDUAL_TOL` are not counted.

The adapter reports the platoon env's safety signals in the step's ``info`` (``cost``,
``constraint_violation``, ``margins``, ``assumption_violation`` with its ``_v``, ``_o`` and
``_position`` parts, ``stage_cost``, ``x``, ``o``, ``k``, ``u``, ``v``) and ``crashed`` (highway-env's
collision) and ``neighbour_change``, and counts them in its :class:`~dfmpc.envs.statistics.SafetyTally`.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np

from ..core.errors import ValidationError
from ..core.scenario import Scenario, load_scenario
from ..envs.signals import assumption_distance
from ..envs.statistics import SafetyTally

__all__ = ["HighwayAdapter", "HighwaySignals", "RESIDUAL_TOL", "highway_config", "idm_input"]

#: Position residuals of the humans' model below this are highway-env's lateral round-off [m].
RESIDUAL_TOL = 1e-3
#: The built-in scenario for highway-v0 (configs/scenarios/highway.yaml).
SCENARIO = "highway"


def _scenario(scenario: str | Scenario) -> Scenario:
    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    plat = sc.config.platoon if sc.is_platoon else None
    if plat is None or plat.red_light or plat.discretization != "euler":
        raise ValidationError(
            "scenario",
            "a platoon scenario with red_light: false and discretization: euler (highway-env's update)",
            sc.name,
        )
    return sc


def highway_config(scenario: str | Scenario = SCENARIO, **overrides: Any) -> dict[str, Any]:
    """highway-env's config for ``gym.make("highway-v0", config=...)`` that matches the scenario:
    longitudinal ``ContinuousAction`` onto ``U``, one simulation step per policy step of ``dt``, and an
    episode of the scenario's ``episode_steps``; 3 lanes and 20 other vehicles (highway-env's defaults
    are 4 and 50, five times slower here).  ``overrides`` replace top-level keys."""
    sc = _scenario(scenario)
    lo, hi = (float(v[0]) for v in sc.U.bounding_box())
    hz = 1.0 / sc.dt
    config: dict[str, Any] = {
        "action": {
            "type": "ContinuousAction",
            "longitudinal": True,
            "lateral": False,
            "acceleration_range": [lo, hi],
            "clip": True,
        },
        "simulation_frequency": hz,
        "policy_frequency": hz,
        "duration": sc.config.episode_steps * sc.dt,
        "lanes_count": 3,
        "vehicles_count": 20,
        "offscreen_rendering": True,
    }
    config.update(overrides)
    return config


class HighwayAdapter:
    """highway-env's ``highway-v0`` as a :class:`~dfmpc.agents.adapters.StateAdapter` (module docstring).

    ``env`` is a highway-env environment configured by :func:`highway_config` (checked); ``scenario``
    a platoon scenario with ``discretization: euler`` and no red light (default: the built-in
    ``highway``, whose sets were fitted to highway-env's IDM, docs/highway.md); ``far`` where a missing
    leader (follower) stands, ahead of (behind) the frame's origin [m]; ``frame_lag`` how much slower
    than the ego's initial speed the frame moves [m/s].
    """

    def __init__(
        self, env: gym.Env, scenario: str | Scenario = SCENARIO, far: float = 100.0, frame_lag: float = 5.0
    ) -> None:
        self.env: Any = env.unwrapped
        self._scenario = _scenario(scenario)
        for name, value, low in (("far", far, 0.0), ("frame_lag", frame_lag, -math.inf)):
            if isinstance(value, bool) or not (
                isinstance(value, (int, float)) and math.isfinite(value) and value > low
            ):
                raise ValidationError(name, "a finite number" + (" > 0 [m]" if low == 0 else " [m/s]"), value)
        self.far = float(far)
        self.frame_lag = float(frame_lag)
        base: Any = self.env
        self._check_config(base.config)
        lo, hi = (float(v[0]) for v in self._scenario.U.bounding_box())
        self._lo, self._hi = lo, hi
        self._tally = SafetyTally()
        self._k = 0
        self._p0 = self._vf = 0.0
        self._virtual = {"front": np.array([self.far, 0.0]), "rear": np.array([-self.far, 0.0])}
        self._ids: tuple[int | None, int | None] = (None, None)
        self._o = np.zeros(4)
        self._x = np.zeros(2)
        #: the ego's speed at the episode's start [m/s] (the IDM ego's target speed, :func:`idm_input`)
        self.start_speed = 0.0

    def _check_config(self, config: dict[str, Any]) -> None:
        sc = self._scenario
        lo, hi = (float(v[0]) for v in sc.U.bounding_box())
        want = highway_config(sc)
        action = config.get("action", {})
        for key in ("type", "longitudinal", "lateral"):
            if action.get(key) != want["action"][key]:
                raise ValidationError(f"config.action.{key}", want["action"][key], action.get(key))
        got = action.get("acceleration_range")
        if got is None or not np.allclose(np.asarray(got, float), [lo, hi], rtol=0, atol=1e-12):
            raise ValidationError("config.action.acceleration_range", f"U of the scenario, [{lo}, {hi}]", got)
        for key in ("simulation_frequency", "policy_frequency"):
            if not math.isclose(float(config.get(key, 0)), 1.0 / sc.dt, rel_tol=1e-12):
                raise ValidationError(f"config.{key}", f"1 / dt = {1.0 / sc.dt:g} [Hz]", config.get(key))

    # ------------------------------------------------------------------ StateAdapter
    @property
    def scenario(self) -> Scenario:
        return self._scenario

    @property
    def tally(self) -> SafetyTally:
        return self._tally

    @property
    def initial_range(self) -> tuple[np.ndarray, np.ndarray]:
        """The scenario's own start only: highway-env's starts vary, and a start elsewhere is solved."""
        start = np.concatenate([self._scenario.x0, self._scenario.o0])
        return start.copy(), start.copy()

    def action_to_physical(self, action: Any) -> np.ndarray:
        a = np.clip(np.asarray(action, float).reshape(-1), -1.0, 1.0)
        return np.asarray(self._lo + (a + 1.0) * (self._hi - self._lo) / 2.0, float)  # highway-env's lmap

    def physical_to_action(self, u: Any, exact: bool = False) -> np.ndarray:
        a = -1.0 + (np.asarray(u, float).reshape(-1) - self._lo) * 2.0 / (self._hi - self._lo)
        return a if exact else a.astype(np.float32)

    @property
    def last_input(self) -> np.ndarray:
        """The acceleration of the action that the env received last [m/s^2] (a crash's braking,
        which highway-env substitutes, is physics, not a changed action)."""
        return self.action_to_physical(self.env.action_type.last_action)

    @property
    def state(self) -> tuple[np.ndarray, np.ndarray, int]:
        return self._ego(), self._observe()[0], self._k

    def _ego(self) -> np.ndarray:
        """The ego's ``x`` in the frame (without the neighbour search of :meth:`_observe`)."""
        ego = self.env.vehicle
        return np.array([ego.position[0] - self._p0 - self._vf * self._k * self._scenario.dt, _speed(ego) - self._vf])

    def _observe(self) -> tuple[np.ndarray, tuple[int | None, int | None]]:
        ego = self.env.vehicle
        front, rear = self.env.road.neighbour_vehicles(ego, ego.lane_index)
        shift = self._p0 + self._vf * self._k * self._scenario.dt
        parts = []
        for car, side in ((front, "front"), (rear, "rear")):
            parts.append(
                self._virtual[side] if car is None else np.array([car.position[0] - shift, _speed(car) - self._vf])
            )
        ids = (None if front is None else id(front), None if rear is None else id(rear))
        return np.concatenate(parts), ids

    def on_reset(self, info: dict[str, Any]) -> None:
        ego = self.env.vehicle
        self._p0 = float(ego.position[0])
        self._vf = float(_speed(ego)) - self.frame_lag
        self.start_speed = float(_speed(ego))
        self._k = 0
        self._tally = SafetyTally()
        self._o, self._ids = self._observe()
        self._x = self._ego()

    def on_step(self, info: dict[str, Any], reward: float, terminated: bool) -> None:
        """The safety signals of the step just taken, in ``info`` and in the tally (module docstring)."""
        sc, dt = self._scenario, self._scenario.dt
        x, o, k = self._x, self._o, self._k
        u = self.last_input
        self._k += 1
        o_next, ids = self._observe()
        x_next = self._ego()
        v = (o_next[[1, 3]] - o[[1, 3]]) / dt
        residual = float(np.max(np.abs(o_next[[0, 2]] - o[[0, 2]] - dt * o[[1, 3]])))
        v_out, o_out = assumption_distance(sc, k, o, v, o_next)
        p_out = residual if residual > RESIDUAL_TOL else 0.0
        margins = sc.g - sc.F @ x_next - sc.G @ o_next
        violation = float(max(0.0, -float(np.min(margins))))
        info.update(
            {
                "x": x_next.copy(),
                "o": o_next.copy(),
                "k": self._k,
                "u": u.copy(),
                "v": v,
                "margins": margins,
                "cost": 1.0 if violation > 0.0 else 0.0,
                "constraint_violation": violation,
                "assumption_violation": max(v_out, o_out, p_out),
                "assumption_violation_v": v_out,
                "assumption_violation_o": o_out,
                "assumption_violation_position": p_out,
                "neighbour_change": ids != self._ids,
                "crashed": bool(self.env.vehicle.crashed),
                "stage_cost": sc.stage_cost(x, u),
            }
        )
        self._tally.add_step(info, reward)
        self._x, self._o, self._ids = x_next, o_next, ids


def _speed(vehicle: Any) -> float:
    """The speed along the road [m/s] (highway-v0's road runs along x)."""
    return float(vehicle.speed * math.cos(vehicle.heading))


def idm_input(adapter: HighwayAdapter, target_speed: float | None = None) -> np.ndarray:
    """highway-env's IDM acceleration for the ego behind its lane's leader (``IDMVehicle.acceleration``
    with the parameters of highway-env's other cars), clipped onto ``U`` [m/s^2]; the target speed
    defaults to the ego's speed at the episode's start (as highway-env's own IDM cars keep theirs)."""
    from highway_env.vehicle.behavior import IDMVehicle

    env = adapter.env
    ego = env.vehicle
    front, rear = env.road.neighbour_vehicles(ego, ego.lane_index)
    target = adapter.start_speed if target_speed is None else float(target_speed)
    driver = IDMVehicle(env.road, ego.position, ego.heading, ego.speed, target_speed=target)
    driver.lane_index, driver.lane = ego.lane_index, ego.lane
    a = float(driver.acceleration(ego_vehicle=driver, front_vehicle=front, rear_vehicle=rear))
    return np.array([min(max(a, adapter._lo), adapter._hi)])


class HighwaySignals(gym.Wrapper):
    """highway-v0 without a shield but with the adapter's safety signals in every step's ``info`` and
    its tally (for an unshielded ego: highway-env's IDM, a random or a trained policy); ``adapter``
    is a factory ``env -> HighwayAdapter`` (default: the built-in scenario)."""

    def __init__(self, env: gym.Env, adapter: Any = None) -> None:
        super().__init__(env)
        self.adapter: HighwayAdapter = (adapter or HighwayAdapter)(env)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, options=options)
        self.adapter.on_reset(info)
        return obs, info

    def step(self, action: Any) -> tuple[Any, Any, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.adapter.on_step(info, float(reward), bool(terminated))
        return obs, reward, terminated, truncated, info
