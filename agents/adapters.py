"""What a shield needs from the environment it guards: the :class:`StateAdapter` protocol.

A shield certifies physical inputs for a scenario's state ``(x, o, k)``; an environment speaks in its
own observations and actions.  An adapter is the bridge, one per kind of environment:

* :attr:`StateAdapter.scenario`: the scenario whose sets the shield certifies against;
* :attr:`StateAdapter.state`: the environment's present ``(x, o, k)`` in that scenario's units;
* :meth:`StateAdapter.action_to_physical` / :meth:`StateAdapter.physical_to_action`: the map between
  the environment's action and the physical input;
* :attr:`StateAdapter.last_input`: the input the environment applied in its last step (the shield
  checks that it is its own);
* :attr:`StateAdapter.initial_range`: the box of ``(x, o)`` starts the first-step policies cover;
* :attr:`StateAdapter.tally`: the episode's :class:`~dfmpc.envs.statistics.SafetyTally`;
* :meth:`StateAdapter.on_reset` and :meth:`StateAdapter.on_step`: called after the environment's own
  ``reset`` and ``step``; an adapter whose environment does not report the safety signals computes
  them here (``info`` keys ``cost``, ``constraint_violation``, ``assumption_violation``, ...) and
  counts the step in its tally.

:class:`PlatoonAdapter` serves ``dfmpc/Platoon-v0``, which reports everything itself;
:class:`~dfmpc.agents.highway.HighwayAdapter` serves highway-env's ``highway-v0``.  A shield picks
the adapter from the environment (:func:`adapter_for`) unless it is given a factory
``adapter(env) -> StateAdapter``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol, runtime_checkable

import gymnasium as gym
import numpy as np

from ..core.errors import ValidationError
from ..core.scenario import Scenario
from ..envs.statistics import SafetyTally

__all__ = ["AdapterFactory", "PlatoonAdapter", "StateAdapter", "adapter_for"]


@runtime_checkable
class StateAdapter(Protocol):
    """The environment as a shield sees it (module docstring)."""

    @property
    def scenario(self) -> Scenario: ...

    @property
    def state(self) -> tuple[np.ndarray, np.ndarray, int]: ...

    @property
    def initial_range(self) -> tuple[np.ndarray, np.ndarray]: ...

    @property
    def last_input(self) -> np.ndarray: ...

    @property
    def tally(self) -> SafetyTally: ...

    def action_to_physical(self, action: Any) -> np.ndarray: ...

    def physical_to_action(self, u: Any, exact: bool = False) -> np.ndarray: ...

    def on_reset(self, info: dict[str, Any]) -> None: ...

    def on_step(self, info: dict[str, Any], reward: float, terminated: bool) -> None: ...


AdapterFactory = Callable[[gym.Env], StateAdapter]

#: what ``dfmpc/Platoon-v0`` provides (the attributes :class:`PlatoonAdapter` forwards)
PLATOON_ATTRIBUTES = (
    "scenario",
    "state",
    "initial_range",
    "action_to_physical",
    "physical_to_action",
    "last_input",
    "tally",
)


class PlatoonAdapter:
    """``dfmpc/Platoon-v0`` as a :class:`StateAdapter`: it keeps the scenario's state and reports the
    safety signals and its tally itself, so the hooks do nothing."""

    def __init__(self, env: gym.Env) -> None:
        base: Any = env.unwrapped
        for attr in PLATOON_ATTRIBUTES:
            if not hasattr(base, attr):
                raise ValidationError(
                    "env",
                    "a dfmpc/Platoon-v0 environment (with scenario and state), highway-env's highway-v0, or an "
                    "adapter for your environment (adapter=..., dfmpc.agents.adapters.StateAdapter)",
                    type(base).__name__,
                )
        self.env = base

    @property
    def scenario(self) -> Scenario:
        return self.env.scenario  # type: ignore[no-any-return]

    @property
    def state(self) -> tuple[np.ndarray, np.ndarray, int]:
        return self.env.state  # type: ignore[no-any-return]

    @property
    def initial_range(self) -> tuple[np.ndarray, np.ndarray]:
        return self.env.initial_range  # type: ignore[no-any-return]

    @property
    def last_input(self) -> np.ndarray:
        return np.asarray(self.env.last_input, float)

    @property
    def tally(self) -> SafetyTally:
        return self.env.tally  # type: ignore[no-any-return]

    def action_to_physical(self, action: Any) -> np.ndarray:
        return np.asarray(self.env.action_to_physical(action), float)

    def physical_to_action(self, u: Any, exact: bool = False) -> np.ndarray:
        return np.asarray(self.env.physical_to_action(u, exact=exact))

    def on_reset(self, info: dict[str, Any]) -> None:
        if hasattr(self.env, "render_note"):
            self.env.render_note = None

    def on_step(self, info: dict[str, Any], reward: float, terminated: bool) -> None:
        """Nothing: the environment counted the step in its own tally."""


def adapter_for(env: gym.Env, factory: AdapterFactory | None = None) -> StateAdapter:
    """The adapter of ``env``: ``factory(env)`` when given, highway-env's environments get
    :class:`~dfmpc.agents.highway.HighwayAdapter` with the built-in ``highway`` scenario, and anything
    else must be a ``dfmpc/Platoon-v0`` (:class:`PlatoonAdapter`)."""
    if factory is not None:
        adapter = factory(env)
        if not isinstance(adapter, StateAdapter):
            raise ValidationError(
                "adapter", "a factory env -> StateAdapter (dfmpc.agents.adapters)", type(adapter).__name__
            )
        return adapter
    if type(env.unwrapped).__module__.startswith("highway_env."):
        from .highway import HighwayAdapter

        return HighwayAdapter(env)
    return PlatoonAdapter(env)
