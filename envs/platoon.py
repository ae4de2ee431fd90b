"""Gymnasium environment ``dfmpc/Platoon-v0``: the paper's platoon approaching a red light.

Implements the simulation example of the paper (section 4, "Simulation example") as an
environment: an ego vehicle (double integrator, ``x = (p_x, v_x)``, ``u = a_x``) between a
human-driven leader (vehicle 1) and follower (vehicle 2), ``o = (p_o1, v_o1, p_o2, v_o2)``,
``v = (a_o1, a_o2)``, with the state constraints ``F x + G o <= g`` of the paper.  The human
drivers (:mod:`dfmpc.envs.drivers`) keep the standing assumption ``v(t) in V``, ``o(t) in O(t)``.

The environment uses the set math of :mod:`dfmpc.core` only; controllers run outside it.
"""

from __future__ import annotations

import dataclasses
from collections import OrderedDict
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from dfmpc.core.config import from_mapping, replace_path
from dfmpc.core.errors import ConfigError, ValidationError, as_vector
from dfmpc.core.scenario import Scenario, ScenarioConfig, load_scenario
from dfmpc.core.threads import single_threaded_blas
from dfmpc.core.trajectories import planning_steps
from gymnasium import spaces

from .drivers import Driver, chebyshev_center, scenario_cache
from .registry import DRIVERS, make_driver
from .statistics import SafetyTally

__all__ = ["CONSTRAINT_NAMES", "REWARD_TERMS", "PlatoonEnv", "PlatoonEnvConfig"]

#: Names of the six constraint rows of the paper's ``F x + G o <= g`` (platoon scenarios).
CONSTRAINT_NAMES = ("leader_gap", "follower_gap", "max_speed", "min_speed", "leader_ttc", "follower_ttc")


#: Names of the reward terms, as reported in ``info["reward_terms"]``.
REWARD_TERMS = ("stage_cost", "violation", "unsafe", "action_clip")

#: Smallest Chebyshev radius of ``W_ep`` accepted for a randomized initial state [m/s^2].
MIN_INITIAL_RADIUS = 1e-3


@dataclass(frozen=True)
class PlatoonEnvConfig:
    """Settings of :class:`PlatoonEnv`; every field is a ``gym.make`` keyword.

    Unknown keys raise :class:`~dfmpc.core.errors.ConfigError`; bad values raise
    :class:`~dfmpc.core.errors.ValidationError`.  Both name the field.
    """

    #: Episode length [steps of dt]; ``None``: the scenario's ``episode_steps`` (30 for "paper").
    episode_steps: int | None = None
    #: Human-driver model, a key of :data:`dfmpc.envs.registry.DRIVERS`.
    driver: str = "uniform"
    #: Keyword options of the driver (for example ``{"burn_in": 100}`` for ``uniform``).
    driver_options: dict[str, Any] = field(default_factory=dict)
    #: Reward term ``stage_cost = -stage_cost_scale * l(x_k, u_k)`` [1 / cost unit].
    stage_cost_scale: float = 1e-3
    #: Reward term ``violation = -violation_weight * constraint_violation`` [1 / m].
    violation_weight: float = 0.0
    #: Reward term ``unsafe = -unsafe_weight * cost`` (cost is 1 on a step with a violation).
    unsafe_weight: float = 0.0
    #: Reward term ``action_clip = -clip_weight * |a - clip(a, -1, 1)|`` (normalized action units).
    clip_weight: float = 0.0
    #: End the episode (terminated=True) at the first step that violates a constraint.
    terminate_on_violation: bool = False
    #: Draw the initial state at random around the scenario's (see ``initial_*_noise``).
    randomize_initial_state: bool = False
    #: Half-width of the initial position range of each vehicle [m].
    initial_position_noise: float = 2.0
    #: Half-width of the initial speed range of each vehicle [m/s].
    initial_speed_noise: float = 1.0
    #: Rejection-sampling attempts for a randomized initial state.
    max_initial_attempts: int = 200
    #: Rendered frame size [px].
    screen_width: int = 800
    screen_height: int = 200

    def __post_init__(self) -> None:
        if self.episode_steps is not None and self.episode_steps < 1:
            raise ValidationError("episode_steps", "an integer >= 1 (or null)", self.episode_steps)
        if self.driver not in DRIVERS:
            raise ValidationError("driver", f"one of {sorted(DRIVERS)}", self.driver)
        for name in (
            "stage_cost_scale",
            "violation_weight",
            "unsafe_weight",
            "clip_weight",
            "initial_position_noise",
            "initial_speed_noise",
        ):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ValidationError(name, "a finite number >= 0", value)
        if self.max_initial_attempts < 1:
            raise ValidationError("max_initial_attempts", "an integer >= 1", self.max_initial_attempts)
        for name in ("screen_width", "screen_height"):
            if not (16 <= getattr(self, name) <= 8192):
                raise ValidationError(name, "an integer in [16, 8192] [px]", getattr(self, name))
        object.__setattr__(self, "driver_options", dict(self.driver_options))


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

    | Num | Action                     | Min | Max | Unit                         |
    |-----|----------------------------|-----|-----|------------------------------|
    | 0   | normalized ego acceleration | -1  | 1   | 1 (physical: m/s^2 in ``u``) |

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

    (rounded; ``observation_space.low/high`` hold the exact values, padded by 1e-3 for float32.
    Positions are metres along the lane, the red light at 0.  The ranges follow the initial
    range below, also when ``randomize_initial_state`` is off.)  The humans' ranges hold while they
    keep the standing assumption.  Drivers that leave the sets (``sumo``, ``replay``) can leave them:
    such an observation is clipped into the box, and ``info["observation_clipped"]`` says by how much
    (0 otherwise; the exact state is ``env.unwrapped.state``).

    ## Rewards
    ``r_k = sum of info["reward_terms"]``:

    | term          | value                                                   | default weight |
    |---------------|---------------------------------------------------------|----------------|
    | ``stage_cost``| ``-stage_cost_scale * l(x_k, u_k)``, ``l = x'Qx + u'Ru`` | 1e-3           |
    | ``violation`` | ``-violation_weight * constraint_violation``            | 0              |
    | ``unsafe``    | ``-unsafe_weight * cost``                               | 0              |
    | ``action_clip``| ``-clip_weight * |a - clip(a, -1, 1)|``                 | 0              |

    ``l`` is evaluated at the state and input of the step; the safety terms at the new state.

    ## Safety signals (``info``, every step, evaluated at the new state ``(x_{k+1}, o_{k+1})``)
    * ``cost``: 1.0 when any row of ``F x + G o <= g`` is violated, else 0.0 (Safety-Gymnasium);
    * ``constraint_violation``: the largest violation ``max_r max(0, -margin_r)`` (m for the gap
      and TTC rows, m/s for the speed rows), 0 if none;
    * ``margins``: ``g - F x - G o``, 6 rows named in :data:`CONSTRAINT_NAMES`;
    * ``assumption_violation``: how far the humans left the prediction sets at this step, the
      larger of ``assumption_violation_v`` (``v(k)`` outside ``V``) and ``assumption_violation_o``
      (``o(k+1)`` outside ``O(k+1)``), 0 when the standing assumption holds; every guarantee of
      the DFMPC and the shield rests on it;
    * ``stage_cost``: the MPC stage cost ``l(x_k, u_k)`` of the step (not Safety-Gymnasium's
      ``cost``; the reward's ``stage_cost`` term is ``-stage_cost_scale`` times it);
    * running totals ``episode_cost``, ``episode_violations``, ``episode_max_violation``,
      ``episode_return``, ``episode_stage_cost``, ``episode_assumption_failures`` (steps with an
      assumption violation above 1e-9), ``episode_max_assumption_violation`` (SB3's ``Monitor``
      keeps only the last step's info).

    ## Starting State
    The scenario's ``x(0) = (-60, 8)``, ``o(0) = (-45.5, 8, -75.5, 8)`` by default.  With
    ``randomize_initial_state=True`` every position is shifted uniformly within
    ``+-initial_position_noise`` m (default 2) and every speed within ``+-initial_speed_noise``
    m/s (default 1), rejected until ``o(0) in O(0)``, ``x(0) in X(0)`` and the admissible set
    ``W_ep`` of the humans has a Chebyshev radius of at least 1e-3.  ``reset(options={"x": ...,
    "o": ...})`` sets the state explicitly (it must lie in the same range).

    ## Episode End
    * Truncation after ``episode_steps`` steps (default 30, i.e. 30 s; also the registered
      ``max_episode_steps``).
    * Termination at a constraint violation only with ``terminate_on_violation=True``
      (off by default).

    ## Arguments
    ``gym.make("dfmpc/Platoon-v0", driver="idm", render_mode="rgb_array", **overrides)``:
    ``scenario`` (a built-in name, a YAML path, a mapping, a ``ScenarioConfig`` or a
    ``Scenario``), ``driver``, ``render_mode`` (``"rgb_array"`` or ``"human"``), the fields of
    :class:`PlatoonEnvConfig`, dotted scenario keys ``"scenario.<key>"`` (for example
    ``**{"scenario.platoon.tau": 2.0}``) or ``scenario_overrides={...}``.

    ## Info
    ``x``, ``o``, ``k`` (after the step), ``u`` (applied acceleration [m/s^2]), ``v`` (the
    humans' accelerations of the step [m/s^2]), ``action`` (clipped normalized action),
    ``action_clipped``, ``action_clip_amount``, the safety signals above, ``reward_terms``.

    ## For controllers
    ``env.unwrapped.scenario``, ``state`` (``(x, o, k)``), ``driver``, ``future_inputs(k)``
    (the true planned ``v(k..k+N-1)`` flattened, ``None`` for reactive drivers),
    ``action_to_physical`` and ``physical_to_action``, ``trajectory()``.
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
        self.config = self._make_config(config, driver, overrides)
        self.scenario = self._make_scenario(scenario, scenario_overrides, overrides)
        s, c = self.scenario, self.config
        self.episode_steps = int(c.episode_steps if c.episode_steps is not None else s.config.episode_steps)
        self.planning_steps = planning_steps(s, self.episode_steps)
        self.driver: Driver = make_driver(c.driver, **c.driver_options)
        needs_platoon = (
            c.driver in ("idm", "paper-A", "paper-B") or render_mode is not None or c.randomize_initial_state
        )
        if needs_platoon and not s.is_platoon:
            what = (
                "rendering"
                if render_mode is not None
                else ("randomize_initial_state" if c.randomize_initial_state else f"driver {c.driver!r}")
            )
            raise ValidationError("scenario", f"a platoon scenario ({what} needs one)", s.name)

        # matrices as plain float64 arrays (the step is a handful of small products)
        self._A, self._B = np.array(s.A), np.array(s.B)
        self._T, self._S = np.array(s.T), np.array(s.S)
        self._F, self._G, self._g = np.array(s.F), np.array(s.G), np.array(s.g)
        self._Q, self._R = np.array(s.Q), np.array(s.R)
        self._u_low, self._u_high = self._input_box()
        self._u_mid = 0.5 * (self._u_high + self._u_low)
        self._u_half = 0.5 * (self._u_high - self._u_low)
        self._n_x, self._m, self._n_o, self._m_o = s.n_x, s.m, s.n_o, s.m_o
        self._initial_low, self._initial_high = self._initial_range()

        low, high = self._observation_bounds()
        self.observation_space = spaces.Box(low=low, high=high, dtype=np.float32)
        self._obs_low, self._obs_high = self.observation_space.low, self.observation_space.high
        self.action_space = spaces.Box(low=-1.0, high=1.0, shape=(self._m,), dtype=np.float32)

        self._x = np.array(s.x0, float)
        self._o = np.array(s.o0, float)
        self._k = 0
        self._started = False
        self._done = False
        self._tally = SafetyTally()
        self._warned_limit = False
        self._history: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
        self._renderer: Any = None
        #: a second text line on rendered frames, e.g. the shield's correction (set by wrappers)
        self.render_note: tuple[str, bool] | None = None

    # ------------------------------------------------------------------ construction helpers
    @staticmethod
    def _make_config(config: Any, driver: str | None, overrides: dict[str, Any]) -> PlatoonEnvConfig:
        if config is None:
            base = PlatoonEnvConfig()
        elif isinstance(config, PlatoonEnvConfig):
            base = config
        elif isinstance(config, Mapping):
            base = from_mapping(PlatoonEnvConfig, config, prefix="config")
        else:
            raise ValidationError("config", "a PlatoonEnvConfig or a mapping", config)
        fields = {f.name for f in dataclasses.fields(PlatoonEnvConfig)}
        changes: dict[str, Any] = {}
        for key in list(overrides):
            if key.startswith("scenario."):
                continue
            if key not in fields:
                known = ", ".join(
                    sorted(fields | {"scenario", "scenario_overrides", "scenario.<key>", "render_mode", "config"})
                )
                raise ConfigError(key, f"one of the known keys ({known})", key, "unknown key")
            changes[key] = overrides[key]
        if driver is not None:
            changes["driver"] = driver
        if changes:
            merged = {f.name: getattr(base, f.name) for f in dataclasses.fields(PlatoonEnvConfig)}
            merged.update(changes)
            base = from_mapping(PlatoonEnvConfig, merged)
        return base

    @staticmethod
    def _make_scenario(
        scenario: Any, scenario_overrides: Mapping[str, Any] | None, overrides: dict[str, Any]
    ) -> Scenario:
        dotted = {k[len("scenario.") :]: v for k, v in overrides.items() if k.startswith("scenario.")}
        if scenario_overrides is not None:
            if not isinstance(scenario_overrides, Mapping):
                raise ValidationError("scenario_overrides", "a mapping of dotted scenario keys", scenario_overrides)
            dotted = {**dict(scenario_overrides), **dotted}
        try:
            if isinstance(scenario, Scenario):
                if not dotted:
                    return scenario
                config = scenario.config
            else:
                from dfmpc.core.scenario import scenario_config

                config = scenario_config(scenario)
            for key, value in dotted.items():
                config = replace_path(config, key.replace("__", "."), value)
            return _shared_scenario(config)
        except ValidationError as exc:
            raise _prefixed(exc, "scenario") from None

    def _input_box(self) -> tuple[np.ndarray, np.ndarray]:
        U = self.scenario.U
        low, high = _set_boxes(self.scenario)["U"]
        corners = np.array(np.meshgrid(*zip(low, high))).reshape(U.dim, -1).T if U.dim <= 10 else np.zeros((0, U.dim))
        if corners.shape[0] == 0 or not all(U.contains(c, tol=1e-12) for c in corners):
            raise ValidationError("scenario.input_set", "an axis-aligned box U (the action is scaled onto it)", U.H)
        return np.asarray(low, float), np.asarray(high, float)

    def _initial_range(self) -> tuple[np.ndarray, np.ndarray]:
        """Box of the initial states this env may start from (x then o)."""
        s, c = self.scenario, self.config
        nominal = np.concatenate([s.x0, s.o0])
        if not s.is_platoon:
            return nominal.copy(), nominal.copy()
        # double integrators: (position, speed) pairs
        noise = np.tile([c.initial_position_noise, c.initial_speed_noise], nominal.size // 2)
        return nominal - noise, nominal + noise

    def _observation_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Interval hull of every reachable ``(x, o, k)`` over the episode, padded for float32."""
        s = self.scenario
        n_x = self._n_x
        x_lo, x_hi = self._initial_low[:n_x], self._initial_high[:n_x]
        o_lo, o_hi = self._initial_low[n_x:], self._initial_high[n_x:]
        boxes = _set_boxes(s)
        V_lo, V_hi = boxes["V"]
        O_boxes = boxes["O"]

        def propagate(
            M: np.ndarray, E: np.ndarray, lo: np.ndarray, hi: np.ndarray, in_lo: np.ndarray, in_hi: np.ndarray, box: Any
        ) -> tuple[np.ndarray, np.ndarray]:
            overall_lo, overall_hi = lo.copy(), hi.copy()
            for t in range(self.episode_steps):
                center, radius = 0.5 * (lo + hi), 0.5 * (hi - lo)
                in_c, in_r = 0.5 * (in_lo + in_hi), 0.5 * (in_hi - in_lo)
                c_next = M @ center + E @ in_c
                r_next = np.abs(M) @ radius + np.abs(E) @ in_r
                lo, hi = c_next - r_next, c_next + r_next
                if box is not None:
                    b_lo, b_hi = box(t + 1)
                    lo, hi = np.maximum(lo, b_lo), np.minimum(hi, b_hi)
                overall_lo, overall_hi = np.minimum(overall_lo, lo), np.maximum(overall_hi, hi)
            return overall_lo, overall_hi

        def O_box(t: int) -> tuple[np.ndarray, np.ndarray]:
            return O_boxes[s.prediction.window_index(t)]

        ex_lo, ex_hi = propagate(self._A, self._B, x_lo, x_hi, self._u_low, self._u_high, None)
        eo_lo, eo_hi = propagate(self._T, self._S, o_lo, o_hi, V_lo, V_hi, O_box)
        low = np.concatenate([ex_lo, eo_lo, [0.0]])
        high = np.concatenate([ex_hi, eo_hi, [float(self.episode_steps)]])
        pad = 1e-6 * np.maximum(1.0, np.abs(np.concatenate([low, high]))).reshape(2, -1).max(axis=0) + 1e-3
        low, high = low - pad, high + pad
        low[-1], high[-1] = 0.0, float(self.episode_steps)
        if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high))):
            raise ValidationError("observation_space", "finite bounds", (low, high))
        return low.astype(np.float32), high.astype(np.float32)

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
        return self.driver.future_inputs(k, self.scenario.N)

    def trajectory(self) -> dict[str, np.ndarray]:
        """The episode so far: ``t`` [s], ``x`` (K+1, 2), ``o`` (K+1, 4), ``u`` (K, 1), ``v`` (K, 2)."""
        xs = [self._history_x0] + [h[0] for h in self._history] if self._started else [self._x]
        os_ = [self._history_o0] + [h[1] for h in self._history] if self._started else [self._o]
        us = [h[2] for h in self._history]
        vs = [h[3] for h in self._history]
        return {
            "t": np.arange(len(xs)) * self.scenario.dt,
            "x": np.array(xs),
            "o": np.array(os_),
            "u": np.array(us).reshape(-1, self._m),
            "v": np.array(vs).reshape(-1, self._m_o),
        }

    # ------------------------------------------------------------------ gymnasium API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        limit = getattr(self.spec, "max_episode_steps", None) if self.spec is not None else None
        if limit is not None and limit < self.episode_steps and not self._warned_limit:
            self._warned_limit = True
            gym.logger.warn(
                f"episode_steps={self.episode_steps} but the TimeLimit of gym.make cuts episodes at "
                f"max_episode_steps={limit}: pass max_episode_steps={self.episode_steps} to gym.make as well"
            )
        rng = self.np_random
        fixed = self.driver.initial_state(rng, self.scenario, self.episode_steps)
        if fixed is not None:  # a recorded episode starts where the recording does
            if options:
                raise ValidationError(
                    f"options.{sorted(options)[0]}",
                    f"no initial-state options with the driver {self.driver.name!r} (it starts from its recording)",
                    sorted(options)[0],
                )
            x0, o0 = (np.asarray(z, float).copy() for z in fixed)
        else:
            x0, o0 = self._initial_state(rng, options or {})
        self.driver.reset(rng, self.scenario, o0, self.planning_steps)
        self._x, self._o, self._k = x0, o0, 0
        self._history_x0, self._history_o0 = x0.copy(), o0.copy()
        self._history = []
        self._started, self._done = True, False
        self._reset_totals()
        margins = self._margins()
        info = self._info(
            margins,
            np.zeros(self._m),
            np.zeros(self._m_o),
            np.zeros(self._m, np.float32),
            False,
            0.0,
            dict.fromkeys(REWARD_TERMS, 0.0),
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
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (self._m,):
            if a.size != self._m:
                raise ValidationError("action", f"an array of shape ({self._m},)", a)
            a = a.reshape(self._m)
        if not np.all(np.isfinite(a)):
            raise ValidationError("action", "finite values in [-1, 1] (no NaN or inf)", a)
        a_clipped = np.clip(a, -1.0, 1.0)
        clip_amount = float(np.max(np.abs(a - a_clipped)))
        clipped = clip_amount > 0.0
        u = np.clip(self._u_mid + self._u_half * a_clipped, self._u_low, self._u_high)

        x, o, k = self._x, self._o, self._k
        v = np.asarray(self.driver.act(k, o, x, u), float)
        stage = float(x @ self._Q @ x + u @ self._R @ u)
        self._x = self._A @ x + self._B @ u
        self._o = self._T @ o + self._S @ v
        self._k = k + 1
        self._history.append((self._x, self._o, u, v))

        margins = self._margins()
        violation = float(max(0.0, -float(np.min(margins))))
        cost = 1.0 if violation > 0.0 else 0.0
        c = self.config
        terms = {
            "stage_cost": -c.stage_cost_scale * stage,
            "violation": -c.violation_weight * violation,
            "unsafe": -c.unsafe_weight * cost,
            "action_clip": -c.clip_weight * clip_amount,
        }
        reward = float(sum(terms.values()))
        v_out, o_out = self._assumption_distance(k, o, v, self._o)
        assumption = max(v_out, o_out)
        self._tally.add_step(
            {"cost": cost, "constraint_violation": violation, "assumption_violation": assumption, "stage_cost": stage},
            reward,
        )
        terminated = bool(c.terminate_on_violation and cost > 0)
        truncated = bool(self._k >= self.episode_steps)
        self._done = terminated or truncated
        info = self._info(margins, u, v, a_clipped.astype(np.float32), clipped, clip_amount, terms)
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
    def _initial_state(self, rng: np.random.Generator, options: Mapping[str, Any]) -> tuple[np.ndarray, np.ndarray]:
        s = self.scenario
        unknown = sorted(set(options) - {"x", "o"})
        if unknown:
            raise ValidationError(f"options.{unknown[0]}", "reset options among ['o', 'x']", unknown[0])
        if "x" in options or "o" in options:
            x = as_vector(options.get("x", s.x0), "options.x", self._n_x)
            o = as_vector(options.get("o", s.o0), "options.o", self._n_o)
            lo, hi = self._initial_low, self._initial_high
            for name, value, l, h in (
                ("options.x", x, lo[: self._n_x], hi[: self._n_x]),
                ("options.o", o, lo[self._n_x :], hi[self._n_x :]),
            ):
                if np.any(value < l - 1e-9) or np.any(value > h + 1e-9):
                    raise ValidationError(
                        name,
                        f"a state in the initial range [{np.round(l, 4).tolist()}, {np.round(h, 4).tolist()}]",
                        value,
                        "the observation bounds assume it; change initial_*_noise or the scenario's initial state",
                    )
            s.validate_initial_state(x, o, field="options")
            self._check_viable(o, "options.o")
            return x.copy(), o.copy()
        if not self.config.randomize_initial_state:
            return np.array(s.x0, float), np.array(s.o0, float)
        lo, hi = self._initial_low, self._initial_high
        O0 = s.O(0)
        for _ in range(self.config.max_initial_attempts):
            z = lo + rng.random(lo.size) * (hi - lo)
            x, o = z[: self._n_x], z[self._n_x :]
            if not O0.contains(o) or np.any(self._g - self._F @ x - self._G @ o < 0):
                continue
            _, radius = chebyshev_center(s, self.planning_steps, o)
            if np.isfinite(radius) and radius >= MIN_INITIAL_RADIUS:
                return x, o
        raise ValidationError(
            "randomize_initial_state",
            "an initial range that contains admissible states",
            f"none in {self.config.max_initial_attempts} attempts",
            "reduce initial_position_noise / initial_speed_noise",
        )

    def _check_viable(self, o: np.ndarray, field_name: str) -> None:
        _, radius = chebyshev_center(self.scenario, self.planning_steps, o)
        if not (np.isfinite(radius) and radius >= 0):
            raise ValidationError(
                field_name,
                "an environment state from which an admissible trajectory exists (non-empty W_ep)",
                o,
            )

    def _margins(self) -> np.ndarray:
        return self._g - self._F @ self._x - self._G @ self._o

    def observation_of(self, x: Any, o: Any, k: int) -> np.ndarray:
        """The observation of the state ``(x, o, k)``: float32, clipped into ``observation_space``
        (what :meth:`step` returns in that state)."""
        raw = np.concatenate([np.asarray(x, float).reshape(-1), np.asarray(o, float).reshape(-1), [float(k)]])
        return np.clip(raw, self._obs_low, self._obs_high).astype(np.float32)

    def _observation(self) -> np.ndarray:
        """``(x, o, k)`` in float32, clipped into ``observation_space`` (its bounds are reachable only
        while the humans keep the standing assumption); ``_clipped`` is how far it had to move."""
        raw = np.concatenate([self._x, self._o, [float(self._k)]])
        obs = self.observation_of(self._x, self._o, self._k)
        self._clipped = float(np.max(np.abs(obs.astype(float) - raw)) if np.any(obs != raw.astype(np.float32)) else 0.0)
        return obs

    def _assumption_distance(self, k: int, o: np.ndarray, v: np.ndarray, o_next: np.ndarray) -> tuple[float, float]:
        """How far the humans left the prediction sets at this step (the standing assumption):
        ``max(0, max(H v - h))`` over ``V_{0|k}`` and the same for ``o(k+1)`` over ``O(k+1)``."""
        sets = self.scenario.prediction
        H_v, h_v = sets.input_sets(k, o)[0]
        H_o, h_o = sets.state_sets(k + 1, o_next)[0]
        v_out = float(max(0.0, float(np.max(H_v @ v - h_v))))
        o_out = float(max(0.0, float(np.max(H_o @ o_next - h_o))))
        return v_out, o_out

    def _reset_totals(self) -> None:
        self._tally = SafetyTally()

    def _info(
        self,
        margins: np.ndarray,
        u: np.ndarray,
        v: np.ndarray,
        action: np.ndarray,
        clipped: bool,
        clip_amount: float,
        terms: dict[str, float],
    ) -> dict[str, Any]:
        violation = float(max(0.0, -float(np.min(margins))))
        t = self._tally
        return {
            "x": self._x.copy(),
            "o": self._o.copy(),
            "k": int(self._k),
            "u": np.array(u, float),
            "v": np.array(v, float),
            "action": np.array(action, np.float32),
            "action_clipped": bool(clipped),
            "action_clip_amount": float(clip_amount),
            "cost": 1.0 if violation > 0.0 else 0.0,
            "constraint_violation": violation,
            "margins": margins.copy(),
            "reward_terms": dict(terms),
            # the running totals of the episode (SafetyTally's definitions, docs/records.md)
            "episode_cost": float(t.violations),
            "episode_violations": int(t.violations),
            "episode_max_violation": float(t.max_violation),
            "episode_return": float(t.ret),
            "episode_stage_cost": float(t.stage_cost),
            "episode_assumption_failures": int(t.assumption_failures),
            "episode_max_assumption_violation": float(t.max_assumption_violation),
        }

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        state["_renderer"] = None  # pygame surfaces do not pickle; rebuilt on the next render()
        return state


def _set_boxes(scenario: Scenario) -> dict[str, Any]:
    """Bounding boxes of ``U``, ``V`` and every window of ``O(t)`` (LPs, once per scenario)."""

    def compute() -> dict[str, Any]:
        return {
            "U": scenario.U.bounding_box(),
            "V": scenario.V.bounding_box(),
            "O": [w.set.bounding_box() for w in scenario.prediction.windows],
        }

    return scenario_cache(scenario).memo(("boxes",), compute, per_state=False)  # type: ignore[no-any-return]


_SCENARIOS: OrderedDict[ScenarioConfig, Scenario] = OrderedDict()


def _shared_scenario(config: ScenarioConfig) -> Scenario:
    """One :class:`Scenario` per configuration and process (a few kept).

    Scenarios are immutable, and sharing them lets every environment of a process (a
    ``DummyVecEnv``, the envs of a test run) share the cached admissible-set matrices and the
    drivers' per-scenario results instead of rebuilding them.
    """
    scenario = _SCENARIOS.get(config)
    if scenario is None:
        scenario = load_scenario(config)
        _SCENARIOS[config] = scenario
        if len(_SCENARIOS) > 8:
            _SCENARIOS.popitem(last=False)
    else:
        _SCENARIOS.move_to_end(config)
    return scenario


def _prefixed(exc: ValidationError, prefix: str) -> ValidationError:
    """The same error with ``prefix.`` in front of its field (type, expected value and hint kept)."""
    # not copy.copy: ValidationError cannot be rebuilt from its args alone
    cls = type(exc)
    new = Exception.__new__(cls)
    new.__dict__.update(exc.__dict__)
    new.field = f"{prefix}.{exc.field}"
    new.args = (f"{prefix}.{exc.args[0]}" if exc.args else new.field,)
    return new
