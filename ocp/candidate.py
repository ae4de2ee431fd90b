"""The shifted candidate solution of Proposition 2 and its independent feasibility check.

Given the solution at time ``k`` and the measurement ``o(k+1)``, the candidate at ``k+1`` keeps
the tail of the old policy, with ``o(k)`` (equivalently ``v(k)``) now known, and appends the
terminal controller ``kappa`` (eqs. candidate_c and candidate_K).  Two implementations:

* :func:`paper_candidate` - the paper's formulas literally, in the state-feedback form (c, K);
* :func:`shift_disturbance_policy` - the same construction in the disturbance form (mu, M),
  which is what the controllers use (it needs no pseudo-inverse of S).

Both define the same input map on every admissible trajectory (tested).  The check
:func:`check_candidate` maximises every constraint row over ``W_{k+1}`` with LPs (scipy HiGHS,
through :class:`~dfmpc.core.worstcase.WorstCaseOracle`); it never reads the OCP's dual variables.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.prediction import AdmissibleSet
from ..core.worstcase import WorstCaseOracle, exact_row_maxima
from .structure import OCPStructure


def realized_input(structure: OCPStructure, o_k: np.ndarray, o_next: np.ndarray) -> np.ndarray:
    """``v(k) = S^+ (o(k+1) - T o(k))`` (exact when the measurement follows the model)."""
    T = structure.scenario.T
    return structure.S_pinv @ (np.asarray(o_next, float) - T @ np.asarray(o_k, float))


def shift_disturbance_policy(
    structure: OCPStructure, mu: np.ndarray, M: np.ndarray, x_k: np.ndarray, v_k: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Candidate ``(mu~, M~)`` at ``k+1`` from ``(mu, M)`` at ``k`` and the realized ``v(k)``.

    ``u~_i(w') = u_{i+1|k}(v(k), w')`` for ``i <= N-2`` and ``u~_{N-1}(w') = kappa x_{N|k}(v(k), w')``.
    """
    st = structure
    N, m, m_o = st.N, st.m, st.m_o
    kappa = st.kappa
    mu = np.asarray(mu, float)
    M = np.asarray(M, float)
    v_k = np.asarray(v_k, float)
    nw = N * m_o
    mu_new = np.zeros(N * m)
    M_new = np.zeros((N * m, nw))
    # old input map with w = (v(k), w'): u_t = mu_t + M_t0 v(k) + sum_{l>=1} M_tl w'_{l-1}
    mu_eff = mu + M[:, :m_o] @ v_k
    M_shift = np.zeros((N * m, nw))
    M_shift[:, : nw - m_o] = M[:, m_o:]
    mu_new[: (N - 1) * m] = mu_eff[m:]
    M_new[: (N - 1) * m] = M_shift[m:]
    # terminal step: kappa x_N with x_N = A^N x + sum_t A^{N-1-t} B u_t(w)
    BN = st.Bbar[N * st.n :]  # (n, N m) = [A^{N-1}B ... B]
    AN = st.Abar[N * st.n :]
    mu_new[(N - 1) * m :] = kappa @ (AN @ x_k + BN @ mu_eff)
    M_new[(N - 1) * m :] = kappa @ BN @ M_shift
    M_new[~st.mask] = 0.0  # the last block column is never used; keep the structure exact
    return mu_new, M_new


def paper_candidate(
    structure: OCPStructure, c: np.ndarray, K: np.ndarray, x_k: np.ndarray, o_k: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Eqs. (candidate_c) and (candidate_K) of the paper, literally, in the (c, K) form.

    ``c`` has ``N m`` entries and ``K`` shape ``(N m, (N+1) n_o)`` with blocks ``K_(i,l)``.
    """
    st = structure
    N, m, n_o = st.N, st.m, st.n_o
    A, B, kappa = st.scenario.A, st.scenario.B, st.kappa
    o_k = np.asarray(o_k, float)

    def Kb(i: int, j: int) -> np.ndarray:
        return K[i * m : (i + 1) * m, j * n_o : (j + 1) * n_o]

    def cb(i: int) -> np.ndarray:
        return c[i * m : (i + 1) * m]

    c_new = np.zeros(N * m)
    K_new = np.zeros_like(K)
    for i in range(N - 1):
        c_new[i * m : (i + 1) * m] = cb(i + 1) + Kb(i + 1, 0) @ o_k
    tail = np.linalg.matrix_power(A, N) @ x_k
    for j in range(N):
        tail = tail + np.linalg.matrix_power(A, N - j - 1) @ B @ (cb(j) + Kb(j, 0) @ o_k)
    c_new[(N - 1) * m :] = kappa @ tail
    for i in range(N):
        for j in range(i + 1):
            if i <= N - 2:
                block = Kb(i + 1, j + 1)
            else:  # i = N-1
                block = np.zeros((m, n_o))
                for n_ in range(j, N - 1):
                    block = block + kappa @ np.linalg.matrix_power(A, N - n_ - 2) @ B @ Kb(n_ + 1, j + 1)
            K_new[i * m : (i + 1) * m, j * n_o : (j + 1) * n_o] = block
    return c_new, K_new


@dataclass(frozen=True)
class CandidateCheck:
    """Result of :func:`check_candidate`.

    ``feasible`` is ``True`` when ``x(k+1) in X(k+1)`` and every robust row of the candidate holds
    over ``W_{k+1}`` (to ``tol``).  ``max_violation`` is the largest worst-case row value (an
    upper bound where certified without LP); ``margins`` holds it per row.
    """

    feasible: bool
    max_violation: float
    margins: np.ndarray
    lp_calls: int
    u0: np.ndarray
    points: dict = None  # type: ignore[assignment]  # row index -> worst-case point of W
    exact: np.ndarray | None = None  # per row: the margin is the exact one, attained at points[j]


#: The candidate is feasible in exact arithmetic (Proposition 2); this only absorbs round-off.
CANDIDATE_TOL = 1e-7


def _certified_rows(
    st: OCPStructure,
    A: np.ndarray,
    b: np.ndarray,
    W: AdmissibleSet,
    oracle: WorstCaseOracle,
    labels: list | None,
    want_points: bool,
    multipliers: np.ndarray | None,
    exact_above: float | None,
) -> tuple[np.ndarray, np.ndarray, dict[int, np.ndarray], int]:
    """Every row's worst value over ``W`` (certified upper bounds, exact where marked), by the
    ``multipliers`` first, then the oracle, then exact LPs above ``exact_above`` (:func:`check_candidate`):
    ``(values, exact, points, lp_calls)``."""
    is_exact = np.ones(A.shape[0], dtype=bool)
    robust = np.flatnonzero(st.robust)
    values = -b.copy()  # deterministic rows: a_j = 0, exact
    lp_calls = 0
    if multipliers is not None:
        lam = multipliers[robust]
        residual = A[robust] - lam @ W.P
        bound = lam @ W.q + np.sum(np.maximum(residual * W.lower, residual * W.upper), axis=1) - b[robust]
        proved = bound <= oracle.tol
        values[robust[proved]] = bound[proved]
        is_exact[robust[proved]] = False
        robust = robust[~proved]
    chk = oracle.check(
        W, A[robust], b[robust], None if labels is None else [labels[j] for j in robust], want_points=want_points
    )
    values[robust] = chk.value
    is_exact[robust] = chk.exact
    lp_calls += chk.lp_calls
    points = {int(robust[i]): w for i, w in chk.witness.items()}
    if exact_above is not None:
        rows_all = np.flatnonzero(st.robust)
        loose = rows_all[(values[rows_all] > exact_above) & ~is_exact[rows_all] & np.isfinite(values[rows_all])]
        for j in loose:
            got = oracle.exact_row(W, A[j], float(b[j]), None if labels is None else labels[j])
            lp_calls += 1
            if got is not None:
                values[j], is_exact[j], points[int(j)] = -got[0], True, got[1]
    return values, is_exact, points, lp_calls


def check_candidate(
    structure: OCPStructure,
    mu: np.ndarray,
    M: np.ndarray,
    x: np.ndarray,
    o: np.ndarray,
    W: AdmissibleSet,
    oracle: WorstCaseOracle | None = None,
    exact: bool = False,
    labels: list | None = None,
    want_points: bool = True,
    multipliers: np.ndarray | None = None,
    exact_above: float | None = None,
) -> CandidateCheck:
    """Is the policy ``(mu, M)`` feasible for the OCP at ``(x, o)`` over ``W``?

    With ``exact=True`` (or without an oracle) every row is maximised by its own HiGHS LP; with an
    oracle, certified bounds and cached LP-duality certificates are used first (still exact in
    the verdict, see :mod:`dfmpc.core.worstcase`).  ``want_points=False`` skips the face points of
    rows certified without an LP (then only LP rows are ``exact``, with their maximiser in ``points``).
    ``multipliers`` (shape ``(rows, rows of W)``, ``>= 0``) are candidate LP-duality certificates, one
    row per constraint row: weak duality bounds row ``j``'s worst case by
    ``q' lam_j + max_box (a_j - P' lam_j)' w``, and only the rows they do not prove go to the oracle.
    Certified values are upper bounds; ``exact_above`` makes every robust row whose bound is above it
    exact (one LP each), so that the reported ``max_violation`` is the exact worst row whenever it
    is above that threshold (a certified bound can be looser than the back-off the rows keep).
    """
    st = structure
    sc = st.scenario
    theta = st.join(mu, M)
    A, b = st.rows_at(theta, x, o)
    state_margin = sc.g - sc.F @ x - sc.G @ o
    tol = CANDIDATE_TOL
    points: dict[int, np.ndarray] = {}
    if oracle is None or exact:
        values = exact_row_maxima(W, A, b)
        lp_calls, is_exact = A.shape[0], np.ones(A.shape[0], dtype=bool)
    else:
        values, is_exact, points, lp_calls = _certified_rows(
            st, A, b, W, oracle, labels, want_points, multipliers, exact_above
        )
    worst = float(max(np.max(values), np.max(-state_margin)))
    feasible = bool(worst <= tol)
    u0 = np.asarray(mu[: st.m], float).copy()
    return CandidateCheck(feasible, worst, -values, lp_calls, u0, points, is_exact)
