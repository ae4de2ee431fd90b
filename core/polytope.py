"""Convex polytopes in half-space form, with the LP-based operations the paper needs.

A :class:`Polytope` is ``{x : H x <= h}``.  All LPs go to scipy's HiGHS (``linprog``).  This
module is the bottom of the set math (layer 1): numpy and scipy only.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.linalg import null_space
from scipy.optimize import linprog

from .errors import EmptySetError, ValidationError, as_matrix, as_vector

#: Absolute tolerance used for containment and redundancy tests.
TOL = 1e-9


try:  # scipy's own HiGHS binding, called without linprog's per-call option validation (2-3x faster)
    import scipy.sparse as _sp
    from scipy.optimize._highspy import _core as _highs_core
    from scipy.optimize._highspy._highs_wrapper import _highs_wrapper

    _FAST_LP = True
except Exception:  # pragma: no cover - other scipy layouts: use linprog
    _FAST_LP = False


def _lp_max_fast(c: np.ndarray, H: np.ndarray, h: np.ndarray) -> tuple[str, float, np.ndarray | None] | None:
    A = _sp.csc_matrix(H)
    n = H.shape[1]
    res = _highs_wrapper(
        -c,
        A.indptr,
        A.indices,
        A.data,
        np.full(h.size, -np.inf),
        np.asarray(h, float),
        np.full(n, -np.inf),
        np.full(n, np.inf),
        np.empty(0, dtype=np.uint8),
        {"output_flag": False},
    )
    status = res.get("status")
    if status == _highs_core.HighsModelStatus.kOptimal:
        return "optimal", float(-res["fun"]), np.asarray(res["x"])
    return None  # anything else: let linprog decide (it handles every status carefully)


def lp_max(c: np.ndarray, H: np.ndarray, h: np.ndarray) -> tuple[str, float, np.ndarray | None]:
    """Maximise ``c @ x`` over ``{H x <= h}`` with HiGHS (scipy).

    Returns ``(status, value, argmax)`` with status one of ``"optimal"``, ``"infeasible"``,
    ``"unbounded"`` or ``"error"``; the value is ``+inf`` when unbounded, ``-inf`` when infeasible.
    """
    c = np.asarray(c, float)
    if _FAST_LP:
        try:
            out = _lp_max_fast(c, np.asarray(H, float), np.asarray(h, float))
        except Exception:  # pragma: no cover - binding changed: fall back
            out = None
        if out is not None:
            return out
    res = linprog(-c, A_ub=H, b_ub=h, bounds=(None, None), method="highs")
    if res.status == 0:
        return "optimal", float(-res.fun), np.asarray(res.x)
    if res.status == 2:
        # HiGHS's presolve can report an unbounded LP as infeasible: confirm with a feasibility LP
        feas = linprog(np.zeros(len(c)), A_ub=H, b_ub=h, bounds=(None, None), method="highs")
        if feas.status == 0:
            return "unbounded", np.inf, None
        return "infeasible", -np.inf, None
    if res.status == 3:
        return "unbounded", np.inf, None
    return "error", np.nan, None


_HIGHS_STARTED = False


def quiet_highs() -> Any:
    """A ``highspy.Highs`` model with logging off.  HiGHS prints its banner to the C-level stdout
    when the first model of a process is made; that one construction runs with stdout closed."""
    global _HIGHS_STARTED
    import os
    import sys

    import highspy

    if not _HIGHS_STARTED:
        _HIGHS_STARTED = True
        sys.stdout.flush()
        saved = os.dup(1)
        try:
            with open(os.devnull, "w") as null:
                os.dup2(null.fileno(), 1)
                model = highspy.Highs()
        finally:
            os.dup2(saved, 1)
            os.close(saved)
    else:
        model = highspy.Highs()
    model.setOptionValue("output_flag", False)
    return model


class SupportLP:
    """``max c @ x`` over one fixed ``{H x <= h}`` for many ``c``: one HiGHS model, only the cost changes.

    Each solve starts from the previous optimal basis, so a cost close to the last one takes a
    few simplex iterations, and the per-call set-up of :func:`lp_max` is paid once.  Any status
    other than optimal is handed to :func:`lp_max`, which classifies it carefully.
    """

    def __init__(self, H: np.ndarray, h: np.ndarray) -> None:
        import highspy

        self.H = np.asarray(H, float)
        self.h = np.asarray(h, float)
        self._highspy = highspy
        model = quiet_highs()
        inf = highspy.kHighsInf
        n = self.H.shape[1]
        lp = highspy.HighsLp()
        lp.num_col_ = n
        lp.num_row_ = self.H.shape[0]
        lp.col_cost_ = np.zeros(n)
        lp.col_lower_ = np.full(n, -inf)
        lp.col_upper_ = np.full(n, inf)
        lp.row_lower_ = np.full(self.H.shape[0], -inf)
        lp.row_upper_ = self.h
        A = _sp.csc_matrix(self.H)
        lp.a_matrix_.format_ = highspy.MatrixFormat.kColwise
        lp.a_matrix_.start_ = A.indptr.astype(np.int32)
        lp.a_matrix_.index_ = A.indices.astype(np.int32)
        lp.a_matrix_.value_ = A.data
        lp.sense_ = highspy.ObjSense.kMaximize
        # tolerances below HiGHS's default 1e-7: the values certify rows that keep a 1e-6 back-off
        model.setOptionValue("primal_feasibility_tolerance", 1e-9)
        model.setOptionValue("dual_feasibility_tolerance", 1e-9)
        model.passModel(lp)
        self._model = model
        self._cols = np.arange(n, dtype=np.int32)

    def maximize(self, c: np.ndarray) -> tuple[str, float, np.ndarray | None]:
        """``(status, value, argmax)`` as :func:`lp_max` returns them."""
        status, value, x, _ = self.maximize_with_dual(c)
        return status, value, x

    def maximize_with_dual(self, c: np.ndarray) -> tuple[str, float, np.ndarray | None, np.ndarray | None]:
        """``(status, value, argmax, lam)``: also the row multipliers ``lam >= 0`` with
        ``H' lam = c`` and ``h' lam = value`` at an optimum (HiGHS's row duals; ``None`` otherwise)."""
        c = np.asarray(c, float)
        model = self._model
        model.changeColsCost(c.size, self._cols, c)
        model.run()
        if model.getModelStatus() == self._highspy.HighsModelStatus.kOptimal:
            sol = model.getSolution()
            x = np.asarray(sol.col_value, float)
            lam = np.maximum(np.asarray(sol.row_dual, float), 0.0) if sol.dual_valid else None
            return "optimal", float(c @ x), x, lam
        status, value, arg = lp_max(c, self.H, self.h)
        return status, value, arg, None

    def reset(self) -> None:
        """Forget the last basis: the next LP starts cold (its answer then depends on its cost only)."""
        self._model.clearSolver()


@dataclass(frozen=True, eq=False)
class Polytope:
    """The polyhedron ``{x : H x <= h}`` (bounded or not; the name follows common use).

    Parameters
    ----------
    H:
        Matrix of shape ``(rows, dim)``.
    h:
        Vector of length ``rows``.
    name:
        Field name used in error messages.
    """

    H: np.ndarray
    h: np.ndarray
    name: str = field(default="polytope", compare=False)

    def __post_init__(self) -> None:
        H = np.asarray(self.H, dtype=float)
        if H.ndim == 1:
            H = H.reshape(1, -1)
        H = as_matrix(H, f"{self.name}.H")
        h = as_vector(self.h, f"{self.name}.h")
        if h.shape[0] != H.shape[0]:
            raise ValidationError(f"{self.name}.h", f"a vector of length {H.shape[0]} (rows of H)", h)
        H.setflags(write=False)
        h.setflags(write=False)
        object.__setattr__(self, "H", H)
        object.__setattr__(self, "h", h)

    # ------------------------------------------------------------------ basics
    @property
    def dim(self) -> int:
        return int(self.H.shape[1])

    @property
    def n_rows(self) -> int:
        return int(self.H.shape[0])

    @classmethod
    def from_box(cls, lower: Iterable[float], upper: Iterable[float], name: str = "box") -> Polytope:
        lo = np.asarray(list(lower), float)
        hi = np.asarray(list(upper), float)
        if lo.shape != hi.shape:
            raise ValidationError(f"{name}.upper", f"the same length as lower ({lo.size})", hi)
        if np.any(lo > hi):
            raise EmptySetError(f"{name}", "lower <= upper in every coordinate", {"lower": lo, "upper": hi})
        n = lo.size
        H = np.vstack([np.eye(n), -np.eye(n)])
        h = np.concatenate([hi, -lo])
        keep = np.isfinite(h)
        return cls(H[keep], h[keep], name=name)

    def contains(self, x: np.ndarray, tol: float = TOL) -> bool:
        """True when ``x`` satisfies every half-space up to ``tol``."""
        x = np.asarray(x, float)
        return bool(np.all(self.H @ x <= self.h + tol))

    def margins(self, x: np.ndarray) -> np.ndarray:
        """Slack ``h - H x`` of every row (negative means violated)."""
        return self.h - self.H @ np.asarray(x, float)

    # ------------------------------------------------------------- LP geometry
    def support(self, direction: np.ndarray) -> float:
        """Support function ``max_{x in P} direction @ x`` (``-inf`` if empty, ``inf`` if unbounded)."""
        return lp_max(np.asarray(direction, float), self.H, self.h)[1]

    def chebyshev(self) -> tuple[np.ndarray | None, float]:
        """Chebyshev centre and radius: the largest Euclidean ball inside the set.

        The radius is ``-inf`` when the set is empty and ``inf`` when it contains arbitrarily large
        balls.  A radius of (about) zero means the set has an empty interior.
        """
        norms = np.linalg.norm(self.H, axis=1)
        # maximise r s.t. H x + ||H_i|| r <= h, r >= 0 ; zero rows (0 <= h_i) are dropped
        rows = norms > 0
        if np.any(self.h[~rows] < -TOL):
            return None, -np.inf
        Hx = np.hstack([self.H[rows], norms[rows, None]])
        c = np.zeros(self.dim + 1)
        c[-1] = 1.0
        bounds = [(None, None)] * self.dim + [(0, None)]
        res = linprog(-c, A_ub=Hx, b_ub=self.h[rows], bounds=bounds, method="highs")
        if res.status == 2:
            return None, -np.inf
        if res.status == 3:
            return None, np.inf
        if res.status != 0:
            return None, np.nan
        return np.asarray(res.x[:-1]), float(res.x[-1])

    def implicit_equalities(self, tol: float = 1e-9) -> np.ndarray:
        """Mask of the rows that hold with equality at every point of the set (its affine hull's rows).

        Rounds of one LP each: maximise ``sum s_r`` over the undecided rows, ``H x + s <= h``,
        ``0 <= s_r <= 1``; a row with ``s_r > tol`` at the optimum has a point with slack and is not
        implicit.  When the optimum is (about) zero, every undecided row is an implicit equality.  An
        empty set raises :class:`EmptySetError`.
        """
        m, n = self.H.shape
        undecided = np.linalg.norm(self.H, axis=1) > 0
        implicit = np.zeros(m, bool)
        while np.any(undecided):
            idx = np.flatnonzero(undecided)
            S = np.zeros((m, idx.size))
            S[idx, np.arange(idx.size)] = 1.0
            c = np.concatenate([np.zeros(n), -np.ones(idx.size)])
            bounds = [(None, None)] * n + [(0.0, 1.0)] * idx.size
            res = linprog(c, A_ub=np.hstack([self.H, S]), b_ub=self.h, bounds=bounds, method="highs")
            if res.status == 2:
                raise EmptySetError(self.name, "a non-empty set", "an empty set")
            if res.status != 0:
                raise ValidationError(self.name, "a set whose slack LP solves", res.message)
            slack = res.x[n:]
            if np.max(slack, initial=0.0) <= tol:
                implicit[idx] = True
                break
            undecided[idx[slack > tol]] = False
        return implicit

    def in_affine_hull(self, tol: float = 1e-9) -> tuple[Polytope, np.ndarray, np.ndarray]:
        """The set in coordinates ``y`` of its affine hull: ``x = x0 + Z y`` with ``Z`` orthonormal.

        Returns ``(Polytope in y, x0, Z)``.  Distances in ``y`` are Euclidean distances in ``x``
        within the hull, so the Chebyshev radius of the result is the radius of the largest ball of
        the hull's dimension inside the set (its *relative* interior).
        """
        implicit = self.implicit_equalities(tol)
        E, f = self.H[implicit], self.h[implicit]
        if E.shape[0] == 0:
            return Polytope(self.H, self.h, name=self.name), np.zeros(self.dim), np.eye(self.dim)
        x0 = np.linalg.lstsq(E, f, rcond=None)[0]
        Z = null_space(E)
        H = self.H[~implicit] @ Z
        h = self.h[~implicit] - self.H[~implicit] @ x0
        return Polytope(H, h, name=f"{self.name} (affine hull)"), x0, Z

    def is_empty(self) -> bool:
        """True when no point satisfies ``H x <= h``."""
        res = linprog(np.zeros(self.dim), A_ub=self.H, b_ub=self.h, bounds=(None, None), method="highs")
        return bool(res.status == 2)

    def is_bounded(self) -> bool:
        return all(np.isfinite(self.support(d)) for d in np.vstack([np.eye(self.dim), -np.eye(self.dim)]))

    def bounding_box(self) -> tuple[np.ndarray, np.ndarray]:
        """Tightest axis-aligned box ``(lower, upper)`` around the set (LP per coordinate)."""
        eye = np.eye(self.dim)
        upper = np.array([self.support(e) for e in eye])
        lower = np.array([-self.support(-e) for e in eye])
        return lower, upper

    def irredundant_rows(self, tol: float = TOL) -> np.ndarray:
        """Indices of the rows that are not implied by the others.

        Row ``i`` is redundant when ``max H_i x`` over the other rows (with row ``i`` relaxed by one)
        does not exceed ``h_i``.  Duplicated rows keep their first copy.
        """
        H, h = self.H, self.h
        n = self.n_rows
        norms = np.linalg.norm(H, axis=1)
        keep = np.ones(n, dtype=bool)
        keep[norms == 0] = False  # 0 <= h_i carries no information (emptiness is checked elsewhere)
        for i in range(n):
            if not keep[i]:
                continue
            others = keep.copy()
            others[i] = False
            if not np.any(others):
                continue
            # relax row i by a unit so that the LP is bounded in its direction when i matters
            A = np.vstack([H[others], H[i]])
            b = np.concatenate([h[others], [h[i] + 1.0]])
            status, value, _ = lp_max(H[i], A, b)
            if status == "optimal" and value <= h[i] + tol * max(1.0, abs(h[i])):
                keep[i] = False
        return np.flatnonzero(keep)

    def remove_redundant(self, tol: float = TOL) -> Polytope:
        """The same set described by its irredundant half-spaces only."""
        idx = self.irredundant_rows(tol)
        return Polytope(self.H[idx], self.h[idx], name=self.name)

    def intersect(self, other: Polytope) -> Polytope:
        if other.dim != self.dim:
            raise ValidationError(f"{other.name}", f"a set of dimension {self.dim}", f"dimension {other.dim}")
        return Polytope(np.vstack([self.H, other.H]), np.concatenate([self.h, other.h]), name=self.name)

    def preimage(self, M: np.ndarray, offset: np.ndarray | None = None) -> Polytope:
        """``{x : M x + offset in self}``."""
        M = np.asarray(M, float)
        off = np.zeros(M.shape[0]) if offset is None else np.asarray(offset, float)
        return Polytope(self.H @ M, self.h - self.H @ off, name=self.name)

    def containment_excess(self, inner: Polytope) -> float:
        """``max_i (max_{x in inner} H_i x - h_i)``: at most 0 (up to tolerance) iff ``inner ⊆ self``.

        Returns ``-inf`` for an empty ``inner`` and ``inf`` when ``inner`` is unbounded in a
        direction that ``self`` bounds.
        """
        worst = -np.inf
        for Hi, hi in zip(self.H, self.h):
            value = inner.support(Hi)
            worst = max(worst, value - hi)
        return float(worst)

    def vertices_2d(self) -> np.ndarray:
        """Vertices of a bounded 2-D polytope in counter-clockwise order (for plotting)."""
        if self.dim != 2:
            raise ValidationError(f"{self.name}", "a 2-D polytope", f"dimension {self.dim}")
        from scipy.spatial import ConvexHull, HalfspaceIntersection

        center, radius = self.chebyshev()
        if center is None or not np.isfinite(radius):
            return np.zeros((0, 2))
        if radius <= 1e-9:
            # degenerate (segment or point): fall back to LP extremes in many directions
            angles = np.linspace(0, 2 * np.pi, 64, endpoint=False)
            pts = []
            for a in angles:
                d = np.array([np.cos(a), np.sin(a)])
                _, _, x = lp_max(d, self.H, self.h)
                if x is not None:
                    pts.append(x)
            return np.unique(np.round(np.array(pts), 9), axis=0)
        halfspaces = np.hstack([self.H, -self.h[:, None]])
        hs = HalfspaceIntersection(halfspaces, center)
        pts = hs.intersections
        hull = ConvexHull(pts)
        return np.asarray(pts[hull.vertices])

    def __repr__(self) -> str:  # pragma: no cover - debugging aid
        return f"Polytope(name={self.name!r}, rows={self.n_rows}, dim={self.dim})"
