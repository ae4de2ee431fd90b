"""The straightforward exact formulation of eq. (OCP) in cvxpy: every robust row dualized.

This is the *reference*: every robust row of ``Pi_k`` is dualized against the whole admissible
set ``W_k = {w : P w <= q}`` (LP duality, the paper's Remark on implementation), each row with its
own multiplier vector.  The cvxpy problem is built once with named Parameters

* ``x`` and ``o`` - the measured ego and environment states,
* ``P`` and ``q`` - the prediction-set data in the environment-input coordinates (fixed shapes:
  padded rows ``0 <= 1`` keep the shape constant over ``k``),
* ``w_hat`` - the nominal environment inputs,

written in matrix form, and it is DPP (``problem.is_dpp()``), so re-solving only re-binds
parameter values.  Both policy parameterisations are built literally:

* ``policy="state"``: ``u = c + K o`` with ``K`` block lower triangular (eq. inputParam);
* ``policy="disturbance"``: ``u = mu + M v`` with ``M`` strictly block lower triangular
  (eq. inputParam2).

It is slow (13,350 variables at N = 12, ``problem_sizes`` in docs/figures/claims.json) and kept as
the reference that the fast :class:`~dfmpc.ocp.rowgen.RowGenerationOCP` is tested against.
"""

from __future__ import annotations

import time
from typing import Any, Literal

import cvxpy as cp
import numpy as np
import scipy.sparse as sp

from ..core.errors import ValidationError
from ..core.prediction import AdmissibleSet
from ..core.scenario import Scenario
from .structure import OCPStructure

Policy = Literal["state", "disturbance"]

_STATUS = {
    cp.OPTIMAL: "optimal",
    cp.OPTIMAL_INACCURATE: "optimal_inaccurate",
    cp.INFEASIBLE: "infeasible",
    cp.INFEASIBLE_INACCURATE: "infeasible",
    cp.UNBOUNDED: "unbounded",
}


def padded_admissible(scenario: Scenario, k: int, o: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(P, q)`` of ``W_k`` with the padding rows kept (shape constant over ``k``)."""
    builder = scenario.admissible
    V, O = builder.stage_matrices(k, o)
    N, m_o, n_o = builder.N, builder.m_o, builder.n_o
    rows, rhs = [], []
    for i, (E, e) in enumerate(V):
        block = np.zeros((E.shape[0], N * m_o))
        block[:, i * m_o : (i + 1) * m_o] = E
        rows.append(block)
        rhs.append(np.asarray(e, float))
    for i in range(1, N + 1):
        H, h = (np.asarray(a, float) for a in O[i])
        rows.append(H @ builder.Sbar[i * n_o : (i + 1) * n_o])
        rhs.append(h - H @ builder.Tbar[i * n_o : (i + 1) * n_o] @ o)
    return np.vstack(rows), np.concatenate(rhs)


def dual_sizes(structure: OCPStructure) -> tuple[int, int, np.ndarray, np.ndarray]:
    """What every dualized formulation needs to size its multipliers: ``(n_w, n_W, robust, det)``,
    the length ``N m_o`` of the environment inputs, the rows of the padded ``W_k`` (one shape for
    every ``k``), and the indices of the robust rows (dualized) and of the deterministic ones."""
    sc = structure.scenario
    P0, _ = padded_admissible(sc, 0, sc.o0)
    robust, det = np.flatnonzero(structure.robust), np.flatnonzero(structure.deterministic)
    return structure.N * structure.m_o, P0.shape[0], robust, det


class DualizedOCP:
    """Reference formulation, compiled once; :meth:`solve` re-binds the parameters.

    Parameters
    ----------
    scenario:
        Problem data.
    policy:
        ``"state"`` or ``"disturbance"``.
    feedback:
        ``False`` forces ``K = 0`` / ``M = 0`` (the open-loop robust MPC).
    solver:
        A cvxpy solver name; PIQP by default.
    """

    def __init__(
        self, scenario: Scenario, policy: Policy = "disturbance", feedback: bool = True, solver: str = "PIQP"
    ) -> None:
        self.scenario = scenario
        self.policy = policy
        self.solver = solver
        st = self.structure = OCPStructure(scenario, feedback=feedback)
        nw, nW, robust, det = dual_sizes(st)
        t0 = time.perf_counter()
        self._parameters(nw, nW)
        mu, M = self._state_policy(feedback) if policy == "state" else self._disturbance_policy()
        self._mu_expr, self._M_expr = mu, M
        d = st.Dx @ self.x + st.Do @ self.o + st.d0
        # robust rows: a_j = Sw_j + Gam_j M  (a row vector over w),  b_j = -(d_j + Gam_j mu)
        A_lin = st.Sw[robust] + st.Gam[robust] @ M
        self.lam = cp.Variable((robust.size, nW), nonneg=True, name="lambda")
        constraints = self._dual_rows(A_lin, d, mu, robust, det, tightened=False)
        cost = self._nominal_cost(mu, M)
        ax = st.Abar @ scenario.x0
        self.cost_scale = 1.0 / max(1.0, float(ax @ st.Qbar @ ax))
        self.problem = cp.Problem(cp.Minimize(self.cost_scale * cost), constraints)
        # the same rows tightened by a margin (the fast solver's back-off), for u0_interval
        self.margin = cp.Parameter(nonneg=True, name="margin", value=0.0)
        self._constraints = self._dual_rows(A_lin, d, mu, robust, det, tightened=True)
        self._tightened = cp.Problem(self.problem.objective, self._constraints)
        self._u0_problems: dict[float, cp.Problem] = {}
        self.is_dpp = self.problem.is_dpp()
        self.build_time = time.perf_counter() - t0
        self.compile_time = float("nan")
        self.n_robust = robust.size

    def _parameters(self, nw: int, nW: int) -> None:
        """The named Parameters: the states ``x`` and ``o``, the padded ``W_k`` data ``(P, q)`` and ``w_hat``."""
        st = self.structure
        self.x = cp.Parameter(st.n, name="x")
        self.o = cp.Parameter(st.n_o, name="o")
        self.P = cp.Parameter((nW, nw), name="P")
        self.q = cp.Parameter(nW, name="q")
        self.w_hat = cp.Parameter(nw, name="w_hat")
        #: ``u_(-1)`` of the rate term (the structure's ``previous_input`` at :meth:`bind`)
        self.u_prev = cp.Parameter(st.m, name="u_prev", value=np.zeros(st.m))

    def _state_policy(self, feedback: bool) -> tuple[Any, Any]:
        """``u = c + K o`` with ``K`` block lower triangular (eq. inputParam), as ``(mu, M)`` of
        ``u = mu + M w``: ``mu = c + K Tbar o(k)``, ``M = K Sbar``."""
        st = self.structure
        N, m, n_o = st.N, st.m, st.n_o
        self.c = cp.Variable(N * m, name="c")
        K_mask = np.zeros((N * m, (N + 1) * n_o), dtype=bool)
        if feedback:
            for t in range(N):
                K_mask[t * m : (t + 1) * m, : (t + 1) * n_o] = True
        self._K_mask = K_mask
        nK = int(K_mask.sum())
        self.k_entries = cp.Variable(nK, name="K_entries")
        K = self._embed(K_mask, self.k_entries)
        self.K = K
        # mu = c + K bold T o(k),  M = K bold S
        mu = self.c + K @ (st.Tbar @ self.o)
        M = K @ st.Sbar
        return mu, M

    def _disturbance_policy(self) -> tuple[Any, Any]:
        """``u = mu + M w`` with ``M`` strictly block lower triangular (eq. inputParam2); a constant
        zero ``M`` when the structure has no free gain entries."""
        st = self.structure
        self.mu = cp.Variable(st.N * st.m, name="mu")
        self.m_entries = cp.Variable(st.n_M, name="M_entries") if st.n_M else None
        M = self._embed(st.mask, self.m_entries) if st.n_M else np.zeros(st.mask.shape)
        return self.mu, M

    def _dual_rows(
        self, A_lin: Any, d: Any, mu: Any, robust: np.ndarray, det: np.ndarray, tightened: bool
    ) -> list[Any]:
        """Every robust row dualized against ``W_k`` (``P' lambda_j = a_j``, ``q' lambda_j <= b_j``) and
        the deterministic rows; each bound ``0``, or ``-margin`` when ``tightened``."""
        st = self.structure
        rows = [self.lam @ self.P == A_lin]  # P' lambda_j = a_j for every robust row j
        lhs = self.lam @ self.q + d[robust] + st.Gam[robust] @ mu  # q' lambda_j <= b_j
        rows.append(lhs <= (-self.margin if tightened else 0))
        if det.size:
            lhs = d[det] + st.Gam[det] @ mu
            rows.append(lhs <= (-self.margin if tightened else 0))
        return rows

    def _nominal_cost(self, mu: Any, M: Any) -> Any:
        """Eq. (nomCost) along ``w_hat``: ``|Lq x_hat|^2 + |Lr u_hat|^2`` (``Lq' Lq = Qbar``, ``Lr' Lr = Rbar``)."""
        st = self.structure
        u_hat = mu + M @ self.w_hat
        x_hat = st.Abar @ self.x + st.Bbar @ u_hat
        Lq = np.linalg.cholesky(st.Qbar + 1e-12 * np.eye(st.Qbar.shape[0])).T
        Lr = np.linalg.cholesky(st.Rbar).T
        cost = cp.sum_squares(Lq @ x_hat) + cp.sum_squares(Lr @ u_hat)
        if st.rate is not None:  # |D u_hat - (u_(-1), 0, ...)|^2 with R_rate's square root
            D, Rr_bar = st.rate
            values, vectors = np.linalg.eigh(Rr_bar)
            Lrr = (vectors * np.sqrt(np.clip(values, 0.0, None))).T
            first = np.zeros((D.shape[0], st.m))
            first[: st.m] = np.eye(st.m)
            cost = cost + cp.sum_squares(Lrr @ (D @ u_hat - first @ self.u_prev))
        return cost

    @staticmethod
    def _embed(mask: np.ndarray, entries: Any) -> Any:
        """Matrix with ``entries`` at the ``True`` positions of ``mask`` (zero elsewhere)."""
        rows, cols = np.nonzero(mask)
        E = sp.csc_matrix(
            (np.ones(rows.size), (rows * mask.shape[1] + cols, np.arange(rows.size))), shape=(mask.size, rows.size)
        )
        return cp.reshape(E @ entries, mask.shape, order="C")

    def bind(self, x: np.ndarray, o: np.ndarray, k: int, w_hat: np.ndarray | None = None) -> AdmissibleSet:
        W = self.scenario.admissible.build(k, o)
        if w_hat is None:
            w_hat = self.scenario.nominal_chooser(W)
        P, q = padded_admissible(self.scenario, k, o)
        self.x.value = np.asarray(x, float)
        self.o.value = np.asarray(o, float)
        self.P.value = P
        self.q.value = q
        self.w_hat.value = np.asarray(w_hat, float)
        self.u_prev.value = np.asarray(self.structure.previous_input, float)
        return W

    def solve(
        self,
        x: np.ndarray,
        o: np.ndarray,
        k: int,
        w_hat: np.ndarray | None = None,
        margin: float = 0.0,
        **solver_opts: Any,
    ) -> dict[str, Any]:
        """Solve at ``(x, o, k)``; returns status, objective, policy and solver statistics.

        ``margin`` > 0 tightens every row by it (the back-off of the fast solver,
        ``RowGenSettings.backoff``): the exact problem's active rows then sit at 0 up to the solver's
        tolerance, which a row-by-row check of the policy can see as a violation of about 1e-8."""
        W = self.bind(x, o, k, w_hat)
        t0 = time.perf_counter()
        margin0 = self._start_margins(x, o)
        if np.min(margin0) < 0:
            # the i = 0 rows of Pi_k (F x(k) + G o(k) <= g) do not depend on the policy, so they are not
            # in the compiled problem; when they fail, Pi_k is empty
            return self._infeasible_start(W, t0, margin0)
        problem = self.problem
        if margin > 0:
            self.margin.value = float(margin)
            problem = self._tightened
        status = self._run(problem, solver_opts)
        elapsed = time.perf_counter() - t0
        if np.isnan(self.compile_time):
            self.compile_time = elapsed
        out: dict[str, Any] = {"status": status, "solve_time": elapsed, "W": W, "w_hat": np.asarray(self.w_hat.value)}
        stats = problem.solver_stats
        out["iterations"] = getattr(stats, "num_iters", None)
        out["solver_time"] = getattr(stats, "solve_time", None)
        if status in ("optimal", "optimal_inaccurate"):
            out.update(self._solution(x, out["w_hat"]))
        else:
            out["objective"] = float("nan")
        return out

    def _start_margins(self, x: np.ndarray, o: np.ndarray) -> np.ndarray:
        """``g - F x(k) - G o(k)``: the margins of the ``i = 0`` rows, which no policy changes."""
        sc = self.scenario
        return sc.g - sc.F @ np.asarray(x, float) - sc.G @ np.asarray(o, float)

    def _infeasible_start(self, W: AdmissibleSet, t0: float, margin0: np.ndarray) -> dict[str, Any]:
        """The answer of :meth:`solve` when ``x(k)`` violates a row of ``X(k)`` (``Pi_k`` is empty)."""
        return {
            "status": "infeasible",
            "solve_time": time.perf_counter() - t0,
            "W": W,
            "objective": float("nan"),
            "w_hat": np.asarray(self.w_hat.value),
            "iterations": 0,
            "solver_time": 0.0,
            "reason": f"x(k) violates constraint row {int(np.argmin(margin0))} by {-np.min(margin0):.3g}",
        }

    def _run(self, problem: cp.Problem, solver_opts: dict[str, Any]) -> str:
        """Solve ``problem`` with the configured solver; its status (``"solver_error"`` when it fails)."""
        try:
            problem.solve(solver=self.solver, **solver_opts)
            return _STATUS.get(problem.status, "solver_error")
        except cp.SolverError:
            return "solver_error"

    def _solution(self, x: np.ndarray, w_hat: np.ndarray) -> dict[str, Any]:
        """The solved policy ``(mu, M)``, its ``theta`` and nominal cost (and ``c``, ``K`` of the state policy)."""
        st = self.structure
        mu = np.asarray(self._mu_expr.value).ravel()
        M = np.asarray(self._M_expr.value) if not isinstance(self._M_expr, np.ndarray) else self._M_expr
        out: dict[str, Any] = {"mu": mu, "M": M}
        H, f, c0 = st.cost(np.asarray(x, float), w_hat)
        theta = st.join(mu, M)
        out["theta"] = theta
        out["objective"] = st.cost_value(theta, H, f, c0)
        if self.policy == "state":
            out["c"] = np.asarray(self.c.value)
            out["K"] = np.asarray(self.K.value)
        return out

    def u0_interval(
        self, x: np.ndarray, o: np.ndarray, k: int, margin: float = 0.0, **solver_opts: Any
    ) -> tuple[float, float] | None:
        """The exact safe interval ``[min u_0, max u_0]`` over ``Pi_k`` (two LPs over the same dualized
        rows; a single input only), every row tightened by ``margin`` (the fast solver's back-off,
        :class:`~dfmpc.ocp.rowgen.RowGenSettings`, to compare like with like).  ``None`` when empty."""
        if self.structure.m != 1:
            raise ValidationError("m", "a single input for u0_interval", self.structure.m)
        self.bind(x, o, k)
        self.margin.value = float(margin)
        if np.min(self._start_margins(x, o)) < 0:
            return None
        ends = []
        for sign in (-1.0, 1.0):
            prob = self._u0_problems.get(sign)
            if prob is None:
                prob = cp.Problem(cp.Maximize(sign * self._mu_expr[0]), self._constraints)
                self._u0_problems[sign] = prob
            try:
                prob.solve(solver=self.solver, **solver_opts)
            except cp.SolverError:
                return None
            if _STATUS.get(prob.status) != "optimal":
                return None
            ends.append(float(np.asarray(self._mu_expr.value).ravel()[0]))
        return ends[0], ends[1]

    def size(self) -> dict[str, int]:
        """Scalar variables and constraint rows of the compiled problem."""
        n_var = sum(int(np.prod(v.shape)) for v in self.problem.variables())
        n_con = sum(int(np.prod(c.shape)) if c.shape else 1 for c in self.problem.constraints)
        return {"variables": n_var, "constraints": n_con}
