"""``DFMPCPolicy``: the DFMPC as the full controller, usable like any policy on ``dfmpc/Platoon-v0``.

Two ways to call it:

* ``policy.act(env)`` reads the exact physical state from ``env.unwrapped.state`` (recommended);
* ``policy.predict(obs)`` follows SB3's ``predict`` signature and reads the float32 observation
  ``(p_x, v_x, p_o1, v_o1, p_o2, v_o2, k)``; float32 rounding perturbs the state by ~1e-5 m.

Both return the normalised action of the environment (``act`` in float64, so that the applied
input is exactly the DFMPC's; ``predict`` in float32 like SB3).  The fallback of Proposition 2 (shifted
candidate) is applied by the wrapped :class:`~dfmpc.controllers.dfmpc.DFMPCController`; the last
:class:`~dfmpc.controllers.base.StepResult` is kept in ``policy.last``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..controllers.base import StepResult
from ..controllers.dfmpc import DFMPCController
from ..core.errors import ValidationError
from ..core.scenario import Scenario, load_scenario


class DFMPCPolicy:
    """Observation -> action with the DFMPC (closed loop with candidate fallback).

    Parameters
    ----------
    scenario:
        The scenario of the environment (``env.unwrapped.scenario``) or a built-in name.
    controller:
        Any closed-loop controller with ``reset()`` and ``act(x, o, k) -> StepResult`` (default: the
        DFMPC); baselines from :func:`dfmpc.controllers.make_controller` work too.
    """

    def __init__(self, scenario: Scenario | str = "paper", controller: Any = None, **kwargs: Any) -> None:
        self.scenario = load_scenario(scenario) if isinstance(scenario, str) else scenario
        self.controller = controller if controller is not None else DFMPCController(self.scenario, **kwargs)
        self.last: StepResult | None = None
        self._k_last = -1

    def reset(self) -> None:
        self.controller.reset()
        self.last = None
        self._k_last = -1

    def _action(self, x: np.ndarray, o: np.ndarray, k: int) -> np.ndarray:
        if k <= self._k_last:  # a new episode started without reset()
            self.controller.reset()
        self._k_last = k
        self.last = self.controller.act(x, o, k)
        lo, hi = self._bounds()
        u = np.asarray(self.last.u, float)
        # float64: the environment maps it back to the physical input without float32 round-off
        return np.clip(2.0 * (u - lo) / (hi - lo) - 1.0, -1.0, 1.0)

    def _bounds(self) -> tuple[np.ndarray, np.ndarray]:
        lo, hi = self.scenario.U.bounding_box()
        return lo, hi

    def act(self, env: Any) -> np.ndarray:
        """Action for the environment's current exact state."""
        x, o, k = env.unwrapped.state
        return self._action(np.asarray(x, float), np.asarray(o, float), int(k))

    def predict(
        self, observation: np.ndarray, state: Any = None, episode_start: Any = None, deterministic: bool = True
    ) -> tuple[np.ndarray, None]:
        """SB3-style ``predict`` from the observation ``(x, o, k)`` (single, unbatched)."""
        obs = np.asarray(observation, float).reshape(-1)
        n, n_o = self.scenario.n_x, self.scenario.n_o
        if obs.size != n + n_o + 1 or not np.all(np.isfinite(obs)):
            raise ValidationError("observation", f"a finite (x, o, k) of {n + n_o + 1} entries", observation)
        x, o, k = obs[:n], obs[n : n + n_o], int(round(obs[n + n_o]))
        if episode_start is not None and bool(np.any(episode_start)):
            self.reset()
        return self._action(x, o, k).astype(np.float32), None

    __call__ = predict
