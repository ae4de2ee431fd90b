"""Baselines with the DFMPC interface: ``solve(x, o, k) -> Solution`` and closed-loop ``act``.

* :class:`OpenLoopRobustMPC` - ``K = 0``: one input sequence that must satisfy the constraints for
  every admissible environment trajectory (the approach of the paper's references).  Exact, same
  solver as DFMPC.
* :class:`NominalMPC` - constraints only along the nominal trajectory ``o_hat``.
* :class:`ClairvoyantMPC` - knows the true future environment trajectory; the lower bound on cost.
* :class:`MultistageMPC` - multi-stage (scenario-tree) MPC in the style of do-mpc: the tree
  branches on the extreme environment inputs (vertices of ``V``) for ``n_robust`` steps, then each
  branch holds its last input.  Unlike stock do-mpc, each branch trajectory is projected onto the
  admissible set ``W_k`` (an L1 projection, one LP), so that branches respect the O(t) sets.

Closed-loop fallback of the baselines (documented): when a solve fails, the previous plan's next
input is applied (the shifted open-loop sequence; for the open-loop robust MPC this shift is the
paper's certified candidate with ``K = 0``); without a previous plan the emergency input (the input
in ``U`` closest to zero) is applied.  Such a step counts as infeasible.
"""

from __future__ import annotations

import itertools
import time
from typing import Any, Callable

import numpy as np
from scipy.optimize import linprog

from ..core.errors import EmptySetError, ValidationError
from ..core.prediction import AdmissibleSet
from ..core.scenario import Scenario, load_scenario
from ..ocp.qp import QPResult, QPSettings, solve_qp
from ..ocp.solution import Solution
from ..ocp.structure import OCPStructure
from .base import StepResult, emergency_input, unchecked_step, validate_measurement
from .dfmpc import DFMPC
from .plan import Plan


def _scenario(scenario: Scenario | str) -> Scenario:
    return load_scenario(scenario) if isinstance(scenario, str) else scenario


class OpenLoopRobustMPC(DFMPC):
    """Robust MPC with one open-loop input sequence (``K = 0``); exact, via the DFMPC solver."""

    def __init__(self, scenario: Scenario | str = "paper", solver: str | None = None, **kwargs: Any) -> None:
        super().__init__(_scenario(scenario), policy="disturbance", solver=solver, feedback=False, **kwargs)


class _SequenceMPC:
    """Shared machinery of the MPCs that optimise one input sequence along given trajectories."""

    name = "sequence-mpc"
    #: Every row is tightened by this margin [constraint units], as in the DFMPC (``RowGenSettings.backoff``):
    #: otherwise the QP solver's tolerance (about 1e-8) shows up as "violations" on active rows.
    backoff = 1e-6

    def __init__(self, scenario: Scenario | str = "paper", solver: str = "PIQP") -> None:
        self.scenario = _scenario(scenario)
        self.structure = OCPStructure(self.scenario, feedback=False)
        self.qp = QPSettings(solver=solver.upper(), fallbacks=("CLARABEL",))

    def _solve_along(
        self,
        x: np.ndarray,
        o: np.ndarray,
        k: int,
        w: np.ndarray,
        t0: float,
        info: dict[str, Any] | None = None,
        proposal: np.ndarray | None = None,
    ) -> Solution:
        """min J along ``w`` s.t. every row holds along ``w`` (one trajectory).  With a ``proposal``
        the objective is the safety filter's ``||u_0 - a||^2 + eps ||u_rest||^2`` instead of ``J``
        (the solution's ``objective`` is then that value)."""
        st = self.structure
        m = self.scenario.m
        H, f, c0 = st.cost(x, w) if proposal is None else self._filter_cost(proposal)
        scale = 1.0 / max(1.0, c0)
        d = st.d(x, o)
        # rows along w: d + Gam u + Sw w <= 0 with u = mu
        G = st.Gam
        h = -d - st.Sw @ w - self.backoff
        if proposal is not None and m == 1:
            res = _project_first_input(G, h, float(proposal[0]))
        else:
            res = solve_qp(2 * scale * H, 2 * scale * f, None, None, G, h, None, None, self.qp)
        elapsed = time.perf_counter() - t0
        if not res.ok:
            return Solution.failure(res.status, m, elapsed, k, info=info or {})
        assert res.x is not None
        mu = res.x
        objective = float(mu @ H @ mu + 2 * f @ mu + c0)
        info = dict(info or {}, iterations=res.iterations, solver=res.solver)
        return open_loop_solution(st, mu, mu[:m].copy(), (x, o, k), w, objective, elapsed, info)

    #: Weight of ``||u_rest||^2`` in the filter's objective: it only makes the minimiser unique.
    filter_regularization = 1e-8

    def _filter_cost(self, proposal: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        """``(H, f, c0)`` of ``||u_0 - a||^2 + eps ||u_rest||^2`` in the sequence ``mu``."""
        m, n = self.scenario.m, self.structure.N * self.scenario.m
        a = np.asarray(proposal, float).reshape(m)
        H = self.filter_regularization * np.eye(n)
        H[:m, :m] = np.eye(m)
        f = np.zeros(n)
        f[:m] = -a
        return H, f, float(a @ a)


def _project_first_input(G: np.ndarray, h: np.ndarray, a: float) -> QPResult:
    """The filter's problem for a single input, exactly: the first inputs of ``{mu : G mu <= h}`` form
    an interval, whose ends are two HiGHS LPs, and the answer is ``a`` clipped to it (with a plan that
    starts with it).  An interior-point QP stops short of an end by up to ``sqrt(eps)`` when the
    proposal sits on it (the objective's pull vanishes there), which would count a safe proposal
    at the bound of ``U`` as an intervention."""
    n = G.shape[1]
    e0 = np.zeros(n)
    e0[0] = 1.0
    ends = []
    for sign in (1.0, -1.0):
        lp = linprog(sign * e0, A_ub=G, b_ub=h, bounds=(None, None), method="highs")
        if lp.status != 0:
            return QPResult("infeasible" if lp.status == 2 else "solver_error", None, 0, 0.0, "HiGHS")
        ends.append(np.asarray(lp.x))
    lo, hi = float(ends[0][0]), float(ends[1][0])
    if a <= lo:
        return QPResult("optimal", ends[0], 0, 0.0, "HiGHS")
    if a >= hi:
        return QPResult("optimal", ends[1], 0, 0.0, "HiGHS")
    # a inside: the segment between the two ends' plans passes through u_0 = a (the set is convex)
    t = (a - lo) / (hi - lo)
    mu = (1 - t) * ends[0] + t * ends[1]
    mu[0] = a
    return QPResult("optimal", mu, 0, 0.0, "HiGHS")


class NominalMPC(_SequenceMPC):
    """MPC that trusts the nominal prediction: constraints only along ``o_hat`` (not robust)."""

    name = "nominal-mpc"

    def solve(self, x: Any, o: Any, k: int = 0, proposal: Any = None) -> Solution:
        """The nominal MPC's plan; with a ``proposal`` (an input [m/s^2]) the nominal predictive safety
        filter's instead: the plan closest to it in ``u_0`` that keeps every row along ``o_hat``."""
        x, o, k = validate_measurement(self.scenario, x, o, k)
        a = None if proposal is None else _proposal(self.scenario, proposal)
        t0 = time.perf_counter()
        W = self.scenario.admissible.build(k, o)
        try:
            w_hat = self.scenario.nominal_chooser(W)
        except EmptySetError:  # the humans left the prediction sets: no nominal trajectory exists
            return Solution.failure(
                "empty_admissible_set",
                self.scenario.m,
                time.perf_counter() - t0,
                k,
                reason="no admissible environment trajectory from o(k)",
            )
        info = {"method": "nominal-filter" if a is not None else "nominal-mpc"}
        return self._solve_along(x, o, k, w_hat, t0, info, proposal=a)


def _proposal(scenario: Scenario, proposal: Any) -> np.ndarray:
    a = np.asarray(proposal, dtype=float).reshape(-1)
    if a.shape != (scenario.m,) or not np.all(np.isfinite(a)):
        raise ValidationError("proposal", f"{scenario.m} finite input value(s)", proposal)
    return a


class ClairvoyantMPC(_SequenceMPC):
    """MPC that is told the true future environment inputs (the lower bound on cost).

    Parameters
    ----------
    future:
        Callable ``k -> (N m_o,)`` array: the true inputs ``v(k), ..., v(k+N-1)``.  Environments that
        plan their drivers expose it; it can also be set later with :meth:`set_future`.
    """

    name = "clairvoyant"

    def __init__(
        self,
        scenario: Scenario | str = "paper",
        future: Callable[[int], np.ndarray] | None = None,
        solver: str = "PIQP",
    ) -> None:
        super().__init__(scenario, solver)
        self.future = future

    def set_future(self, future: Callable[[int], np.ndarray] | np.ndarray) -> None:
        """Give the true inputs: a callable ``k -> w`` or a whole input sequence ``(T, m_o)``."""
        if callable(future):
            self.future = future
            return
        seq = np.asarray(future, float).reshape(-1, self.scenario.m_o)
        N, m_o = self.scenario.N, self.scenario.m_o

        def window(k: int) -> np.ndarray:
            part = seq[k : k + N]
            if part.shape[0] < N:  # beyond the known future: hold the last input at zero acceleration
                part = np.vstack([part, np.zeros((N - part.shape[0], m_o))])
            return part.ravel()

        self.future = window

    def solve(self, x: Any, o: Any, k: int = 0) -> Solution:
        x, o, k = validate_measurement(self.scenario, x, o, k)
        if self.future is None:
            raise ValidationError("future", "the true future environment inputs (set_future)", None)
        t0 = time.perf_counter()
        w = np.asarray(self.future(k), float)
        if w.shape != (self.scenario.N * self.scenario.m_o,):
            raise ValidationError("future(k)", f"an array of shape ({self.scenario.N * self.scenario.m_o},)", w)
        return self._solve_along(x, o, k, w, t0)


def _vertices(H: np.ndarray, h: np.ndarray) -> np.ndarray:
    """Vertices of a small bounded polytope (input set V) by enumerating active sets."""
    n = H.shape[1]
    pts = []
    for rows in itertools.combinations(range(H.shape[0]), n):
        A = H[list(rows)]
        if abs(np.linalg.det(A)) < 1e-12:
            continue
        v = np.linalg.solve(A, h[list(rows)])
        if np.all(H @ v <= h + 1e-9):
            pts.append(v)
    return np.unique(np.round(np.array(pts), 12), axis=0)


class MultistageMPC:
    """Multi-stage (scenario-tree) MPC in the style of do-mpc.

    Parameters
    ----------
    n_robust:
        Robust horizon: the number of steps over which the tree branches (default 1).
    project:
        Project every branch trajectory onto the admissible set ``W_k`` (default ``True``).
    """

    name = "multistage"

    def __init__(
        self, scenario: Scenario | str = "paper", n_robust: int = 1, project: bool = True, solver: str = "PIQP"
    ) -> None:
        self.scenario = sc = _scenario(scenario)
        if isinstance(n_robust, bool) or not isinstance(n_robust, int) or not (0 <= n_robust <= sc.N):
            raise ValidationError("n_robust", f"an integer in [0, {sc.N}]", n_robust)
        self.n_robust = n_robust
        self.project = project
        self.structure = OCPStructure(sc, feedback=False)
        self.qp = QPSettings(solver=solver.upper(), fallbacks=("CLARABEL",))
        self.vertices = _vertices(sc.V.H, sc.V.h)
        N, m = sc.N, sc.m
        # branches: sequences of vertex indices of length n_robust (then held)
        self.branches = list(itertools.product(range(len(self.vertices)), repeat=n_robust)) or [()]
        # decision variables: one input per (step, branch prefix); u_t depends on the first
        # min(t, n_robust) branch choices (non-anticipativity)
        index: dict[tuple[int, tuple[int, ...]], int] = {}
        for b in self.branches:
            for t in range(N):
                key = (t, b[: min(t, n_robust)])
                if key not in index:
                    index[key] = len(index)
        self._index = index
        self.n_var = len(index) * m
        self._E = []
        for b in self.branches:
            E = np.zeros((N * m, self.n_var))
            for t in range(N):
                j = index[(t, b[: min(t, n_robust)])]
                E[t * m : (t + 1) * m, j * m : (j + 1) * m] = np.eye(m)
            self._E.append(E)

    def branch_inputs(self, W: AdmissibleSet) -> list[np.ndarray]:
        """Environment input sequence of every branch (projected onto ``W`` when requested)."""
        N, m_o = self.scenario.N, self.scenario.m_o
        out = []
        for b in self.branches:
            seq = [self.vertices[b[min(t, len(b) - 1)]] if b else np.zeros(m_o) for t in range(N)]
            w = np.concatenate(seq)
            if self.project:
                projected = _l1_projection(W, w)
                if projected is None:
                    return []
                w = projected
            out.append(w)
        return out

    def solve(self, x: Any, o: Any, k: int = 0) -> Solution:
        x, o, k = validate_measurement(self.scenario, x, o, k)
        t0 = time.perf_counter()
        st = self.structure
        m = self.scenario.m
        W = self.scenario.admissible.build(k, o)
        ws = self.branch_inputs(W)
        if not ws:
            return Solution.failure("empty_admissible_set", m, time.perf_counter() - t0, k)
        d = st.d(x, o)
        Hs, fs, c_tot = np.zeros((self.n_var, self.n_var)), np.zeros(self.n_var), 0.0
        Gs, hs = [], []
        weight = 1.0 / len(ws)
        for E, w in zip(self._E, ws):
            H, f, c0 = st.cost(x, w)  # cost on u = mu (open-loop structure: theta = u)
            Hs += weight * E.T @ H @ E
            fs += weight * E.T @ f
            c_tot += weight * c0
            Gs.append(st.Gam @ E)
            hs.append(-d - st.Sw @ w)
        scale = 1.0 / max(1.0, c_tot)
        res = solve_qp(
            2 * scale * Hs, 2 * scale * fs, None, None, np.vstack(Gs), np.concatenate(hs), None, None, self.qp
        )
        elapsed = time.perf_counter() - t0
        if not res.ok:
            return Solution.failure(res.status, m, elapsed, k, branches=len(ws))
        assert res.x is not None
        z = res.x
        u_first = self._E[0] @ z  # branch 0 as the reported nominal plan
        objective = float(z @ Hs @ z + 2 * fs @ z + c_tot)
        info = {"branches": len(ws), "iterations": res.iterations, "solver": res.solver}
        return open_loop_solution(st, u_first, z[:m].copy(), (x, o, k), ws[0], objective, elapsed, info)


def open_loop_solution(
    st: OCPStructure,
    plan: np.ndarray,
    u0: np.ndarray,
    at: tuple[np.ndarray, np.ndarray, int],
    w: np.ndarray,
    objective: float,
    elapsed: float,
    info: dict[str, Any],
) -> Solution:
    """The optimal :class:`Solution` of an open-loop input sequence ``plan`` (``M = 0``) solved at
    ``at = (x, o, k)``, first input ``u0``, its nominal trajectories along the environment ``w``."""
    x, o, k = at
    x_hat, u_hat, o_hat = st.nominal_trajectories(plan, x, o, w)
    return Solution(
        "optimal",
        True,
        u0,
        objective,
        elapsed,
        k,
        mu=plan,
        M=np.zeros(st.mask.shape),
        x_hat=x_hat,
        u_hat=u_hat,
        o_hat=o_hat,
        w_hat=w,
        info=info,
    )


def _l1_projection(W: AdmissibleSet, target: np.ndarray) -> np.ndarray | None:
    """``argmin ||w - target||_1`` over ``W`` (HiGHS LP with ``w = target + p - n``)."""
    n = W.dim
    # variables (w, s) with |w - target| <= s
    c = np.concatenate([np.zeros(n), np.ones(n)])
    I = np.eye(n)
    A = np.block([[W.P, np.zeros((W.P.shape[0], n))], [I, -I], [-I, -I]])
    b = np.concatenate([W.q, target, -target])
    res = linprog(c, A_ub=A, b_ub=b, bounds=[(None, None)] * n + [(0, None)] * n, method="highs")
    if res.status != 0:
        return None
    return np.asarray(res.x[:n])


class BaselineController:
    """Closed loop around any ``solve(x, o, k)`` baseline with the documented fallback.  A
    ``proposal`` given to :meth:`act` goes to ``solve(x, o, k, proposal=...)`` (the MPCs that filter
    one: :class:`NominalMPC`)."""

    def __init__(self, mpc: Any) -> None:
        self.mpc = mpc
        self.scenario: Scenario = mpc.scenario
        self.structure = OCPStructure(self.scenario, feedback=False)
        self.reset()

    def reset(self, seed: int | None = None) -> None:
        self._plan: Plan | None = None  # an input sequence (M = None), shifted on a failed solve
        if hasattr(self.mpc, "reset"):
            self.mpc.reset()

    def act(self, x: Any, o: Any, k: int, proposal: Any = None) -> StepResult:
        x, o, k = validate_measurement(self.scenario, x, o, k)
        t0 = time.perf_counter()
        sol = self.mpc.solve(x, o, k) if proposal is None else self.mpc.solve(x, o, k, proposal=proposal)
        m = self.scenario.m
        if sol.feasible:
            assert sol.mu is not None
            self._plan = Plan(np.array(sol.mu), None, x, None, k)
            u, fallback, kind = np.array(sol.u0), False, ""
        elif self._plan is not None and k == self._plan.k + 1 and self._plan.mu.size >= 2 * m:
            mu, x_prev = self._plan.mu, self._plan.x
            st = self.structure
            # shifted sequence, with the terminal controller appended (the K = 0 candidate)
            x_N = st.Abar[st.N * st.n :] @ x_prev + st.Bbar[st.N * st.n :] @ mu
            new = np.concatenate([mu[m:], st.kappa @ x_N])
            self._plan = Plan(new, None, x, None, k)
            u, fallback, kind = new[:m].copy(), True, "previous-plan"
        else:
            self._plan = None
            u, fallback, kind = emergency_input(self.scenario), True, "emergency"
        return unchecked_step(u, sol, fallback, kind, time.perf_counter() - t0, k)
