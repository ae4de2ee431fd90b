"""Exact worst-case evaluation of affine rows over the admissible set, with certificates.

For rows ``r_j(w) = A_j @ w - b_j`` this module decides whether ``max_{w in W} r_j(w) <= tol`` for
every ``j``.  Every answer is backed by a mathematical certificate computed here, never by a
solver's reported duals of the OCP:

1. **Box bound.**  ``W`` lies in the box of the input sets, so
   ``max_W A_j w <= sum_l max(A_jl lo_l, A_jl hi_l)``.  If that is below ``b_j`` the row holds.
2. **Stored LP multipliers.**  For a row that was maximised by LP before, its row multipliers
   ``lambda >= 0`` (``P' lambda = A_j`` at that LP) are kept by row key.  Weak duality bounds
   ``max_W A_j w <= q_S' lambda + max_box (A_j - P_S' lambda)' w`` over the rows ``S`` of today's
   ``W`` with those keys, at the cost of one matrix-vector product.  While ``A_j`` is unchanged
   (the slice, where the gains are fixed) the bound is the exact maximum; for the shifted
   candidate of Proposition 2 it carries the previous step's proof over (the rows of ``W`` are
   keyed by absolute time, and the realized input only drops out of them).
3. **Cached LP-duality certificate.**  For a row that was maximised by LP before, the active rows
   ``S`` of ``W`` at the maximiser are remembered.  Non-negative least squares gives
   ``lambda >= 0`` with ``P_S' lambda ~= A_j``; weak duality then bounds
   ``max_W A_j w <= q_S' lambda + ||A_j - P_S' lambda||_1 * max|w|``.  If the bound holds, so
   does the row.  The point ``w_S`` with ``P_S w = q_S`` is also tried as a witness of a violation.
4. **LP.**  Otherwise the row is maximised over ``W`` with HiGHS (exact), and its active set and
   multipliers are kept for the next call.

The cache is keyed by a stable row label chosen by the caller, so it carries over between time
steps.
"""

from __future__ import annotations

from collections.abc import Hashable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.sparse as sp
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
        How each row was decided: ``"box"``, ``"dual"``, ``"cert"``, ``"point"``, ``"lp-rows"`` (the
        restricted LP's upper bound, :attr:`WorstCaseOracle.columns`) or ``"lp"``; every row is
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
    #: the columns of ``w`` that the rows' policies react to (``OCPStructure.columns`` under
    #: ``support="rows"``); a row that is zero outside them is first bounded by the LP over the rows of
    #: ``W`` among them (:meth:`AdmissibleSet.restricted_lp`), a smaller LP whose value bounds the
    #: exact one from above.  ``None``: every LP over the whole set.
    columns: np.ndarray | None = None
    #: row label -> keys (:meth:`AdmissibleSet.row_keys`) of the rows of W active at its last LP
    _cache: dict[Hashable, np.ndarray] = field(default_factory=dict)
    #: row label -> (keys of the rows of W with a positive multiplier, those multipliers)
    _duals: dict[Hashable, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)

    def clear(self) -> None:
        """Forget every certificate (the next checks decide each row from scratch)."""
        self._cache.clear()
        self._duals.clear()

    def state(self) -> tuple[dict[Hashable, Any], dict[Hashable, Any]]:
        """A copy of the certificate caches (see :meth:`set_state`)."""
        return dict(self._cache), dict(self._duals)

    def set_state(self, state: tuple[dict[Hashable, Any], dict[Hashable, Any]]) -> None:
        self._cache, self._duals = dict(state[0]), dict(state[1])

    def _dual_bounds(
        self, W: AdmissibleSet, A: np.ndarray, rows: np.ndarray, labels: list[Hashable]
    ) -> tuple[np.ndarray, np.ndarray]:
        """Weak-duality bounds on ``max_W A[j] @ w`` for the rows ``rows`` of ``A`` from their stored
        multipliers (``inf`` where nothing is stored), and whether the multipliers still represent the
        row (``P_S' lambda = A[j]``: then the bound is that of the multipliers' own basis, and a
        least-squares fit on the same rows cannot do better): one lookup of every stored key and two
        sparse products."""
        n = rows.size
        bounds = np.full(n, np.inf)
        represented = np.zeros(n, dtype=bool)
        owners, keys, lams = [], [], []
        for i, j in enumerate(rows):
            stored = self._duals.get(labels[int(j)])
            if stored is not None and stored[1].size:
                owners.append(np.full(stored[1].size, i))
                keys.append(stored[0])
                lams.append(stored[1])
        if not owners:
            return bounds, represented
        owner = np.concatenate(owners)
        idx = W.row_index(np.concatenate(keys))
        lam = np.concatenate(lams)
        here = idx >= 0
        S = sp.csr_matrix((lam[here], (owner[here], idx[here])), shape=(n, W.P.shape[0]))
        sub = A[rows]
        residual = sub - S @ W.P
        has = np.zeros(n, dtype=bool)
        has[np.unique(owner)] = True
        b_box = np.sum(np.maximum(residual * W.lower, residual * W.upper), axis=1)
        bounds[has] = (S @ W.q + b_box)[has]
        scale = 1.0 + np.max(np.abs(sub), axis=1)
        represented[has] = (np.max(np.abs(residual), axis=1) <= 1e-9 * scale)[has]
        return bounds, represented

    def _lp(self, W: AdmissibleSet, a: np.ndarray, key: Hashable | None) -> tuple[str, float, np.ndarray | None]:
        """``max_W a @ w`` by HiGHS, certified from above; keeps the row's active set and multipliers
        under ``key``.

        HiGHS stops at an optimum to its tolerances: its primal value ``a @ w`` can lie below the
        maximum (measured: 1.0e-6 below, from a warm basis, on a row whose support is 5.6), which is
        the size of the back-off that accepted policies keep.  The value returned is therefore the
        larger of that primal value and the weak-duality bound of HiGHS's own multipliers
        (``q' lam`` plus the box bound of the residual ``a - P' lam``): an upper bound on the
        maximum, so that a margin computed from it is never optimistic."""
        status, vmax, w, lam = W.support_lp().maximize_with_dual(a)
        if status == "optimal" and lam is not None:
            upper = float(W.q @ lam + W.box_bound(a - W.P.T @ lam))
            if np.isfinite(upper):
                vmax = max(vmax, upper)
        if status == "optimal" and w is not None and key is not None and self.use_cache:
            active = np.flatnonzero(W.q - W.P @ w <= self.active_tol * (1.0 + np.abs(W.q)))
            self._cache[key] = _frozen(W.row_keys(active))
            if lam is not None:
                pos = np.flatnonzero(lam > 0)
                self._duals[key] = (_frozen(W.row_keys(pos)), _frozen(lam[pos].copy()))
        return status, vmax, w

    def seed(self, W: AdmissibleSet, labels: list[Hashable], multipliers: np.ndarray) -> None:
        """Keep given multipliers (one row per label, on the rows of ``W``) as the rows' certificates,
        as if their LPs had found them (they are verified like any stored multiplier)."""
        for key, lam in zip(labels, np.asarray(multipliers, float)):
            pos = np.flatnonzero(lam > 0)
            self._duals[key] = (_frozen(W.row_keys(pos)), _frozen(lam[pos].copy()))

    def exact_row(
        self, W: AdmissibleSet, a: np.ndarray, b: float, key: Hashable | None = None
    ) -> tuple[float, np.ndarray] | None:
        """``(b - max_W a @ w, maximiser)`` by LP: the exact margin of one row, or ``None`` when the LP
        does not end optimal.  Keeps the row's certificate under ``key``."""
        status, value, w = self._lp(W, np.asarray(a, float), key)
        return None if status != "optimal" or w is None else (float(b - value), w)

    def row_margin(
        self, W: AdmissibleSet, a: np.ndarray, b: float, key: Hashable | None = None
    ) -> tuple[float, np.ndarray | None] | None:
        """A certified lower bound on the margin ``b - max_W a @ w`` of one row: the restricted LP's
        (:attr:`columns`) where it applies, with no maximiser, else :meth:`exact_row`'s exact margin and
        maximiser.  ``None`` when an LP does not end optimal."""
        bound = self._restricted_bound(W, np.asarray(a, float), key)
        if bound is not None:
            return float(b - bound), None
        return self.exact_row(W, a, b, key)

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
        out = RowCheck(np.zeros(n, dtype=bool), np.full(n, np.nan), np.zeros(n, dtype=bool), {}, [""] * n)
        todo = self._box_stage(W, A, b, exact, out)
        dual_bound = np.full(n, np.inf)
        represented = np.zeros(n, dtype=bool)
        use_cache = self.use_cache and labels is not None and not exact
        if use_cache and todo.size:
            assert labels is not None
            dual_bound[todo], represented[todo] = self._dual_bounds(W, A, todo, labels)
        for j_ in todo:
            j = int(j_)
            key = labels[j] if labels is not None else None
            if use_cache and key is not None:
                if self._by_certificate(W, A[j], b[j], j, key, dual_bound[j], bool(represented[j]), want_points, out):
                    continue
            if self._by_lp(W, A[j], b[j], j, key, out):
                break  # W is empty: every row is settled
        return out

    def _box_stage(self, W: AdmissibleSet, A: np.ndarray, b: np.ndarray, exact: bool, out: RowCheck) -> np.ndarray:
        """1. the box bound, vectorised over rows (rows with ``A_j = 0`` are deterministic and exact);
        returns the rows it does not settle."""
        box = np.maximum(A * W.lower, A * W.upper).sum(axis=1) - b
        zero = ~np.any(A != 0, axis=1)
        settled = box <= self.tol if not exact else zero
        out.ok[settled] = box[settled] <= self.tol
        out.value[settled] = box[settled]
        out.exact[zero] = True
        for jb in np.flatnonzero(settled):
            out.method[jb] = "box"
        return np.flatnonzero(~settled)

    def _by_certificate(
        self,
        W: AdmissibleSet,
        a: np.ndarray,
        bj: float,
        j: int,
        key: Hashable,
        dual_bound: float,
        represented: bool,
        want_points: bool,
        out: RowCheck,
    ) -> bool:
        """2. row ``j`` by its stored multipliers (weak duality) or its cached active set (NNLS);
        ``True`` when that settles it."""
        if dual_bound <= bj + self.tol:
            out.ok[j], out.value[j], out.method[j] = True, dual_bound - bj, "dual"
            if want_points:
                S = W.rows_of_keys(self._duals[key][0])
                pt = self._face_point(W, S) if S.size else None
                if pt is not None:
                    out.witness[j] = pt
                    out.exact[j] = a @ pt - bj >= out.value[j] - EXACT_TOL * (1.0 + abs(bj))
            return True
        if key not in self._cache or represented:
            return False
        S = W.rows_of_keys(self._cache[key])
        if not S.size:
            return False
        verdict, val, pt = self._certificate(W, a, bj, S, want_points)
        if pt is not None:
            out.witness[j] = pt
        if verdict != "ok":
            return False
        out.ok[j], out.value[j], out.method[j] = True, val, "cert"
        # the bound is the exact maximum when the face point attains it
        out.exact[j] = pt is not None and a @ pt - bj >= val - EXACT_TOL * (1.0 + abs(bj))
        return True

    def _restricted_bound(self, W: AdmissibleSet, a: np.ndarray, key: Hashable | None) -> float | None:
        """An upper bound on ``max_W a @ w`` from the LP over the rows of ``W`` among :attr:`columns`
        (weak duality with HiGHS's multipliers, as in :meth:`_lp`), or ``None`` where it does not apply
        (``a`` not zero outside the columns, or no optimum).  Its multipliers, on rows of ``W``, are
        kept as the row's certificate."""
        cols_mask = self.columns
        if cols_mask is None or cols_mask.size != a.size or np.any(a[~cols_mask] != 0):
            return None
        lp, rows, cols = W.restricted_lp(cols_mask)
        ar = a[cols]
        status, vmax, _, lam = lp.maximize_with_dual(ar)
        if status != "optimal" or lam is None:
            return None
        residual = ar - lp.H.T @ lam
        upper = float(lp.h @ lam + np.sum(np.maximum(residual * W.lower[cols], residual * W.upper[cols])))
        if not np.isfinite(upper):
            return None
        if key is not None and self.use_cache:
            pos = np.flatnonzero(lam > 0)
            self._duals[key] = (_frozen(W.row_keys(rows[pos])), _frozen(lam[pos].copy()))
        return max(float(vmax), upper)

    def _by_lp(self, W: AdmissibleSet, a: np.ndarray, bj: float, j: int, key: Hashable | None, out: RowCheck) -> bool:
        """3. row ``j`` by its LP (first the restricted one, which settles a row it proves); ``True``
        when the LP found ``W`` empty (then every row is settled)."""
        bound = self._restricted_bound(W, a, key)
        if bound is not None:
            out.lp_calls += 1
            if bound - bj <= self.tol:
                out.ok[j], out.value[j], out.method[j] = True, bound - bj, "lp-rows"
                return False
        status, vmax, w = self._lp(W, a, key)
        out.lp_calls += 1
        out.method[j] = "lp"
        if status == "optimal" and w is not None:
            out.value[j] = vmax - bj
            out.exact[j] = True
            out.ok[j] = out.value[j] <= self.tol
            out.witness[j] = w
            return False
        if status == "infeasible":
            # W is empty: every row's maximum over it is -inf (the rows hold vacuously; callers
            # treat an empty W as an error).  That holds for the rows not reached yet too, so
            # stop here instead of proving the same infeasibility once per row.
            out.value[:], out.ok[:], out.exact[:] = -np.inf, True, True
            out.witness.clear()
            out.method[:] = ["empty"] * len(out.method)
            return True
        out.value[j], out.ok[j] = np.inf, False
        return False


def _frozen(a: np.ndarray) -> np.ndarray:
    """``a`` made read-only: stored certificates are shared by copies of the cache, never changed."""
    a.setflags(write=False)
    return a


def exact_row_maxima(W: AdmissibleSet, A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``max_{w in W} A_j w - b_j`` for every row, one HiGHS LP per row (no caching, no bounds)."""
    out = np.empty(A.shape[0])
    for j, (a, bj) in enumerate(zip(np.asarray(A, float), np.asarray(b, float))):
        status, value, _ = lp_max(a, W.P, W.q)
        out[j] = value - bj if status == "optimal" else (np.inf if status == "unbounded" else -np.inf)
    return out
