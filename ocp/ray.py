"""The safety filter's slice for several inputs (``m > 1``): the largest step towards the proposal.

With one input the safe first inputs form an interval and :class:`~dfmpc.ocp.slice.CandidateSlice`
finds its ends.  With ``m`` inputs they form a polytope of ``R^m``, and this module answers on the
same slice of a certified policy ``(mu_c, M_c)``: the gains stay ``M_c`` and only ``mu`` moves, so
every row moves by exactly ``Gam_j (mu - mu_c)`` and the certified margins ``m_j`` describe the slice
as ``{mu : Gam (mu - mu_c) <= m - backoff}``, inside ``Pi_k``.

* **Pass.**  The proposal ``a`` with the policy's continuation keeps every row: ``u_0 = a``.
* **Step.**  Otherwise one LP (HiGHS through scipy) finds the largest ``t in [0, 1]`` with a ``mu``
  of the slice that starts with ``u_c + t (a - u_c)``, the rest of the plan free: the policy
  moves from the certified one straight towards the proposal as far as the slice allows.  The
  answer is a policy certified row by row (its margins are the certified ones minus ``Gam dmu``, at
  least the back-off); what it gives up is the minimality of the correction (the exact filter
  projects ``a`` onto the whole safe set), which the shield's statistics measure.  In the
  certified mode a row that the policy keeps with less than the back-off (the step before ended on
  it) may not lose any of its certified margin.

No KKT proof is attempted: for the exact mode only a pass is an answer here (it is the exact
projection of a safe proposal), and every other step goes to the QP.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy.optimize import linprog

from .slice import HOW, SliceResult
from .structure import OCPStructure


class RaySlice:
    """The slice of a certified policy for ``m > 1`` inputs (module docstring); the same ``answer``
    as :class:`~dfmpc.ocp.slice.CandidateSlice`."""

    def __init__(self, structure: OCPStructure, backoff: float) -> None:
        self.structure = structure
        self.backoff = float(backoff)
        G = np.asarray(structure.Gam, float)
        self._rows = np.flatnonzero(np.any(G != 0, axis=1))  # rows that move with mu
        self._G = G[self._rows]

    def reset(self) -> None:
        """Nothing is kept between answers (each LP starts cold)."""

    def answer(
        self,
        a: np.ndarray,
        mu_c: np.ndarray,
        margins: np.ndarray,
        exact: np.ndarray,
        points: dict[int, np.ndarray],
        exact_row: Callable[[int], tuple[float, np.ndarray] | None],
        how: str = "exact",
    ) -> SliceResult | None:
        """The answer for the proposal ``a`` on the slice of ``(mu_c, M_c)``, whose certified margins
        (lower bounds) are ``margins``; ``None`` where the slice gives none (the QP decides).
        ``exact``, ``points`` and ``exact_row`` are the scalar slice's (unused: no proof is made)."""
        prove, _, offset = HOW[how]
        m = self.structure.m
        a = np.asarray(a, float).reshape(m)
        mu_c = np.asarray(mu_c, float)
        margin = np.asarray(margins, float)[self._rows]
        if np.min(margin, initial=np.inf) < 0:
            return None  # not certified: the QP decides
        slack = margin - self.backoff
        if np.min(slack, initial=np.inf) < 0:
            if not offset:
                return None  # the policy does not keep the back-off on a row that moves: the QP decides
            # certified mode: a row inside the back-off (the previous answer ended on it, and round-off
            # of the shift) may not lose margin, and keeps its certified one (>= 0)
            slack = np.maximum(slack, 0.0)
        d = a - mu_c[:m]
        direct = slack - self._G[:, :m] @ d
        if np.min(direct, initial=np.inf) >= 0:
            mu = mu_c.copy()
            mu[:m] = a
            return SliceResult("passed", a.copy(), mu, float(np.min(direct, initial=np.inf)) + self.backoff)
        if prove:
            return None
        # max t  s.t.  G[:, :m] d t + G[:, m:] dmu_rest <= slack,  0 <= t <= 1
        n_rest = mu_c.size - m
        A = np.hstack([(self._G[:, :m] @ d)[:, None], self._G[:, m:]])
        c = np.zeros(1 + n_rest)
        c[0] = -1.0
        bounds = [(0.0, 1.0)] + [(None, None)] * n_rest
        res = linprog(c, A_ub=A, b_ub=slack, bounds=bounds, method="highs")
        if res.status != 0:
            return None
        t = float(res.x[0])
        dmu = np.concatenate([t * d, res.x[1:]])
        left = slack - self._G @ dmu
        if np.min(left) < -1e-9:  # the LP's own tolerance: never answer with a policy off the slice
            return None
        mu = mu_c + dmu
        return SliceResult(
            "projected", mu[:m].copy(), mu, float(max(np.min(left), 0.0)) + self.backoff, lp_calls=1, info={"step": t}
        )
