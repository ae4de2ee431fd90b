"""Certified policies a step of the safety filter builds on: its anchors.

An anchor is a policy ``u = mu + M w`` whose every row is certified over ``W_k``
(:func:`certify`): the shifted candidate of Proposition 2, a policy offered with the proposal
(:class:`~dfmpc.controllers.plan.Offer`), or, at the first step of an episode, a first-step policy
robust for every start in the episode's start box (:class:`FirstStepAnchors`, computed once per
scenario and box by :mod:`dfmpc.ocp.first_step`).  Nothing is trusted before it is certified: a
first-step policy read from a damaged cache, or an offered policy that breaks a row, is left out.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..core.errors import ValidationError
from ..ocp.candidate import check_candidate
from ..ocp.first_step import FirstStepPolicies, StartBox, load_or_compute
from ..ocp.warmstart import WarmStart
from .plan import Offer, StepContext
from .receding import Anchor, CandidateStep

log = logging.getLogger("dfmpc.controllers")


def certify(
    dfmpc: Any,
    mu: np.ndarray,
    M: np.ndarray,
    ctx: StepContext,
    W: Any,
    source: str,
    want_points: bool,
    multipliers: np.ndarray | None = None,
) -> Anchor | None:
    """``(mu, M)`` as an anchor once every row is certified over ``W`` (``multipliers``: LP-duality
    certificates to try first), else ``None`` (logged)."""
    chk = check_candidate(
        dfmpc.structure,
        mu,
        M,
        ctx.x,
        ctx.o,
        W,
        oracle=dfmpc.ocp.oracle,
        labels=dfmpc.ocp.labels(ctx.k),
        want_points=want_points,
        multipliers=multipliers,
    )
    if chk.feasible and np.all(np.isfinite(chk.margins)):
        return Anchor(mu, M, chk, source, multipliers)
    log.info("k=%d: the policy %r is not certified at this state (worst row %.3g)", ctx.k, source, chk.max_violation)
    return None


def validate_offer(structure: Any, offer: Any) -> Offer:
    """An :class:`~dfmpc.controllers.plan.Offer` of the right shapes, finite and causal (errors name the field)."""
    if not isinstance(offer, Offer):
        raise ValidationError("offer", "an Offer(mu, M, source) or None", type(offer).__name__)
    st = structure
    mu = np.array(offer.mu, float).reshape(-1)
    M = np.array(offer.M, float)
    if mu.shape != (st.n_mu,) or not np.all(np.isfinite(mu)):
        raise ValidationError("offer.mu", f"a finite vector of length {st.n_mu}", mu.shape)
    if M.shape != (st.n_mu, st.N * st.m_o) or not np.all(np.isfinite(M)):
        raise ValidationError("offer.M", f"a finite ({st.n_mu}, {st.N * st.m_o}) matrix", M.shape)
    if np.any(M[~st.mask] != 0):
        raise ValidationError("offer.M", "a causal policy: zero on and above the block diagonal", M)
    return Offer(mu, M, str(offer.source))


class FirstStepAnchors:
    """The first-step policies of one scenario and start box, and their use at an episode's start.

    Parameters
    ----------
    dfmpc:
        The filter's :class:`~dfmpc.controllers.dfmpc.DFMPC`.
    start_box:
        The starts the policies are robust for (:class:`~dfmpc.ocp.first_step.StartBox`).
    objectives:
        Names of :data:`dfmpc.ocp.first_step.OBJECTIVES` to compute (``()``: none).
    cache:
        Folder of the disk cache; ``None`` (or ``True``): the default folder; ``False``: memory only.
    """

    def __init__(
        self, dfmpc: Any, start_box: StartBox, objectives: Sequence[str], cache: Path | str | bool | None
    ) -> None:
        self.dfmpc = dfmpc
        self.start_box = start_box
        self.objectives = tuple(objectives)
        self.cache = cache
        self._policies: FirstStepPolicies | None = None

    @property
    def policies(self) -> FirstStepPolicies | None:
        """The policies (computed, or read from the disk cache, on first use); ``None`` without objectives."""
        if self._policies is None and self.objectives:
            folder = None if self.cache in (None, True) else Path(str(self.cache))
            self._policies = load_or_compute(
                self.dfmpc.structure,
                self.start_box,
                self.objectives,
                self.dfmpc.settings.backoff,
                folder=folder,
                use_disk=self.cache is not False,
            )
        return self._policies

    def first_input(self, x: np.ndarray, o: np.ndarray) -> np.ndarray | None:
        """The first input of the first policy at the start ``(x, o)`` (``None`` outside the box)."""
        first = self.policies
        if first is None or not first.policies:
            return None
        delta = first.box.offset(x, o)
        if delta is None:
            return None
        mu, _ = first.policies[0].at(delta)
        return np.array(mu[: self.dfmpc.structure.m])

    def at(self, ctx: StepContext, want_points: bool) -> tuple[Anchor, ...]:
        """The policies at the start of ``ctx``, each certified row by row over ``W_0`` (the failed
        ones are left out, with a warning: inside its box a policy is robust by construction, so a
        failure means a damaged or stale cache).  Empty for a start outside the box."""
        first = self.policies
        if first is None or not first.policies:
            return ()
        delta = first.box.offset(ctx.x, ctx.o)
        if delta is None:
            return ()
        W = self.dfmpc.admissible_set(0, ctx.o)
        out = []
        for pol in first.policies:
            mu, M = pol.at(delta)
            anchor = certify(self.dfmpc, mu, M, ctx, W, f"first-step:{pol.name}", want_points, pol.multipliers)
            if anchor is not None:
                out.append(anchor)
            else:
                log.warning(
                    "k=0: the first-step policy %r is not certified at a start inside its box; its cache "
                    "(%s) may be damaged or stale. The policy is not used.",
                    pol.name,
                    "memory" if self.cache is False else "first_step_cache",
                )
        return tuple(out)

    def step(self, ctx: StepContext, want_points: bool) -> CandidateStep | None:
        """The first step's check built on the certified policies (the first one's warm start for
        the QP), or ``None`` when none is certified here."""
        anchors = self.at(ctx, want_points)
        if not anchors:
            return None
        st, ocp = self.dfmpc.structure, self.dfmpc.ocp
        best = anchors[0]
        labels = ocp.labels(0)
        near = np.flatnonzero(best.check.margins <= self.dfmpc.control.candidate_band)
        warm = WarmStart(
            rows=frozenset(labels[j] for j in near if st.robust[j]),
            points={labels[j]: w for j, w in best.check.points.items()},
            anchor=st.join(best.mu, best.M),
            margins=best.check.margins,
        )
        W = self.dfmpc.admissible_set(0, ctx.o)
        return CandidateStep(candidate=None, check=best.check, W=W, anchors=anchors, warm=warm)
