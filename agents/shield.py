"""Safety shields over any policy: ``DFMPCShield`` (the DFMPC as a predictive safety filter) and
the baselines it is compared with, ``NominalShield`` and ``CBFShield``; :func:`make_shield` builds one
by name (the ``+shield:filter=...`` of a controller spec).

* ``filter="dfmpc"`` (:class:`DFMPCShield`): the robust shield below, in either mode, and with
  ``action="replace"`` the DFMPC's own input instead of the projection whenever the proposal is
  unsafe (Krasowski et al., TMLR 2023, compare projection, replacement and masking).
* ``filter="nominal"`` (:class:`NominalShield`): a nominal predictive safety filter in the manner of
  Wabersich & Zeilinger: the proposal projected onto the first inputs of plans that keep every row
  along the nominal environment prediction only (:class:`~dfmpc.controllers.baselines.NominalMPC`).
* ``filter="cbf"`` (:class:`CBFShield`): a one-step robust control-barrier-function QP with the
  humans' worst-case accelerations in ``V`` (:class:`~dfmpc.controllers.cbf.RobustCBFFilter`).

The two baselines keep no guarantee (they ignore either the spread of the predictions or what comes
after the next step); they are here to measure what the robust shield buys.  All shields write the
same ``info["shield"]`` keys (below; ``filter`` and ``action`` say which shield answered, and the
candidate keys stay unchecked for the baselines, which have no shifted candidate).

``DFMPCShield``:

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

**Order of wrappers.**  The shield certifies the input it hands to the environment, so nothing
between them may change it: action wrappers go *outside* the shield,
``RescaleAction(DFMPCShield(env), -6.0, 4.0)``, where they change only what the policy proposes.
Inside, the shield refuses them at construction (:func:`check_wrappers`: every ``ActionWrapper``
and every wrapper with another action space, named in the error), and at every step it compares
the input that the environment applied (``env.unwrapped.last_input``) with its own and raises on a
mismatch.  Observation, reward and info wrappers, ``TimeLimit``, ``OrderEnforcing`` and
``PassiveEnvChecker`` may sit inside.
Works inside SB3's ``DummyVecEnv`` and ``SubprocVecEnv`` (guard the script with
``if __name__ == "__main__":`` for the latter).

``info["shield"]`` at every step: ``filter``, ``action``, ``mode``, ``path`` (what answered:
``"slice"``, ``"first_step"``, ``"cached_interval"``, ``"unconstrained"``, ``"rowgen"`` - the QP -,
``"replaced"`` (the DFMPC's own input), ``"nominal-filter"``, ``"cbf"``, or ``"fallback:<kind>"``),
``intervened`` (``|u_0 - a| > 1e-6``), ``correction`` ``|u_0 - a|`` [m/s^2], ``proposed``,
``applied`` [m/s^2], ``status``, ``fallback``, ``fallback_kind``, ``candidate_feasible``,
``candidate_violation`` (the shifted candidate's worst row over ``W_k``, ``None`` when not checked),
``solve_time`` [s] (only with ``timing=True``: a time differs from run to run), ``recovery``,
``applied_action`` (the applied input as a normalised action in
float64: what an off-policy learner stores with ``learner_action: applied``, see
:mod:`dfmpc.agents.learners`).  At the end of an episode ``info["shield_episode"]`` holds the
episode totals (the per-episode recursive-feasibility log): ``steps``, ``interventions``,
``mean_correction``, ``fallbacks``, ``solver_failures``, ``candidate_feasible_all``,
``violations``, ``max_violation``, ``assumption_failures`` (steps where the humans left ``V`` or
``O(t)``, see the environment's ``info["assumption_violation"]``), ``max_assumption_violation``.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np

from ..controllers.base import Controller, StepResult
from ..controllers.baselines import BaselineController, NominalMPC
from ..controllers.cbf import RobustCBFFilter
from ..controllers.filter import INTERVENTION_THRESHOLD, MODES, Mode, SafetyFilter
from ..controllers.plan import Offer
from ..controllers.settings import ControllerSettings
from ..core.errors import ValidationError
from ..envs.statistics import ASSUMPTION_TOL, SafetyTally
from ..ocp.first_step import StartBox
from .adapters import AdapterFactory, StateAdapter, adapter_for

log = logging.getLogger("dfmpc.shield")

#: The shields by name (:func:`make_shield`, ``+shield:filter=...``).
FILTERS = ("dfmpc", "nominal", "cbf")
#: What the DFMPC shield applies to an unsafe proposal: its projection, or the DFMPC's own input.
ACTIONS = ("project", "replace")


def wrappers_between(env: gym.Env) -> list[gym.Wrapper]:
    """The wrappers between ``env`` and its unwrapped environment, outermost first."""
    chain = []
    while isinstance(env, gym.Wrapper):
        chain.append(env)
        env = env.env
    return chain


def check_wrappers(env: gym.Env) -> tuple[str, ...]:
    """Refuse a wrapper between a shield and its environment that may change an action.

    The shield's guarantee holds for the input it certifies, so that input must reach the
    environment unchanged.  Refused (:class:`~dfmpc.core.errors.ValidationError` naming the wrapper):
    every :class:`gymnasium.ActionWrapper` (``RescaleAction``, ``ClipAction``, ``TransformAction``,
    ``DiscretizeAction``, ...) and every wrapper whose action space differs from the environment's
    (a ``Discrete`` wrapper, say).  Observation, reward and info wrappers, ``TimeLimit``,
    ``OrderEnforcing``, ``PassiveEnvChecker`` and ``RecordEpisodeStatistics`` pass.  A wrapper of any
    other kind that changes the action in its ``step`` is caught at that step: the shield compares
    the input the environment applied with its own (:meth:`Shield.step`).  Returns the names of the
    wrappers, outermost first."""
    base = env.unwrapped
    names = []
    for wrapper in wrappers_between(env):
        name = type(wrapper).__name__
        names.append(name)
        if isinstance(wrapper, gym.ActionWrapper) or wrapper.action_space != base.action_space:
            raise ValidationError(
                "env",
                "an environment whose wrappers leave actions untouched (put action wrappers outside the "
                f"shield: {name}(DFMPCShield(env)), not DFMPCShield({name}(env)))",
                f"{name}, which changes actions"
                + (f" (action space {wrapper.action_space})" if wrapper.action_space != base.action_space else ""),
            )
    return tuple(names)


@dataclass(frozen=True, eq=False)
class Proposal:
    """A normalised action with a policy offered to the certified shield in the same step
    (:class:`~dfmpc.controllers.plan.Offer`, e.g. a DFMPC solve's ``mu`` and ``M``): the shield
    certifies the policy row by row and, once certified, lets proposals on its slice pass.  Pass it
    to :meth:`Shield.step` in place of the action; the exact mode and the baselines ignore the offer."""

    action: Any
    offer: Offer | None = None


class Shield(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """A safety filter between a policy and a ``dfmpc/Platoon-v0`` environment (the base of the shields).

    A subclass sets :attr:`controller`: a :class:`~dfmpc.controllers.base.Controller` whose
    ``act(x, o, k, proposal)`` returns the input to apply for the proposed input.  The base turns the
    policy's normalised action into that proposal, applies the answer, writes ``info["shield"]`` and
    keeps the episode's :class:`~dfmpc.envs.statistics.SafetyTally`.

    Parameters
    ----------
    env:
        The environment (``gym.make("dfmpc/Platoon-v0", ...)``).  Wrappers between it and the shield
        must leave actions untouched (:func:`check_wrappers`): put action wrappers outside the shield,
        ``RescaleAction(DFMPCShield(env), ...)``.
    beta:
        Reward shaping: subtract ``beta * |u_0 - a|`` from the reward (default 0: off).
    """

    #: ``info["shield"]["filter"]``
    filter_name = "shield"
    controller: Controller

    def __init__(
        self,
        env: gym.Env,
        beta: float = 0.0,
        timing: bool = False,
        adapter: AdapterFactory | None = None,
        **recorded: Any,
    ) -> None:
        # recorded with the env's spec, so that gym.make(env.spec) (and check_env) rebuild the shield
        if adapter is not None:
            recorded["adapter"] = adapter
        gym.utils.RecordConstructorArgs.__init__(self, beta=beta, timing=timing, **recorded)
        gym.Wrapper.__init__(self, env)
        #: the environment as the shield sees it (:mod:`dfmpc.agents.adapters`): ``adapter(env)``, or
        #: chosen by the environment's kind (dfmpc/Platoon-v0, highway-env's highway-v0)
        self.adapter: StateAdapter = adapter_for(env, adapter)
        #: the wrappers between the shield and the environment, outermost first (:func:`check_wrappers`)
        self.wrappers = check_wrappers(env)
        if not (isinstance(beta, (int, float)) and beta >= 0 and np.isfinite(beta)):
            raise ValidationError("beta", "a finite number >= 0", beta)
        self.beta = float(beta)
        #: put the step's ``solve_time`` [s] in ``info["shield"]`` (off by default: the info of a step is
        #: then the same in every run, as Gymnasium's determinism check expects; the tally keeps the times)
        self.timing = bool(timing)
        self._solve_time = 0.0
        self.mode = "-"
        self.action = "project"

    @property
    def tally(self) -> SafetyTally:
        """The episode's safety tally: the environment's own (:attr:`~dfmpc.envs.platoon.PlatoonEnv.tally`),
        which counts its steps; the shield adds what answered each of them."""
        return self.adapter.tally

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, options=options)
        self.controller.reset()
        self.adapter.on_reset(info)
        return obs, info

    def filter(self, action: Any) -> tuple[np.ndarray, dict[str, Any]]:
        """The safe input for a proposed (normalised) action, without stepping the environment; the
        action may be a :class:`Proposal` (an action with an offered policy)."""
        offer = None
        if isinstance(action, Proposal):
            action, offer = action.action, action.offer
        a = np.asarray(action, dtype=float).reshape(-1)
        if not np.all(np.isfinite(a)):
            raise ValidationError("action", "finite values", a)
        base = self.adapter
        proposed = np.asarray(base.action_to_physical(np.clip(a, -1.0, 1.0)), dtype=float).reshape(-1)
        x, o, k = base.state
        res = self._answer(x, o, k, proposed, offer)
        applied = np.asarray(res.u, float).reshape(-1)
        correction = float(np.linalg.norm(applied - proposed))
        path = f"fallback:{res.fallback_kind}" if res.fallback else str(res.solution.info.get("method", res.status))
        info = {
            "filter": self.filter_name,
            "action": self.action,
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
            # None when not checked (not NaN: a step's info compares equal to itself, as check_env expects)
            "candidate_violation": float(res.candidate_violation) if res.candidate_checked else None,
            # the DFMPC's recovery when the humans left the prediction sets (settings.recovery):
            # {"invalid_state": by, "widened": total, "widened_rows": n}, {} when the assumption held
            "recovery": dict(res.solution.info.get("recovery", {})) if res.solution is not None else {},
        }
        self._solve_time = float(res.solve_time)
        if self.timing:
            info["solve_time"] = self._solve_time
        return applied, info

    def _answer(self, x: Any, o: Any, k: int, proposed: np.ndarray, offer: Offer | None = None) -> StepResult:
        """The controller's answer to the proposed input [m/s^2] (the baselines take no offer)."""
        return self.controller.act(x, o, k, proposal=proposed)

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        applied, sinfo = self.filter(action)
        base = self.adapter
        # float64 on purpose: a float32 round trip would move the applied input by ~1e-7 m/s^2,
        # enough to erase the solver's safety margin on active constraints
        inner_action = np.clip(base.physical_to_action(applied, exact=True), -1.0, 1.0)
        note = (
            f"shield: proposed {_inputs(sinfo['proposed'])} -> applied {_inputs(applied)} m/s^2"
            + ("  (corrected)" if sinfo["intervened"] else "  (passed)"),
            bool(sinfo["intervened"]),
        )
        if hasattr(self.env.unwrapped, "render_note"):
            self.env.unwrapped.render_note = note  # drawn on the frames of render() / RecordVideo
        obs, reward, terminated, truncated, info = self.env.step(inner_action)
        self._check_applied(applied, np.asarray(base.last_input, float).reshape(-1))
        reward = float(reward)
        base.on_step(info, reward, bool(terminated))
        if self.beta > 0:
            penalty = self.beta * sinfo["correction"]
            reward -= penalty
            info.setdefault("reward_terms", {})["shield_penalty"] = -penalty
        self.tally.add_answer({**sinfo, "solve_time": self._solve_time})  # the environment counted the step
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

    def _check_applied(self, applied: np.ndarray, received: np.ndarray) -> None:
        """The environment must have applied the shield's input (to the round-off of the action map)."""
        if not np.allclose(received, applied, rtol=1e-9, atol=1e-9):
            raise ValidationError(
                "env",
                f"the shield's input {applied.tolist()} m/s^2 applied by the environment (a wrapper between them "
                f"changed the action: {', '.join(self.wrappers) or 'none'}; put action wrappers outside the shield)",
                f"{received.tolist()} m/s^2 applied",
            )

    def episode_totals(self) -> dict[str, Any]:
        """The episode's :class:`~dfmpc.envs.statistics.SafetyTally` so far (``info["shield_episode"]``)."""
        return self.tally.summary()


class DFMPCShield(Shield):
    """Predictive safety filter around a ``dfmpc/Platoon-v0`` environment (module docstring).

    Parameters
    ----------
    env:
        The environment (``gym.make("dfmpc/Platoon-v0", ...)``, possibly wrapped).
    mode:
        ``"certified"`` (default) or ``"exact"`` (module docstring).
    beta:
        Reward shaping: subtract ``beta * |u_0 - a|`` from the reward (default 0: off).
    action:
        ``"project"`` (default): apply the filtered input; ``"replace"``: when the proposal is unsafe
        (the mode's filter moves it), apply the DFMPC's own input instead, whose policy becomes the
        plan that the next step's candidate shifts.  The guarantee is the same (that policy is in
        ``Pi_k``); a step costs one DFMPC solve more whenever it intervenes.  Should that solve fail,
        the filtered input is applied (path ``"replace-failed"``).
    **filter_options:
        ``solver``, ``policy``, ``slice_filter``, ``cache_size``, ``first_step_cache``, ``fault_rate``,
        ``fault_seed``, ``fault_after``: passed to :class:`~dfmpc.controllers.filter.SafetyFilter` (in
        the exact mode ``slice_filter``
        and ``cache_size`` choose how often the exact answer is found without a QP; they never change
        it).
    allow_infeasible_start:
        Shield a scenario whose OCP has no solution from its initial state at ``k = 0`` (refused by
        default, as ``dfmpc check`` refuses it: every step would then apply the emergency input).
    recovery:
        What happens when the humans leave the prediction sets (``ControllerSettings.recovery``):
        ``"resolve"`` (default) solves from the measured state on the least widening of an empty
        ``W_k``; ``"none"`` leaves such steps to the fallback.  ``info["shield"]["recovery"]`` says
        what was done (docs/assumptions.md).
    """

    filter_name = "dfmpc"
    controller: SafetyFilter

    def __init__(
        self,
        env: gym.Env,
        mode: Mode = "certified",
        beta: float = 0.0,
        recovery: str = "resolve",
        action: str = "project",
        timing: bool = False,
        allow_infeasible_start: bool = False,
        adapter: AdapterFactory | None = None,
        **filter_options: Any,
    ) -> None:
        recorded = {"mode": mode, "recovery": recovery, "action": action, **filter_options}
        if allow_infeasible_start:
            recorded["allow_infeasible_start"] = True
        super().__init__(env, beta, timing, adapter, **recorded)
        if mode not in MODES:
            raise ValidationError("mode", f"one of {list(MODES)}", mode)
        if action not in ACTIONS:
            raise ValidationError("action", f"one of {list(ACTIONS)}", action)
        self.mode: Mode = mode  # type: ignore[assignment]
        self.action = action
        base = self.adapter
        sc = base.scenario
        if not allow_infeasible_start:
            _require_feasible_start(sc)
        low, high = base.initial_range
        self.controller = SafetyFilter(
            sc,
            mode=mode,
            start_box=StartBox.around(sc.x0, sc.o0, low, high),
            control=ControllerSettings(recovery=recovery),
            **filter_options,
        )

    def candidate_input(self) -> np.ndarray:
        """The first input of the shield's own plan at the environment's state [m/s^2]: the shifted
        candidate (Proposition 2), at the first step of an episode the first-step ``"mpc"`` policy,
        and where neither exists (a fallback dropped the plan, a start outside the box) the DFMPC's
        own solve; zeros when that fails too.  A residual agent's ``base="candidate"``."""
        x, o, k = self.adapter.state
        filt = self.controller
        u = filt.candidate_input(o, k) if k > 0 else filt.first_step_input(x, o)
        if u is None:
            sol = filt.dfmpc.solve(x, o, k)
            u = np.asarray(sol.u0, float) if sol.feasible else None
        return np.zeros(self.adapter.scenario.m) if u is None else np.asarray(u, float)

    def _answer(self, x: Any, o: Any, k: int, proposed: np.ndarray, offer: Offer | None = None) -> StepResult:
        """The filter's state-level answer (:meth:`SafetyFilter.certify_action`); with
        ``action="replace"`` a changed input becomes the DFMPC's own."""
        cert = self.controller.certify_action(x, o, k, proposed, offer=offer)
        if self.action != "replace" or cert.step.fallback or not cert.changed:
            return cert.step
        return self.controller.replace(cert.step, x, o, k)


_FEASIBLE_STARTS: dict[Any, dict[str, Any]] = {}


def _require_feasible_start(scenario: Any) -> None:
    """Refuse a scenario whose OCP has no solution from its initial state at ``k = 0`` (as ``dfmpc check``
    does): the shield would apply its emergency input at every step.  Solved once per scenario."""
    from ..controllers.dfmpc import first_step_solve

    first = _FEASIBLE_STARTS.get(scenario.config)
    if first is None:
        first = _FEASIBLE_STARTS[scenario.config] = first_step_solve(scenario)
    if not first["feasible"]:
        raise ValidationError(
            "scenario",
            "a scenario whose OCP has a solution from its initial state at k = 0 (dfmpc check)",
            f"{scenario.name} ({first['status']})",
            "the shield would apply its emergency input at every step; dfmpc check --scenario FILE says why, "
            "and allow_infeasible_start=True shields it anyway",
        )


class NominalShield(Shield):
    """The nominal predictive safety filter (module docstring) around a ``dfmpc/Platoon-v0``
    environment; ``solver`` is the QP solver (PIQP by default)."""

    filter_name = "nominal"

    def __init__(
        self,
        env: gym.Env,
        beta: float = 0.0,
        solver: str = "PIQP",
        timing: bool = False,
        adapter: AdapterFactory | None = None,
    ) -> None:
        super().__init__(env, beta, timing, adapter, solver=solver)
        self.controller = BaselineController(NominalMPC(self.adapter.scenario, solver=solver))


class CBFShield(Shield):
    """The robust CBF filter (module docstring) around a ``dfmpc/Platoon-v0`` environment; ``gamma``
    is the barriers' decay rate in ``(0, 1]`` (:class:`~dfmpc.controllers.cbf.RobustCBFFilter`)."""

    filter_name = "cbf"

    def __init__(
        self,
        env: gym.Env,
        beta: float = 0.0,
        gamma: float = 0.5,
        solver: str = "PIQP",
        timing: bool = False,
        adapter: AdapterFactory | None = None,
    ) -> None:
        super().__init__(env, beta, timing, adapter, gamma=gamma, solver=solver)
        self.controller = RobustCBFFilter(self.adapter.scenario, gamma=gamma, solver=solver)


def make_shield(
    env: gym.Env, filter: str = "dfmpc", mode: str = "certified", action: str = "project", **kwargs: Any
) -> Shield:
    """The shield ``filter`` (one of :data:`FILTERS`) around ``env``; ``mode`` and ``action`` belong to
    the DFMPC shield (the baselines have one mode and only project), ``kwargs`` go to the class."""
    if filter not in FILTERS:
        raise ValidationError("filter", f"one of {list(FILTERS)}", filter)
    if filter == "dfmpc":
        return DFMPCShield(env, mode=mode, action=action, **kwargs)  # type: ignore[arg-type]
    if mode not in ("-", "certified") or action != "project":
        raise ValidationError(
            "filter", "dfmpc for mode or action options (the baselines have one mode and project)", filter
        )
    return NominalShield(env, **kwargs) if filter == "nominal" else CBFShield(env, **kwargs)


def _inputs(u: np.ndarray) -> str:
    """``+1.25`` for one input, ``(+1.25, -0.50)`` for several (the rendered shield note)."""
    values = [f"{float(v):+.2f}" for v in np.ravel(u)]
    return values[0] if len(values) == 1 else "(" + ", ".join(values) + ")"
