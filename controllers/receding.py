"""The receding-horizon loop that the DFMPC controller and the safety filter share (Proposition 2).

Every step of a closed loop does the same around its answer:

1. build the shifted candidate of Proposition 2 from the last plan
   (:func:`~dfmpc.ocp.candidate.shift_disturbance_policy`) and check it row by row over ``W_k``
   (:func:`~dfmpc.ocp.candidate.check_candidate`); the check is a :class:`CandidateStep`, whose
   certified policies (:class:`Anchor`) and warm start (:class:`~dfmpc.ocp.warmstart.WarmStart`)
   the answer builds on;
2. answer: :meth:`RecedingHorizon._fast` (no QP) or :meth:`RecedingHorizon._solve` (the QP),
   retried at the first step of an episode, where no certified fallback exists yet;
3. fall back when the answer failed: the shifted candidate (certified when the assumptions hold),
   a certified anchor of the step, the minimal-risk input after an assumption failure, or the
   emergency input.  Every fallback is logged and returned in the :class:`~dfmpc.controllers.base.StepResult`.

:class:`~dfmpc.controllers.dfmpc.DFMPCController` answers with the OCP, and
:class:`~dfmpc.controllers.filter.SafetyFilter` with the projection of a proposed input; in the
manner of SB3's ``OnPolicyAlgorithm``, this base holds the loop and the subclasses what differs.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..core.errors import ValidationError
from ..core.prediction import AdmissibleSet
from ..core.threads import single_threaded_blas
from ..ocp.candidate import CandidateCheck, check_candidate, realized_input, shift_disturbance_policy
from ..ocp.solution import Solution
from ..ocp.warmstart import COLD, WarmStart
from .base import StepResult, emergency_input, project_onto_input_set, stop_input, validate_measurement
from .plan import CachedStep, ExactInputCache, Offer, Plan, StepContext, StepKey

__all__ = [
    "ASSUMPTION_EVIDENCE",
    "EMPTY",
    "FALLBACK_KINDS",
    "RETRYABLE",
    "Anchor",
    "CachedStep",
    "CandidateStep",
    "ExactInputCache",
    "Offer",
    "Plan",
    "RecedingHorizon",
    "StepContext",
    "StepKey",
]

log = logging.getLogger("dfmpc.controllers")

#: A shifted candidate infeasible by more than this is evidence that the humans left the prediction
#: sets (Proposition 2 makes it feasible up to floating point otherwise).
ASSUMPTION_EVIDENCE = 1e-3
#: Solver statuses worth retrying (a fault of the solver, not a verdict on the problem).
RETRYABLE = ("injected_fault", "solver_error", "max_iterations", "numerical_check_failed")
#: Values of :attr:`~dfmpc.controllers.base.StepResult.fallback_kind`.
FALLBACK_KINDS = ("", "candidate", "candidate-projected", "anchor", "stop", "emergency")


@dataclass(frozen=True, eq=False)
class Anchor:
    """A policy ``u = mu + M w`` certified in ``Pi_k`` row by row (``check.feasible``), with its check.

    ``source`` says where it comes from: ``"candidate"`` (the shifted candidate of Proposition 2) or
    ``"first-step:<objective>"`` (:mod:`dfmpc.ocp.first_step`).
    """

    mu: np.ndarray
    M: np.ndarray
    check: CandidateCheck
    source: str
    #: LP-duality certificates of its rows on the rows of ``W_k``, when known (first-step policies)
    multipliers: np.ndarray | None = None

    @property
    def u0(self) -> float:
        return float(self.mu[0])


@dataclass(frozen=True, eq=False)
class CandidateStep:
    """What the candidate check of one step found.

    Attributes
    ----------
    candidate:
        The shifted candidate ``(mu, M)``, or ``None`` at the first step of an episode.
    checked, feasible, violation:
        Whether the check ran, its verdict and the candidate's worst row value over ``W_k``
        (``inf`` when ``W_k`` is empty).
    check:
        The full :class:`~dfmpc.ocp.candidate.CandidateCheck` (``None`` when not checked).
    W:
        The admissible set the check used (``None`` when it was empty).
    anchors:
        Policies certified in ``Pi_k`` at this step: the candidate when feasible, or the first-step
        policies of the safety filter.
    warm:
        The warm start for the step's solve.
    """

    candidate: tuple[np.ndarray, np.ndarray] | None = None
    checked: bool = False
    feasible: bool = True
    violation: float = float("nan")
    check: CandidateCheck | None = None
    W: AdmissibleSet | None = None
    anchors: tuple[Anchor, ...] = ()
    warm: WarmStart = field(default=COLD)


#: The check of a step whose ``W_k`` turned out empty (the humans left the prediction sets).
EMPTY = CandidateStep(checked=True, feasible=False, violation=float("inf"))


class EpisodeState:
    """The episode-level state of :class:`RecedingHorizon`: reset, the replayable :meth:`prior`, and
    the warm state a caller may copy and restore (:meth:`warm_state`).  Kept apart from the step, which
    only reads it."""

    dfmpc: Any
    scenario: Any
    replayable: bool
    _prior: Any
    _started: bool
    _plan: Plan | None
    last_step: tuple[StepKey, CandidateStep] | None
    last_method: str

    def act(self, x: Any, o: Any, k: int, proposal: Any = None, offer: Offer | None = None) -> StepResult:
        raise NotImplementedError

    def reset(self, seed: int | None = None) -> None:
        """Start a new episode: forget the plan (and, if :attr:`replayable`, every warm start)."""
        self._plan = None
        self.dfmpc.reset()
        self._started = False  # the first act of the episode sets the replayable warm state

    def _begin_episode(self) -> None:
        """The first :meth:`act` of an episode: a replayable controller starts from the :meth:`prior`."""
        self._started = True
        #: the input this controller applied at the previous step (0 at an episode's start)
        self.last_input = np.zeros(self.scenario.m)
        if self.replayable:
            prior = self.prior()
            self.dfmpc.forget()
            self._forget_caches()
            self.dfmpc.ocp.set_warm_state(prior)

    def _forget_caches(self) -> None:
        """Forget the subclass's caches whose values depend on the warm state they were computed in."""

    def prior(self) -> Any:
        """The warm state that a replayable controller starts every episode from (made on first use).

        The solver's working sets and row certificates left by one rehearsal episode that depends on
        nothing but the scenario and the controller: from the scenario's initial state, the humans
        along the nominal prediction (the least-norm admissible trajectory of each ``W_k``) and, for
        the filter, proposals at the ends of ``U`` in turn (:meth:`_rehearsal_proposal`).  Starting
        each episode from it keeps most of what warm starts across episodes save (certificates of the
        rows at the same absolute times) without tying an episode to the ones before it.  Fault
        injection is off while it runs, and nothing of it stays but the warm state."""
        if self._prior is None:
            self.dfmpc.forget()
            self._forget_caches()
            faults, self.dfmpc.faults = self.dfmpc.faults, _no_faults
            started, self._started = self._started, True
            try:
                if getattr(self.dfmpc, "method", "rowgen") == "rowgen":  # the others keep no warm start
                    self._rehearse()
            finally:
                self.dfmpc.faults = faults
                self._started = started
            self._prior = self.dfmpc.ocp.warm_state()
            self._plan, self.last_step, self.last_method = None, None, ""
            self.dfmpc.forget()
            self._forget_caches()
        return self._prior

    def _rehearse(self) -> None:
        sc = self.scenario
        x, o = np.array(sc.x0, float), np.array(sc.o0, float)
        self._plan = None
        for k in range(int(sc.config.episode_steps)):
            W = self.dfmpc.admissible_set(k, o)
            try:
                w = W.min_norm_point()
            except ValidationError:  # W_k empty: nothing more to rehearse
                return
            step = self.act(x, o, k, proposal=self._rehearsal_proposal(k))
            x = np.asarray(sc.A, float) @ x + np.asarray(sc.B, float) @ np.asarray(step.u, float)
            o = W.states(w)[1]

    def _rehearsal_proposal(self, k: int) -> np.ndarray | None:
        """The proposal of step ``k`` of the :meth:`prior`'s rehearsal (``None``: the controller takes none)."""
        return None

    def warm_state(self) -> Any:
        """A copy of everything a solve may carry over from earlier episodes (the solver's working
        sets and certificates, the exact-input caches).  :meth:`set_warm_state` puts it back, so that
        an episode started from it does the same work, bit for bit, whatever ran before."""
        return self.dfmpc.ocp.warm_state(), self._caches()

    def set_warm_state(self, state: Any) -> None:
        """Put a :meth:`warm_state` back; after :meth:`reset` the episode then starts from it (not from
        the :meth:`prior`)."""
        ocp_state, caches = state
        self.dfmpc.ocp.set_warm_state(ocp_state)
        self.dfmpc.forget_widened()
        self._set_caches(caches)
        self._started = True

    def _caches(self) -> dict[str, Any]:
        """The subclass's caches that outlive an episode (see :meth:`warm_state`)."""
        return {}

    def _set_caches(self, caches: dict[str, Any]) -> None:
        pass

    def episode_state(self) -> Plan | None:
        """The state the next step builds on (the last plan); see :meth:`restore`."""
        return self._plan

    def restore(self, state: Plan | None) -> None:
        """Go back to an :meth:`episode_state` (e.g. to ask several questions at one step)."""
        self._plan = state


class RecedingHorizon(EpisodeState):
    """The closed loop around a :class:`~dfmpc.controllers.dfmpc.DFMPC` solver (module docstring).

    Parameters
    ----------
    dfmpc:
        The stateless solver.
    check_candidate:
        Check the shifted candidate at every step (default ``True``).
    first_step_retries:
        Without a certified fallback (the first step of an episode) a solver failure (not an
        infeasible problem) is retried this many times before the fallback.
    replayable:
        ``True`` (default): :meth:`reset` replaces every warm start that earlier episodes left (the
        solver's working sets and certificates, and the caches whose values depend on them) by the
        :meth:`prior` warm state, which depends on the scenario and the controller's settings only.
        An episode's inputs then depend only on its own measurements, bit for bit, whatever the same
        controller or process ran before.  ``False`` keeps the warm starts across episodes: the same
        guarantees, but round-off differences between a replayed episode and its first run
        (docs/speed.md measures both).
    """

    #: ``"mpc"`` or ``"filter"``: what :meth:`act` answers.
    objective = "mpc"

    def __init__(
        self, dfmpc: Any, check_candidate: bool = True, first_step_retries: int = 5, replayable: bool = True
    ) -> None:
        single_threaded_blas()  # results must not depend on the process's BLAS thread count
        if isinstance(first_step_retries, bool) or not isinstance(first_step_retries, int) or first_step_retries < 0:
            raise ValidationError("first_step_retries", "an integer >= 0", first_step_retries)
        if not isinstance(replayable, bool):
            raise ValidationError("replayable", "True or False", replayable)
        self.replayable = replayable
        self._prior: Any = None
        self._started = False
        self.dfmpc = dfmpc
        self.scenario = dfmpc.scenario
        self.last_input = np.zeros(dfmpc.scenario.m)
        self.structure = dfmpc.structure
        self.check_candidate = bool(check_candidate)
        self.first_step_retries = first_step_retries
        #: How the last step was answered: "slice", "first_step", "cached_interval", "rowgen",
        #: "unconstrained", ... or the failed solve's status.
        self.last_method = ""
        #: the last step's candidate check, by its (k, x, o) (its warm start serves another solve at
        #: that step: the shield's replace action)
        self.last_step: tuple[StepKey, CandidateStep] | None = None
        self._plan: Plan | None = None

    @property
    def plan(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The current plan ``(mu, M)`` (the last solution or the fallback policy applied instead)."""
        if self._plan is None:
            return None
        assert self._plan.M is not None
        return self._plan.mu, self._plan.M

    # ------------------------------------------------------------------ the step
    def act(self, x: Any, o: Any, k: int, proposal: Any = None, offer: Offer | None = None) -> StepResult:
        """The input at time ``k`` (``proposal``: the policy's input, for the safety filter; ``offer``:
        a policy of the caller's that the certified filter may build on, :class:`Offer`)."""
        ctx = StepContext(*validate_measurement(self.scenario, x, o, k))
        if not self._started:
            self._begin_episode()
        t0 = time.perf_counter()
        a = self._proposal(proposal)
        candidate = self._candidate(ctx.o, ctx.k)
        step = self._check(candidate, ctx, offer)
        sol = self._fast(a, step, ctx)
        if sol is not None and sol.status == "empty_admissible_set":
            # the certified rows held vacuously over an empty W_k (no LP ran to notice)
            log.warning("k=%d: the admissible set W_k is empty: the humans left the prediction sets", ctx.k)
            step = dataclasses.replace(EMPTY, candidate=candidate)
            sol = None
        retries = 0
        if sol is None:
            sol, retries = self._solve_with_retries(a, step, ctx)
        if sol.feasible and candidate is None:
            self._remember(ctx, a, sol)
        self.last_step = (ctx.key, step)
        self.last_method = str(sol.info.get("method", sol.status)) if sol.feasible else sol.status
        u, fallback, kind = self._apply(sol, step, ctx)
        self.last_input = np.asarray(u, float).reshape(-1).copy()
        return StepResult(
            u=u,
            fallback=fallback,
            candidate_feasible=step.feasible,
            solution=sol,
            fallback_kind=kind,
            candidate_checked=step.checked,
            candidate_violation=step.violation,
            solve_time=time.perf_counter() - t0,
            k=ctx.k,
            info={"retries": retries} if retries else {},
        )

    def _solve_with_retries(self, a: np.ndarray | None, step: CandidateStep, ctx: StepContext) -> tuple[Solution, int]:
        """The QP's answer, retried (:meth:`_retry`) while no certified fallback exists."""
        sol = self._solve(a, step, ctx)
        retries = 0
        while not sol.feasible and self._retry(step, sol) and retries < self.first_step_retries:
            retries += 1
            log.warning(
                "k=%d: solver status %s and no candidate yet: retrying the solve (%d/%d)",
                ctx.k,
                sol.status,
                retries,
                self.first_step_retries,
            )
            sol = self._solve(a, step, ctx)
        return sol, retries

    def _retry(self, step: CandidateStep, sol: Solution) -> bool:
        """Retry a failed first solve: no certified fallback exists yet."""
        return step.candidate is None and not step.anchors and sol.status in RETRYABLE

    def _apply(self, sol: Solution, step: CandidateStep, ctx: StepContext) -> tuple[np.ndarray, bool, str]:
        """The applied input, whether it is a fallback, and which (:data:`FALLBACK_KINDS`); updates the plan."""
        st, x, o, k = self.structure, ctx.x, ctx.o, ctx.k
        if sol.feasible:
            assert sol.mu is not None and sol.M is not None
            self._plan = Plan(np.array(sol.mu), np.array(sol.M), x, o, k)
            return np.array(sol.u0), False, ""
        if self._assumption_failed(sol, step):
            # the humans left the prediction sets and no certified plan exists: neither the shifted
            # candidate (its guarantee assumed them inside) nor the emergency input means anything
            # now; brake to standstill, or keep the largest margin in a moving frame
            # (ControllerSettings.recovery == "resolve", docs/assumptions.md)
            u = stop_input(self.scenario, x, o)
            self._plan = None
            log.warning("k=%d: solver status %s after an assumption failure: minimal-risk input %s", k, sol.status, u)
            return u, True, "stop"
        if step.candidate is not None:
            mu_c, M_c = step.candidate
            self._plan = Plan(mu_c, M_c, x, o, k)
            u = mu_c[: st.m].copy()
            log.info("k=%d: solver status %s; applying the shifted candidate", k, sol.status)
            # with recovery, also keep the ego's own speed rows (no braking into reverse)
            resolve = self.dfmpc.control.recovery == "resolve"
            u_in = project_onto_input_set(self.scenario, u, x if resolve else None)
            if np.max(np.abs(u_in - u)) > 1e-9:
                # only when an assumption failed (a certified candidate keeps U and the speed rows):
                # its gains react to inputs outside V and can ask for any input, or brake the ego into
                # reverse; apply the closest input in U that keeps the ego's own speed rows
                log.warning("k=%d: the candidate's input %s leaves U or the speed rows; applying %s", k, u, u_in)
                return u_in, True, "candidate-projected"
            return u, True, "candidate"
        if step.anchors:
            # a certified policy of this step (the filter's first-step policy): as good a fallback
            # as the candidate, and Proposition 2 builds on it from the next step on
            anchor = step.anchors[0]
            self._plan = Plan(np.array(anchor.mu), np.array(anchor.M), x, o, k)
            log.info("k=%d: solver status %s; applying the certified %s policy", k, sol.status, anchor.source)
            return np.array(anchor.mu[: st.m]), True, "anchor"
        self._plan = None
        u = emergency_input(self.scenario)
        log.warning("k=%d: solver status %s and no candidate: applying the emergency input %s", k, sol.status, u)
        return u, True, "emergency"

    def _assumption_failed(self, sol: Solution, step: CandidateStep) -> bool:
        """Did this step find the standing assumption broken (only with ``recovery == "resolve"``)?"""
        if self.dfmpc.control.recovery != "resolve":
            return False
        if sol.status in ("empty_admissible_set", "invalid_state") or sol.info.get("recovery"):
            return True
        return bool(step.checked and not step.feasible and step.violation > ASSUMPTION_EVIDENCE)

    # ------------------------------------------------------------------ the candidate
    def candidate_input(self, o: Any, k: int) -> np.ndarray | None:
        """The first input of the shifted candidate at time ``k`` for the measured environment state
        ``o`` (the plan of step ``k - 1`` moved on by one step, Proposition 2), without checking it;
        ``None`` without a plan of step ``k - 1``."""
        candidate = self._candidate(np.asarray(o, float), int(k))
        return None if candidate is None else np.array(candidate[0][: self.structure.m])

    def _candidate(self, o: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray] | None:
        """The last plan shifted to ``(o, k)`` (Proposition 2); ``None`` when it is not of step ``k - 1``."""
        plan = self._plan
        if plan is None or k != plan.k + 1:
            return None
        assert plan.M is not None and plan.o is not None
        v = realized_input(self.structure, plan.o, o)
        return shift_disturbance_policy(self.structure, plan.mu, plan.M, plan.x, v)

    #: Compute the face points of certified rows in the candidate check (the KKT proof of the
    #: exact filter and the master's cutting planes use them).
    want_points = True

    def _check(
        self, candidate: tuple[np.ndarray, np.ndarray] | None, ctx: StepContext, offer: Offer | None = None
    ) -> CandidateStep:
        """Check the shifted candidate over ``W_k`` (Proposition 2) and collect its warm start
        (``offer``: see :meth:`act`; this loop has no use for it)."""
        if candidate is None or not self.check_candidate:
            return CandidateStep(candidate=candidate)
        return check_shifted_candidate(self.dfmpc, candidate, ctx, self.want_points)

    # ------------------------------------------------------------------ what subclasses answer
    def _proposal(self, proposal: Any) -> np.ndarray | None:
        """The validated proposal (``None`` for the controller, which takes none)."""
        if proposal is not None:
            raise ValidationError("proposal", "None (the DFMPC controller takes no proposal)", proposal)
        return None

    def _fast(self, a: np.ndarray | None, step: CandidateStep, ctx: StepContext) -> Solution | None:
        """An answer without a QP, or ``None``."""
        return None

    def _solve(self, a: np.ndarray | None, step: CandidateStep, ctx: StepContext) -> Solution:
        """The answer by the QP."""
        raise NotImplementedError

    def _remember(self, ctx: StepContext, a: np.ndarray | None, sol: Solution) -> None:
        """Keep a first step's answer (called after every successful solve without a candidate)."""


def check_shifted_candidate(
    dfmpc: Any, candidate: tuple[np.ndarray, np.ndarray], ctx: StepContext, want_points: bool
) -> CandidateStep:
    """The shifted candidate checked row by row over ``W_k`` (Proposition 2), with the warm start it
    gives the step's solve; ``want_points``: also the face points of rows certified without an LP."""
    st, x, o, k = dfmpc.structure, ctx.x, ctx.o, ctx.k
    W = dfmpc.admissible_set(k, o)
    labels = dfmpc.ocp.labels(k)
    mu_c, M_c = candidate
    chk = check_candidate(
        st,
        mu_c,
        M_c,
        x,
        o,
        W,
        oracle=dfmpc.ocp.oracle,
        labels=labels,
        want_points=want_points,
        exact_above=-0.5 * dfmpc.settings.backoff,
    )
    if np.any(np.isposinf(chk.margins)):
        # an LP over W_k was infeasible: W_k is empty, so no environment trajectory is admissible
        # from o(k) - the humans left the prediction sets.  The rows then hold vacuously; do not
        # build on them (the solve reports "empty_admissible_set" and the candidate is applied).
        log.warning("k=%d: the admissible set W_k is empty: the humans left the prediction sets", k)
        return CandidateStep(candidate=candidate, checked=True, feasible=False, violation=float("inf"))
    near = np.flatnonzero(chk.margins <= dfmpc.control.candidate_band)
    rows = frozenset(labels[j] for j in near if st.robust[j])
    points = {labels[j]: w for j, w in chk.points.items()}
    if not chk.feasible:
        log.warning(
            "k=%d: the shifted candidate is infeasible (worst row %.3g): an assumption is violated",
            k,
            chk.max_violation,
        )
        warm = WarmStart(rows=rows, points=points, anchor=st.join(mu_c, M_c))
        return CandidateStep(candidate, True, False, chk.max_violation, chk, W, (), warm)
    # certified lower bounds on every row's margin (every row was certified)
    warm = WarmStart(rows=rows, points=points, anchor=st.join(mu_c, M_c), margins=chk.margins)
    anchor = Anchor(mu_c, M_c, chk, "candidate")
    return CandidateStep(candidate, True, True, chk.max_violation, chk, W, (anchor,), warm)


def _no_faults() -> bool:
    return False
