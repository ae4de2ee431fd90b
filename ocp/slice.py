"""The safety filter on the candidate's slice of the policy set, with an exactness certificate.

For a single input (``m = 1``) the set of safe first inputs ``{u_0 : theta in Pi_k}`` is an
interval ``[lo, hi]`` (the projection of a convex set), so the exact safety filter is
``clip(a, lo, hi)``.  This module answers it without a QP whenever it can prove the answer:

* **The slice.**  Fix the feedback gains at the checked candidate's, ``M = M_c``, and move only
  the open-loop part ``mu``.  Every robust row ``d_j + Gam_j mu + max_W (Sw_j + Gam_j M) w`` then
  moves by exactly ``Gam_j (mu - mu_c)``, so the candidate's certified margins ``m_j`` describe the
  slice exactly as the polytope ``{mu : Gam (mu - mu_c) <= m - backoff}`` in ``N m`` variables.
  It contains the candidate and lies inside ``Pi_k``: its ``u_0`` interval ``[lo_s, hi_s]`` is an
  inner approximation of ``[lo, hi]``.
* **Pass.**  A proposal inside ``[lo_s, hi_s]`` is safe; the policy on the segment between the
  candidate and the slice's end point starts with it, and its margins are the same affine
  combination of certified margins (no LP).
* **Project.**  A proposal beyond ``hi_s`` is projected onto ``hi_s`` only when ``hi_s = hi`` is
  proved: the KKT conditions of ``max mu_0 s.t. theta in Pi_k`` hold at ``(mu_s, M_c)``.  The
  subgradient of row ``j`` with respect to ``M`` is ``Gam_j[t] w*_j[l]`` at an exact worst case
  ``w*_j`` of the row (which the slice shares with the candidate), so non-negative least squares
  over the active rows either finds multipliers with ``sum_j y_j grad_j = e_0`` (the end point is
  the exact one) or not (the caller solves the exact QP).

With the proof every answer is exact, and the slice only decides how often the QP can be skipped.
Without it (``kkt=False``, the certified filter of :class:`~dfmpc.controllers.filter.SafetyFilter`)
every answer is still a policy certified in ``Pi_k``, on a certified sub-interval
``[lo', hi'] of [lo, hi]``: safety is the same, only the minimality of the correction is given up.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import highspy
import numpy as np
from scipy.optimize import nnls

from ..core.polytope import quiet_highs
from .structure import OCPStructure

#: A row whose slice margin is within this of the back-off counts as active [constraint units].
ACTIVE_TOL = 1e-7
#: KKT residual (2-norm, the objective gradient has norm 1) below which an end point is exact.
KKT_TOL = 1e-8


@dataclass
class SliceResult:
    """Outcome of :meth:`CandidateSlice.filter`.

    ``kind`` is ``"passed"`` (the proposal is safe, ``u0 = a``) or ``"projected"`` (``u0`` is the
    exact end point of the safe interval on the proposal's side).  ``mu`` is the open-loop part of
    a policy in ``Pi_k`` that starts with ``u0`` (its gains are the candidate's); ``min_margin`` is
    a certified lower bound on its smallest row margin.
    """

    kind: str
    u0: np.ndarray
    mu: np.ndarray
    min_margin: float
    lp_calls: int = 0
    info: dict = field(default_factory=dict)


class CandidateSlice:
    """The slice LP ``max +-mu_0 s.t. Gam dmu <= m - backoff`` kept as one HiGHS model.

    ``Gam`` is constant for a scenario, so only the row bounds and the objective's sign change
    between solves (a warm-started dual simplex).
    """

    def __init__(self, structure: OCPStructure, backoff: float) -> None:
        if structure.m != 1:
            raise ValueError(f"m: expected a single input for the interval filter, received {structure.m}")
        self.structure = structure
        self.backoff = float(backoff)
        G = np.asarray(structure.Gam, float)
        keep = np.any(G != 0, axis=1)  # rows that do not involve mu are fixed by the candidate's check
        self._rows = np.flatnonzero(keep)
        Gk = G[self._rows]
        n_rows, n_mu = Gk.shape
        h = quiet_highs()
        inf = highspy.kHighsInf
        lp = highspy.HighsLp()
        lp.num_col_ = n_mu
        lp.num_row_ = n_rows
        lp.col_cost_ = np.zeros(n_mu)
        lp.col_lower_ = np.full(n_mu, -inf)
        lp.col_upper_ = np.full(n_mu, inf)
        lp.row_lower_ = np.full(n_rows, -inf)
        lp.row_upper_ = np.ones(n_rows)
        csc = _csc(Gk)
        lp.a_matrix_.format_ = highspy.MatrixFormat.kColwise
        lp.a_matrix_.start_ = csc[0]
        lp.a_matrix_.index_ = csc[1]
        lp.a_matrix_.value_ = csc[2]
        lp.sense_ = highspy.ObjSense.kMaximize
        h.passModel(lp)
        self._h = h
        self._Gk = Gk
        self._row_idx = np.arange(n_rows, dtype=np.int32)
        self._lower = np.full(n_rows, -inf)
        self._sign = 0.0

    def _end(self, slack: np.ndarray, sign: float) -> np.ndarray | None:
        """``dmu`` maximising ``sign * dmu_0`` over ``Gam dmu <= slack`` (``None`` if HiGHS fails)."""
        h = self._h
        if sign != self._sign:
            h.changeColCost(0, float(sign))
            self._sign = sign
        h.changeRowsBounds(self._row_idx.size, self._row_idx, self._lower, slack[self._rows])
        h.run()
        if h.getModelStatus() != highspy.HighsModelStatus.kOptimal:
            return None
        return np.asarray(h.getSolution().col_value, float)

    def answer(
        self,
        a: float,
        mu_c: np.ndarray,
        margins: np.ndarray,
        exact: np.ndarray,
        points: dict[int, np.ndarray],
        exact_row: Callable[[int], tuple[float, np.ndarray] | None],
        how: str = "exact",
    ) -> SliceResult | None:
        """The filtered input for the proposal ``a`` on the slice of the certified policy ``(mu_c, M_c)``,
        or ``None`` when the slice cannot give it.

        ``margins`` are certified lower bounds on the policy's row margins (``-`` worst row value),
        ``exact`` marks those that are exact with their worst case in ``points``, and ``exact_row(j)``
        returns ``(exact margin, worst case)`` of robust row ``j`` by LP; rows refined on the way are
        refined in copies (the arguments are not changed).  ``how`` (:data:`HOW`):

        * ``"exact"``: an end point only with its KKT certificate (the exact filter's answer);
        * ``"best"``: the KKT certificate is computed, but an end point without it is returned all the
          same (``info["proved"] = False``): still a certified policy in ``Pi_k``, the best on this slice;
        * ``"certified"``: no certificate, and an answer also when the policy itself misses the back-off
          by round-off (its margins in ``[0, backoff)``): both ends of the slice polytope, which then
          does not contain it, come from two LPs (:meth:`_interval`).
        """
        prove, kkt, offset = HOW[how]
        rows = _Rows(np.array(margins, float), np.array(exact, bool), dict(points), exact_row)
        if np.min(rows.margins) < 0:
            return None  # the policy is not certified: leave it to the QP
        if offset:
            # rows below the back-off whose margin is only a bound: their exact margins first
            short = [int(j) for j in self._rows[rows.margins[self._rows] < self.backoff] if self.structure.robust[j]]
            if rows.refine(short) is None:
                return None
        slack = rows.margins - self.backoff
        if np.min(slack[self._rows], initial=np.inf) < 0:
            # the policy itself does not keep the back-off
            return self._interval(a, mu_c, slack, rows.lp_calls) if offset else None
        # the proposal with the policy's continuation
        direct = slack - self.structure.Gam[:, 0] * float(a - mu_c[0])
        if np.min(direct) >= 0:
            mu = np.asarray(mu_c, float).copy()
            mu[0] = a
            return SliceResult("passed", np.array([a]), mu, float(np.min(direct)) + self.backoff)
        return self._towards_end(a, np.asarray(mu_c, float), rows, prove, kkt)

    def _towards_end(self, a: float, mu_c: np.ndarray, rows: _Rows, prove: bool, kkt: bool) -> SliceResult | None:
        """The end of the slice on the proposal's side (rows refined by LP while they move it): a pass
        when the proposal lies before it, else the end point (with its KKT residual when ``kkt``)."""
        st = self.structure
        s = float(a - mu_c[0])
        sign = 1.0 if s > 0 else -1.0
        slack = rows.margins - self.backoff
        for _ in range(3):
            dmu = self._end(slack, sign)
            if dmu is None:
                return None
            if sign * (s - dmu[0]) <= 0:  # the proposal lies between the policy and the end point
                mu = mu_c + (s / dmu[0]) * dmu
                mu[0] = a
                left = slack - st.Gam @ (mu - mu_c)
                if np.min(left) + self.backoff < 0:
                    return None
                return SliceResult("passed", np.array([a]), mu, float(np.min(left)) + self.backoff, rows.lp_calls)
            left = slack - st.Gam @ dmu
            active = np.flatnonzero(left <= ACTIVE_TOL)
            moved = rows.refine([int(j) for j in active if st.robust[j] and not rows.exact[j]])
            if moved is None:
                return None
            slack = rows.margins - self.backoff
            if not moved:
                break
        else:
            if prove:
                return None
            # the rows kept moving: the last end stays certified (refining only raised the margins)
            left = slack - st.Gam @ dmu
            active = np.flatnonzero(left <= ACTIVE_TOL)
        residual = self._kkt_residual(active, rows, sign) if kkt else np.inf
        if np.min(left) + self.backoff < 0 or (prove and residual > KKT_TOL):
            return None
        mu = mu_c + dmu
        info = {"kkt_residual": float(residual), "active_rows": int(active.size), "proved": bool(residual <= KKT_TOL)}
        return SliceResult("projected", mu[:1].copy(), mu, float(np.min(left)) + self.backoff, rows.lp_calls, info)

    def _kkt_residual(self, active: np.ndarray, rows: _Rows, sign: float) -> float:
        """Residual of the KKT conditions of ``max sign*mu_0`` over ``Pi_k`` at the end point, by NNLS over
        the active rows' subgradients (``inf`` when a robust active row has no exact worst case)."""
        st = self.structure
        cols: list[np.ndarray] = []
        for row in (int(j) for j in active):
            grad_M = np.zeros(st.n_M)
            if st.robust[row]:
                if not rows.exact[row] or row not in rows.points:
                    return np.inf
                grad_M = st.gain_gradient(row, rows.points[row])
            cols.append(np.concatenate([st.Gam[row], grad_M]))
        if not cols:
            return np.inf
        target = np.zeros(st.n_theta)
        target[0] = sign
        return float(nnls(np.array(cols).T, target)[1])

    def _interval(self, a: float, mu_c: np.ndarray, slack: np.ndarray, lp_calls: int = 0) -> SliceResult | None:
        """Both ends of ``{dmu : Gam dmu <= slack}`` (two LPs), the proposal clipped to them and the
        policy on the segment between the two end policies; ``None`` when the polytope is empty."""
        st = self.structure
        d_lo, d_hi = self._end(slack, -1.0), self._end(slack, 1.0)
        if d_lo is None or d_hi is None:
            return None
        lo, hi = float(mu_c[0] + d_lo[0]), float(mu_c[0] + d_hi[0])
        if hi < lo:
            return None
        u = min(max(float(a), lo), hi)
        t = 0.0 if hi <= lo else (u - lo) / (hi - lo)
        mu = mu_c + (1 - t) * d_lo + t * d_hi
        mu[0] = u
        left = slack - st.Gam @ (mu - mu_c)
        if np.min(left) + self.backoff < 0:
            return None
        kind = "passed" if u == float(a) else "projected"
        info = {"interval": (lo, hi), "offset_candidate": True}
        return SliceResult(kind, np.array([u]), mu, float(np.min(left)) + self.backoff, lp_calls + 2, info)

    def reset(self) -> None:
        """Forget the LP's basis: the next end starts cold (its answer depends on its data only)."""
        self._h.clearSolver()
        self._sign = 0.0


#: ``how`` of :meth:`CandidateSlice.answer`: (only a proved end point, compute the KKT residual,
#: answer a policy that misses the back-off by round-off)
HOW = {"exact": (True, True, False), "best": (False, True, False), "certified": (False, False, True)}


@dataclass
class _Rows:
    """The row margins of one answer, refined by exact LPs on the way (copies of the caller's)."""

    margins: np.ndarray
    exact: np.ndarray
    points: dict[int, np.ndarray]
    exact_row: Callable[[int], tuple[float, np.ndarray] | None]
    lp_calls: int = 0

    def refine(self, rows: list[int]) -> bool | None:
        """The exact margins of ``rows`` that are still bounds: did any rise by more than
        :data:`ACTIVE_TOL`?  ``None`` when an LP does not end optimal."""
        moved = False
        for j in rows:
            if self.exact[j]:
                continue
            got = self.exact_row(j)
            self.lp_calls += 1
            if got is None:
                return None
            moved |= got[0] > self.margins[j] + ACTIVE_TOL
            self.margins[j], self.exact[j], self.points[j] = got[0], True, got[1]
        return moved


def _csc(G: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    import scipy.sparse as sp

    A = sp.csc_matrix(G)
    return A.indptr.astype(np.int32), A.indices.astype(np.int32), A.data
