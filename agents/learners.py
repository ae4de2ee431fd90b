"""Which action an off-policy learner stores behind the shield (``shield.learner_action``).

Behind the shield the environment applies ``u_0``, not the proposal ``a``.  Two choices:

* ``proposed`` (SB3's default): the replay buffer holds ``(s, a, r, s')``.  The transition was
  caused by the shield's input, so the learner sees an action that does not cause what follows;
  the shield's correction penalty ``beta |u_0 - a|`` (``shield.beta``) tells it that ``a`` was
  corrected.  The only choice for PPO, whose log-probabilities are those of ``a``.
* ``applied``: the buffer holds ``(s, u_0, r, s')`` with ``u_0`` as a normalised action
  (``info["shield"]["applied_action"]``): the transitions the environment really made.

:func:`learner_class` returns SB3's SAC/TD3 or the thin subclass that stores the applied action.
A saved model is a plain SB3 model either way (``SAC.load`` reads it).
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np

from ..core.errors import ValidationError

LEARNER_ACTIONS = ("proposed", "applied")


class _StoresAppliedAction:
    """Mixin for SB3 off-policy algorithms: store the shield's applied action in the replay buffer."""

    def _store_transition(self, replay_buffer: Any, buffer_action: np.ndarray, *args: Any, **kwargs: Any) -> None:
        infos = args[3] if len(args) > 3 else kwargs["infos"]
        applied = [(info.get("shield") or {}).get("applied_action") for info in infos]
        if all(a is not None for a in applied):
            act = np.asarray(applied, dtype=np.float64).reshape(buffer_action.shape)
            buffer_action = self.policy.scale_action(act).astype(buffer_action.dtype)  # type: ignore[attr-defined]
        super()._store_transition(replay_buffer, buffer_action, *args, **kwargs)  # type: ignore[misc]


@functools.lru_cache(maxsize=None)
def learner_class(algo: str, learner_action: str) -> Any:
    """The SB3 class for ``algo`` that stores ``learner_action`` (see the module docstring)."""
    from stable_baselines3 import PPO, SAC, TD3

    if learner_action not in LEARNER_ACTIONS:
        raise ValidationError("shield.learner_action", f"one of {list(LEARNER_ACTIONS)}", learner_action)
    base: Any = {"ppo": PPO, "sac": SAC, "td3": TD3}[algo]
    if learner_action == "proposed":
        return base
    if algo == "ppo":
        raise ValidationError(
            "shield.learner_action", "'proposed' for PPO (on-policy: it learns from its own actions)", learner_action
        )
    return type(f"{base.__name__}StoresApplied", (_StoresAppliedAction, base), {})
