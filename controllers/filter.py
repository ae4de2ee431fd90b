"""The predictive safety filter: a proposed input projected onto the DFMPC's safe first inputs.

For a proposed input ``a`` the filter returns ``u_0`` of a policy in the same robust policy set
``Pi_k`` as the DFMPC (eq. paramSet), and makes that policy its plan.  The shifted candidate of
Proposition 2 does not depend on the cost, so the filtered closed loop inherits recursive
feasibility: with the assumptions satisfied it never violates a constraint, whatever the
proposals.  For a single input the safe first inputs form an interval ``[lo, hi]`` (the
projection of the convex set ``Pi_k``).  Two modes, each a strategy object of
:mod:`dfmpc.controllers.projection`:

* ``mode="exact"``: ``u_0 = clip(a, lo, hi)``, the exact projection
  ``min ||u_0 - a||^2 + eps ||theta_rest - theta_candidate||^2`` over ``Pi_k``.  Most steps need
  no QP: the checked candidate's slice answers whenever it can prove its answer exact
  (:mod:`dfmpc.ocp.slice`, a KKT certificate), a first step seen before is answered from its
  cached exact interval, and at the first step of an episode the certified first-step policies
  (:mod:`dfmpc.controllers.anchors`) are the slice's anchors.  Otherwise the QP decides
  (:mod:`dfmpc.controllers.qp_projection`).
* ``mode="certified"`` (the default): ``u_0 = clip(a, lo', hi')`` onto a certified sub-interval
  ``[lo', hi']`` of ``[lo, hi]``: the slice of the candidate (``k >= 1``) or of the first-step
  policies (``k = 0``), without the KKT proof.  Every applied input is still the first input of a
  policy certified row by row over ``W_k``, so the guarantee is the same; what is given up is only
  the minimality of the correction, which the benchmark measures against the exact mode.  Where
  nothing certifies (an infeasible candidate, a start outside the box) the exact path runs.  A
  policy offered with the proposal (``act(..., offer=Offer(mu, M))``, e.g. a DFMPC solve) joins the
  anchors once it is certified the same way.

Either way a failed solve falls back to the shifted candidate (or the certified first-step policy),
logged, as in :class:`~dfmpc.controllers.receding.RecedingHorizon`.

:meth:`SafetyFilter.certify_action` is the state-level call (physical units, no Gymnasium; its
:class:`Certificate` carries the plan and the candidate's verdict); ``DFMPCShield`` is built on it.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Literal

import numpy as np

from ..core.errors import ValidationError
from ..core.scenario import Scenario
from ..ocp.first_step import FirstStepPolicies, StartBox
from ..ocp.ray import RaySlice
from ..ocp.slice import CandidateSlice
from ..ocp.solution import Solution
from ..ocp.warmstart import COLD
from .anchors import FirstStepAnchors, certify, validate_offer
from .base import StepResult, validate_measurement
from .dfmpc import DFMPC, Policy
from .plan import Offer, Plan, StepContext
from .projection import CertifiedProjection, ExactProjection, IntervalCache, SliceAnswers
from .qp_projection import PASS_BAND, QPProjection
from .receding import CandidateStep, RecedingHorizon

log = logging.getLogger("dfmpc.controllers")

__all__ = ["FIRST_STEP", "INTERVENTION_THRESHOLD", "MODES", "PASS_BAND", "Certificate", "Mode", "Offer", "SafetyFilter"]

#: A correction ``|u - proposed|`` above this counts as a change of the proposed input [m/s^2].
INTERVENTION_THRESHOLD = 1e-6

Mode = Literal["certified", "exact"]
MODES = ("certified", "exact")
#: The first-step policies each mode computes (names of :data:`dfmpc.ocp.first_step.OBJECTIVES`).
FIRST_STEP = ("mpc", "min_u0")


@dataclasses.dataclass(frozen=True)
class Certificate:
    """The answer of :meth:`SafetyFilter.certify_action`: the input to apply and why it is safe.

    Attributes
    ----------
    u:
        The input to apply [m/s^2]: the proposal itself where it is safe, else its correction.
    proposed:
        The proposed input [m/s^2].
    changed:
        ``correction > INTERVENTION_THRESHOLD``.
    correction:
        ``|u - proposed|`` (Euclidean norm) [m/s^2].
    certified:
        ``True`` when ``u`` is the first input of a plan certified row by row over the admissible set
        ``W_k``: the filter's answer, a certified first-step policy (``fallback_kind == "anchor"``) or
        a shifted candidate that passed its check; ``False`` for the emergency input, the stop after
        an assumption failure and a candidate applied without a passed check.
    plan:
        ``(mu, M)``: the disturbance-feedback policy ``u_(i|k) = mu_i + sum_l M_(i,l) w_l`` over the
        horizon whose first input is ``u`` (eq. paramSet), the plan that the next step's candidate
        shifts; ``None`` after an emergency input or a stop.
    status:
        The step's solver status (``"optimal"``; ``"no_solve"`` where no QP ran; a failure's status).
    candidate_feasible:
        The shifted candidate's verdict at this step (Proposition 2), ``None`` where it was not checked
        (the first step of an episode).
    fallback_kind:
        ``""`` or the fallback's kind (:class:`~dfmpc.controllers.base.StepResult`).
    step:
        The filter's whole :class:`~dfmpc.controllers.base.StepResult` (its ``solution.info`` says which
        path answered: the slice, the first-step policies, the QP).
    """

    u: np.ndarray
    proposed: np.ndarray
    changed: bool
    correction: float
    certified: bool
    plan: tuple[np.ndarray, np.ndarray] | None
    status: str
    candidate_feasible: bool | None
    fallback_kind: str
    step: StepResult


class SafetyFilter(RecedingHorizon):
    """The safety filter (module docstring) around a :class:`~dfmpc.controllers.dfmpc.DFMPC`.

    Parameters
    ----------
    scenario:
        A scenario or a built-in name.
    mode:
        ``"certified"`` (default) or ``"exact"`` (module docstring).
    start_box:
        The initial states of the episodes (:class:`~dfmpc.ocp.first_step.StartBox`): the first-step
        policies are robust for every start in it.  ``None``: the scenario's initial state only.
    first_step:
        Objectives of the first-step policies (default :data:`FIRST_STEP`; ``()`` turns them off).
    first_step_cache:
        Folder of the first-step policies' disk cache; ``None``: the default
        (:func:`dfmpc.ocp.first_step.cache_dir`); ``False``: compute them in memory only.
    slice_filter:
        Answer from the slices (both modes); ``False`` sends every step to the QP.
    cache_size:
        Exact first-step intervals remembered by their exact inputs ``(x, o, k)`` (exact mode, with
        ``replayable=False``: a replayable filter forgets them at every reset, since their ends come
        from solves warm-started within an earlier episode); 0 turns the cache off.
    policy, solver, check_candidate, first_step_retries, dfmpc, replayable, and the other keywords:
        As for :class:`~dfmpc.controllers.dfmpc.DFMPCController` (``replayable``:
        :class:`~dfmpc.controllers.receding.RecedingHorizon`).
    """

    objective = "filter"

    def __init__(
        self,
        scenario: Scenario | str = "paper",
        mode: Mode = "certified",
        start_box: StartBox | None = None,
        first_step: Sequence[str] = FIRST_STEP,
        first_step_cache: Path | str | bool | None = None,
        policy: Policy = "disturbance",
        solver: str | None = None,
        check_candidate: bool = True,
        first_step_retries: int = 5,
        slice_filter: bool = True,
        cache_size: int = 64,
        dfmpc: DFMPC | None = None,
        replayable: bool = True,
        **kwargs: Any,
    ) -> None:
        if mode not in MODES:
            raise ValidationError("mode", f"one of {list(MODES)}", mode)
        if start_box is not None and not isinstance(start_box, StartBox):
            raise ValidationError("start_box", "a StartBox (or None)", type(start_box).__name__)
        solver_ = dfmpc or DFMPC(scenario, policy=policy, solver=solver, **kwargs)
        super().__init__(solver_, check_candidate, first_step_retries, replayable)
        self.mode: Mode = mode
        self.cache_size = cache_size
        sc = self.scenario
        self.start_box = start_box or StartBox(sc.x0, sc.o0, np.zeros(sc.n_x + sc.n_o), np.zeros(sc.n_x + sc.n_o))
        self._slice: CandidateSlice | RaySlice | None = None
        if slice_filter and check_candidate and self.dfmpc.method == "rowgen":
            # one input: the interval's ends; several: the largest step towards the proposal (ocp/ray.py)
            kind = CandidateSlice if self.structure.m == 1 else RaySlice
            self._slice = kind(self.structure, self.dfmpc.settings.backoff)
        if self.structure.m > 1:
            first_step = tuple(o for o in first_step if o == "mpc")  # the others name a scalar input
        answers = None if self._slice is None else SliceAnswers(self.dfmpc, self._slice)
        self.qp = QPProjection(self.dfmpc, answers)
        intervals = IntervalCache(self.dfmpc, cache_size, self.qp.ends)
        # without slices no mode answers without the QP; the exact strategy still keeps its intervals
        self.projection: CertifiedProjection | ExactProjection = (
            CertifiedProjection(answers) if mode == "certified" else ExactProjection(answers, intervals)  # type: ignore[arg-type]
        )
        self.first_steps = FirstStepAnchors(self.dfmpc, self.start_box, first_step if answers else (), first_step_cache)
        self.want_points = self.projection.want_points
        self.reset()

    # ------------------------------------------------------------------ the state-level call
    def certify_action(self, x: Any, o: Any, k: int, u: Any, offer: Offer | None = None) -> Certificate:
        """Certify the proposed input ``u`` [m/s^2] at the measured state ``x`` and environment state
        ``o`` at time ``k``: the input to apply, whether it differs from ``u``, and its certificate.

        The filter keeps the plan of the step before (the shifted candidate of Proposition 2 is
        checked against the new measurement), so an episode is explicit: call :meth:`reset` before its
        first step, then certify ``k = 0, 1, 2, ...`` in order, applying each answer's ``u``.  A ``k``
        that does not follow the last step (or a first call without ``reset``) finds no plan to shift
        and certifies from the OCP alone.  ``offer``: a policy ``(mu, M)`` to try as an anchor (see
        :meth:`act`).  No Gymnasium is needed::

            flt = SafetyFilter(scenario)
            flt.reset()
            cert = flt.certify_action(x, o, 0, u=[1.0])
        """
        proposed = self._proposal(u, field="u")
        step = self.act(x, o, k, proposal=proposed, offer=offer)
        applied = np.asarray(step.u, float)
        correction = float(np.linalg.norm(applied - proposed))
        kind = step.fallback_kind
        passed = step.candidate_checked and step.candidate_feasible
        solved = not step.fallback and step.solution.feasible
        return Certificate(
            u=applied,
            proposed=proposed,
            changed=correction > INTERVENTION_THRESHOLD,
            correction=correction,
            certified=solved or kind == "anchor" or (kind == "candidate" and passed),
            plan=self.plan,
            status=step.status,
            candidate_feasible=step.candidate_feasible if step.candidate_checked else None,
            fallback_kind=step.fallback_kind,
            step=step,
        )

    # ------------------------------------------------------------------ the first-step policies
    @property
    def first_step_policies(self) -> FirstStepPolicies | None:
        """The first-step policies (computed, or read from the disk cache, on first use)."""
        return self.first_steps.policies

    def first_step_input(self, x: Any, o: Any) -> np.ndarray | None:
        """The first input of the first first-step policy (``"mpc"``: the DFMPC's plan made robust for
        every start in the box) at the start ``(x, o)``; ``None`` outside the box or without them."""
        return self.first_steps.first_input(np.asarray(x, float), np.asarray(o, float))

    # ------------------------------------------------------------------ the step's anchors
    def _check(
        self, candidate: tuple[np.ndarray, np.ndarray] | None, ctx: StepContext, offer: Offer | None = None
    ) -> CandidateStep:
        """The candidate's check; at an episode's first step the first-step policies' instead; and an
        offered policy among the anchors once it is certified (certified mode)."""
        offer = None if offer is None else validate_offer(self.structure, offer)
        step = super()._check(candidate, ctx)
        if candidate is None and ctx.k == 0 and self._slice is not None and not self.projection.knows(ctx):
            step = self.first_steps.step(ctx, self.want_points) or step
        if offer is None or not self.projection.takes_offers or self._slice is None or not step.feasible:
            return step
        W = step.W if step.W is not None else self.dfmpc.admissible_set(ctx.k, ctx.o)
        anchor = certify(self.dfmpc, offer.mu, offer.M, ctx, W, offer.source, self.want_points)
        if anchor is None:
            return step
        return dataclasses.replace(step, W=W, anchors=(*step.anchors, anchor))

    # ------------------------------------------------------------------ the answer
    def _proposal(self, proposal: Any, field: str = "proposal") -> np.ndarray:
        if proposal is None:
            raise ValidationError(field, "the proposed input for the safety filter [m/s^2]", None)
        try:
            a = np.atleast_1d(np.asarray(proposal, float))
        except (TypeError, ValueError):
            raise ValidationError(field, f"a finite input of shape ({self.structure.m},) [m/s^2]", proposal) from None
        if a.shape != (self.structure.m,) or not np.all(np.isfinite(a)):
            raise ValidationError(field, f"a finite input of shape ({self.structure.m},) [m/s^2]", a)
        return a

    def _fast(self, a: np.ndarray | None, step: CandidateStep, ctx: StepContext) -> Solution | None:
        """An answer without a QP, or ``None`` (the QP decides)."""
        assert a is not None
        t0 = time.perf_counter()
        if step.candidate is None:
            hit = self.projection.recall(ctx, a)
            if hit is not None:
                return hit
        if self._slice is None or not step.anchors or step.W is None:
            return None
        if self.dfmpc.faults():  # the fault injector covers this path too (tests of the fallback)
            return Solution.failure(
                "injected_fault", self.structure.m, time.perf_counter() - t0, ctx.k, self.dfmpc.policy
            )
        sol = self.projection.answer(a, step, ctx, t0)
        if sol is not None and sol.feasible:
            self._warm_next(sol, step, ctx.k)
            if step.candidate is None:
                self._seed(sol, step)
        return sol

    def _solve(self, a: np.ndarray | None, step: CandidateStep, ctx: StepContext) -> Solution:
        assert a is not None
        return self.qp.solve(a, step, ctx)

    def _remember(self, ctx: StepContext, a: np.ndarray | None, sol: Solution) -> None:
        self.projection.remember(ctx, sol)

    def _warm_next(self, sol: Solution, step: CandidateStep, k: int) -> None:
        """Tell the row-generation solver which rows are near active under the applied policy (from the
        anchors' certified margins: each row moves by ``Gam_j dmu`` on a slice), so that a QP at the
        next step starts warm."""
        assert sol.mu is not None and sol.M is not None
        st = self.structure
        margins = None
        for anchor in step.anchors:
            if anchor.M is sol.M or np.array_equal(anchor.M, sol.M):
                margins = anchor.check.margins - st.Gam @ (np.asarray(sol.mu) - anchor.mu)
                break
        if margins is None:  # a hull answer: the rows of every anchor that could be near
            margins = np.min([an.check.margins for an in step.anchors], axis=0) - 1.0
        self.dfmpc.ocp.remember(k, margins)

    def _seed(self, sol: Solution, step: CandidateStep) -> None:
        """Hand the answering first-step policy's multipliers to the row oracle: the applied policy
        shares its gains, so they certify its rows, and after the shift those of the next candidate
        (the rows of ``W`` are keyed by absolute time)."""
        source = str(sol.info.get("anchor", "")).split("|")[0]
        anchor = next((an for an in step.anchors if an.source == source), None)
        if anchor is None or anchor.multipliers is None or step.W is None:
            return
        robust = np.flatnonzero(self.structure.robust)
        labels = self.dfmpc.ocp.labels(0)
        self.dfmpc.ocp.oracle.seed(step.W, [labels[j] for j in robust], anchor.multipliers[robust])

    # ------------------------------------------------------------------ the replace action
    def replace(self, result: StepResult, x: Any, o: Any, k: int) -> StepResult:
        """The DFMPC's own input instead of the filtered ``result`` of this step (the shield's
        ``action="replace"``): the DFMPC's policy becomes the plan that the next step's candidate
        shifts.  It lies in the same ``Pi_k``, so Proposition 2 holds as for the projection.  When the
        DFMPC's solve fails, ``result`` stands (its policy stays the plan) and says so in
        ``solution.info["replace"]``."""
        ctx = StepContext(*validate_measurement(self.scenario, x, o, k))
        t0 = time.perf_counter()
        # the step's candidate check found the rows that bind and their worst cases: the solve starts
        # from them (the row generation's answer is the same, only sooner)
        last = self.last_step  # its margins were certified for that (k, x, o) only
        warm = last[1].warm if last is not None and last[0] == ctx.key else COLD
        sol = self.dfmpc.solve(ctx.x, ctx.o, ctx.k, warm=warm)
        elapsed = time.perf_counter() - t0
        if not sol.feasible or sol.mu is None or sol.M is None:
            log.info("k=%d: the DFMPC's solve for the replacement ended %s; the filtered input stands", k, sol.status)
            assert result.solution is not None
            info = {**result.solution.info, "method": "replace-failed", "replace": sol.status}
            solution = Solution(**{**result.solution.__dict__, "info": info})
            return dataclasses.replace(result, solution=solution, solve_time=result.solve_time + elapsed)
        self._plan = Plan(np.array(sol.mu), np.array(sol.M), ctx.x, ctx.o, ctx.k)
        solution = Solution(**{**sol.__dict__, "info": {**sol.info, "method": "replaced"}})
        return dataclasses.replace(
            result, u=np.array(sol.u0), solution=solution, solve_time=result.solve_time + elapsed
        )

    # ------------------------------------------------------------------ episode state
    def reset(self, seed: int | None = None) -> None:
        super().reset()
        if self._slice is not None:
            self._slice.reset()  # the slice LP starts every episode from no basis

    def _begin_episode(self) -> None:
        super()._begin_episode()
        if self._slice is not None:
            self._slice.reset()  # after the prior's rehearsal, which used it

    def _rehearsal_proposal(self, k: int) -> np.ndarray:
        low, high = self.scenario.U.bounding_box()
        return np.array(high if k % 2 == 0 else low, float)

    def _forget_caches(self) -> None:
        # an interval's ends come from solves that started from the warm state of their episode
        if isinstance(self.projection, ExactProjection):
            self.projection.intervals.clear()

    def _caches(self) -> dict[str, Any]:
        if not isinstance(self.projection, ExactProjection):
            return {}
        return {"intervals": self.projection.intervals.cache.items(), "seen": self.projection.intervals.seen.items()}

    def _set_caches(self, caches: dict[str, Any]) -> None:
        if isinstance(self.projection, ExactProjection):
            self.projection.intervals.cache.set_items(caches.get("intervals", {}))
            self.projection.intervals.seen.set_items(caches.get("seen", {}))
