"""The safety filter's answers without a QP: the two modes as strategy objects.

Both project the proposal ``a`` onto safe first inputs through the slices of the step's anchors
(:mod:`dfmpc.ocp.slice`, :mod:`dfmpc.controllers.anchors`); where they cannot answer, the QP
(:mod:`dfmpc.controllers.qp_projection`) decides.

* :class:`CertifiedProjection` (``mode="certified"``): the proposal clipped to the union hull of the
  anchors' slices, without the KKT proof.  Every answer is a policy certified row by row over
  ``W_k``; only the minimality of the correction is given up.  It takes offered policies as anchors.
* :class:`ExactProjection` (``mode="exact"``): an answer only where the slice proves it exact (the
  KKT certificate), and a first step whose exact interval is known from the :class:`IntervalCache`.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from ..ocp.ray import RaySlice
from ..ocp.slice import CandidateSlice, SliceResult
from ..ocp.solution import Solution
from .plan import CachedStep, ExactInputCache, StepContext
from .receding import Anchor, CandidateStep


class SliceAnswers:
    """The slice's answers through one anchor, as the filter's :class:`~dfmpc.ocp.solution.Solution`."""

    def __init__(self, dfmpc: Any, slice_: CandidateSlice | RaySlice) -> None:
        self.dfmpc = dfmpc
        self.slice = slice_
        self.structure = dfmpc.structure

    def through(self, a: np.ndarray, anchor: Anchor, W: Any, ctx: StepContext, how: str) -> SliceResult | None:
        """The slice's answer for ``a`` through the certified policy ``anchor``
        (:meth:`~dfmpc.ocp.slice.CandidateSlice.answer`, ``how`` one of its modes)."""
        st, oracle, labels = self.structure, self.dfmpc.ocp.oracle, self.dfmpc.ocp.labels(ctx.k)
        rows: list[tuple[np.ndarray, np.ndarray]] = []

        def exact_row(j: int) -> tuple[float, np.ndarray] | None:
            if not rows:
                rows.append(st.rows_at(st.join(anchor.mu, anchor.M), ctx.x, ctx.o))
            A, b = rows[0]
            if how == "certified":  # no proof is made: a certified lower bound of the margin will do
                return oracle.row_margin(W, A[j], float(b[j]), labels[j])  # type: ignore[no-any-return]
            return oracle.exact_row(W, A[j], float(b[j]), labels[j])

        chk = anchor.check
        assert chk.exact is not None  # an anchor's check marks its exact rows
        proposal = float(a[0]) if st.m == 1 else np.asarray(a, float)
        return self.slice.answer(proposal, anchor.mu, chk.margins, chk.exact, chk.points, exact_row, how)  # type: ignore[arg-type]

    def wrap(
        self,
        mu: np.ndarray,
        M: np.ndarray,
        res: SliceResult,
        method: str,
        W: Any,
        ctx: StepContext,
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
        return self.dfmpc.wrap(self.structure.join(mu, M), ctx.x, ctx.o, ctx.k, W, info, time.perf_counter() - t0)

    def exact_on_slice(
        self, a: np.ndarray, anchor: Anchor, W: Any, ctx: StepContext, t0: float, prove: bool
    ) -> Solution | None:
        """The exact filter's answer on the slice of ``anchor`` (``prove``: only with the KKT proof)."""
        res = self.through(a, anchor, W, ctx, "exact" if prove else "best")
        if res is None:
            return None
        method = "slice" if anchor.source == "candidate" else "first_step"
        return self.wrap(res.mu, anchor.M, res, method, W, ctx, t0, anchor=anchor.source)


class CertifiedProjection:
    """``mode="certified"`` (module docstring)."""

    name = "certified"
    #: the certificate does not need the face points of certified rows (only the KKT proof does)
    want_points = False
    takes_offers = True

    def __init__(self, answers: SliceAnswers) -> None:
        self.answers = answers

    def recall(self, ctx: StepContext, a: np.ndarray) -> Solution | None:
        return None

    def knows(self, ctx: StepContext) -> bool:
        return False

    def remember(self, ctx: StepContext, sol: Solution) -> None:
        pass

    def answer(self, a: np.ndarray, step: CandidateStep, ctx: StepContext, t0: float) -> Solution | None:
        """The proposal clipped to the union hull of the anchors' slices.

        Each anchor's slice answers ``a`` (it passes, or it is projected onto the slice's end on its
        side; with several inputs, the largest step towards ``a``, :mod:`dfmpc.ocp.ray`, and the step
        that ends closest to ``a`` is the answer).  A pass wins.  Otherwise, with ends on both sides
        of ``a``, the policy on the segment between the two closest end policies starts with ``a``:
        every row's worst case is convex in the policy, so its margin there is at least the same
        convex combination of certified margins.  Else ``a`` is projected onto the end closest to it."""
        W, wrap = step.W, self.answers.wrap
        method = "slice" if step.candidate is not None else "first_step"
        results: list[tuple[Anchor, SliceResult]] = []
        for anchor in step.anchors:
            res = self.answers.through(a, anchor, W, ctx, "certified")
            if res is None:
                continue
            if res.kind == "passed":
                return wrap(res.mu, anchor.M, res, method, W, ctx, t0, anchor=anchor.source, certified=True)
            results.append((anchor, res))
        if not results:
            return None
        if self.answers.structure.m > 1:  # several inputs: the step that ends closest to the proposal
            _, anchor, res = min(((float(np.linalg.norm(r.u0 - a)), an, r) for an, r in results), key=lambda t: t[0])
            return wrap(res.mu, anchor.M, res, method, W, ctx, t0, anchor=anchor.source, certified=True)
        target = float(a[0])
        below = [(float(r.u0[0]), an, r) for an, r in results if float(r.u0[0]) < target]
        above = [(float(r.u0[0]), an, r) for an, r in results if float(r.u0[0]) > target]
        if below and above:
            return self._hull(target, max(below, key=lambda t: t[0]), min(above, key=lambda t: t[0]), step, ctx, t0)
        _, anchor, res = min(((abs(float(r.u0[0]) - target), an, r) for an, r in results), key=lambda t: t[0])
        return wrap(res.mu, anchor.M, res, method, W, ctx, t0, anchor=anchor.source, certified=True)

    def _hull(
        self,
        target: float,
        lo: tuple[float, Anchor, SliceResult],
        hi: tuple[float, Anchor, SliceResult],
        step: CandidateStep,
        ctx: StepContext,
        t0: float,
    ) -> Solution:
        """The policy on the segment between the end policies ``lo`` and ``hi`` that starts with ``target``."""
        (u_lo, an_lo, r_lo), (u_hi, an_hi, r_hi) = lo, hi
        t = (target - u_lo) / (u_hi - u_lo)
        st = self.answers.structure
        theta = (1 - t) * st.join(r_lo.mu, an_lo.M) + t * st.join(r_hi.mu, an_hi.M)
        theta[0] = target
        info = {
            "method": "slice" if step.candidate is not None else "first_step",
            "filter": "passed",
            "pass_check": "hull",
            "lp_calls": r_lo.lp_calls + r_hi.lp_calls,
            "rounds": 0,
            "qp_iterations": 0,
            "qp_time": 0.0,
            "min_margin": float((1 - t) * r_lo.min_margin + t * r_hi.min_margin),
            "anchor": f"{an_lo.source}|{an_hi.source}",
            "certified": True,
        }
        return self.answers.dfmpc.wrap(theta, ctx.x, ctx.o, ctx.k, step.W, info, time.perf_counter() - t0)


class ExactProjection:
    """``mode="exact"`` (module docstring)."""

    name = "exact"
    #: the KKT proof needs the face points of certified rows
    want_points = True
    #: its correction is minimal already: an offered policy cannot make it smaller
    takes_offers = False

    def __init__(self, answers: SliceAnswers, intervals: IntervalCache) -> None:
        self.answers = answers
        self.intervals = intervals

    def recall(self, ctx: StepContext, a: np.ndarray) -> Solution | None:
        return self.intervals.recall(ctx, a)

    def knows(self, ctx: StepContext) -> bool:
        """Is the exact interval of this first step known (then no first-step anchors are needed)?"""
        return self.intervals.get(ctx) is not None

    def remember(self, ctx: StepContext, sol: Solution) -> None:
        self.intervals.remember(ctx, sol)

    def answer(self, a: np.ndarray, step: CandidateStep, ctx: StepContext, t0: float) -> Solution | None:
        for anchor in step.anchors:
            sol = self.answers.exact_on_slice(a, anchor, step.W, ctx, t0, prove=True)
            if sol is not None:
                return sol
        return None


class IntervalCache:
    """Exact first-step intervals by the step's exact inputs (the exact mode, from a start's second
    visit on).

    The filter solved for proposals beyond either end of ``U`` gives the end points ``lo``, ``hi``
    with policies ``theta_lo``, ``theta_hi`` in ``Pi_k``, and every ``u in [lo, hi]`` starts the
    policy on the segment between them (``Pi_k`` is convex)."""

    def __init__(self, dfmpc: Any, size: int, ends: Any) -> None:
        self.dfmpc = dfmpc
        self.structure = dfmpc.structure
        #: ``ends(ctx) -> (Solution, Solution) | None``: the filter's answers beyond either end of U
        self.ends = ends
        self.size = size
        self.cache: ExactInputCache[CachedStep] = ExactInputCache(size)
        self.seen: ExactInputCache[CachedStep] = ExactInputCache(size)

    def get(self, ctx: StepContext) -> CachedStep | None:
        return self.cache.get(ctx.key)

    def clear(self) -> None:
        self.cache.clear()
        self.seen.clear()

    def remember(self, ctx: StepContext, sol: Solution) -> None:
        if self.size <= 0 or self.structure.m != 1 or sol.info.get("method") == "cached_interval":
            return
        key = ctx.key
        if key in self.seen and key not in self.cache:
            ends = self.ends(ctx)
            if ends is not None:
                self.cache.put(key, CachedStep(ends))
        else:
            self.seen.put(key, CachedStep())

    def recall(self, ctx: StepContext, a: np.ndarray) -> Solution | None:
        hit = self.cache.get(ctx.key)
        if hit is None:
            return None
        t0 = time.perf_counter()
        if self.dfmpc.faults():  # a cached answer counts as a solve for the fault injector too
            return Solution.failure("injected_fault", self.structure.m, 0.0, ctx.k, self.dfmpc.policy)
        lo, hi = hit.solutions
        u_lo, u_hi = float(lo.u0[0]), float(hi.u0[0])
        u = min(max(float(a[0]), u_lo), u_hi)
        t = 0.0 if u_hi <= u_lo else (u - u_lo) / (u_hi - u_lo)
        st = self.structure
        theta = (1 - t) * st.join(lo.mu, lo.M) + t * st.join(hi.mu, hi.M)
        theta[0] = u
        kind = "passed" if u == float(a[0]) else "projected"
        W = self.dfmpc.admissible_set(ctx.k, ctx.o)
        info = {
            "method": "cached_interval",
            "filter": kind,
            "lp_calls": 0,
            "rounds": 0,
            "qp_iterations": 0,
            "qp_time": 0.0,
        }
        return self.dfmpc.wrap(theta, ctx.x, ctx.o, ctx.k, W, info, time.perf_counter() - t0)
