"""Gymnasium environment ``dfmpc/Platoon-v0``: the paper's platoon approaching a red light.

Implements the simulation example of the paper (section 4, "Simulation example") as an
environment: an ego vehicle (double integrator, ``x = (p_x, v_x)``, ``u = a_x``) between a
human-driven leader (vehicle 1) and follower (vehicle 2), ``o = (p_o1, v_o1, p_o2, v_o2)``,
``v = (a_o1, a_o2)``, with the state constraints ``F x + G o <= g`` of the paper.  The human
drivers (:mod:`dfmpc.envs.drivers`) keep the standing assumption ``v(t) in V``, ``o(t) in O(t)``.

The environment uses the set math of :mod:`dfmpc.core` only; controllers run outside it.

## Arguments
``gym.make("dfmpc/Platoon-v0", driver="idm", render_mode="rgb_array", **overrides)``:
``scenario`` (a built-in name, a YAML path, a mapping, a ``ScenarioConfig`` or a
``Scenario``), ``driver``, ``render_mode`` (``"rgb_array"`` or ``"human"``), the fields of
:class:`PlatoonEnvConfig`, dotted scenario keys ``"scenario.<key>"`` (for example
``**{"scenario.platoon.tau": 2.0}``) or ``scenario_overrides={...}``.

## For controllers
``env.unwrapped.scenario``, ``state`` (``(x, o, k)``), ``driver``, ``future_inputs(k)``
(the true planned ``v(k..k+N-1)`` flattened, ``None`` for reactive drivers),
``action_to_physical`` and ``physical_to_action``, ``trajectory()``.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from dfmpc.core.errors import ValidationError
from dfmpc.core.scenario import Scenario, ScenarioConfig
from dfmpc.core.threads import single_threaded_blas
from dfmpc.core.trajectories import planning_steps
from gymnasium import spaces

from .construction import (
    MIN_INITIAL_RADIUS,
    PlatoonEnvConfig,
    episode_start,
    initial_range,
    input_box,
    make_config,
    make_scenario,
    observation_bounds,
    observation_vector,
    require_vehicles,
    set_boxes,
    warn_short_time_limit,
)
from .drivers import Driver
from .events import EventSchedule
from .registry import make_driver
from .rewards import SAFETY_TERMS, StepData, resolve_reward
from .signals import REWARD_TERMS, assumption_distance, clip_action, safety_terms, step_info, trajectory_of
from .statistics import SafetyTally

__all__ = ["CONSTRAINT_NAMES", "MIN_INITIAL_RADIUS", "REWARD_TERMS", "PlatoonEnv", "PlatoonEnvConfig", "set_boxes"]

#: Names of the six constraint rows of the paper's ``F x + G o <= g`` (platoon scenarios).
CONSTRAINT_NAMES = ("leader_gap", "follower_gap", "max_speed", "min_speed", "leader_ttc", "follower_ttc")


class PlatoonEnv(gym.Env[np.ndarray, np.ndarray]):
    """The paper's platoon: keep the ego between two human-driven cars and bring it to the red light.

    ## Description
    Three vehicles drive in one lane towards a red light at ``p = 0``: a human-driven leader
    (vehicle 1), the controlled ego, and a human-driven follower (vehicle 2), all double
    integrators with ``dt = 1 s`` simulated exactly.  The ego must keep 6 m to both neighbours,
    a time-to-collision gap (tau = 1.5 s), and ``-0.05 <= v_x <= 12`` (paper, section 4, and
    docs/scenario.md).  The goal is the origin ``x = (0, 0)``.  The humans follow a driver model
    (``driver``) whose inputs stay in the prediction sets ``V`` and states in ``O(t)``.

    ## Action Space
    ``Box(-1, 1, (1,), float32)``, the normalized ego acceleration, mapped affinely onto
    ``U = [-6, 4]`` m/s^2: ``u = -1 + 5 a``, so ``a = -1`` is full braking, ``a = 1`` full
    throttle and ``a = 0`` is -1 m/s^2.  Out-of-range actions are clipped
    (``info["action_clipped"]``); NaN or inf raise ``ValueError``.  The applied physical
    acceleration is ``info["u"]``.  ``action_to_physical`` and ``physical_to_action`` convert.

    ## Observation Space
    ``Box(low, high, (7,), float32)``: ``(x, o, k)`` in physical units.  The bounds are finite
    and contain every reachable observation: the ego's reachable range under any ``u in U``
    from the initial range over the episode, and the humans' range under ``V`` within the
    bounding boxes of the sets ``O(t)``.  Default ("paper", 30 steps):

    | Num | Observation                    | Min     | Max    | Unit  |
    |-----|--------------------------------|---------|--------|-------|
    | 0   | ego position ``p_x``           | -2552   | 2012   | m     |
    | 1   | ego speed ``v_x``              | -173    | 129    | m/s   |
    | 2   | leader position ``p_o1``       | -47.5   | 325.5  | m     |
    | 3   | leader speed ``v_o1``          | 0       | 12     | m/s   |
    | 4   | follower position ``p_o2``     | -91.5   | 58     | m     |
    | 5   | follower speed ``v_o2``        | 0       | 12     | m/s   |
    | 6   | time index ``k``               | 0       | 30     | steps |

    (rounded; ``observation_space.low/high`` are exact, padded by 1e-3 for float32; positions along
    the lane, the red light at 0; from the initial range below, also when it is not randomized.)  The
    humans' ranges hold while they keep the standing assumption; a driver that leaves the sets
    (``sumo``, ``replay``) gets its observation clipped into the box, and
    ``info["observation_clipped"]`` says by how much (the exact state is ``env.unwrapped.state``).

    ## Rewards
    ``r_k = sum of info["reward_terms"]``: by default ``stage_cost = -stage_cost_scale * l(x_k, u_k)``
    (``l = x'Qx + u'Ru`` at the step's state and input, weight 1e-3) and the safety terms at the new
    state, ``violation = -violation_weight * constraint_violation``, ``unsafe = -unsafe_weight * cost``,
    ``action_clip = -clip_weight * |a - clip(a, -1, 1)|`` (weights 0).  ``reward="comfort"`` (or
    ``"crossing"``, ``"energy"``, a mapping ``{term: weight}``) puts a task's terms (jerk, the time to
    cross a light, battery energy, ...) in place of ``stage_cost``: :mod:`dfmpc.envs.rewards`.

    ## Safety signals and info
    Every step's ``info`` holds the safety signals at the new state (``cost``: 1.0 when a row of
    ``F x + G o <= g`` is violated, as in Safety-Gymnasium; ``constraint_violation`` [m, m/s];
    ``margins``, named in :data:`CONSTRAINT_NAMES`; ``assumption_violation``: how far the humans left
    the prediction sets), the stage cost, the state and inputs, and the episode's running totals:
    :mod:`dfmpc.envs.signals` lists them all.

    ## Starting State
    The scenario's ``x(0) = (-60, 8)``, ``o(0) = (-45.5, 8, -75.5, 8)`` by default.  With
    ``randomize_initial_state=True`` every position is shifted uniformly within
    ``+-initial_position_noise`` m (default 2) and every speed within ``+-initial_speed_noise``
    m/s (default 1), rejected until ``o(0) in O(0)``, ``x(0) in X(0)`` and the admissible set
    ``W_ep`` of the humans has a Chebyshev radius of at least 1e-3.  ``reset(options={"x": ...,
    "o": ...})`` sets the state explicitly (it must lie in the same range).  A scenario's events (the
    uncertain light's green, :mod:`dfmpc.envs.events`) switch at a step drawn uniformly from their
    window at every reset, or at the step that ``event_steps={"light": 5}`` (a keyword, or a reset
    option) fixes; their indicators close ``o`` and ``info["events"]``; ``events.switch`` holds the steps.

    ## Episode End
    * Truncation after ``episode_steps`` steps (default 30 s; the registered ``max_episode_steps``).
    * Termination at a constraint violation only with ``terminate_on_violation=True`` (off by default).
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 4}  # noqa: RUF012  (Gymnasium's convention)

    def __init__(
        self,
        scenario: str | Path | Mapping[str, Any] | ScenarioConfig | Scenario = "paper",
        driver: str | None = None,
        render_mode: str | None = None,
        config: PlatoonEnvConfig | Mapping[str, Any] | None = None,
        scenario_overrides: Mapping[str, Any] | None = None,
        **overrides: Any,
    ) -> None:
        super().__init__()
        single_threaded_blas()  # results must not depend on the process's BLAS thread count
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValidationError("render_mode", f"None or one of {self.metadata['render_modes']}", render_mode)
        self.render_mode = render_mode
        self.config = make_config(config, driver, overrides)
        self.scenario = make_scenario(scenario, scenario_overrides, overrides)
        s, c = self.scenario, self.config
        self.episode_steps = int(c.episode_steps if c.episode_steps is not None else s.config.episode_steps)
        self.planning_steps = planning_steps(s, self.episode_steps)
        self.driver: Driver = make_driver(c.driver, **c.driver_options)
        require_vehicles(s, c, render_mode)
        #: the events' switching steps (a light's); the driver moves the humans of ``scenario.without_events``
        self.events = EventSchedule(s, c.event_steps)
        self._n_h = s.without_events.n_o

        # matrices as plain float64 arrays (the step is a handful of small products)
        self._A, self._B = np.array(s.A), np.array(s.B)
        self._T, self._S = np.array(s.T), np.array(s.S)
        self._F, self._G, self._g = np.array(s.F), np.array(s.G), np.array(s.g)
        self._Q, self._R = np.array(s.Q), np.array(s.R)
        self._u_low, self._u_high = input_box(self)
        self._u_mid = 0.5 * (self._u_high + self._u_low)
        self._u_half = 0.5 * (self._u_high - self._u_low)
        self._n_x, self._m, self._n_o, self._m_o = s.n_x, s.m, s.n_o, s.m_o
        self._initial_low, self._initial_high = initial_range(self)

        low, high = observation_bounds(self)
        self.observation_space = spaces.Box(low=low, high=high, dtype=np.float32)
        self._obs_low, self._obs_high = self.observation_space.low, self.observation_space.high
        self.action_space = spaces.Box(low=-1.0, high=1.0, shape=(self._m,), dtype=np.float32)

        self._x = np.array(s.x0, float)
        self._o = np.array(s.o0, float)
        self._k = 0
        #: the reward's terms on this scenario (``reward``: :mod:`dfmpc.envs.rewards`)
        self.reward = resolve_reward(c.reward, s, c.stage_cost_scale)
        self._started = False
        self._done = False
        #: the episode's safety tally (:class:`~dfmpc.envs.statistics.SafetyTally`): its steps here, and
        #: what answered them when a shield or a controller's loop adds it
        self.tally = SafetyTally()
        self._warned_limit = False
        self._history: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
        self._renderer: Any = None
        #: a second text line on rendered frames, e.g. the shield's correction (set by wrappers)
        self.render_note: tuple[str, bool] | None = None

    # ------------------------------------------------------------------ action conversion
    def action_to_physical(self, action: Any, clip: bool = True) -> np.ndarray:
        """Physical ego acceleration [m/s^2] of a normalized action (clipped to [-1, 1] by default)."""
        a = np.asarray(action, float)
        if clip:
            a = np.clip(a, -1.0, 1.0)
        return self._u_mid + self._u_half * a

    def physical_to_action(self, u: Any, exact: bool = False) -> np.ndarray:
        """Normalized action of a physical ego acceleration ``u`` [m/s^2] (inverse of the affine map),
        in float32 like the action space; ``exact=True`` keeps float64, which :meth:`step` maps back to
        ``u`` to a few ulp.  A controller's input must go through ``exact=True``: the float32 round trip
        moves it by up to about 3e-7 m/s^2, which over a few steps exceeds the 1e-6 margin that the
        robust policies keep, and the next shifted candidate (Proposition 2) is then infeasible."""
        a = (np.asarray(u, float) - self._u_mid) / self._u_half
        return a if exact else a.astype(np.float32)

    # ------------------------------------------------------------------ state for controllers
    @property
    def initial_range(self) -> tuple[np.ndarray, np.ndarray]:
        """``(low, high)``: the box of initial states ``(x, o)`` this env may start from (the
        randomized start draws from it; ``reset(options=...)`` must stay inside it) [m, m/s]."""
        return self._initial_low.copy(), self._initial_high.copy()

    @property
    def state(self) -> tuple[np.ndarray, np.ndarray, int]:
        """``(x, o, k)``: ego state, environment state and time index (physical units, copies)."""
        return self._x.copy(), self._o.copy(), int(self._k)

    @property
    def last_input(self) -> np.ndarray:
        """The input the last :meth:`step` applied [m/s^2] (after clipping onto ``U``); zeros before the
        first step.  A shield checks with it that its input reached the environment unchanged."""
        return np.array(self._history[-1][2], float) if self._history else np.zeros(self._m)

    def future_inputs(self, k: int | None = None) -> np.ndarray | None:
        """The true environment inputs ``v(k), ..., v(k+N-1)`` flattened (shape ``(N m_o,)``).

        Known only for planned drivers (``uniform``, ``paper-A``, ``paper-B``, ``vertex``);
        ``None`` for reactive ones (``idm``, ``adversarial``).  ``k`` defaults to the current step.
        """
        k = self._k if k is None else int(k)
        return self.events.join_future(self.driver.future_inputs(k, self.scenario.N), k, self.scenario.N)

    def trajectory(self) -> dict[str, np.ndarray]:
        """The episode so far: ``t`` [s], ``x`` (K+1, 2), ``o`` (K+1, 4), ``u`` (K, 1), ``v`` (K, 2)."""
        return trajectory_of(self)

    # ------------------------------------------------------------------ gymnasium API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        if not self._warned_limit:
            self._warned_limit = warn_short_time_limit(self)
        rng = self.np_random
        x0, o0 = episode_start(self, rng, options or {})  # and the driver's and the events' draws
        self._x, self._o, self._k = x0, o0, 0
        self._history_x0, self._history_o0 = x0.copy(), o0.copy()
        self._history = []
        self._started, self._done = True, False
        self._reset_totals()
        margins = self._margins()
        zeros = {**self.reward.zeros(), **dict.fromkeys(SAFETY_TERMS, 0.0)}
        info = step_info(
            self, margins, np.zeros(self._m), np.zeros(self._m_o), np.zeros(self._m, np.float32), 0.0, zeros
        )
        info["driver"] = self.driver.name
        if self.render_mode == "human":
            self.render()
        obs = self._observation()
        info["observation_clipped"] = self._clipped
        return obs, info

    def step(self, action: Any) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        if not self._started:
            raise RuntimeError("PlatoonEnv: call reset() before step()")
        if self._done:
            raise RuntimeError("PlatoonEnv: the episode has ended; call reset()")
        a_clipped, clip_amount = clip_action(action, self._m)
        u = np.clip(self._u_mid + self._u_half * a_clipped, self._u_low, self._u_high)

        x, o, k = self._x, self._o, self._k
        u_prev = self.last_input  # u_(k-1): 0 at the first step
        v = self.events.join(np.asarray(self.driver.act(k, o[: self._n_h], x, u), float), k)
        stage = float(x @ self._Q @ x + u @ self._R @ u)
        self._x = self._A @ x + self._B @ u
        self._o = self._T @ o + self._S @ v
        self._k = k + 1
        self._history.append((self._x, self._o, u, v))

        margins = self._margins()
        violation = float(max(0.0, -float(np.min(margins))))
        cost = 1.0 if violation > 0.0 else 0.0
        step = StepData(x, u, self._x, u_prev, o, self._o, k, self.scenario.dt, self.scenario)
        terms = {**self.reward.terms(step), **safety_terms(self.config, violation, cost, clip_amount)}
        reward = float(sum(terms.values()))
        v_out, o_out = assumption_distance(self.scenario, k, o, v, self._o)
        assumption = max(v_out, o_out)
        self.tally.add_step(
            {"cost": cost, "constraint_violation": violation, "assumption_violation": assumption, "stage_cost": stage},
            reward,
        )
        terminated = bool(self.config.terminate_on_violation and cost > 0)
        truncated = bool(self._k >= self.episode_steps)
        self._done = terminated or truncated
        info = step_info(self, margins, u, v, a_clipped.astype(np.float32), clip_amount, terms)
        info["stage_cost"] = stage
        info["assumption_violation"] = assumption
        info["assumption_violation_v"] = v_out
        info["assumption_violation_o"] = o_out
        if self.render_mode == "human":
            self.render()
        obs = self._observation()
        info["observation_clipped"] = self._clipped
        return obs, reward, terminated, truncated, info

    def render(self) -> np.ndarray | None:  # type: ignore[override]
        if self.render_mode is None:
            return None
        if self._renderer is None:
            from .render import PlatoonRenderer

            self._renderer = PlatoonRenderer(
                self.scenario,
                self.render_mode,
                self.config.screen_width,
                self.config.screen_height,
                fps=self.metadata["render_fps"],
            )
        return self._renderer.render(
            self._x, self._o, self._k, self._margins(), self.driver.name, note=self.render_note
        )

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        self.driver.close()
        super().close()

    # ------------------------------------------------------------------ internals
    def _margins(self) -> np.ndarray:
        return self._g - self._F @ self._x - self._G @ self._o

    def observation_of(self, x: Any, o: Any, k: int, u_prev: Any = None) -> np.ndarray:
        """The observation of the state ``(x, o, k)`` (and ``u_prev`` with ``observe_input``; ``None``:
        the last applied input): float32, clipped into ``observation_space`` (what :meth:`step` returns)."""
        return np.clip(observation_vector(self, x, o, k, u_prev), self._obs_low, self._obs_high).astype(np.float32)

    def _observation(self) -> np.ndarray:
        """``(x, o, k)`` in float32, clipped into ``observation_space`` (its bounds are reachable only
        while the humans keep the standing assumption); ``_clipped`` is how far it had to move."""
        raw = observation_vector(self, self._x, self._o, self._k)
        obs = self.observation_of(self._x, self._o, self._k)
        self._clipped = float(np.max(np.abs(obs.astype(float) - raw)) if np.any(obs != raw.astype(np.float32)) else 0.0)
        return obs

    def _reset_totals(self) -> None:
        self.tally = SafetyTally()

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        state["_renderer"] = None  # pygame surfaces do not pickle; rebuilt on the next render()
        return state
