"""How a :class:`~dfmpc.envs.platoon.PlatoonEnv` is built from its arguments: its settings and scenario,
the input box, the initial range, the observation bounds and the episode's start.

The environment stays a short template over these (reset, step, render); what each computes from
the scenario is written once here.
"""

from __future__ import annotations

import dataclasses
from collections import OrderedDict
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Optional

import numpy as np
from dfmpc.core.config import from_mapping, replace_path
from dfmpc.core.errors import ConfigError, ValidationError, as_vector
from dfmpc.core.scenario import Scenario, ScenarioConfig, load_scenario

from .drivers import chebyshev_center, scenario_cache
from .registry import DRIVERS
from .rewards import check_reward_spec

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
    #: The reward: a named one (``"stage-cost"``, the MPC's stage cost; ``"comfort"``, ``"crossing"``,
    #: ``"energy"``) or a mapping ``{term: weight}`` (:mod:`dfmpc.envs.rewards`).
    reward: Any = "stage-cost"
    #: Append the last applied input ``u_(k-1)`` [m/s^2] (0 at reset) to the observation, after ``k``:
    #: a reward with a ``jerk`` term (``comfort``, ``crossing``) depends on it, and without it the
    #: observation is not Markov for that reward.
    observe_input: bool = False
    #: Reward term ``stage_cost = -stage_cost_scale * l(x_k, u_k)`` of the named rewards [1 / cost unit].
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
    #: Switching step of an event, by name (for example ``{"light": 5}``; ``None``: a cut-in that does
    #: not happen); the others are drawn at every reset.  A reset option of the same name overrides it.
    event_steps: dict[str, Optional[int]] = field(default_factory=dict)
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
        object.__setattr__(self, "reward", check_reward_spec(self.reward))
        if not isinstance(self.event_steps, Mapping):
            raise ValidationError("event_steps", "a mapping of event names to switching steps", self.event_steps)
        object.__setattr__(self, "event_steps", dict(self.event_steps))


def make_config(config: Any, driver: str | None, overrides: dict[str, Any]) -> PlatoonEnvConfig:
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


def make_scenario(scenario: Any, scenario_overrides: Mapping[str, Any] | None, overrides: dict[str, Any]) -> Scenario:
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
        return shared_scenario(config)
    except ValidationError as exc:
        raise prefixed(exc, "scenario") from None


def warn_short_time_limit(env: Any) -> bool:
    """Warn (once, returns ``True``) when ``gym.make``'s time limit cuts episodes shorter than ``episode_steps``."""
    limit = getattr(env.spec, "max_episode_steps", None) if env.spec is not None else None
    if limit is None or limit >= env.episode_steps:
        return False
    import gymnasium as gym

    gym.logger.warn(
        f"episode_steps={env.episode_steps} but the TimeLimit of gym.make cuts episodes at "
        f"max_episode_steps={limit}: pass max_episode_steps={env.episode_steps} to gym.make as well"
    )
    return True


def require_vehicles(scenario: Scenario, config: PlatoonEnvConfig, render_mode: str | None) -> None:
    """What only a platoon scenario supports (the paper's drivers), and what needs a platoon or a lane
    of vehicles (rendering, random starts; the ``idm`` driver checks it at its reset)."""
    c = config
    if c.driver in ("paper-A", "paper-B") and not scenario.is_platoon:
        raise ValidationError("scenario", f"a platoon scenario (driver {c.driver!r} needs one)", scenario.name)
    if (render_mode is not None or c.randomize_initial_state) and scenario.lane is None:
        what = "rendering" if render_mode is not None else "randomize_initial_state"
        raise ValidationError("scenario", f"a platoon or lane scenario ({what} needs one)", scenario.name)


def input_box(env: Any) -> tuple[np.ndarray, np.ndarray]:
    """``(low, high)`` of ``U``, which must be an axis-aligned box (the action is scaled onto it)."""
    U = env.scenario.U
    low, high = set_boxes(env.scenario)["U"]
    corners = np.array(np.meshgrid(*zip(low, high))).reshape(U.dim, -1).T if U.dim <= 10 else np.zeros((0, U.dim))
    if corners.shape[0] == 0 or not all(U.contains(c, tol=1e-12) for c in corners):
        raise ValidationError("scenario.input_set", "an axis-aligned box U (the action is scaled onto it)", U.H)
    return np.asarray(low, float), np.asarray(high, float)


def initial_range(env: Any) -> tuple[np.ndarray, np.ndarray]:
    """Box of the initial states this env may start from (x then o)."""
    s, c = env.scenario, env.config
    nominal = np.concatenate([s.x0, s.o0])
    if s.lane is None:
        return nominal.copy(), nominal.copy()
    # double integrators: (position, speed) pairs; the events' indicators start at 0
    vehicles = s.n_x + s.without_events.n_o
    noise = np.zeros(nominal.size)
    noise[:vehicles] = np.tile([c.initial_position_noise, c.initial_speed_noise], vehicles // 2)
    return nominal - noise, nominal + noise


def observation_bounds(env: Any) -> tuple[np.ndarray, np.ndarray]:
    """Interval hull of every reachable ``(x, o, k)`` over the episode, padded for float32."""
    s = env.scenario
    n_x = env._n_x
    x_lo, x_hi = env._initial_low[:n_x], env._initial_high[:n_x]
    o_lo, o_hi = env._initial_low[n_x:], env._initial_high[n_x:]
    boxes = set_boxes(s)
    V_lo, V_hi = boxes["V"]
    O_boxes = boxes["O"]

    def propagate(
        M: np.ndarray, E: np.ndarray, lo: np.ndarray, hi: np.ndarray, in_lo: np.ndarray, in_hi: np.ndarray, box: Any
    ) -> tuple[np.ndarray, np.ndarray]:
        overall_lo, overall_hi = lo.copy(), hi.copy()
        for t in range(env.episode_steps):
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

    ex_lo, ex_hi = propagate(env._A, env._B, x_lo, x_hi, env._u_low, env._u_high, None)
    eo_lo, eo_hi = propagate(env._T, env._S, o_lo, o_hi, V_lo, V_hi, O_box)
    low = np.concatenate([ex_lo, eo_lo, [0.0]])
    high = np.concatenate([ex_hi, eo_hi, [float(env.episode_steps)]])
    pad = 1e-6 * np.maximum(1.0, np.abs(np.concatenate([low, high]))).reshape(2, -1).max(axis=0) + 1e-3
    low, high = low - pad, high + pad
    low[-1], high[-1] = 0.0, float(env.episode_steps)
    if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high))):
        raise ValidationError("observation_space", "finite bounds", (low, high))
    if env.config.observe_input:  # u_(k-1) in U's box, and 0 (at reset)
        low = np.concatenate([low, np.minimum(env._u_low, 0.0)])
        high = np.concatenate([high, np.maximum(env._u_high, 0.0)])
    return low.astype(np.float32), high.astype(np.float32)


def observation_vector(env: Any, x: Any, o: Any, k: int, u_prev: Any = None) -> np.ndarray:
    """The raw observation ``(x, o, k)``, and ``u_(k-1)`` with ``observe_input`` (``u_prev``; ``None``:
    the env's last applied input)."""
    parts: list[np.ndarray] = [np.asarray(x, float).reshape(-1), np.asarray(o, float).reshape(-1), np.array([float(k)])]
    if env.config.observe_input:
        parts.append(np.asarray(env.last_input if u_prev is None else u_prev, float).reshape(-1))
    return np.concatenate(parts)


def episode_start(env: Any, rng: np.random.Generator, options: Mapping[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """The start of an episode (:func:`start_state`), with the events' switching steps drawn (the
    option ``event_steps`` fixes them) and the driver reset on the humans of the scenario."""
    options = dict(options)
    event_steps = options.pop("event_steps", None)
    x0, o0 = start_state(env, rng, options)
    env.events.reset(rng, env.planning_steps, event_steps)
    env.driver.reset(rng, env.scenario.without_events, o0[: env._n_h], env.planning_steps)
    return x0, o0


def start_state(env: Any, rng: np.random.Generator, options: Mapping[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """The start of an episode: where a recorded driver's recording starts, else :func:`initial_state`."""
    fixed = env.driver.initial_state(rng, env.scenario, env.episode_steps)
    if fixed is None:
        return initial_state(env, rng, options)
    if options:  # a recorded episode starts where the recording does
        raise ValidationError(
            f"options.{sorted(options)[0]}",
            f"no initial-state options with the driver {env.driver.name!r} (it starts from its recording)",
            sorted(options)[0],
        )
    x0, o0 = (np.asarray(z, float).copy() for z in fixed)
    return x0, o0


def initial_state(env: Any, rng: np.random.Generator, options: Mapping[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """The start of an episode: ``options`` (``x``, ``o``) checked, the scenario's, or drawn from the initial range."""
    s = env.scenario
    unknown = sorted(set(options) - {"x", "o"})
    if unknown:
        raise ValidationError(f"options.{unknown[0]}", "reset options among ['event_steps', 'o', 'x']", unknown[0])
    if "x" in options or "o" in options:
        x = as_vector(options.get("x", s.x0), "options.x", env._n_x)
        o = as_vector(options.get("o", s.o0), "options.o", env._n_o)
        lo, hi = env._initial_low, env._initial_high
        for name, value, l, h in (
            ("options.x", x, lo[: env._n_x], hi[: env._n_x]),
            ("options.o", o, lo[env._n_x :], hi[env._n_x :]),
        ):
            if np.any(value < l - 1e-9) or np.any(value > h + 1e-9):
                raise ValidationError(
                    name,
                    f"a state in the initial range [{np.round(l, 4).tolist()}, {np.round(h, 4).tolist()}]",
                    value,
                    "the observation bounds assume it; change initial_*_noise or the scenario's initial state",
                )
        s.validate_initial_state(x, o, field="options")
        check_viable(env, o, "options.o")
        return x.copy(), o.copy()
    if not env.config.randomize_initial_state:
        return np.array(s.x0, float), np.array(s.o0, float)
    lo, hi = env._initial_low, env._initial_high
    O0 = s.O(0)
    for _ in range(env.config.max_initial_attempts):
        z = lo + rng.random(lo.size) * (hi - lo)
        x, o = z[: env._n_x], z[env._n_x :]
        if not O0.contains(o) or np.any(env._g - env._F @ x - env._G @ o < 0):
            continue
        _, radius = chebyshev_center(s.without_events, env.planning_steps, o[: env._n_h])
        if np.isfinite(radius) and radius >= MIN_INITIAL_RADIUS:
            return x, o
    raise ValidationError(
        "randomize_initial_state",
        "an initial range that contains admissible states",
        f"none in {env.config.max_initial_attempts} attempts",
        "reduce initial_position_noise / initial_speed_noise",
    )


def check_viable(env: Any, o: np.ndarray, field_name: str) -> None:
    """An environment state from which some admissible trajectory exists (else the error names ``field_name``)."""
    _, radius = chebyshev_center(env.scenario.without_events, env.planning_steps, o[: env._n_h])
    if not (np.isfinite(radius) and radius >= 0):
        raise ValidationError(
            field_name,
            "an environment state from which an admissible trajectory exists (non-empty W_ep)",
            o,
        )


def set_boxes(scenario: Scenario) -> dict[str, Any]:
    """Bounding boxes of ``U``, ``V`` and every window of ``O(t)`` (LPs, once per scenario)."""

    def compute() -> dict[str, Any]:
        return {
            "U": scenario.U.bounding_box(),
            "V": scenario.V.bounding_box(),
            "O": [w.set.bounding_box() for w in scenario.prediction.windows],
        }

    return scenario_cache(scenario).memo(("boxes",), compute, per_state=False)  # type: ignore[no-any-return]


_SCENARIOS: OrderedDict[ScenarioConfig, Scenario] = OrderedDict()


def shared_scenario(config: ScenarioConfig) -> Scenario:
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


def prefixed(exc: ValidationError, prefix: str) -> ValidationError:
    """The same error with ``prefix.`` in front of its field (type, expected value and hint kept)."""
    # not copy.copy: ValidationError cannot be rebuilt from its args alone
    cls = type(exc)
    new = Exception.__new__(cls)
    new.__dict__.update(exc.__dict__)
    new.field = f"{prefix}.{exc.field}"
    new.args = (f"{prefix}.{exc.args[0]}" if exc.args else new.field,)
    return new
