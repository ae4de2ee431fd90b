"""``DFMPCShield``: the DFMPC as a safety shield over any policy (predictive safety filter).

The wrapper hands every proposed action to a :class:`~dfmpc.controllers.filter.SafetyFilter` over
the DFMPC's robust policy set ``Pi_k`` and applies the filtered input.  Two modes:

* ``mode="certified"`` (default): the proposal is clipped to a certified sub-interval of the safe
  first inputs; every applied input is the first input of a policy certified row by row over
  ``W_k``, so recursive feasibility (Proposition 2) holds exactly as in the exact mode, and only
  the minimality of the correction is given up (``dfmpc bench`` measures how much).
* ``mode="exact"``: the exact projection onto the safe first inputs.

The candidate argument of Proposition 2 does not depend on the cost, so the filter inherits
recursive feasibility: with the assumptions satisfied the shielded closed loop never violates a
constraint, whatever the policy proposes.  When the solver fails, the first input of the
shifted candidate from the last solved step is applied and logged.

The wrapper needs the physical state, so it is a :class:`gymnasium.Wrapper` (not an
``ActionWrapper``); it reads ``env.unwrapped.state`` and the start box ``env.unwrapped.initial_range``.
Works inside SB3's ``DummyVecEnv`` and ``SubprocVecEnv`` (guard the script with
``if __name__ == "__main__":`` for the latter).

``info["shield"]`` at every step: ``mode``, ``path`` (what answered: ``"slice"``, ``"first_step"``,
``"cached_interval"``, ``"unconstrained"``, ``"rowgen"`` - the QP -, or ``"fallback:<kind>"``),
``intervened`` (``|u_0 - a| > 1e-6``), ``correction`` ``|u_0 - a|`` [m/s^2], ``proposed``,
``applied`` [m/s^2], ``status``, ``fallback``, ``fallback_kind``, ``candidate_feasible``,
``candidate_violation`` (the shifted candidate's worst row over ``W_k``, NaN when not checked),
``solve_time`` [s], ``recovery``, ``applied_action`` (the applied input as a normalised action in
float64: what an off-policy learner stores with ``learner_action: applied``, see
:mod:`dfmpc.agents.learners`).  At the end of an episode ``info["shield_episode"]`` holds the
episode totals (the per-episode recursive-feasibility log): ``steps``, ``interventions``,
``mean_correction``, ``fallbacks``, ``solver_failures``, ``candidate_feasible_all``,
``violations``, ``max_violation``, ``assumption_failures`` (steps where the humans left ``V`` or
``O(t)``, see the environment's ``info["assumption_violation"]``), ``max_assumption_violation``.
"""

from __future__ import annotations

import logging
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np

from ..controllers.dfmpc import Policy
from ..controllers.filter import MODES, Mode, SafetyFilter
from ..controllers.settings import ControllerSettings
from ..core.errors import ValidationError
from ..envs.statistics import ASSUMPTION_TOL, SafetyTally
from ..ocp.first_step import StartBox

log = logging.getLogger("dfmpc.shield")

INTERVENTION_THRESHOLD = 1e-6


class DFMPCShield(gym.Wrapper):
    """Predictive safety filter around a ``dfmpc/Platoon-v0`` environment.

    Parameters
    ----------
    env:
        The environment (``gym.make("dfmpc/Platoon-v0", ...)``, possibly wrapped).
    mode:
        ``"certified"`` (default) or ``"exact"`` (module docstring).
    beta:
        Reward shaping: subtract ``beta * |u_0 - a|`` from the reward (default 0: off).
    solver, policy, slice_filter, cache_size, first_step_cache, fault_rate, fault_seed, fault_after:
        Passed to :class:`~dfmpc.controllers.filter.SafetyFilter` (in the exact mode ``slice_filter``
        and ``cache_size`` choose how often the exact answer is found without a QP; they never change
        it).
    recovery:
        What happens when the humans leave the prediction sets (``ControllerSettings.recovery``):
        ``"resolve"`` (default) solves from the measured state on the least widening of an empty
        ``W_k``; ``"none"`` leaves such steps to the fallback.  ``info["shield"]["recovery"]`` says
        what was done (docs/assumptions.md).
    """

    def __init__(
        self,
        env: gym.Env,
        mode: Mode = "certified",
        beta: float = 0.0,
        solver: str = "PIQP",
        policy: Policy = "disturbance",
        slice_filter: bool = True,
        cache_size: int = 64,
        first_step_cache: Any = None,
        fault_rate: float = 0.0,
        fault_seed: int | None = None,
        fault_after: int = 0,
        recovery: str = "resolve",
    ) -> None:
        super().__init__(env)
        base: Any = env.unwrapped
        for attr in ("scenario", "state", "initial_range", "action_to_physical", "physical_to_action"):
            if not hasattr(base, attr):
                raise ValidationError(
                    "env", "a dfmpc/Platoon-v0 environment (with scenario and state)", type(base).__name__
                )
        if not (isinstance(beta, (int, float)) and beta >= 0 and np.isfinite(beta)):
            raise ValidationError("beta", "a finite number >= 0", beta)
        if mode not in MODES:
            raise ValidationError("mode", f"one of {list(MODES)}", mode)
        self.beta = float(beta)
        self.mode: Mode = mode
        sc = base.scenario
        low, high = base.initial_range
        self.controller = SafetyFilter(
            sc,
            mode=mode,
            start_box=StartBox.around(sc.x0, sc.o0, low, high),
            first_step_cache=first_step_cache,
            policy=policy,
            solver=solver,
            slice_filter=slice_filter,
            cache_size=cache_size,
            fault_rate=fault_rate,
            fault_seed=fault_seed,
            fault_after=fault_after,
            control=ControllerSettings(recovery=recovery),
        )
        self.tally = SafetyTally()

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, options=options)
        self.controller.reset()
        if hasattr(self.env.unwrapped, "render_note"):
            self.env.unwrapped.render_note = None
        self.tally = SafetyTally()
        return obs, info

    def filter(self, action: Any) -> tuple[np.ndarray, dict[str, Any]]:
        """The safe input for a proposed (normalised) action, without stepping the environment."""
        a = np.asarray(action, dtype=float).reshape(-1)
        if not np.all(np.isfinite(a)):
            raise ValidationError("action", "finite values", a)
        base: Any = self.env.unwrapped
        proposed = np.asarray(base.action_to_physical(np.clip(a, -1.0, 1.0)), dtype=float).reshape(-1)
        x, o, k = base.state
        res = self.controller.act(x, o, k, proposal=proposed)
        applied = np.asarray(res.u, float).reshape(-1)
        correction = float(np.linalg.norm(applied - proposed))
        path = f"fallback:{res.fallback_kind}" if res.fallback else str(res.solution.info.get("method", res.status))
        info = {
            "mode": self.mode,
            "path": path,
            "intervened": bool(correction > INTERVENTION_THRESHOLD),
            "correction": correction,
            "proposed": proposed.copy(),
            "applied": applied.copy(),
            "status": res.status,
            "fallback": bool(res.fallback),
            "fallback_kind": res.fallback_kind,
            "candidate_checked": bool(res.candidate_checked),
            "candidate_feasible": bool(res.candidate_feasible),
            "candidate_violation": float(res.candidate_violation),
            "solve_time": float(res.solve_time),
            # the DFMPC's recovery when the humans left the prediction sets (settings.recovery):
            # {"invalid_state": by, "widened": total, "widened_rows": n}, {} when the assumption held
            "recovery": dict(res.solution.info.get("recovery", {})) if res.solution is not None else {},
        }
        return applied, info

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        applied, sinfo = self.filter(action)
        base: Any = self.env.unwrapped
        # float64 on purpose: a float32 round trip would move the applied input by ~1e-7 m/s^2,
        # enough to erase the solver's safety margin on active constraints
        inner_action = np.clip(base.physical_to_action(applied, exact=True), -1.0, 1.0)
        note = (
            f"shield: proposed {float(sinfo['proposed'][0]):+.2f} -> applied {float(applied[0]):+.2f} m/s^2"
            + ("  (corrected)" if sinfo["intervened"] else "  (passed)"),
            bool(sinfo["intervened"]),
        )
        if hasattr(base, "render_note"):
            base.render_note = note  # drawn on the frames of render() / RecordVideo
        obs, reward, terminated, truncated, info = self.env.step(inner_action)
        reward = float(reward)
        if self.beta > 0:
            penalty = self.beta * sinfo["correction"]
            reward -= penalty
            info.setdefault("reward_terms", {})["shield_penalty"] = -penalty
        self.tally.add_step(info, reward)
        self.tally.add_answer(sinfo)
        assumption = float(info.get("assumption_violation", 0.0))
        if assumption > ASSUMPTION_TOL:
            log.warning(
                "k=%d: the humans left the prediction sets by %.3g (V or O(t)); the shield's guarantee "
                "assumes they stay inside",
                int(info.get("k", -1)),
                assumption,
            )
        sinfo["applied_action"] = np.asarray(inner_action, dtype=np.float64)
        info["shield"] = sinfo
        if terminated or truncated:
            info["shield_episode"] = self.episode_totals()
            if self.tally.violations:
                log.warning(
                    "shielded episode ended with %d violations (max %.3g)",
                    self.tally.violations,
                    self.tally.max_violation,
                )
        return obs, reward, terminated, truncated, info

    def episode_totals(self) -> dict[str, Any]:
        """The episode's :class:`~dfmpc.envs.statistics.SafetyTally` so far (``info["shield_episode"]``)."""
        return self.tally.summary()
