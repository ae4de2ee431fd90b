"""Residual learning on top of the DFMPC: the policy's action is a correction added to a base input.

:class:`ResidualDFMPC` wraps a ``dfmpc/Platoon-v0`` environment (usually behind
:class:`~dfmpc.agents.shield.DFMPCShield`): it appends the base input (normalised to ``[-1, 1]`` like
an action) to the observation, and applies ``base + scale * action`` [m/s^2], clipped to ``U``, so
the agent starts from the controller's answer and learns what the prediction sets leave out (the
actual drivers).  Behind the shield every applied input is still certified, so the correction can
lower the cost but never break the guarantee.  Two bases:

* ``base="candidate"`` (default): the first input of the shield's shifted candidate, the plan it
  applied at the last step moved on by one step (Proposition 2), known without a solve; at the first
  step of an episode, the first input of the shield's first-step ``"mpc"`` policy (certified for
  every start in the box, computed once); a DFMPC solve only where neither exists.
* ``base="dfmpc"``: the DFMPC's own input at every step (a
  :class:`~dfmpc.controllers.dfmpc.DFMPC` solve at the measured state), one solve per step; where
  the solve fails, the candidate as above.  Its policy is offered to the shield with the proposal
  (:class:`~dfmpc.agents.shield.Proposal`), which certifies it and adds its slice to
  the certified mode's anchors, so that the base input itself is never corrected.

``info["residual"]``: ``base`` (which), ``base_input`` and ``proposed`` [m/s^2], ``base_time`` [s]
(what computing the base cost at this step).
"""

from __future__ import annotations

import time
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np

from ..controllers.plan import Offer
from ..core.errors import ValidationError

#: The base inputs of :class:`ResidualDFMPC`.
BASES = ("candidate", "dfmpc")


class BaseInput:
    """The base input of a step at the environment's state ``(x, o, k)`` (module docstring).

    ``env`` is the environment the agent acts on: a :class:`~dfmpc.agents.shield.DFMPCShield` itself
    (its candidate is the base ``"candidate"``, and it takes the DFMPC's offered policy), or, for
    ``base="dfmpc"`` only, any ``dfmpc/Platoon-v0`` environment.
    """

    def __init__(self, env: gym.Env, base: str) -> None:
        from .shield import DFMPCShield

        if base not in BASES:
            raise ValidationError("residual.base", f"one of {list(BASES)}", base)
        self.base = base
        self.env: Any = env.unwrapped
        self.shield: DFMPCShield | None = env if isinstance(env, DFMPCShield) else None
        if base == "candidate" and self.shield is None:
            raise ValidationError(
                "residual.base", "'dfmpc' unless the environment is a DFMPCShield (the candidate is its)", base
            )
        #: the stateless DFMPC solver of ``base="dfmpc"``: its plans are never applied as they are (the
        #: correction and the shield move them), so a closed loop's candidate would be meaningless
        self.solver: Any = None
        if base == "dfmpc":
            from ..controllers.dfmpc import DFMPC

            raw: Any = env.unwrapped
            self.solver = DFMPC(raw.scenario)

    def reset(self) -> None:
        if self.solver is not None:
            self.solver.reset()

    def __call__(self) -> tuple[np.ndarray, float, Offer | None]:
        """``(u_base [m/s^2], seconds it took, the DFMPC's policy to offer the shield or None)`` at the
        environment's current state."""
        x, o, k = self.env.state
        t0 = time.perf_counter()
        u, offer = None, None
        if self.solver is not None:
            sol = self.solver.solve(x, o, k)
            if sol.feasible and sol.mu is not None and sol.M is not None:
                u = np.asarray(sol.u0, float)
                # the DFMPC's policy as an anchor of the certified shield (which certifies it itself):
                # then the base input itself is never corrected, and proposals near it less
                offer = Offer(np.asarray(sol.mu), np.asarray(sol.M), "residual-base")
        if u is None and self.shield is not None:  # the candidate (or, at k = 0, the first-step policy)
            u = self.shield.candidate_input()
        if u is None:
            u = np.zeros(self.env.scenario.m)  # nothing solved: no base (the shield filters the proposal)
        offer = offer if self.shield is not None else None
        return np.asarray(u, float).reshape(-1), time.perf_counter() - t0, offer


class ResidualDFMPC(gym.Wrapper):
    """Actions as corrections of a base input (module docstring).

    Parameters
    ----------
    env:
        A :class:`~dfmpc.agents.shield.DFMPCShield` (required for ``base="candidate"``, and the one that
        takes the DFMPC's offered policy), or any ``dfmpc/Platoon-v0`` environment for ``base="dfmpc"``.
    base:
        ``"candidate"`` (default) or ``"dfmpc"``.
    scale:
        The correction at action 1 [m/s^2] (default 2).
    """

    def __init__(self, env: gym.Env, base: str = "candidate", scale: float = 2.0) -> None:
        super().__init__(env)
        if isinstance(scale, bool) or not isinstance(scale, (int, float)) or not (0 < scale < np.inf):
            raise ValidationError("residual.scale", "a number > 0 [m/s^2]", scale)
        self.scale = float(scale)
        self.base_input = BaseInput(env, base)
        space = env.observation_space
        assert isinstance(space, gym.spaces.Box)
        self.observation_space = gym.spaces.Box(
            np.concatenate([space.low, [-1.0]]).astype(np.float32),
            np.concatenate([space.high, [1.0]]).astype(np.float32),
            dtype=np.float32,
        )
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(env.unwrapped.scenario.m,), dtype=np.float32)  # type: ignore[attr-defined]
        self._u_base = np.zeros(env.unwrapped.scenario.m)  # type: ignore[attr-defined]
        self._base_time = 0.0
        self._offer: Offer | None = None

    def _observe(self, obs: Any) -> np.ndarray:
        self._u_base, self._base_time, self._offer = self.base_input()
        normalised = np.clip(self.env.unwrapped.physical_to_action(self._u_base, exact=True), -1.0, 1.0)  # type: ignore[attr-defined]
        return np.concatenate([np.asarray(obs, np.float32).reshape(-1), np.asarray(normalised, np.float32)])

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, options=options)
        self.base_input.reset()
        return self._observe(obs), info

    def proposal(self, action: Any) -> np.ndarray:
        """The input [m/s^2] that ``action`` proposes: the base plus the scaled correction, in ``U``."""
        a = np.asarray(action, float).reshape(-1)
        if not np.all(np.isfinite(a)):
            raise ValidationError("action", "finite values", a)
        lo, hi = self.env.unwrapped.scenario.U.bounding_box()  # type: ignore[attr-defined]
        return np.clip(self._u_base + self.scale * np.clip(a, -1.0, 1.0), lo, hi)

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        u = self.proposal(action)
        inner = np.clip(self.env.unwrapped.physical_to_action(u, exact=True), -1.0, 1.0)  # type: ignore[attr-defined]
        base, base_time = self._u_base.copy(), self._base_time
        if self._offer is not None:
            from .shield import Proposal

            obs, reward, terminated, truncated, info = self.env.step(Proposal(inner, self._offer))
        else:
            obs, reward, terminated, truncated, info = self.env.step(inner)
        info["residual"] = {
            "base": self.base_input.base,
            "base_input": base,
            "proposed": u,
            "base_time": base_time,
        }
        # also at the end: SB3 bootstraps a truncated episode's value from its last observation
        return self._observe(obs), reward, terminated, truncated, info
