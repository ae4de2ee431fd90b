"""Prediction sets of the environment and the admissible environment trajectories.

Implements section 2.1 of the paper: the input prediction sets ``V_{i|k}`` (eq. v_tube), the
state prediction sets ``O_{i|k}`` (eq. outer_tube) and the set of admissible environment
trajectories of eq. (O_pred)::

    bold O_k = { (o_0, ..., o_N) : o_0 = o(k), o_i in O_{i|k}, o_i - T o_{i-1} in S V_{i-1|k} }.

The set is represented in the *environment-input coordinates* ``w = (v_0, ..., v_{N-1})``::

    W_k = { w : E_{i|k} v_i <= e_{i|k} (i < N),  H_{i|k} o_i(w) <= h_{i|k} (1 <= i <= N) },
    o_stack(w) = bold T o(k) + bold S w,

so ``bold O_k`` is the image of ``W_k`` under the affine map ``o_stack``.  In these coordinates the
set is full-dimensional whenever it has an interior at all, which is why the Chebyshev radius
(Assumption 7, the "ball" assumption) is measured here: in the stacked-state coordinates
``bold O_k`` always lies in an affine subspace of dimension ``N m_o`` and has no interior.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np
from scipy.optimize import nnls

from .errors import EmptySetError, ValidationError
from .linear import prediction_matrices
from .polytope import Polytope, SupportLP, lp_max

HalfSpaces = tuple[np.ndarray, np.ndarray]

#: Row kinds of the W_k description.
INPUT_ROW = 0
STATE_ROW = 1


@runtime_checkable
class PredictionSets(Protocol):
    """The prediction sets at time ``k``: ``(k, o_k) -> list of (H, h)``.

    Shapes must not change with ``k`` (pad with ``0 <= 1`` rows if needed) so that the OCP can be
    compiled once with parameters.
    """

    N: int
    n_o: int
    m_o: int
    #: True when the sets depend on ``o_k`` (disables caching of the W_k matrices).
    depends_on_state: bool

    def input_sets(self, k: int, o: np.ndarray) -> Sequence[HalfSpaces]:
        """``V_{i|k}`` for ``i = 0..N-1``."""
        ...

    def state_sets(self, k: int, o: np.ndarray) -> Sequence[HalfSpaces]:
        """``O_{i|k}`` for ``i = 0..N``."""
        ...


@dataclass(frozen=True, eq=False)
class TimeWindow:
    """``O(t) = set`` for ``start <= t <= stop`` (``stop=None``: for ever)."""

    start: int
    stop: int | None
    set: Polytope


class AbsoluteTimeSets:
    """The paper's choice ``V_{i|k} = V`` and ``O_{i|k} = O(k + i)`` with absolute-time sets ``O(t)``.

    Assumption 1 holds by construction (``O_{i-1|k+1} = O(k+i) = O_{i|k}``).

    Parameters
    ----------
    V:
        The environment input set (constant).
    windows:
        Pieces ``O(t)`` over absolute time; they must cover every ``t >= 0`` without overlap.
    N:
        Horizon.
    """

    depends_on_state = False

    def __init__(self, V: Polytope, windows: Sequence[TimeWindow], N: int) -> None:
        if not windows:
            raise ValidationError("prediction.state_sets", "at least one time window", windows)
        ordered = sorted(windows, key=lambda w: w.start)
        if ordered[0].start != 0:
            raise ValidationError(
                "prediction.state_sets[0].from", "0 (the windows must start at t = 0)", ordered[0].start
            )
        for a, b in zip(ordered, ordered[1:]):
            if a.stop is None or a.stop + 1 != b.start:
                raise ValidationError(
                    "prediction.state_sets", "contiguous windows (stop + 1 == next start)", (a.start, a.stop, b.start)
                )
        if ordered[-1].stop is not None:
            raise ValidationError(
                "prediction.state_sets[-1].to", "null (the last window lasts for ever)", ordered[-1].stop
            )
        n_o = ordered[0].set.dim
        for i, w in enumerate(ordered):
            if w.set.dim != n_o:
                raise ValidationError(f"prediction.state_sets[{i}].H", f"{n_o} columns", w.set.H)
            if w.set.is_empty():
                raise EmptySetError(f"prediction.state_sets[{i}]", "a non-empty set", "an empty set")
        if V.is_empty():
            raise EmptySetError("prediction.input_set", "a non-empty set", "an empty set")
        self.V = V
        self.windows = tuple(ordered)
        self.N = int(N)
        self.n_o = n_o
        self.m_o = V.dim
        rows = max(w.set.n_rows for w in ordered)
        self._padded = [self._pad(w.set, rows) for w in ordered]
        self._V = (V.H, V.h)

    @staticmethod
    def _pad(P: Polytope, rows: int) -> HalfSpaces:
        extra = rows - P.n_rows
        H = np.vstack([P.H, np.zeros((extra, P.dim))])
        h = np.concatenate([P.h, np.ones(extra)])
        return H, h

    def window_index(self, t: int) -> int:
        for i, w in enumerate(self.windows):
            if t >= w.start and (w.stop is None or t <= w.stop):
                return i
        raise ValidationError("t", "a time index >= 0", t)  # pragma: no cover - windows cover t >= 0

    def O(self, t: int) -> Polytope:
        """The absolute-time set ``O(t)`` (unpadded)."""
        return self.windows[self.window_index(t)].set

    def input_sets(self, k: int, o: np.ndarray | None = None) -> list[HalfSpaces]:
        return [self._V] * self.N

    def state_sets(self, k: int, o: np.ndarray | None = None) -> list[HalfSpaces]:
        return [self._padded[self.window_index(k + i)] for i in range(self.N + 1)]

    def pattern(self, k: int) -> tuple[int, ...]:
        """Window index of every prediction step: W_k matrices are equal for equal patterns."""
        return tuple(self.window_index(k + i) for i in range(self.N + 1))


def environment_matrices(T: np.ndarray, S: np.ndarray, N: int) -> tuple[np.ndarray, np.ndarray]:
    """Stacked maps ``o_stack = bold T o + bold S w`` for ``o_stack = (o_0, ..., o_N)`` (the same
    stacking as the ego's eq. (xVec), :func:`~dfmpc.core.linear.prediction_matrices`)."""
    return prediction_matrices(T, S, N)


@dataclass(frozen=True, eq=False)
class AdmissibleSet:
    """``W_k = {w : P w <= q}`` together with the map to stacked environment states.

    Attributes
    ----------
    P, q:
        Half-space description in the environment-input coordinates ``w``.
    Tbar, Sbar, o0:
        ``o_stack(w) = Tbar @ o0 + Sbar @ w`` with ``o_stack = (o_0, ..., o_N)``.
    stage, kind:
        For every row of ``P``: its prediction step and whether it comes from ``V`` (0) or ``O`` (1).
    lower, upper:
        A box that contains ``W_k`` (from the input sets); used for cheap bounds.
    k:
        The time at which the prediction was made.
    """

    P: np.ndarray
    q: np.ndarray
    Tbar: np.ndarray
    Sbar: np.ndarray
    o0: np.ndarray
    stage: np.ndarray
    kind: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    k: int
    n_o: int
    m_o: int
    group_index: np.ndarray | None = None
    #: ``_table[stage, kind, index in group]``: the row with that key, -1 where there is none
    _table: np.ndarray | None = None
    _lp: list = field(default_factory=list, init=False, repr=False)
    _restricted: dict = field(default_factory=dict, init=False, repr=False)

    def row_keys(self, rows: np.ndarray) -> np.ndarray:
        """Stable identity of rows across time steps: an integer array of shape ``(len(rows), 3)``
        holding (absolute time, kind, index in its group)."""
        gi = self.group_index
        assert gi is not None
        rows = np.asarray(rows, dtype=int)
        return np.stack([self.k + self.stage[rows], self.kind[rows], gi[rows]], axis=1)

    def rows_of_keys(self, keys: np.ndarray) -> np.ndarray:
        """Rows of this set with the given keys (keys that do not exist here are skipped)."""
        return self.rows_present(keys)[0]

    def row_index(self, keys: np.ndarray) -> np.ndarray:
        """The row of this set with each key (:meth:`row_keys`), ``-1`` where there is none."""
        table = self._table
        assert table is not None
        keys = np.asarray(keys, dtype=int).reshape(-1, 3)
        stage = keys[:, 0] - self.k
        kind, idx = keys[:, 1], keys[:, 2]
        valid = (stage >= 0) & (stage < table.shape[0]) & (kind >= 0) & (kind < table.shape[1])
        valid &= (idx >= 0) & (idx < table.shape[2])
        rows = np.full(keys.shape[0], -1)
        rows[valid] = table[stage[valid], kind[valid], idx[valid]]
        return rows

    def rows_present(self, keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(rows, present)``: the rows of this set with the given keys (:meth:`row_keys`), and which
        keys exist here."""
        rows = self.row_index(keys)
        present = rows >= 0
        return rows[present], present

    @property
    def N(self) -> int:
        return self.P.shape[1] // self.m_o

    @property
    def dim(self) -> int:
        return int(self.P.shape[1])

    def polytope(self) -> Polytope:
        return Polytope(self.P, self.q, name="W_k")

    def states(self, w: np.ndarray) -> np.ndarray:
        """Environment trajectory ``(o_0, ..., o_N)`` as an array of shape ``(N+1, n_o)``."""
        return (self.Tbar @ self.o0 + self.Sbar @ np.asarray(w, float)).reshape(self.N + 1, self.n_o)

    def contains(self, w: np.ndarray, tol: float = 1e-9) -> bool:
        return bool(np.all(self.P @ np.asarray(w, float) <= self.q + tol))

    def is_empty(self) -> bool:
        return self.polytope().is_empty()

    def chebyshev(self) -> tuple[np.ndarray | None, float]:
        """Chebyshev centre and radius in the input coordinates ``w`` (Assumption 7)."""
        return self.polytope().chebyshev()

    def support(self, a: np.ndarray) -> tuple[str, float, np.ndarray | None]:
        """``max_{w in W_k} a @ w`` with its maximiser (HiGHS; one model per set, warm-started)."""
        return self.support_lp().maximize(a)

    def support_lp(self) -> SupportLP:
        """The set's persistent HiGHS model (made on first use)."""
        if not self._lp:
            self._lp.append(SupportLP(self.P, self.q))
        return self._lp[0]  # type: ignore[no-any-return]

    def restricted_lp(self, columns: np.ndarray) -> tuple[SupportLP, np.ndarray, np.ndarray]:
        """The rows of the set that involve only ``columns`` (a boolean per column of ``w``), as a
        persistent HiGHS model in those columns, with the indices of those rows and columns.  The
        polytope they describe contains the set's projection onto the columns, so its support along
        a direction that is zero outside them bounds the set's support from above."""
        key = columns.tobytes()
        if key not in self._restricted:
            rows = np.flatnonzero(~np.any(self.P[:, ~columns] != 0, axis=1))
            cols = np.flatnonzero(columns)
            self._restricted[key] = (SupportLP(self.P[np.ix_(rows, cols)], self.q[rows]), rows, cols)
        return self._restricted[key]  # type: ignore[no-any-return]

    def box_bound(self, a: np.ndarray) -> float:
        """``max a @ w`` over the box ``[lower, upper]`` that contains the set (an upper bound of the
        support; ``inf`` when the box is unbounded along ``a``)."""
        a = np.asarray(a, float)
        return float(np.sum(np.maximum(a * self.lower, a * self.upper)))

    def least_widening(self, margin: float = 1e-3) -> np.ndarray:
        """The smallest widening ``s >= 0`` of the rows that makes ``{w : P w <= q + s}`` non-empty.

        One LP (scipy's HiGHS): ``min sum_r s_r / ||P_r||`` s.t. ``P w - s <= q``, ``s >= 0``, i.e. the
        least total distance (in ``w`` units) by which the rows must move.  It is 0 when ``W_k`` is not
        empty; when the humans left the prediction sets, only the rows they broke move.  Rows that
        move get ``margin`` more, so that the widened set keeps an interior along them.
        """
        P, q = self.P, self.q
        n_r, n = P.shape
        norms = np.linalg.norm(P, axis=1)
        norms[norms == 0] = 1.0
        from scipy.optimize import linprog

        c = np.concatenate([np.zeros(n), 1.0 / norms])
        A = np.hstack([P, -np.eye(n_r)])
        bounds = [(None, None)] * n + [(0.0, None)] * n_r
        res = linprog(c, A_ub=A, b_ub=q, bounds=bounds, method="highs")
        if res.status != 0 or res.x is None:  # cannot happen for finite data (w = 0, s = max(0, -q))
            return np.maximum(0.0, -q) + margin
        slack = np.maximum(0.0, np.asarray(res.x[n:], float))
        moved = slack > 1e-12 * (1.0 + np.abs(q))
        slack[~moved] = 0.0
        slack[moved] += margin
        return slack

    def widened(self, slack: np.ndarray) -> "AdmissibleSet":
        """``{w : P w <= q + slack}`` with its containing box recomputed (the box of ``V`` no longer
        contains the set when rows of ``V`` moved): exactly from the axis-aligned rows of ``V`` when
        ``V`` is a box, else by LPs."""
        slack = np.asarray(slack, float)
        q = self.q + slack
        lower, upper = self.lower.copy(), self.upper.copy()
        if np.any(slack[self.kind == 0] > 0):
            rows = np.flatnonzero(self.kind == 0)
            Pv = self.P[rows]
            single = np.count_nonzero(Pv, axis=1) == 1
            if np.all(single):
                lower[:] = -np.inf
                upper[:] = np.inf
                idx = np.argmax(Pv != 0, axis=1)
                coef = Pv[np.arange(rows.size), idx]
                bound = q[rows] / coef
                for i, c, bd in zip(idx, coef, bound):
                    if c > 0:
                        upper[i] = min(upper[i], bd)
                    else:
                        lower[i] = max(lower[i], bd)
            if not (np.all(single) and np.all(np.isfinite(lower)) and np.all(np.isfinite(upper))):
                lower, upper = Polytope(self.P, q, name="widened W_k").bounding_box()
        return dataclasses.replace(self, q=q, lower=lower, upper=upper)

    def min_norm_point(self) -> np.ndarray:
        """The admissible input sequence with the smallest Euclidean norm.

        Least-distance programming solved exactly through non-negative least squares
        (Lawson & Hanson, *Solving Least Squares Problems*, ch. 23) with scipy's ``nnls``.
        """
        return least_distance_point(self.P, self.q, field=f"W_{self.k}")


def least_distance_point(P: np.ndarray, q: np.ndarray, field: str = "set") -> np.ndarray:
    """``argmin ||w||`` subject to ``P w <= q`` (LDP via NNLS).  Raises EmptySetError if empty."""
    norms = np.linalg.norm(P, axis=1)
    norms[norms == 0] = 1.0
    G = -P / norms[:, None]  # G w >= hq
    hq = -q / norms
    n = P.shape[1]
    E = np.vstack([G.T, hq[None, :]])
    f = np.zeros(n + 1)
    f[-1] = 1.0
    try:
        u, _ = nnls(E, f, maxiter=50 * E.shape[1])
        r = E @ u - f
    except RuntimeError:  # iteration limit on a degenerate problem
        r = np.zeros(n + 1)
    if abs(r[-1]) < 1e-12:
        # NNLS declares the set empty; on sets without interior (degenerate admissible sets)
        # this can be round-off.  Decide emptiness with an LP and, if not empty, use the LDP of a
        # slightly relaxed set, pulled back inside.
        status, _, x = lp_max(np.zeros(n), P, q)
        if status != "optimal" or x is None:
            raise EmptySetError(
                field, "a non-empty admissible set", "an empty set", "least-distance problem infeasible"
            )
        relax = 1e-9 * (1.0 + np.abs(q))
        try:
            w = least_distance_point(P, q + relax, field)
        except EmptySetError:
            return x
        return _pull_inside(P, q, w, x)
    w = -r[:n] / r[-1]
    viol = P @ w - q
    if np.max(viol, initial=-np.inf) > 1e-9:
        status, _, x = lp_max(np.zeros(n), P, q)
        if status != "optimal" or x is None:
            raise EmptySetError(field, "a non-empty admissible set", "an empty set")
        return _pull_inside(P, q, w, x)
    return w


def _pull_inside(P: np.ndarray, q: np.ndarray, w: np.ndarray, inside: np.ndarray) -> np.ndarray:
    """The point of the segment [w, inside] closest to ``w`` that satisfies ``P z <= q`` (1e-9)."""
    if np.max(P @ w - q) <= 1e-9:
        return w
    for lam in (1e-9, 1e-7, 1e-5, 1e-3, 1e-2, 1e-1, 0.5, 1.0):
        cand = (1 - lam) * w + lam * inside
        if np.max(P @ cand - q) <= 1e-9:
            return cand
    return inside


@dataclass
class _StageRows:
    """The rows of ``W_k`` gathered stage by stage: ``P w <= q0 - Qo o(k)`` row blocks, each row's
    stage and kind, and the bounding boxes ``[lo, hi]`` of the input sets."""

    rows: list[np.ndarray] = field(default_factory=list)
    q0: list[np.ndarray] = field(default_factory=list)
    qo: list[np.ndarray] = field(default_factory=list)
    stage: list[int] = field(default_factory=list)
    kind: list[int] = field(default_factory=list)
    lo: list[np.ndarray] = field(default_factory=list)
    hi: list[np.ndarray] = field(default_factory=list)

    def add(self, P: np.ndarray, q0: np.ndarray, Qo: np.ndarray, stage: int, kind: int) -> None:
        """Append a block of rows, all of one ``stage`` and ``kind``."""
        self.rows.append(P)
        self.q0.append(q0)
        self.qo.append(Qo)
        self.stage += [stage] * P.shape[0]
        self.kind += [kind] * P.shape[0]


def _group_index(stage: np.ndarray, kind: np.ndarray) -> np.ndarray:
    """The index of every row within its ``(stage, kind)`` group, counting padding rows too, so that
    a row keeps its key whatever the padding."""
    group = np.zeros(stage.size, dtype=int)
    counters: dict[tuple[int, int], int] = {}
    for r, (st_, kd) in enumerate(zip(stage, kind)):
        c = counters.get((int(st_), int(kd)), 0)
        group[r] = c
        counters[(int(st_), int(kd))] = c + 1
    return group


def _row_table(N: int, stage: np.ndarray, kind: np.ndarray, group: np.ndarray) -> np.ndarray:
    """Read-only ``table[stage, kind, group]``: the row with that key, ``-1`` where there is none."""
    table = np.full((N + 1, 2, int(group.max(initial=0)) + 1), -1, dtype=int)
    table[stage, kind, group] = np.arange(stage.size)
    table.setflags(write=False)
    return table


class AdmissibleSetBuilder:
    """Builds ``W_k`` for a prediction model; caches the k-dependent matrices when possible.

    With state-independent prediction sets, ``P`` depends on ``k`` only and ``q`` is affine in
    ``o(k)``, so the expensive part is computed once per distinct pattern of sets.
    """

    def __init__(self, T: np.ndarray, S: np.ndarray, sets: PredictionSets) -> None:
        self.T = np.asarray(T, float)
        self.S = np.asarray(S, float)
        self.sets = sets
        self.N = sets.N
        self.n_o, self.m_o = self.S.shape
        self.Tbar, self.Sbar = environment_matrices(self.T, self.S, self.N)
        self._cache: dict[object, tuple[Any, ...]] = {}
        self._boxes: dict[object, tuple[np.ndarray, np.ndarray]] = {}

    def _box(self, E: np.ndarray, e: np.ndarray, name: str) -> tuple[np.ndarray, np.ndarray]:
        """Bounding box of an input set (LPs), cached by the set's data."""
        key = (E.shape, E.tobytes(), e.tobytes())
        box = self._boxes.get(key)
        if box is None:
            box = Polytope(E, e, name=name).bounding_box()
            self._boxes[key] = box
        return box

    def _key(self, k: int) -> object:
        pattern = getattr(self.sets, "pattern", None)
        return pattern(k) if callable(pattern) else k

    def _matrices(self, k: int, o: np.ndarray) -> tuple[Any, ...]:
        """``(P, q0, Qo, stage, kind, lo, hi, group, table)`` of ``W_k`` without its padding rows,
        read-only (cached by the sets' pattern when they do not depend on ``o(k)``)."""
        cacheable = not getattr(self.sets, "depends_on_state", True)
        key = self._key(k)
        if cacheable and key in self._cache:
            return self._cache[key]
        V, O = self._checked_sets(k, o)
        rows = _StageRows()
        self._add_input_rows(rows, k, V)
        self._add_state_rows(rows, O)
        P = np.vstack(rows.rows)
        nonzero = np.linalg.norm(P, axis=1) > 0  # padding rows 0 <= 1 carry no information
        stage_arr = np.asarray(rows.stage)
        kind_arr = np.asarray(rows.kind)
        group = _group_index(stage_arr, kind_arr)
        out = (
            P[nonzero],
            np.concatenate(rows.q0)[nonzero],
            np.vstack(rows.qo)[nonzero],
            stage_arr[nonzero],
            kind_arr[nonzero],
            np.concatenate(rows.lo),
            np.concatenate(rows.hi),
            group[nonzero],
        )
        for a in out:
            a.setflags(write=False)
        out = out + (_row_table(self.N, out[3], out[4], out[7]),)  # type: ignore[assignment]
        if cacheable:
            self._cache[key] = out
        return out

    def _checked_sets(self, k: int, o: np.ndarray) -> tuple[list[HalfSpaces], list[HalfSpaces]]:
        """The sets ``V_{i|k}`` (``N`` of them) and ``O_{i|k}`` (``N + 1``), their numbers checked."""
        N = self.N
        V = list(self.sets.input_sets(k, o))
        O = list(self.sets.state_sets(k, o))
        if len(V) != N:
            raise ValidationError("prediction.input_sets", f"{N} sets (i = 0..N-1)", f"{len(V)} sets")
        if len(O) != N + 1:
            raise ValidationError("prediction.state_sets", f"{N + 1} sets (i = 0..N)", f"{len(O)} sets")
        return V, O

    def _add_input_rows(self, rows: _StageRows, k: int, V: list[HalfSpaces]) -> None:
        """The rows ``E_{i|k} v_i <= e_{i|k}`` of every ``i < N``, with the bounding box of each set."""
        N, n_o, m_o = self.N, self.n_o, self.m_o
        for i, (E, e) in enumerate(V):
            E = np.asarray(E, float)
            block = np.zeros((E.shape[0], N * m_o))
            block[:, i * m_o : (i + 1) * m_o] = E
            rows.add(block, np.asarray(e, float), np.zeros((E.shape[0], n_o)), i, INPUT_ROW)
            l, u = self._box(E, np.asarray(e, float), f"V_{i}|{k}")
            rows.lo.append(l)
            rows.hi.append(u)

    def _add_state_rows(self, rows: _StageRows, O: list[HalfSpaces]) -> None:
        """The rows ``H_{i|k} (Tbar_i o(k) + Sbar_i w) <= h_{i|k}`` of every ``1 <= i <= N``."""
        n_o = self.n_o
        for i in range(1, self.N + 1):
            H, h = (np.asarray(a, float) for a in O[i])
            rows.add(H @ self.Sbar[i * n_o : (i + 1) * n_o], h, H @ self.Tbar[i * n_o : (i + 1) * n_o], i, STATE_ROW)

    def affine(self, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(P, q0, Qo)`` with ``W_k(o) = {w : P w <= q0 - Qo o}`` for every ``o(k)`` (the rows of
        :meth:`build`, read-only).  Only for prediction sets that do not depend on ``o(k)``."""
        if getattr(self.sets, "depends_on_state", True):
            raise ValidationError("prediction", "prediction sets that do not depend on o(k)", type(self.sets).__name__)
        P, q0, Qo, *_ = self._matrices(k, np.zeros(self.n_o))
        return P, q0, Qo

    def build(self, k: int, o: np.ndarray) -> AdmissibleSet:
        o = np.asarray(o, float)
        P, q0, Qo, stage, kind, lo, hi, group, table = self._matrices(k, o)
        q = q0 - Qo @ o
        return AdmissibleSet(
            P, q, self.Tbar, self.Sbar, o, stage, kind, lo, hi, int(k), self.n_o, self.m_o, group, table
        )

    def stage_matrices(self, k: int, o: np.ndarray) -> tuple[list[HalfSpaces], list[HalfSpaces]]:
        """The raw (padded) prediction sets at time k."""
        return list(self.sets.input_sets(k, o)), list(self.sets.state_sets(k, o))


NominalChooser = Callable[[AdmissibleSet], np.ndarray]


def min_norm_nominal(W: AdmissibleSet) -> np.ndarray:
    """Default nominal environment inputs: the admissible ``w`` with the smallest norm (docs/scenario.md)."""
    return W.min_norm_point()


def chebyshev_nominal(W: AdmissibleSet) -> np.ndarray:
    """Alternative nominal: the Chebyshev centre of ``W_k`` (the most 'central' trajectory)."""
    center, radius = W.chebyshev()
    if center is None:
        raise EmptySetError(f"W_{W.k}", "a non-empty admissible set", "an empty set")
    return center


NOMINALS: dict[str, NominalChooser] = {"min-norm": min_norm_nominal, "chebyshev": chebyshev_nominal}
