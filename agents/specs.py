"""Controller specs (``"dfmpc:recovery=none"``, ``"ppo:runs/ppo+shield:mode=exact"``), parsed once,
and the :class:`~dfmpc.controllers.base.Controller` each one builds.

A spec is ``BASE[:OPTIONS][+shield[:filter=F][:mode=M][:action=A]]``:

* ``BASE`` is an MPC of :data:`~dfmpc.controllers.factory.CONTROLLERS` (``dfmpc``,
  ``open-loop-rmpc``, ``nominal-mpc``, ``clairvoyant``, ``multistage``), a saved SB3 model
  ``ppo:PATH`` / ``sac:PATH`` / ``td3:PATH``, ``random`` (uniform actions) or ``brake``
  (decelerate to standstill and hold);
* ``OPTIONS`` of ``dfmpc`` and ``open-loop-rmpc`` are fields of
  :class:`~dfmpc.controllers.settings.ControllerSettings` as ``:key=value`` (``dfmpc:recovery=none``);
* ``+shield`` puts the environment behind a shield (:func:`~dfmpc.agents.shield.make_shield`):
  ``filter=dfmpc`` (default, :class:`~dfmpc.agents.shield.DFMPCShield`), ``nominal`` (a nominal
  predictive safety filter) or ``cbf`` (a robust CBF filter); the DFMPC shield takes
  ``mode=certified|exact`` and ``action=project|replace`` (the DFMPC's own input for an unsafe
  proposal).

:func:`build_controller` turns a spec into one :class:`Controller` for an environment, whatever its
kind: the MPCs as they are, the clairvoyant MPC told the environment's true future at every step, and
the learned, random and braking policies adapted to ``act(x, o, k)``.  Those three decide in the
environment's normalised action space and return that action in ``StepResult.info["action"]``, which
the closed loop applies unchanged.
"""

from __future__ import annotations

import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..controllers.base import Controller, StepResult, brake_input, unsolved_step
from ..controllers.factory import CONTROLLERS, make_controller
from ..controllers.settings import ControllerSettings
from ..core.config import from_mapping
from ..core.errors import ValidationError
from .shield import ACTIONS, FILTERS, make_shield

__all__ = [
    "LEARNED",
    "SHIELD_OPTIONS",
    "SIMPLE",
    "BrakeController",
    "ControllerSpec",
    "LearnedController",
    "RandomController",
    "build_controller",
    "parse_controller",
    "shield_env",
]

#: Saved SB3 models, as ``ALGO:PATH``.
LEARNED = ("ppo", "sac", "td3")
#: Policies without a model: uniform random actions, the brake, and the episode planned for the
#: env's task reward with the humans' true future (:mod:`dfmpc.agents.task_reference`).
SIMPLE = ("random", "brake", "task-clairvoyant")
#: ``+shield:key=value`` options and their values (the first is the default).
SHIELD_OPTIONS = {"filter": FILTERS, "mode": ("certified", "exact"), "action": ACTIONS}
#: The MPCs that take :class:`ControllerSettings` options.
_SETTINGS_OPTIONS = ("dfmpc", "open-loop-rmpc")


@dataclass(frozen=True)
class ControllerSpec:
    """One controller of an evaluation, validated once (:func:`parse_controller`).

    ``text`` is the spec as given (the records' ``controller``), ``base`` its kind, ``path`` the model
    file of a learned one, ``options`` the base's ``:key=value`` settings, ``shield``,
    ``shield_filter``, ``shield_mode`` and ``shield_action`` the shield in front of the environment.
    """

    text: str
    base: str
    path: str | None = None
    shield: bool = False
    #: the DFMPC shield's mode (``+shield:mode=...``; certified by default; ``"-"`` for the baselines)
    shield_mode: str = "certified"
    options: tuple[tuple[str, Any], ...] = ()
    #: which shield (``+shield:filter=...``; the DFMPC's by default)
    shield_filter: str = "dfmpc"
    #: the DFMPC shield's answer to an unsafe proposal (``+shield:action=...``)
    shield_action: str = "project"

    @property
    def learned(self) -> bool:
        return self.base in LEARNED

    @property
    def mpc(self) -> bool:
        return self.base in CONTROLLERS

    def __str__(self) -> str:
        return self.text


def parse_controller(text: str | ControllerSpec, field: str = "--controllers") -> ControllerSpec:
    """The :class:`ControllerSpec` of ``text`` (the module docstring's grammar); errors name ``field``."""
    if isinstance(text, ControllerSpec):
        return text
    if not isinstance(text, str) or not text.strip():
        raise ValidationError(field, "a controller spec such as dfmpc or ppo:PATH+shield", text)
    raw = text.strip()
    core, sep, tail = raw.rpartition("+shield")
    shield = bool(sep)
    if not shield:
        core, tail = raw, ""
    elif tail and not tail.startswith(":"):
        raise ValidationError(field, "'+shield' at the end, optionally with ':key=value' options", raw)
    shield_opts = _shield_options(raw, tail, field)
    mode, filt, action = (shield_opts.get(key, SHIELD_OPTIONS[key][0]) for key in ("mode", "filter", "action"))
    mode = mode if filt == "dfmpc" else "-"  # the baselines' single mode
    base, _, rest = core.partition(":")
    if base in LEARNED:
        path = _model_file(raw, base, rest, field)
        return ControllerSpec(raw, base, path, shield, mode, shield_filter=filt, shield_action=action)
    if base not in CONTROLLERS + SIMPLE:
        raise ValidationError(
            field, f"one of {list(CONTROLLERS + SIMPLE)} or ppo:PATH/sac:PATH/td3:PATH, optionally +shield", raw
        )
    options = _options(raw, base, rest, field)
    return ControllerSpec(raw, base, None, shield, mode, options, filt, action)


def _shield_options(raw: str, tail: str, field: str) -> dict[str, str]:
    """The ``:key=value`` options after ``+shield``."""
    options: dict[str, str] = {}
    for item in (t for t in tail.split(":") if t) if tail else ():
        key, eq, value = item.partition("=")
        if not eq or key not in SHIELD_OPTIONS:
            raise ValidationError(field, f"+shield options as key=value with keys {sorted(SHIELD_OPTIONS)}", raw)
        if value not in SHIELD_OPTIONS[key]:
            raise ValidationError(field, f"+shield:{key}= one of {list(SHIELD_OPTIONS[key])}", raw)
        options[key] = value
    if options.get("filter", "dfmpc") != "dfmpc" and ({"mode", "action"} & set(options)):
        raise ValidationError(
            field, "+shield:mode= and +shield:action= only with filter=dfmpc (the baselines project)", raw
        )
    return options


def _options(raw: str, base: str, rest: str, field: str) -> tuple[tuple[str, Any], ...]:
    """``:key=value`` settings of an MPC (values read as YAML scalars), validated against
    :class:`ControllerSettings`."""
    if not rest:
        return ()
    if base not in _SETTINGS_OPTIONS:
        raise ValidationError(field, f"no ':' after '{base}' (only {list(_SETTINGS_OPTIONS)} take options)", raw)
    import yaml

    options: dict[str, Any] = {}
    for part in rest.split(":"):
        key, eq, value = part.partition("=")
        if not eq or not key.strip():
            raise ValidationError(field, f"options written as {base}:key=value", raw, f"at {part!r}")
        options[key.strip()] = yaml.safe_load(value) if value.strip() else ""
    settings = {k: v for k, v in options.items() if not k.startswith(PLAN_PREFIX)}
    from_mapping(ControllerSettings, settings, prefix=f"{field} {base}")  # validates names and values
    return tuple(options.items())


def _model_file(raw: str, base: str, path: str, field: str) -> str:
    """The saved model of ``ALGO:PATH`` (a zip file, or a folder holding ``model.zip``) of algorithm ``base``."""
    if not path:
        raise ValidationError(field, f"'{base}:PATH' with the path of a saved model", raw)
    model = Path(path)
    if model.is_dir():
        model = model / "model.zip"
    if not model.is_file():
        raise ValidationError(field, "an existing SB3 model file (model.zip)", str(model))
    if not zipfile.is_zipfile(model):
        raise ValidationError(field, "an SB3 model zip file", f"{model} (not a zip file)")
    from .saved import saved_algo

    saved = saved_algo(model)
    if saved is not None and saved != base:
        raise ValidationError(
            field, f"'{saved}:{path}' ({model} is a {saved.upper()} model)", raw, "wrong algorithm prefix"
        )
    return str(model)


# ----------------------------------------------------------------------------- the controllers of specs
def build_controller(spec: ControllerSpec, env: Any) -> Controller:
    """The :class:`Controller` of ``spec`` for ``env`` (a ``dfmpc/Platoon-v0``, possibly wrapped)."""
    base = env.unwrapped
    if spec.mpc:
        kwargs: dict[str, Any] = {}
        settings = {k: v for k, v in spec.options if not k.startswith(PLAN_PREFIX)}
        plan = {k[len(PLAN_PREFIX) :]: v for k, v in spec.options if k.startswith(PLAN_PREFIX)}
        if settings:
            kwargs["control"] = from_mapping(ControllerSettings, settings, prefix=spec.base)
        scenario = planning_scenario(base.scenario, plan, spec.text) if plan else base.scenario
        ctrl = make_controller(spec.base, scenario, **kwargs)
        return TrueFuture(ctrl, base) if spec.base == "clairvoyant" else ctrl
    if spec.learned:
        from .saved import load_agent

        assert spec.path is not None
        return LearnedController(load_agent(spec.path, algo=spec.base), base, wrapped=env)
    if spec.base == "random":
        return RandomController(base)
    if spec.base == "task-clairvoyant":
        from .task_reference import TaskClairvoyant

        return TaskClairvoyant(base)  # type: ignore[return-value]
    return BrakeController(base)


#: Options of an MPC spec that change its own model's cost or targets, not the environment's
#: (``dfmpc:plan.cost.R=[[10.0]]``, ``dfmpc:plan.lane.vehicles.1.stop=40``): a tuned baseline.
PLAN_PREFIX = "plan."


def planning_scenario(scenario: Any, changes: dict[str, Any], field: str) -> Any:
    """The controller's own scenario: ``scenario`` with the dotted ``changes`` of its cost or targets.
    A change that moves the dynamics, the input set or the safety rows ``F x + G o <= g`` (what the
    environment checks) is refused naming the option: the guarantees hold for the rows of the env.
    The terminal set follows the model's cost (its LQR set), as recursive feasibility needs."""
    from ..core.errors import ConfigError
    from ..envs.construction import make_scenario

    try:
        planned = make_scenario(scenario.config, changes, {})
    except (ConfigError, ValidationError) as exc:
        name = exc.field.removeprefix("scenario.")
        raise ValidationError(f"{field} plan.{name}", exc.expected, exc.received) from None
    for name in ("A", "B", "T", "S", "F", "G", "g"):
        if not np.array_equal(np.asarray(getattr(planned, name)), np.asarray(getattr(scenario, name))):
            raise ValidationError(
                field, "plan.* changes of the controller's cost or targets only", f"a change of {name}"
            )
    if not (np.array_equal(planned.U.H, scenario.U.H) and np.array_equal(planned.U.h, scenario.U.h)):
        raise ValidationError(field, "plan.* changes of the controller's cost or targets only", "a change of U")
    return planned


def shield_env(spec: ControllerSpec, env: Any) -> Any:
    """``env`` behind the shield of ``spec`` (unchanged when ``spec`` has none)."""
    if not spec.shield:
        return env
    return make_shield(env, filter=spec.shield_filter, mode=spec.shield_mode, action=spec.shield_action)


class TrueFuture:
    """The clairvoyant MPC's closed loop, told the environment's true future inputs before each step."""

    def __init__(self, controller: Any, env: Any) -> None:
        self.controller, self.env = controller, env

    def __getattr__(self, name: str) -> Any:  # warm_state, set_warm_state, mpc, ...
        return getattr(self.controller, name)

    def reset(self, seed: int | None = None) -> None:
        self.controller.reset(seed)

    def act(self, x: Any, o: Any, k: int, proposal: Any = None) -> StepResult:
        self.controller.mpc.set_future(self.env.future_inputs)
        result: StepResult = self.controller.act(x, o, k, proposal)
        return result


class _ActionController:
    """A controller that decides in the environment's normalised action space."""

    def __init__(self, env: Any) -> None:
        self.env = env

    def _step(self, action: Any, k: int) -> StepResult:
        return unsolved_step(self.env.action_to_physical(action), k, {"action": action})


class RandomController(_ActionController):
    """Uniform random actions in ``[-1, 1]``, drawn from ``reset(seed)``'s generator."""

    def __init__(self, env: Any, seed: int | None = None) -> None:
        super().__init__(env)
        self.reset(seed)

    def reset(self, seed: int | None = None) -> None:
        self.rng = np.random.default_rng(seed)

    def act(self, x: Any, o: Any, k: int, proposal: Any = None) -> StepResult:
        return self._step(self.rng.uniform(-1.0, 1.0, size=self.env.action_space.shape).astype(np.float32), k)


class LearnedController(_ActionController):
    """A saved agent (:func:`~dfmpc.agents.saved.load_agent`), deterministic, on the observation the
    environment gives for ``(x, o, k)``.  A residual agent (trained with ``residual:``, see
    :mod:`dfmpc.agents.residual`) also sees its base input, and its action corrects it; ``wrapped`` is
    the environment as the evaluation built it (behind its shield, whose candidate may be the base)."""

    def __init__(self, agent: Any, env: Any, wrapped: Any = None) -> None:
        super().__init__(env)
        self.agent = agent
        meta = agent.meta or {}
        residual = meta.get("residual")
        #: the agent saw ``u_(k-1)`` after ``k`` (it trained with the env option ``observe_input``)
        self.observe_input = bool(((meta.get("env") or {}).get("options") or {}).get("observe_input"))
        self.residual: Any = None
        if residual:
            from .residual import BaseInput

            self.residual = (
                BaseInput(wrapped if wrapped is not None else env, residual["base"]),
                float(residual["scale"]),
            )

    def reset(self, seed: int | None = None) -> None:
        if self.residual is not None:
            self.residual[0].reset()

    def act(self, x: Any, o: Any, k: int, proposal: Any = None) -> StepResult:
        obs = self.env.observation_of(x, o, k)
        if self.observe_input and not self.env.config.observe_input:  # the loop's last applied input
            obs = np.concatenate([obs, np.asarray(self.env.last_input, np.float32)])
        if self.residual is None:
            return self._step(self.agent.predict(obs, deterministic=True)[0], k)
        base, scale = self.residual
        u_base, _, offer = base()
        seen = np.concatenate([obs, np.clip(self.env.physical_to_action(u_base, exact=True), -1.0, 1.0)])
        correction = np.clip(np.asarray(self.agent.predict(seen, deterministic=True)[0], float), -1.0, 1.0)
        lo, hi = self.env.scenario.U.bounding_box()
        u = np.clip(u_base + scale * correction, lo, hi)
        action = np.clip(self.env.physical_to_action(u, exact=True), -1.0, 1.0)
        info: dict[str, Any] = {"action": action, "base_input": u_base}
        if offer is not None:
            info["offer"] = offer  # the DFMPC's policy, for the certified shield that filters the action
        return unsolved_step(u, k, info)


def env_action(res: StepResult, env: Any) -> Any:
    """What a closed loop passes to ``env.step`` for a controller's step: a policy's own action as it
    is, a controller's input exactly (float64: a float32 round trip would move it by ~1e-7 m/s^2),
    and with an offered policy both as a :class:`~dfmpc.agents.shield.Proposal` for the shield."""
    base = env.unwrapped
    action = res.info["action"] if "action" in res.info else base.physical_to_action(res.u, exact=True)
    if res.info.get("offer") is not None:
        from .shield import Proposal

        return Proposal(action, res.info["offer"])
    return action


class BrakeController:
    """Decelerate to standstill and hold (:func:`~dfmpc.controllers.base.brake_input`)."""

    def __init__(self, env: Any) -> None:
        self.scenario = env.scenario

    def reset(self, seed: int | None = None) -> None:
        pass

    def act(self, x: Any, o: Any, k: int, proposal: Any = None) -> StepResult:
        return unsolved_step(brake_input(self.scenario, np.asarray(x, float)), k)
