"""Exact worst-case evaluation of affine rows over the admissible set, with certificates.

For rows ``r_j(w) = A_j @ w - b_j`` this module decides whether ``max_{w in W} r_j(w) <= tol`` for
every ``j``.  Every answer is backed by a mathematical certificate computed here, never by a
solver's reported duals of the OCP:

1. **Box bound.**  ``W`` lies in the box of the input sets, so
   ``max_W A_j w <= sum_l max(A_jl lo_l, A_jl hi_l)``.  If that is below ``b_j`` the row holds.
2. **Cached LP-duality certificate.**  For a row that was maximised by LP before, the active rows
   ``S`` of ``W`` at the maximiser are remembered.  Non-negative least squares gives
   ``lambda >= 0`` with ``P_S' lambda ~= A_j``; weak duality then bounds
   ``max_W A_j w <= q_S' lambda + ||A_j - P_S' lambda||_1 * max|w|``.  If the bound holds, so
   does the row.  The point ``w_S`` with ``P_S w = q_S`` is also tried as a witness of a violation.
3. **LP.**  Otherwise the row is maximised over ``W`` with HiGHS (exact), and its active set is
   cached for the next call.

The cache is keyed by a stable row label chosen by the caller, so it carries over between time
steps.
"""

from __future__ import annotations

from collections.abc import Hashable
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import nnls

from .polytope import lp_max
from .prediction import AdmissibleSet

#: A certified bound counts as the exact worst value when an admissible point attains it to this.
EXACT_TOL = 1e-10


@dataclass
class RowCheck:
    """Outcome of :meth:`WorstCaseOracle.check`.

    Attributes
    ----------
    ok:
        ``True`` for rows proved to satisfy ``max_W A_j w <= b_j + tol``.
    value:
        An upper bound on ``max_W A_j w - b_j`` for certified rows (exact when ``exact``), the exact
        worst value for rows maximised by LP, and a lower bound (a witness value) for rows
        shown violated by a cached point.
    exact:
        ``True`` where ``value`` is the exact maximum.
    witness:
        Points of ``W`` by row index: the LP maximiser, or the admissible face point of the cached
        active rows (a likely maximiser).  Used as cutting planes by the OCP.
    method:
        How each row was decided: ``"box"``, ``"cert"``, ``"point"`` or ``"lp"``; every row is
        ``"empty"`` when an LP found ``W`` empty (each value is then ``-inf``, exact).
    lp_calls:
        Number of HiGHS calls made.
    """

    ok: np.ndarray
    value: np.ndarray
    exact: np.ndarray
    witness: dict[int, np.ndarray]
    method: list[str]
    lp_calls: int = 0

    @property
    def all_ok(self) -> bool:
        return bool(np.all(self.ok))

    @property
    def max_violation(self) -> float:
        return float(np.max(self.value, initial=-np.inf))


@dataclass
class WorstCaseOracle:
    """Certifies affine rows over ``W_k`` (see the module docstring).

    Parameters
    ----------
    tol:
        Absolute tolerance: a row is satisfied when its worst value is at most ``b_j + tol``.
    use_cache:
        Turn off to force one LP per row (the plain independent check).
    """

    tol: float = 1e-6
    use_cache: bool = True
    active_tol: float = 1e-7
    _cache: dict[Hashable, tuple[tuple[int, int, int], ...]] = field(default_factory=dict)

    def clear(self) -> None:
        self._cache.clear()

    def _certificate(
        self, W: AdmissibleSet, a: np.ndarray, b: float, S: np.ndarray, want_point: bool
    ) -> tuple[str, float, np.ndarray | None]:
        """Try the cached support.

        Returns ``("ok", bound, point)`` when weak duality proves the row, ``("violated", value, point)``
        when the face point of the cached active rows is admissible and violates the row, and
        ``("unknown", nan, point)`` otherwise.  ``point`` is that face point when admissible (computed
        for certified rows only when ``want_point``).
        """
        PS = W.P[S]
        try:
            lam, _ = nnls(PS.T, a, maxiter=20 * max(1, S.size))
        except RuntimeError:
            lam = None
        if lam is not None:
            residual = a - PS.T @ lam
            wmax = float(np.max(np.maximum(np.abs(W.lower), np.abs(W.upper))))
            bound = float(W.q[S] @ lam + np.sum(np.abs(residual)) * wmax)
            if bound <= b + self.tol:
                return "ok", bound - b, (self._face_point(W, S) if want_point else None)
        point = self._face_point(W, S)
        if point is not None and a @ point - b > self.tol:
            return "violated", float(a @ point - b), point
        return "unknown", np.nan, point

    @staticmethod
    def _face_point(W: AdmissibleSet, S: np.ndarray) -> np.ndarray | None:
        w, *_ = np.linalg.lstsq(W.P[S], W.q[S], rcond=None)
        return w if W.contains(w, tol=1e-9) else None

    # ------------------------------------------------------------------ main entry
    def check(
        self,
        W: AdmissibleSet,
        A: np.ndarray,
        b: np.ndarray,
        labels: list[Hashable] | None = None,
        exact: bool = False,
        want_points: bool = False,
    ) -> RowCheck:
        """Check ``max_{w in W} A_j w <= b_j + tol`` for every row ``j``.

        ``labels`` name the rows stably across time steps (for the certificate cache).
        ``exact=True`` computes the exact maximum of every row (LP for all rows that are not
        settled exactly by the certificate) - used for reports and tests.  ``want_points`` also
        returns the face points of certified rows (cutting-plane hints for the OCP).
        """
        A = np.asarray(A, float)
        b = np.asarray(b, float)
        n = A.shape[0]
        ok = np.zeros(n, dtype=bool)
        value = np.full(n, np.nan)
        is_exact = np.zeros(n, dtype=bool)
        witness: dict[int, np.ndarray] = {}
        method = [""] * n
        lp_calls = 0

        # 1. box bound, vectorised over rows; rows with A_j = 0 are deterministic and exact
        box = np.maximum(A * W.lower, A * W.upper).sum(axis=1) - b
        zero = ~np.any(A != 0, axis=1)
        if not exact:
            settled = box <= self.tol
        else:
            settled = zero
        ok[settled] = box[settled] <= self.tol
        value[settled] = box[settled]
        is_exact[zero] = True
        for jb in np.flatnonzero(settled):
            method[jb] = "box"

        for j_ in np.flatnonzero(~settled):
            j = int(j_)
            a, bj = A[j], b[j]
            key = labels[j] if labels is not None else None
            if self.use_cache and key is not None and key in self._cache and not exact:
                S = W.rows_of_keys(self._cache[key])
                if S.size:
                    verdict, val, pt = self._certificate(W, a, bj, S, want_points)
                    if pt is not None:
                        witness[j] = pt
                    if verdict == "ok":
                        ok[j], value[j], method[j] = True, val, "cert"
                        # the bound is the exact maximum when the face point attains it
                        is_exact[j] = pt is not None and a @ pt - bj >= val - EXACT_TOL * (1.0 + abs(bj))
                        continue
            status, vmax, w = W.support(a)
            lp_calls += 1
            method[j] = "lp"
            if status == "optimal" and w is not None:
                value[j] = vmax - bj
                is_exact[j] = True
                ok[j] = value[j] <= self.tol
                witness[j] = w
                if key is not None and self.use_cache:
                    active = np.flatnonzero(W.q - W.P @ w <= self.active_tol * (1.0 + np.abs(W.q)))
                    self._cache[key] = W.row_keys(active)
            elif status == "infeasible":
                # W is empty: every row's maximum over it is -inf (the rows hold vacuously; callers
                # treat an empty W as an error).  That holds for the rows not reached yet too, so
                # stop here instead of proving the same infeasibility once per row.
                value[:], ok[:], is_exact[:] = -np.inf, True, True
                witness.clear()
                method = ["empty"] * n
                break
            else:
                value[j], ok[j] = np.inf, False
        return RowCheck(ok, value, is_exact, witness, method, lp_calls)


def exact_row_maxima(W: AdmissibleSet, A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``max_{w in W} A_j w - b_j`` for every row, one HiGHS LP per row (no caching, no bounds)."""
    out = np.empty(A.shape[0])
    for j, (a, bj) in enumerate(zip(np.asarray(A, float), np.asarray(b, float))):
        status, value, _ = lp_max(a, W.P, W.q)
        out[j] = value - bj if status == "optimal" else (np.inf if status == "unbounded" else -np.inf)
    return out
