"""A Lagrangian safe-RL baseline for SB3: a multiplier on the episode cost, updated towards a limit.

The constrained problem of Safety-Gymnasium, ``max E[return]  s.t.  E[episode cost] <= d``, with
the per-step cost ``c_k = info["cost"]`` (1 on a step that violates a constraint), relaxed to
``max_pi min_{lambda >= 0} E[return] - lambda (E[episode cost] - d)``:

* :class:`CostPenalty` (a wrapper) gives the learner ``r_k - lambda c_k``;
* :class:`LagrangianCallback` does the dual step after every rollout that finished at least one
  episode: ``lambda <- clip(lambda + lr (J_c - d), 0, lambda_max)``, with ``J_c`` the mean episode
  cost of the episodes finished since the last update (gradient ascent on the dual, the update of
  OmniSafe's ``Lagrange`` with plain SGD in place of Adam).

With PPO this is PPO-Lagrangian in its reward-shaping form (the penalty enters the rewards, so one
value function learns ``r - lambda c``), with SAC it is SAC-Lagrangian the same way.  ``Monitor``
and the episode log record the environment's own reward: the wrapper sits outside ``Monitor``,
and the callback logs ``lagrangian/multiplier`` and ``lagrangian/episode_cost``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from ..core.errors import ValidationError


@dataclass(frozen=True)
class LagrangianSection:
    """``lagrangian:`` of a training YAML (absent: no multiplier)."""

    cost_limit: float = 0.0  # d: allowed violating steps per episode
    lr: float = 0.05  # dual step size [multiplier per unit of episode cost]
    initial: float = 0.0  # lambda at the start
    max_multiplier: float = 100.0  # upper clip of lambda

    def __post_init__(self) -> None:
        for name in ("cost_limit", "lr", "initial", "max_multiplier"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValidationError(f"lagrangian.{name}", "a finite number >= 0", v)
        if self.initial > self.max_multiplier:
            raise ValidationError("lagrangian.initial", f"at most max_multiplier ({self.max_multiplier})", self.initial)


def dual_step(multiplier: float, episode_cost: float, section: LagrangianSection) -> float:
    """One projected gradient-ascent step on the dual: ``clip(lambda + lr (J_c - d), 0, lambda_max)``."""
    value = multiplier + section.lr * (episode_cost - section.cost_limit)
    return float(min(max(value, 0.0), section.max_multiplier))


class CostPenalty(gym.Wrapper):
    """Reward ``r - multiplier * info["cost"]``; the multiplier is set by :class:`LagrangianCallback`."""

    def __init__(self, env: gym.Env, multiplier: float = 0.0) -> None:
        super().__init__(env)
        self.multiplier = float(multiplier)

    def set_multiplier(self, value: float) -> None:
        self.multiplier = float(value)

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        penalty = self.multiplier * float(info.get("cost", 0.0))
        info["lagrangian_penalty"] = -penalty
        return obs, float(reward) - penalty, terminated, truncated, info


class LagrangianCallback(BaseCallback):
    """The dual update of :mod:`dfmpc.agents.lagrangian`; the env must be wrapped in :class:`CostPenalty`."""

    def __init__(self, section: LagrangianSection, verbose: int = 0) -> None:
        super().__init__(verbose)
        self.section = section
        self.multiplier = float(section.initial)
        self.history: list[tuple[int, float, float]] = []  # (timesteps, J_c, multiplier after the step)
        self._costs: list[float] = []

    def state(self) -> dict[str, Any]:
        """What a resumable checkpoint keeps: the multiplier, its history and the pending costs."""
        return {"multiplier": self.multiplier, "history": [list(h) for h in self.history], "costs": list(self._costs)}

    def restore(self, state: dict[str, Any]) -> None:
        self.multiplier = float(state["multiplier"])
        self.history = [(int(t), float(j), float(m)) for t, j, m in state.get("history", [])]
        self._costs = [float(c) for c in state.get("costs", [])]

    def _on_training_start(self) -> None:
        self.training_env.env_method("set_multiplier", self.multiplier)

    def _on_step(self) -> bool:
        infos = self.locals.get("infos", [])
        dones = self.locals.get("dones", np.zeros(len(infos), dtype=bool))
        for info, done in zip(infos, dones):
            if done:
                self._costs.append(float(info.get("episode_cost", 0.0)))
        return True

    def _on_rollout_end(self) -> None:
        if not self._costs:
            return
        j_c = float(np.mean(self._costs))
        self._costs.clear()
        self.multiplier = dual_step(self.multiplier, j_c, self.section)
        self.training_env.env_method("set_multiplier", self.multiplier)
        self.history.append((int(self.num_timesteps), j_c, self.multiplier))
        self.logger.record("lagrangian/multiplier", self.multiplier)
        self.logger.record("lagrangian/episode_cost", j_c)
