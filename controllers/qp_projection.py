"""The safety filter's exact projection by the QP, where no slice answers (both modes).

The filter QP ``min ||u_0 - a||^2 + eps ||theta_rest - theta_candidate||^2`` over ``Pi_k`` (row
generation, :mod:`dfmpc.ocp.rowgen`): a row that limits ``u_0`` gives (essentially) the projection of
``a``; a safe ``a`` comes back moved by the regularizer's pull only (about ``eps``), so a close answer
is checked exactly: is there a policy in ``Pi_k`` that starts with ``a``?
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from ..ocp.candidate import check_candidate
from ..ocp.solution import Solution
from .plan import StepContext
from .projection import SliceAnswers
from .receding import Anchor, CandidateStep

#: A filtered input this close to the proposal (relative) triggers the exact "is the proposal safe?" check.
PASS_BAND = 1e-2


class QPProjection:
    """The projection of a proposal by the filter QP (module docstring); ``answers`` is ``None``
    when the filter has no slices (every step to the QP, no polishing)."""

    def __init__(self, dfmpc: Any, answers: SliceAnswers | None) -> None:
        self.dfmpc = dfmpc
        self.structure = dfmpc.structure
        self.scenario = dfmpc.scenario
        self.answers = answers

    def solve(self, a: np.ndarray, step: CandidateStep, ctx: StepContext) -> Solution:
        """The exact projection of ``a``: first the filtered policy with ``u_0 := a`` (certified by the
        LP oracle: no QP), else a QP with ``u_0`` pinned to ``a``."""
        warm = step.warm
        scalar = self.structure.m == 1  # the end of an interval and its polish need a single input
        if scalar and self.answers is not None and warm.margins is not None and warm.anchor is not None:
            return self._towards_end(a, step, ctx)
        x, o, k = ctx.x, ctx.o, ctx.k
        sol = self.dfmpc.solve(x, o, k, objective="filter", proposal=a, warm=warm)
        if sol.info.get("method") == "unconstrained" or not sol.feasible:
            return sol
        if np.max(np.abs(np.asarray(sol.u0) - a)) > PASS_BAND * max(1.0, float(np.max(np.abs(a)))):
            return self._polish(sol, a, ctx)
        passed = self._pass_through(sol, a, ctx)
        if passed is not None:
            return passed
        pinned = self.dfmpc.solve(x, o, k, objective="filter", proposal=a, fixed_u0=a, warm=warm)
        if pinned.feasible:
            info = {**pinned.info, "filter": "passed"}
            return Solution(**{**pinned.__dict__, "solve_time": pinned.solve_time + sol.solve_time, "info": info})
        return self._polish(sol, a, ctx)

    def ends(self, ctx: StepContext) -> tuple[Solution, Solution] | None:
        """The filter's answers for proposals beyond either end of ``U`` (the ends of the safe
        interval, for :class:`~dfmpc.controllers.projection.IntervalCache`), or ``None`` when one fails."""
        box = self.scenario.U.bounding_box()
        out = []
        for far in (float(box[0][0]) - 1.0, float(box[1][0]) + 1.0):
            end = self.solve(np.array([far]), CandidateStep(), ctx)
            if not end.feasible:
                return None
            out.append(end)
        return out[0], out[1]

    def _towards_end(self, a: np.ndarray, step: CandidateStep, ctx: StepContext) -> Solution:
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
        end = self.dfmpc.solve(ctx.x, ctx.o, ctx.k, objective="filter", proposal=far, warm=step.warm)
        if not end.feasible:
            return end
        end = self._polish(end, far, ctx)
        assert end.mu is not None and end.M is not None
        e = float(end.u0[0])
        if (float(a[0]) - e) * (1.0 if up else -1.0) > 0 or e == c0:
            return Solution(**{**end.__dict__, "info": {**end.info, "filter": "projected"}})
        t = (float(a[0]) - c0) / (e - c0)
        theta = (1 - t) * anchor + t * st.join(end.mu, end.M)
        theta[0] = float(a[0])
        W = step.W if step.W is not None else self.dfmpc.admissible_set(ctx.k, ctx.o)
        info = {**end.info, "filter": "passed", "pass_check": "segment"}
        return self.dfmpc.wrap(theta, ctx.x, ctx.o, ctx.k, W, info, end.solve_time)

    def _polish(self, sol: Solution, a: np.ndarray, ctx: StepContext) -> Solution:
        """Push a projected QP answer to the end of the safe interval along its own slice.

        The filter QP's ``(u_0 - a)^2`` is flat near its optimum, so its ``u_0`` can stop short of the
        end point by about the square root of the solver's tolerance.  The slice through the QP's
        (certified) policy reaches the end for the QP's gains exactly, and the KKT test says whether
        those gains are optimal; either way the result is a certified policy at least as close to
        ``a`` as the QP's.
        """
        if self.answers is None or sol.mu is None or sol.M is None or self.structure.m != 1:
            return sol
        t0 = time.perf_counter()
        W = self.dfmpc.admissible_set(ctx.k, ctx.o)
        labels = self.dfmpc.ocp.labels(ctx.k)
        chk = check_candidate(
            self.structure, sol.mu, sol.M, ctx.x, ctx.o, W, oracle=self.dfmpc.ocp.oracle, labels=labels
        )
        if not chk.feasible:
            return sol
        anchor = Anchor(np.asarray(sol.mu), np.asarray(sol.M), chk, "qp")
        out = self.answers.exact_on_slice(a, anchor, W, ctx, t0, prove=False)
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

    def _pass_through(self, sol: Solution, a: np.ndarray, ctx: StepContext) -> Solution | None:
        """The filtered policy with its first input replaced by the proposal ``a``, if it is in ``Pi_k``."""
        assert sol.mu is not None and sol.M is not None and sol.w_hat is not None
        t0 = time.perf_counter()
        mu = np.array(sol.mu, float)
        mu[: self.structure.m] = a
        if not self.dfmpc.certify(mu, sol.M, ctx.x, ctx.o, ctx.k):
            return None
        theta = self.structure.join(mu, sol.M)
        info = {**sol.info, "filter": "passed", "pass_check": "certified"}
        W = self.dfmpc.admissible_set(ctx.k, ctx.o)
        return self.dfmpc.wrap(theta, ctx.x, ctx.o, ctx.k, W, info, sol.solve_time + time.perf_counter() - t0)
