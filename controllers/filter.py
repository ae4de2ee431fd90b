"""The predictive safety filter: a proposed input projected onto the DFMPC's safe first inputs.

For a proposed input ``a`` the filter returns ``u_0`` of a policy in the same robust policy set
``Pi_k`` as the DFMPC (eq. paramSet), and makes that policy its plan.  The shifted candidate of
Proposition 2 does not depend on the cost, so the filtered closed loop inherits recursive
feasibility: with the assumptions satisfied it never violates a constraint, whatever the
proposals.  For a single input the safe first inputs form an interval ``[lo, hi]`` (the
projection of the convex set ``Pi_k``).  Two modes:

* ``mode="exact"``: ``u_0 = clip(a, lo, hi)``, the exact projection
  ``min ||u_0 - a||^2 + eps ||theta_rest - theta_candidate||^2`` over ``Pi_k``.  Most steps need
  no QP: the checked candidate's slice answers whenever it can prove its answer exact
  (:mod:`dfmpc.ocp.slice`, a KKT certificate), a first step seen before is answered from its
  cached exact interval, and at the first step of an episode the certified first-step policies
  (:mod:`dfmpc.ocp.first_step`) are the slice's anchors.  Otherwise the QP decides.
* ``mode="certified"`` (the default): ``u_0 = clip(a, lo', hi')`` onto a certified sub-interval
  ``[lo', hi']`` of ``[lo, hi]``: the slice of the candidate (``k >= 1``) or of the first-step
  policies (``k = 0``), without the KKT proof.  Every applied input is still the first input of a
  policy certified row by row over ``W_k``, so the guarantee is the same; what is given up is only
  the minimality of the correction, which the benchmark measures against the exact mode.  Where
  nothing certifies (an infeasible candidate, a start outside the box) the exact path runs.  A
  caller's own policy (:meth:`SafetyFilter.offer`, e.g. a DFMPC solve) joins the anchors once it
  is certified the same way.

Either way a failed solve falls back to the shifted candidate (or the certified first-step policy),
logged, as in :class:`~dfmpc.controllers.receding.RecedingHorizon`.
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
from ..ocp.candidate import check_candidate
from ..ocp.first_step import FirstStepPolicies, StartBox, load_or_compute
from ..ocp.slice import CandidateSlice, SliceResult
from ..ocp.solution import Solution
from ..ocp.warmstart import COLD, WarmStart
from .base import StepResult, validate_measurement
from .dfmpc import DFMPC, Policy
from .receding import Anchor, CandidateStep, ExactInputCache, RecedingHorizon

log = logging.getLogger("dfmpc.controllers")

Mode = Literal["certified", "exact"]
MODES = ("certified", "exact")
#: The first-step policies each mode computes (names of :data:`dfmpc.ocp.first_step.OBJECTIVES`).
FIRST_STEP = ("mpc", "min_u0")
#: A filtered input this close to the proposal (relative) triggers the exact "is the proposal safe?" check.
PASS_BAND = 1e-2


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
    #: the policy offered for the next act (:meth:`offer`): (measurement key, mu, M, source)
    _offered: tuple[tuple[int, bytes, bytes], np.ndarray, np.ndarray, str] | None = None

    def __init__(
        self,
        scenario: Scenario | str = "paper",
        mode: Mode = "certified",
        start_box: StartBox | None = None,
        first_step: Sequence[str] = FIRST_STEP,
        first_step_cache: Path | str | bool | None = None,
        policy: Policy = "disturbance",
        solver: str = "PIQP",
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
        self._cache = ExactInputCache(cache_size)
        self._seen = ExactInputCache(cache_size)
        self.cache_size = cache_size
        sc = self.scenario
        self.start_box = start_box or StartBox(sc.x0, sc.o0, np.zeros(sc.n_x + sc.n_o), np.zeros(sc.n_x + sc.n_o))
        self._first_step_objectives = tuple(first_step)
        self._first_step_cache = first_step_cache
        self._first: FirstStepPolicies | None = None
        self._slice: CandidateSlice | None = None
        if slice_filter and self.structure.m == 1 and check_candidate and self.dfmpc.method == "rowgen":
            self._slice = CandidateSlice(self.structure, self.dfmpc.settings.backoff)
        # the certified mode skips the KKT proof, which alone needs the face points of certified rows
        self.want_points = mode == "exact"
        self.reset()

    # ------------------------------------------------------------------ the first-step policies
    @property
    def first_step_policies(self) -> FirstStepPolicies | None:
        """The first-step policies (computed, or read from the disk cache, on first use)."""
        if self._first is None and self._slice is not None and self._first_step_objectives:
            cache = self._first_step_cache
            folder = None if cache in (None, True) else Path(str(cache))
            self._first = load_or_compute(
                self.structure,
                self.start_box,
                self._first_step_objectives,
                self.dfmpc.settings.backoff,
                folder=folder,
                use_disk=cache is not False,
            )
        return self._first

    def first_step_input(self, x: Any, o: Any) -> np.ndarray | None:
        """The first input of the first first-step policy (``"mpc"``: the DFMPC's plan made robust for
        every start in the box) at the start ``(x, o)``; ``None`` outside the box or without them."""
        first = self.first_step_policies
        if first is None or not first.policies:
            return None
        delta = first.box.offset(np.asarray(x, float), np.asarray(o, float))
        if delta is None:
            return None
        mu, _ = first.policies[0].at(delta)
        return np.array(mu[: self.structure.m])

    def _first_step_anchors(self, x: np.ndarray, o: np.ndarray) -> tuple[Anchor, ...]:
        """The first-step policies at the start ``(x, o)``, each certified row by row over ``W_0``
        (the failed ones are left out).  None for a start outside the box."""
        first = self.first_step_policies
        if first is None or not first.policies:
            return ()
        delta = first.box.offset(x, o)
        if delta is None:
            return ()
        W = self.dfmpc.admissible_set(0, o)
        out = []
        for pol in first.policies:
            mu, M = pol.at(delta)
            anchor = self._certify(mu, M, x, o, 0, W, f"first-step:{pol.name}", pol.multipliers)
            if anchor is not None:
                out.append(anchor)
            else:  # it is robust for every start in its box by construction: the cache file is wrong
                log.warning(
                    "k=0: the first-step policy %r is not certified at a start inside its box; its cache "
                    "(%s) may be damaged or stale. The policy is not used.",
                    pol.name,
                    "memory" if self._first_step_cache is False else "first_step_cache",
                )
        return tuple(out)

    def _certify(
        self, mu: np.ndarray, M: np.ndarray, x: np.ndarray, o: np.ndarray, k: int, W: Any, source: str, lam: Any = None
    ) -> Anchor | None:
        """``(mu, M)`` as an anchor once every row is certified over ``W`` (``lam``: LP-duality
        certificates to try first), else ``None`` (logged)."""
        chk = check_candidate(
            self.structure,
            mu,
            M,
            x,
            o,
            W,
            oracle=self.dfmpc.ocp.oracle,
            labels=self.dfmpc.ocp.labels(k),
            want_points=self.want_points,
            multipliers=lam,
        )
        if chk.feasible and np.all(np.isfinite(chk.margins)):
            return Anchor(mu, M, chk, source, lam)
        log.info("k=%d: the policy %r is not certified at this state (worst row %.3g)", k, source, chk.max_violation)
        return None

    # ------------------------------------------------------------------ offered policies
    def offer(self, mu: Any, M: Any, x: Any, o: Any, k: int, source: str = "offered") -> None:
        """Offer the policy ``u = mu + M w`` (the disturbance-feedback form of
        :class:`~dfmpc.ocp.solution.Solution`, e.g. a DFMPC solve's ``mu`` and ``M``) as one more anchor
        of the certified mode at the measurement ``(x, o, k)`` of the next :meth:`act`.

        Nothing about it is trusted: it is certified row by row over ``W_k``, like the shifted
        candidate, and left out (logged) when a row fails.  Certified, its slice joins the union hull,
        so a proposal on it is not corrected and others are corrected less.  The offer holds for one
        ``act`` at that very measurement; the exact mode ignores it (its correction is already minimal),
        and so does a filter without slices (``slice_filter=False``, which sends every step to the QP).
        """
        x, o, k = validate_measurement(self.scenario, x, o, k)
        st = self.structure
        mu = np.array(mu, float).reshape(-1)
        M = np.array(M, float)
        if mu.shape != (st.n_mu,) or not np.all(np.isfinite(mu)):
            raise ValidationError("offer.mu", f"a finite vector of length {st.n_mu}", mu.shape)
        if M.shape != (st.n_mu, st.N * st.m_o) or not np.all(np.isfinite(M)):
            raise ValidationError("offer.M", f"a finite ({st.n_mu}, {st.N * st.m_o}) matrix", M.shape)
        if np.any(M[~st.mask] != 0):
            raise ValidationError("offer.M", "a causal policy: zero on and above the block diagonal", M)
        self._offered = ((k, x.tobytes(), o.tobytes()), mu, M, str(source))

    def _with_offered(self, step: CandidateStep, x: np.ndarray, o: np.ndarray, k: int) -> CandidateStep:
        """``step`` with the offered policy (:meth:`offer`) among its anchors, once certified."""
        offered, self._offered = self._offered, None
        if offered is None or self.mode != "certified" or self._slice is None or not step.feasible:
            return step
        key, mu, M, source = offered
        if key != (k, x.tobytes(), o.tobytes()):
            log.info("k=%d: a policy offered for another measurement is not used", k)
            return step
        W = step.W if step.W is not None else self.dfmpc.admissible_set(k, o)
        anchor = self._certify(mu, M, x, o, k, W, source)
        if anchor is None:
            return step
        return dataclasses.replace(step, W=W, anchors=(*step.anchors, anchor))

    def _check(
        self, candidate: tuple[np.ndarray, np.ndarray] | None, x: np.ndarray, o: np.ndarray, k: int
    ) -> CandidateStep:
        return self._with_offered(self._check_own(candidate, x, o, k), x, o, k)

    def _check_own(
        self, candidate: tuple[np.ndarray, np.ndarray] | None, x: np.ndarray, o: np.ndarray, k: int
    ) -> CandidateStep:
        step = super()._check(candidate, x, o, k)
        if candidate is not None or k != 0 or self._slice is None:
            return step
        if self.mode == "exact" and self._cache.get(self._cache.key(x, o, k)) is not None:
            return step  # the exact interval of this start is known
        anchors = self._first_step_anchors(x, o)
        if not anchors:
            return step
        st = self.structure
        best = anchors[0]
        labels = self.dfmpc.ocp.labels(0)
        near = np.flatnonzero(best.check.margins <= self.dfmpc.control.candidate_band)
        warm = WarmStart(
            rows=frozenset(labels[j] for j in near if st.robust[j]),
            points={labels[j]: w for j, w in best.check.points.items()},
            anchor=st.join(best.mu, best.M),
            margins=best.check.margins,
        )
        W = self.dfmpc.admissible_set(0, o)
        return CandidateStep(candidate=None, check=best.check, W=W, anchors=anchors, warm=warm)

    # ------------------------------------------------------------------ episode state
    def reset(self, seed: int | None = None) -> None:
        super().reset()
        self._offered = None
        if self._slice is not None:
            self._slice.reset()  # the slice LP starts every episode from no basis

    def prior(self) -> Any:
        offered, self._offered = self._offered, None  # an offer waits for the episode's first act
        try:
            return super().prior()
        finally:
            self._offered = offered

    def _begin_episode(self) -> None:
        super()._begin_episode()
        if self._slice is not None:
            self._slice.reset()  # after the prior's rehearsal, which used it

    def _rehearsal_proposal(self, k: int) -> np.ndarray:
        low, high = self.scenario.U.bounding_box()
        return np.array(high if k % 2 == 0 else low, float)

    def _forget_caches(self) -> None:
        # an interval's ends come from solves that started from the warm state of their episode
        self._cache.clear()
        self._seen.clear()

    def _caches(self) -> dict[str, Any]:
        return {"intervals": self._cache.items(), "seen": self._seen.items()}

    def _set_caches(self, caches: dict[str, Any]) -> None:
        self._cache.set_items(caches.get("intervals", {}))
        self._seen.set_items(caches.get("seen", {}))

    def _proposal(self, proposal: Any) -> np.ndarray:
        if proposal is None:
            raise ValidationError("proposal", "the proposed input for the safety filter", None)
        a = np.atleast_1d(np.asarray(proposal, float))
        if a.shape != (self.structure.m,) or not np.all(np.isfinite(a)):
            raise ValidationError("proposal", f"a finite input of shape ({self.structure.m},)", a)
        return a

    def replace(self, result: StepResult, x: Any, o: Any, k: int) -> StepResult:
        """The DFMPC's own input instead of the filtered ``result`` of this step (the shield's
        ``action="replace"``): the DFMPC's policy becomes the plan that the next step's candidate
        shifts.  It lies in the same ``Pi_k``, so Proposition 2 holds as for the projection.  When the
        DFMPC's solve fails, ``result`` stands (its policy stays the plan) and says so in
        ``solution.info["replace"]``."""
        x, o, k = validate_measurement(self.scenario, x, o, k)
        t0 = time.perf_counter()
        # the step's candidate check found the rows that bind and their worst cases: the solve starts
        # from them (the row generation's answer is the same, only sooner)
        last = self.last_step  # its margins were certified for that (k, x, o) only
        warm = last[1].warm if last is not None and last[0] == (k, x.tobytes(), o.tobytes()) else COLD
        sol = self.dfmpc.solve(x, o, k, warm=warm)
        elapsed = time.perf_counter() - t0
        if not sol.feasible or sol.mu is None or sol.M is None:
            log.info("k=%d: the DFMPC's solve for the replacement ended %s; the filtered input stands", k, sol.status)
            assert result.solution is not None
            info = {**result.solution.info, "method": "replace-failed", "replace": sol.status}
            solution = Solution(**{**result.solution.__dict__, "info": info})
            return dataclasses.replace(result, solution=solution, solve_time=result.solve_time + elapsed)
        self._plan = (np.array(sol.mu), np.array(sol.M), x, o, k)
        solution = Solution(**{**sol.__dict__, "info": {**sol.info, "method": "replaced"}})
        return dataclasses.replace(
            result, u=np.array(sol.u0), solution=solution, solve_time=result.solve_time + elapsed
        )

    # ------------------------------------------------------------------ answers without a QP
    def _fast(self, a: np.ndarray | None, step: CandidateStep, x: np.ndarray, o: np.ndarray, k: int) -> Solution | None:
        """An answer without a QP, or ``None`` (the QP decides)."""
        assert a is not None
        t0 = time.perf_counter()
        if step.candidate is None and self.mode == "exact":
            hit = self._recall(x, o, k, a)
            if hit is not None:
                return hit
        if self._slice is None or not step.anchors or step.W is None:
            return None
        if self.dfmpc.faults():  # the fault injector covers this path too (tests of the fallback)
            return Solution.failure("injected_fault", self.structure.m, time.perf_counter() - t0, k, self.dfmpc.policy)
        if self.mode == "certified":
            sol = self._certified(a, step, x, o, k, t0)
        else:
            sol = None
            for anchor in step.anchors:
                sol = self._on_slice(a, anchor, step.W, x, o, k, t0, prove=True)
                if sol is not None:
                    break
        if sol is not None and sol.feasible:
            self._warm_next(sol, step, k)
            if step.candidate is None:
                self._seed(sol, step)
        return sol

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

    def _slice_of(
        self,
        a: np.ndarray,
        anchor: Anchor,
        W: Any,
        x: np.ndarray,
        o: np.ndarray,
        k: int,
        prove: bool,
        kkt: bool,
        offset: bool,
    ) -> SliceResult | None:
        """The slice's answer for ``a`` through the certified policy ``anchor`` (:meth:`CandidateSlice.filter`)."""
        assert self._slice is not None and anchor.check.exact is not None
        st = self.structure
        oracle = self.dfmpc.ocp.oracle
        rows: list[tuple[np.ndarray, np.ndarray]] = []
        labels = self.dfmpc.ocp.labels(k)

        def exact_row(j: int) -> tuple[float, np.ndarray] | None:
            if not rows:
                rows.append(st.rows_at(st.join(anchor.mu, anchor.M), x, o))
            A, b = rows[0]
            return oracle.exact_row(W, A[j], float(b[j]), labels[j])

        chk = anchor.check
        assert chk.exact is not None
        return self._slice.filter(
            float(a[0]),
            anchor.mu,
            anchor.M,
            chk.margins.copy(),
            chk.exact.copy(),
            dict(chk.points),
            exact_row,
            prove=prove,
            kkt=kkt,
            offset=offset,
        )

    def _wrap(
        self,
        mu: np.ndarray,
        M: np.ndarray,
        res: SliceResult,
        method: str,
        W: Any,
        x: np.ndarray,
        o: np.ndarray,
        k: int,
        t0: float,
        **extra: Any,
    ) -> Solution:
        info: dict[str, Any] = {
            "method": method,
            "filter": res.kind,
            "lp_calls": res.lp_calls,
            "rounds": 0,
            "qp_iterations": 0,
            "qp_time": 0.0,
            "min_margin": res.min_margin,
            **res.info,
            **extra,
        }
        return self.dfmpc.wrap(self.structure.join(mu, M), x, o, k, W, info, time.perf_counter() - t0)

    def _on_slice(
        self, a: np.ndarray, anchor: Anchor, W: Any, x: np.ndarray, o: np.ndarray, k: int, t0: float, prove: bool
    ) -> Solution | None:
        """The exact filter's answer on the slice of ``anchor`` (``prove``: only with the KKT proof)."""
        res = self._slice_of(a, anchor, W, x, o, k, prove=prove, kkt=True, offset=False)
        if res is None:
            return None
        method = "slice" if anchor.source == "candidate" else "first_step"
        return self._wrap(res.mu, anchor.M, res, method, W, x, o, k, t0, anchor=anchor.source)

    def _certified(
        self, a: np.ndarray, step: CandidateStep, x: np.ndarray, o: np.ndarray, k: int, t0: float
    ) -> Solution | None:
        """The certified mode: the proposal clipped to the union hull of the anchors' slices.

        Each anchor's slice answers ``a`` (it passes, or it is projected onto the slice's end on its
        side).  A pass wins.  Otherwise, with ends on both sides of ``a``, the policy on the segment
        between the two closest end policies starts with ``a``: every row's worst case is convex in
        the policy, so its margin there is at least the same convex combination of certified
        margins.  Else ``a`` is projected onto the end closest to it."""
        W = step.W
        method = "slice" if step.candidate is not None else "first_step"
        results: list[tuple[Anchor, SliceResult]] = []
        for anchor in step.anchors:
            res = self._slice_of(a, anchor, W, x, o, k, prove=False, kkt=False, offset=True)
            if res is None:
                continue
            if res.kind == "passed":
                return self._wrap(res.mu, anchor.M, res, method, W, x, o, k, t0, anchor=anchor.source, certified=True)
            results.append((anchor, res))
        if not results:
            return None
        target = float(a[0])
        below = [(float(r.u0[0]), an, r) for an, r in results if float(r.u0[0]) < target]
        above = [(float(r.u0[0]), an, r) for an, r in results if float(r.u0[0]) > target]
        if below and above:
            u_lo, an_lo, r_lo = max(below, key=lambda t: t[0])
            u_hi, an_hi, r_hi = min(above, key=lambda t: t[0])
            t = (target - u_lo) / (u_hi - u_lo)
            st = self.structure
            theta = (1 - t) * st.join(r_lo.mu, an_lo.M) + t * st.join(r_hi.mu, an_hi.M)
            theta[0] = target
            margin = (1 - t) * r_lo.min_margin + t * r_hi.min_margin
            info = {
                "method": method,
                "filter": "passed",
                "pass_check": "hull",
                "lp_calls": r_lo.lp_calls + r_hi.lp_calls,
                "rounds": 0,
                "qp_iterations": 0,
                "qp_time": 0.0,
                "min_margin": float(margin),
                "anchor": f"{an_lo.source}|{an_hi.source}",
                "certified": True,
            }
            return self.dfmpc.wrap(theta, x, o, k, W, info, time.perf_counter() - t0)
        _, anchor, res = min(((abs(float(r.u0[0]) - target), an, r) for an, r in results), key=lambda t: t[0])
        return self._wrap(res.mu, anchor.M, res, method, W, x, o, k, t0, anchor=anchor.source, certified=True)

    # ------------------------------------------------------------------ the QP path (both modes)
    def _solve(self, a: np.ndarray | None, step: CandidateStep, x: np.ndarray, o: np.ndarray, k: int) -> Solution:
        """The exact projection by the QP (row generation).

        The filter ``min ||u_0 - a||^2 + eps ||rest - candidate||^2`` over ``Pi_k``: a row that limits
        ``u_0`` gives (essentially) the projection of ``a``; a safe ``a`` comes back moved by the
        regularizer's pull only (about eps), so a close answer is checked exactly: is there a policy
        in ``Pi_k`` that starts with ``a``?  First the filtered policy with ``u_0 := a`` (certified by
        the LP oracle: no QP), else a QP with ``u_0`` pinned to ``a``."""
        assert a is not None
        warm = step.warm
        if self._slice is not None and warm.margins is not None and warm.anchor is not None:
            return self._solve_end(a, step, x, o, k)
        sol = self.dfmpc.solve(x, o, k, objective="filter", proposal=a, warm=warm)
        if sol.info.get("method") == "unconstrained" or not sol.feasible:
            return sol
        if np.max(np.abs(np.asarray(sol.u0) - a)) > PASS_BAND * max(1.0, float(np.max(np.abs(a)))):
            return self._polish(sol, a, x, o, k)
        passed = self._pass_through(sol, a, x, o, k)
        if passed is not None:
            return passed
        pinned = self.dfmpc.solve(x, o, k, objective="filter", proposal=a, fixed_u0=a, warm=warm)
        if pinned.feasible:
            return Solution(
                **{
                    **pinned.__dict__,
                    "solve_time": pinned.solve_time + sol.solve_time,
                    "info": {**pinned.info, "filter": "passed"},
                }
            )
        return self._polish(sol, a, x, o, k)

    def _solve_end(self, a: np.ndarray, step: CandidateStep, x: np.ndarray, o: np.ndarray, k: int) -> Solution:
        """The filter by the QP when the slice could not prove its answer (a single input, a certified
        anchor): the end ``e`` of the safe interval on the proposal's side is the filter's answer
        for a proposal far beyond ``U`` on that side (where ``(u_0 - a')^2`` is steep, so the QP's
        ``u_0`` is accurate), then polished along its slice.  A proposal between the anchor's
        ``u_0`` and ``e`` is safe: it starts the policy on the segment between the two certified
        policies (``Pi_k`` is convex).  Otherwise ``e`` is the projection."""
        st = self.structure
        anchor = step.warm.anchor
        assert anchor is not None
        box = self.scenario.U.bounding_box()
        c0 = float(anchor[0])
        up = float(a[0]) > c0
        far = np.array([float(box[1][0]) + 1.0 if up else float(box[0][0]) - 1.0])
        end = self.dfmpc.solve(x, o, k, objective="filter", proposal=far, warm=step.warm)
        if not end.feasible:
            return end
        end = self._polish(end, far, x, o, k)
        assert end.mu is not None and end.M is not None
        e = float(end.u0[0])
        if (float(a[0]) - e) * (1.0 if up else -1.0) > 0 or e == c0:
            return Solution(**{**end.__dict__, "info": {**end.info, "filter": "projected"}})
        t = (float(a[0]) - c0) / (e - c0)
        theta = (1 - t) * anchor + t * st.join(end.mu, end.M)
        theta[0] = float(a[0])
        W = step.W if step.W is not None else self.dfmpc.admissible_set(k, o)
        info = {**end.info, "filter": "passed", "pass_check": "segment"}
        return self.dfmpc.wrap(theta, x, o, k, W, info, end.solve_time)

    def _polish(self, sol: Solution, a: np.ndarray, x: np.ndarray, o: np.ndarray, k: int) -> Solution:
        """Push a projected QP answer to the end of the safe interval along its own slice.

        The filter QP's ``(u_0 - a)^2`` is flat near its optimum, so its ``u_0`` can stop short of the
        end point by about the square root of the solver's tolerance.  The slice through the QP's
        (certified) policy reaches the end for the QP's gains exactly, and the KKT test says whether
        those gains are optimal; either way the result is a certified policy at least as close to
        ``a`` as the QP's.
        """
        if self._slice is None or sol.mu is None or sol.M is None:
            return sol
        t0 = time.perf_counter()
        W = self.dfmpc.admissible_set(k, o)
        chk = check_candidate(
            self.structure, sol.mu, sol.M, x, o, W, oracle=self.dfmpc.ocp.oracle, labels=self.dfmpc.ocp.labels(k)
        )
        if not chk.feasible:
            return sol
        anchor = Anchor(np.asarray(sol.mu), np.asarray(sol.M), chk, "qp")
        out = self._on_slice(a, anchor, W, x, o, k, t0, prove=False)
        if out is None or abs(float(out.u0[0]) - float(a[0])) > abs(float(sol.u0[0]) - float(a[0])):
            return sol
        info = {
            **sol.info,
            "filter": out.info["filter"],
            "polished": True,
            "kkt_residual": out.info.get("kkt_residual"),
            "proved": out.info.get("proved", True),
        }
        return Solution(**{**out.__dict__, "solve_time": sol.solve_time + out.solve_time, "info": info})

    def _pass_through(self, sol: Solution, a: np.ndarray, x: np.ndarray, o: np.ndarray, k: int) -> Solution | None:
        """The filtered policy with its first input replaced by the proposal ``a``, if it is in ``Pi_k``."""
        assert sol.mu is not None and sol.M is not None and sol.w_hat is not None
        t0 = time.perf_counter()
        mu = np.array(sol.mu, float)
        mu[: self.structure.m] = a
        if not self.dfmpc.certify(mu, sol.M, x, o, k):
            return None
        theta = self.structure.join(mu, sol.M)
        info = {**sol.info, "filter": "passed", "pass_check": "certified"}
        W = self.dfmpc.admissible_set(k, o)
        return self.dfmpc.wrap(theta, x, o, k, W, info, sol.solve_time + time.perf_counter() - t0)

    # ------------------------------------------------------------------ exact first-step intervals
    def _remember(self, x: np.ndarray, o: np.ndarray, k: int, a: np.ndarray | None, sol: Solution) -> None:
        """Cache a first step's exact interval (exact mode, from the second visit of a state on).

        The filter solved for proposals beyond either end of ``U`` gives the end points ``lo``, ``hi``
        with policies ``theta_lo``, ``theta_hi`` in ``Pi_k``, and every ``u in [lo, hi]`` starts the
        policy on the segment between them (``Pi_k`` is convex)."""
        if self.cache_size <= 0 or self.mode != "exact" or self.structure.m != 1:
            return
        if sol.info.get("method") == "cached_interval":
            return
        key = self._cache.key(x, o, k)
        if key in self._seen and key not in self._cache:
            ends = []
            box = self.scenario.U.bounding_box()
            for far in (float(box[0][0]) - 1.0, float(box[1][0]) + 1.0):
                end = self._solve(np.array([far]), CandidateStep(), x, o, k)
                if not end.feasible:
                    return
                ends.append(end)
            self._cache.put(key, (ends[0], ends[1]))
        else:
            self._seen.put(key, None)

    def _recall(self, x: np.ndarray, o: np.ndarray, k: int, a: np.ndarray) -> Solution | None:
        hit = self._cache.get(self._cache.key(x, o, k))
        if hit is None:
            return None
        t0 = time.perf_counter()
        if self.dfmpc.faults():  # a cached answer counts as a solve for the fault injector too
            return Solution.failure("injected_fault", self.structure.m, 0.0, k, self.dfmpc.policy)
        lo, hi = hit
        u_lo, u_hi = float(lo.u0[0]), float(hi.u0[0])
        u = min(max(float(a[0]), u_lo), u_hi)
        t = 0.0 if u_hi <= u_lo else (u - u_lo) / (u_hi - u_lo)
        st = self.structure
        theta = (1 - t) * st.join(lo.mu, lo.M) + t * st.join(hi.mu, hi.M)
        theta[0] = u
        kind = "passed" if u == float(a[0]) else "projected"
        W = self.dfmpc.admissible_set(k, o)
        info = {
            "method": "cached_interval",
            "filter": kind,
            "lp_calls": 0,
            "rounds": 0,
            "qp_iterations": 0,
            "qp_time": 0.0,
        }
        return self.dfmpc.wrap(theta, x, o, k, W, info, time.perf_counter() - t0)
