"""DFMPC: the paper's controller (eq. OCP) as a stateless solver and as a closed-loop controller.

:class:`DFMPC` solves the OCP at ``(x(k), o(k), k)`` and returns a :class:`~dfmpc.ocp.solution.Solution`.
:class:`DFMPCController` runs the receding-horizon loop: every step it builds the candidate of
Proposition 2 from the previous plan, checks it independently over ``W_k``, solves, and falls
back on the candidate when the solve fails.

The same class, with ``objective="filter"``, is the predictive safety filter used by the shield:
``min ||u_0 - a||^2 + eps J`` over the same policy set ``Pi_k`` (same constraint structure, same
certificates; the candidate argument does not depend on the cost).
"""

from __future__ import annotations

import dataclasses
import logging
import time
from typing import Any, Hashable, Literal

import numpy as np

from ..core.errors import ValidationError
from ..core.scenario import Scenario, load_scenario
from ..ocp.candidate import check_candidate, realized_input, shift_disturbance_policy
from ..ocp.rowgen import RowGenerationOCP, RowGenSettings
from ..ocp.solution import Solution
from ..ocp.structure import OCPStructure, state_feedback_from_disturbance
from .base import StepResult, emergency_input, validate_measurement

log = logging.getLogger("dfmpc.controllers")

Policy = Literal["state", "disturbance"]
Method = Literal["rowgen", "dualized"]
POLICIES = ("state", "disturbance")
#: Solver statuses worth retrying (a fault of the solver, not a verdict on the problem).
RETRYABLE = ("injected_fault", "solver_error", "max_iterations", "numerical_check_failed")
#: A filtered input this close to the proposal (relative) triggers the exact "is the proposal safe?" check.
PASS_BAND = 1e-2
METHODS = ("rowgen", "dualized")
SOLVERS = ("PIQP", "CLARABEL", "OSQP", "SCS", "ECOS")


class FaultInjector:
    """Test hook: makes a seeded fraction of solves fail with status ``"injected_fault"``.

    ``rate`` is the probability per solve; ``after`` solves pass before faults start (for the
    "100 % failures after the first step" test).
    """

    def __init__(self, rate: float = 0.0, seed: int | None = None, after: int = 0) -> None:
        if not (0.0 <= rate <= 1.0):
            raise ValidationError("fault_rate", "a probability in [0, 1]", rate)
        self.rate = float(rate)
        self.after = int(after)
        self.rng = np.random.default_rng(seed)
        self.calls = 0
        self.injected = 0

    def __call__(self) -> bool:
        self.calls += 1
        if self.calls <= self.after or self.rate <= 0.0:
            return False
        hit = bool(self.rate >= 1.0 or self.rng.random() < self.rate)
        self.injected += hit
        return hit


class DFMPC:
    """The DFMPC optimal control problem, eq. (OCP).

    Parameters
    ----------
    scenario:
        A :class:`~dfmpc.core.scenario.Scenario` or a built-in scenario name (``"paper"``).
    policy:
        ``"disturbance"`` (``u = mu + M v``, default) or ``"state"`` (``u = c + K o``).  They give the
        same optimum (Remark in section 2.2); the solver works in the disturbance form and the
        ``"state"`` solution also carries ``(c, K)``.
    solver:
        QP solver for the master problems: ``"PIQP"`` (default) with Clarabel as fallback, or any
        cvxpy QP solver name.
    method:
        ``"rowgen"`` (exact row generation, fast; default) or ``"dualized"`` (the straightforward
        cvxpy formulation with every row dualized; slow, the reference).
    feedback:
        ``False`` gives the open-loop robust MPC (``K = 0``).
    fault_rate, fault_seed, fault_after:
        Fault injection for tests (see :class:`FaultInjector`).
    strict:
        Check the paper's assumptions first and raise :class:`~dfmpc.core.errors.AssumptionError`
        naming the first one that fails (``dfmpc check`` prints the full report).
    """

    def __init__(
        self,
        scenario: Scenario | str = "paper",
        policy: Policy = "disturbance",
        solver: str = "PIQP",
        method: Method = "rowgen",
        feedback: bool = True,
        settings: RowGenSettings | None = None,
        fault_rate: float = 0.0,
        fault_seed: int | None = None,
        fault_after: int = 0,
        strict: bool = False,
    ) -> None:
        if isinstance(scenario, str):
            scenario = load_scenario(scenario)
        if not isinstance(scenario, Scenario):
            raise ValidationError("scenario", "a Scenario or a built-in scenario name", scenario)
        if policy not in POLICIES:
            raise ValidationError("policy", f"one of {list(POLICIES)}", policy)
        if method not in METHODS:
            raise ValidationError("method", f"one of {list(METHODS)}", method)
        if not isinstance(solver, str) or solver.upper() not in SOLVERS:
            raise ValidationError("solver", f"one of {list(SOLVERS)}", solver)
        if policy == "state" and np.linalg.matrix_rank(scenario.S) < scenario.S.shape[1]:
            raise ValidationError("policy", "'disturbance' when S has no full column rank", policy,
                                  "the state-feedback form cannot express every disturbance feedback then")
        if strict:
            from ..core.checks import require_assumptions

            require_assumptions(scenario)
        self.scenario = scenario
        self.policy = policy
        self.method = method
        self.feedback = feedback
        settings = settings or RowGenSettings()
        fallbacks = tuple(s for s in ("CLARABEL",) if s != solver.upper())
        settings.qp = dataclasses.replace(settings.qp, solver=solver.upper(), fallbacks=fallbacks)
        self.settings = settings
        self.solver = solver.upper()
        self.ocp = RowGenerationOCP(scenario, feedback=feedback, settings=settings)
        self.structure: OCPStructure = self.ocp.structure
        self._reference = None
        if method == "dualized":
            from ..ocp.dualized import DualizedOCP

            self._reference = DualizedOCP(scenario, policy=policy, feedback=feedback, solver=self.solver)
        self.faults = FaultInjector(fault_rate, fault_seed, fault_after)

    @property
    def N(self) -> int:
        return self.structure.N

    def reset(self) -> None:
        """Forget the warm-start working set of the previous step (certificate cache is kept)."""
        self.ocp.reset_warm_start()

    def solve(
        self,
        x: Any,
        o: Any,
        k: int = 0,
        objective: Literal["mpc", "filter"] = "mpc",
        proposal: Any = None,
        extra_rows: set[Hashable] | None = None,
        points: dict[Hashable, np.ndarray] | None = None,
        anchor: np.ndarray | None = None,
        fixed_u0: Any = None,
        anchor_margins: np.ndarray | None = None,
    ) -> Solution:
        """Solve the OCP at ``(x(k), o(k), k)``.  Failures are statuses, never exceptions.

        ``extra_rows`` and ``points`` are warm-start hints (rows to dualize, known points of W_k);
        they change the work done, never the result.  ``anchor_margins`` are certified lower bounds
        on the margin of every row under the feasible policy ``anchor`` (the checked candidate); with
        them, the unconstrained optimum is tried first (see :meth:`_unconstrained`).
        """
        x, o, k = validate_measurement(self.scenario, x, o, k)
        t0 = time.perf_counter()
        m = self.scenario.m
        if self.faults():
            return Solution.failure("injected_fault", m, time.perf_counter() - t0, k, self.policy)
        sc = self.scenario
        margins = sc.g - sc.F @ x - sc.G @ o
        if np.min(margins) < -self.settings.tol:
            return Solution.failure("invalid_state", m, time.perf_counter() - t0, k, self.policy,
                                    reason=f"x(k) violates constraint row {int(np.argmin(margins))} by {-np.min(margins):.3g}")
        W = sc.admissible.build(k, o)
        try:
            w_hat = sc.nominal_chooser(W)
        except Exception:
            return Solution.failure("empty_admissible_set", m, time.perf_counter() - t0, k, self.policy,
                                    reason="no admissible environment trajectory from o(k)")
        if (anchor is not None and anchor_margins is not None and fixed_u0 is None and self._reference is None
                and self.settings.unconstrained_shortcut and (proposal is not None or objective != "filter")):
            shortcut = self._unconstrained(x, o, k, w_hat, objective, proposal, anchor, anchor_margins, t0)
            if shortcut is not None:
                return shortcut
        if self._reference is not None and objective == "mpc":
            out = self._reference.solve(x, o, k, w_hat=w_hat)
            if out["status"] not in ("optimal", "optimal_inaccurate"):
                return Solution.failure(out["status"], m, time.perf_counter() - t0, k, self.policy)
            theta = out["theta"]
            # numerical honesty: the independent LP check must confirm the robust rows
            ok, max_violation = self._row_check(theta, x, o, W, None)
            if not ok:
                return Solution.failure("numerical_check_failed", m, time.perf_counter() - t0, k, self.policy,
                                        max_violation=max_violation)
            objective_value = out["objective"]
            info: dict[str, Any] = {"method": "dualized", "iterations": out["iterations"]}
        else:
            res = self.ocp.solve(x, o, k, objective=objective, proposal=proposal, extra_rows=extra_rows,
                                 W=W, w_hat=w_hat, points=points, anchor=anchor, fixed_u0=fixed_u0)
            info = dict(res.info)
            info["method"] = "rowgen"
            if res.status != "optimal" or res.theta is None:
                return Solution.failure(res.status, m, time.perf_counter() - t0, k, self.policy, info=info)
            theta = res.theta
            objective_value = res.objective
        return self._solution(theta, x, o, k, w_hat, objective_value, time.perf_counter() - t0, info)

    def _unconstrained(self, x: np.ndarray, o: np.ndarray, k: int, w_hat: np.ndarray, objective: str, proposal: Any,
                       anchor: np.ndarray, anchor_margins: np.ndarray, t0: float) -> Solution | None:
        """The optimum when no robust row is active, certified without a QP, or ``None``.

        The cost depends on the policy only through the nominal inputs ``u_hat = mu + M w_hat``, and
        ``mu`` alone can produce any ``u_hat``.  So ``theta_0 = (mu_0, M_anchor)``, with ``mu_0`` the
        unconstrained minimiser of ``J`` for the anchor's gains, minimises the master's objective
        (``J`` plus the proximal term on the gains, which is 0 there) with no constraint at all; for
        the filter, ``theta_0`` is the anchor with ``u_0 := proposal`` (objective 0).  Every row is
        affine in ``mu`` with the same ``w``-coefficients for ``theta_0`` and the anchor, so its worst
        case moves by exactly ``Gam_j (mu_0 - mu_anchor)``: the anchor's certified margins give
        certified margins of ``theta_0`` by one matrix-vector product.  When every row keeps the
        master's back-off, ``theta_0`` is feasible, hence the exact optimum of the OCP.
        """
        st = self.structure
        n_mu = st.n_mu
        anchor = np.asarray(anchor, float)
        H, f, c0 = st.cost(x, w_hat)
        if objective == "filter":
            mu = anchor[:n_mu].copy()
            mu[: st.m] = np.atleast_1d(np.asarray(proposal, float))
        else:
            mu = np.linalg.solve(H[:n_mu, :n_mu], -(f[:n_mu] + H[:n_mu, n_mu:] @ anchor[n_mu:]))
        margins = np.asarray(anchor_margins, float) - st.Gam @ (mu - anchor[:n_mu])
        if not np.all(np.isfinite(margins)) or np.min(margins) < self.settings.backoff:
            return None
        theta = np.concatenate([mu, anchor[n_mu:]])
        info: dict[str, Any] = {"method": "unconstrained", "rounds": 0, "lp_calls": 0, "qp_iterations": 0,
                                "qp_time": 0.0, "working_rows": 0, "min_margin": float(np.min(margins))}
        if objective == "filter":
            info["filter"] = "passed"  # u_0 is the proposal itself
        return self._solution(theta, x, o, k, w_hat, float(theta @ H @ theta + 2 * f @ theta + c0),
                              time.perf_counter() - t0, info)

    def certify(self, mu: np.ndarray, M: np.ndarray, x: np.ndarray, o: np.ndarray, k: int) -> bool:
        """Is the policy ``u = mu + M w`` in ``Pi_k``?  Exact: every robust row is certified over ``W_k``
        (box bound, LP-duality certificate or HiGHS LP, see :mod:`dfmpc.core.worstcase`), every
        deterministic row is evaluated, both to ``settings.tol``."""
        W = self.scenario.admissible.build(k, o)
        return self._row_check(self.structure.join(mu, M), x, o, W, self.ocp.labels(k))[0]

    def _row_check(self, theta: np.ndarray, x: np.ndarray, o: np.ndarray, W: Any,
                   labels: list[Hashable] | None) -> tuple[bool, float]:
        """(every robust row certified over ``W`` and every deterministic row within ``settings.tol``,
        the largest robust row value); ``labels`` key the oracle's certificate cache."""
        st = self.structure
        A, b = st.rows_at(theta, x, o)
        robust = np.flatnonzero(st.robust)
        chk = self.ocp.oracle.check(W, A[robust], b[robust], None if labels is None else [labels[j] for j in robust])
        ok = chk.all_ok and np.max(-b[st.deterministic], initial=-np.inf) <= self.settings.tol
        return bool(ok), chk.max_violation

    def _solution(self, theta: np.ndarray, x: np.ndarray, o: np.ndarray, k: int, w_hat: np.ndarray,
                  objective_value: float, elapsed: float, info: dict[str, Any]) -> Solution:
        st = self.structure
        mu, M = st.split(theta)
        x_hat, u_hat, o_hat = st.nominal_trajectories(theta, x, o, w_hat)
        c = K = None
        if self.policy == "state":
            c, K = state_feedback_from_disturbance(st, mu, M)
        return Solution(
            status="optimal", feasible=True, u0=mu[: st.m].copy(), objective=objective_value, solve_time=elapsed,
            k=k, policy=self.policy, mu=mu, M=M, c=c, K=K, x_hat=x_hat, u_hat=u_hat, o_hat=o_hat, w_hat=w_hat,
            info=info,
        )

    def policy_solution(self, mu: np.ndarray, M: np.ndarray, x: np.ndarray, o: np.ndarray, k: int,
                        status: str = "candidate") -> Solution:
        """Wrap a given policy (e.g. a candidate) as a :class:`Solution` with nominal trajectories."""
        W = self.scenario.admissible.build(k, o)
        w_hat = self.scenario.nominal_chooser(W)
        theta = self.structure.join(mu, M)
        H, f, c0 = self.structure.cost(x, w_hat)
        sol = self._solution(theta, x, o, k, w_hat, float(theta @ H @ theta + 2 * f @ theta + c0), 0.0, {})
        return Solution(**{**sol.__dict__, "status": status})


class DFMPCController:
    """Closed-loop DFMPC with the candidate certificate and fallback of Proposition 2.

    Parameters are those of :class:`DFMPC`, plus

    objective:
        ``"mpc"`` (the controller) or ``"filter"`` (the predictive safety filter: pass the proposed
        input to :meth:`act`).
    check_candidate:
        Check the shifted candidate at every step (default ``True``).
    first_step_retries:
        Without a candidate (the first step of an episode) there is no certified fallback, so a
        solver failure (not an infeasible problem) is retried this many times before the
        emergency input is applied.
    """

    def __init__(self, scenario: Scenario | str = "paper", policy: Policy = "disturbance", solver: str = "PIQP",
                 method: Method = "rowgen", objective: Literal["mpc", "filter"] = "mpc", check_candidate: bool = True,
                 feedback: bool = True, first_step_retries: int = 5, **kwargs: Any) -> None:
        self.first_step_retries = int(first_step_retries)
        self.dfmpc = kwargs.pop("dfmpc", None) or DFMPC(scenario, policy=policy, solver=solver, method=method,
                                                       feedback=feedback, **kwargs)
        if objective not in ("mpc", "filter"):
            raise ValidationError("objective", "one of ['mpc', 'filter']", objective)
        self.objective = objective
        self.scenario = self.dfmpc.scenario
        self.structure = self.dfmpc.structure
        self.check_candidate = check_candidate
        self.reset()

    def reset(self) -> None:
        """Start a new episode: forget the plan (warm-start caches stay)."""
        self._plan: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, int] | None = None
        self.dfmpc.reset()

    def _candidate(self, o: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray] | None:
        if self._plan is None:
            return None
        mu, M, x_prev, o_prev, k_prev = self._plan
        if k != k_prev + 1:
            return None
        v = realized_input(self.structure, o_prev, o)
        return shift_disturbance_policy(self.structure, mu, M, x_prev, v)

    def act(self, x: Any, o: Any, k: int, proposal: Any = None) -> StepResult:
        """Compute the input at time ``k`` (``proposal`` is the policy's input for the filter)."""
        x, o, k = validate_measurement(self.scenario, x, o, k)
        t0 = time.perf_counter()
        st = self.structure
        candidate = self._candidate(o, k)
        cand_ok, cand_checked, cand_violation = True, False, float("nan")
        extra: set[Hashable] = set()
        points: dict[Hashable, np.ndarray] = {}
        anchor = None if candidate is None else st.join(*candidate)
        anchor_margins = None
        if candidate is not None and self.check_candidate:
            W = self.scenario.admissible.build(k, o)
            labels = self.dfmpc.ocp.labels(k)
            chk = check_candidate(st, candidate[0], candidate[1], x, o, W, oracle=self.dfmpc.ocp.oracle, labels=labels)
            cand_ok, cand_checked, cand_violation = chk.feasible, True, chk.max_violation
            near = np.flatnonzero(chk.margins <= self.dfmpc.settings.candidate_band)
            extra = {labels[j] for j in near if st.robust[j]}
            points = {labels[j]: w for j, w in chk.points.items()}
            if cand_ok:
                anchor_margins = chk.margins  # certified lower bounds (every row was certified)
            else:
                log.warning("k=%d: the shifted candidate is infeasible (worst row %.3g): an assumption is violated",
                            k, chk.max_violation)

        def solve_once() -> Solution:
            if self.objective == "filter":
                if proposal is None:
                    raise ValidationError("proposal", "the proposed input for the safety filter", None)
                a = np.atleast_1d(np.asarray(proposal, float))
                if a.shape != (st.m,) or not np.all(np.isfinite(a)):
                    raise ValidationError("proposal", f"a finite input of shape ({st.m},)", a)
                # 1. the predictive safety filter  min ||u_0 - a||^2 + eps ||rest - candidate||^2  over Pi_k.
                #    A row that limits u_0 gives (essentially) the projection of a; a safe a comes back
                #    moved by the regularizer's pull only (about eps, 1e-7 by default), so
                sol = self.dfmpc.solve(x, o, k, objective="filter", proposal=a, extra_rows=extra, points=points,
                                       anchor=anchor, anchor_margins=anchor_margins)
                if sol.info.get("method") == "unconstrained":
                    return sol  # the proposal with the candidate's continuation: certified, no QP
                if sol.feasible and np.max(np.abs(np.asarray(sol.u0) - a)) <= PASS_BAND * max(1.0, float(np.max(np.abs(a)))):
                    # 2. ... a close answer is checked exactly: is there a policy in Pi_k that starts with a?
                    #    If so, a passes through unchanged.  First the filtered policy with u_0 := a
                    #    (certified by the LP oracle: no QP), which holds whenever u_0 - a is within
                    #    the master's row back-off; else a QP with u_0 pinned to a.
                    passed = self._pass_through(sol, a, x, o, k)
                    if passed is not None:
                        return passed
                    pinned = self.dfmpc.solve(x, o, k, objective="filter", proposal=a, extra_rows=extra, points=points,
                                              anchor=anchor, fixed_u0=a)
                    if pinned.feasible:
                        sol = Solution(**{**pinned.__dict__, "solve_time": pinned.solve_time + sol.solve_time,
                                          "info": {**pinned.info, "filter": "passed"}})
            else:
                sol = self.dfmpc.solve(x, o, k, extra_rows=extra, points=points, anchor=anchor,
                                       anchor_margins=anchor_margins)
            return sol

        sol = solve_once()
        retries = 0
        while (not sol.feasible and candidate is None and sol.status in RETRYABLE
               and retries < self.first_step_retries):
            # no certified fallback exists yet (first step of an episode): try the solve again
            retries += 1
            log.warning("k=%d: solver status %s and no candidate yet: retrying the solve (%d/%d)", k, sol.status,
                        retries, self.first_step_retries)
            sol = solve_once()
        if sol.feasible:
            assert sol.mu is not None and sol.M is not None
            self._plan = (np.array(sol.mu), np.array(sol.M), x, o, k)
            u = np.array(sol.u0)
            fallback, kind = False, ""
        elif candidate is not None:
            mu_c, M_c = candidate
            self._plan = (mu_c, M_c, x, o, k)
            u = mu_c[: st.m].copy()
            fallback, kind = True, "candidate"
            log.info("k=%d: solver status %s; applying the shifted candidate", k, sol.status)
        else:
            u = emergency_input(self.scenario)
            self._plan = None
            fallback, kind = True, "emergency"
            log.warning("k=%d: solver status %s and no candidate: applying the emergency input %s", k, sol.status, u)
        return StepResult(u=u, status=sol.status, fallback=fallback, candidate_feasible=bool(cand_ok), solution=sol,
                          fallback_kind=kind, candidate_checked=cand_checked, candidate_violation=cand_violation,
                          solve_time=time.perf_counter() - t0, k=k, info={"retries": retries} if retries else {})

    def _pass_through(self, sol: Solution, a: np.ndarray, x: np.ndarray, o: np.ndarray, k: int) -> Solution | None:
        """The filtered policy with its first input replaced by the proposal ``a``, if it is in ``Pi_k``."""
        assert sol.mu is not None and sol.M is not None and sol.w_hat is not None
        t0 = time.perf_counter()
        mu = np.array(sol.mu, float)
        mu[: self.structure.m] = a
        if not self.dfmpc.certify(mu, sol.M, x, o, k):
            return None
        st = self.structure
        theta = st.join(mu, sol.M)
        H, f, c0 = st.cost(x, sol.w_hat)
        info = {**sol.info, "filter": "passed", "pass_check": "certified"}
        return self.dfmpc._solution(theta, x, o, k, sol.w_hat, float(theta @ H @ theta + 2 * f @ theta + c0),
                                    sol.solve_time + time.perf_counter() - t0, info)

    @property
    def plan(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The current plan ``(mu, M)`` (the last solution or the candidate applied instead)."""
        return None if self._plan is None else (self._plan[0], self._plan[1])
