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

import copy
import dataclasses
import logging
import time
from collections.abc import Hashable
from typing import Any, Literal

import numpy as np

from ..core.errors import EmptySetError, ValidationError
from ..core.prediction import AdmissibleSet
from ..core.scenario import Scenario, load_scenario
from ..ocp.candidate import CandidateCheck, check_candidate, realized_input, shift_disturbance_policy
from ..ocp.rowgen import RowGenerationOCP, RowGenSettings
from ..ocp.slice import CandidateSlice
from ..ocp.solution import Solution
from ..ocp.structure import OCPStructure, state_feedback_from_disturbance
from .base import StepResult, emergency_input, project_onto_input_set, stop_input, validate_measurement

log = logging.getLogger("dfmpc.controllers")

Policy = Literal["state", "disturbance"]
Method = Literal["rowgen", "dualized"]
POLICIES = ("state", "disturbance")
#: Solver statuses worth retrying (a fault of the solver, not a verdict on the problem).
#: A shifted candidate infeasible by more than this is evidence that the humans left the prediction
#: sets (Proposition 2 makes it feasible up to floating point otherwise; soaks saw at most 4e-7).
ASSUMPTION_EVIDENCE = 1e-3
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
            raise ValidationError(
                "policy",
                "'disturbance' when S has no full column rank",
                policy,
                "the state-feedback form cannot express every disturbance feedback then",
            )
        if strict:
            from ..core.checks import require_assumptions

            require_assumptions(scenario)
        self.scenario = scenario
        self.policy = policy
        self.method = method
        self.feedback = feedback
        # a copy: the caller's settings (and a solver shared through them) stay untouched
        settings = copy.deepcopy(settings) if settings is not None else RowGenSettings()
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
        self._widened: tuple[int, bytes, AdmissibleSet] | None = None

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
        recover = self.settings.recovery == "resolve"
        recovery: dict[str, Any] = {}
        margins = sc.g - sc.F @ x - sc.G @ o
        if np.min(margins) < -self.settings.tol:
            row, by = int(np.argmin(margins)), float(-np.min(margins))
            if not recover:
                return Solution.failure(
                    "invalid_state",
                    m,
                    time.perf_counter() - t0,
                    k,
                    self.policy,
                    reason=f"x(k) violates constraint row {row} by {by:.3g}",
                )
            # the OCP constrains steps 1..N only: solve from the measured state anyway
            recovery["invalid_state"] = by
            log.warning("k=%d: x(k) violates constraint row %d by %.3g; solving from it (recovery)", k, row, by)
        W = self.admissible_set(k, o)
        try:
            w_hat = sc.nominal_chooser(W)
        except EmptySetError:
            if not recover:
                return Solution.failure(
                    "empty_admissible_set",
                    m,
                    time.perf_counter() - t0,
                    k,
                    self.policy,
                    reason="no admissible environment trajectory from o(k)",
                )
            W, widened = self._widen(W, k, o)
            recovery.update(widened)
            log.warning(
                "k=%d: W_k is empty (the humans left the prediction sets); solving on W_k widened by %.3g "
                "in %d rows (recovery)",
                k,
                recovery["widened"],
                recovery["widened_rows"],
            )
            try:
                w_hat = sc.nominal_chooser(W)
            except EmptySetError:
                return Solution.failure("empty_admissible_set", m, time.perf_counter() - t0, k, self.policy, **recovery)
        if recovery:
            anchor_margins = None  # the candidate's margins were certified over another set
        if (
            anchor is not None
            and anchor_margins is not None
            and fixed_u0 is None
            and self._reference is None
            and self.settings.unconstrained_shortcut
            and (proposal is not None or objective != "filter")
        ):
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
                return Solution.failure(
                    "numerical_check_failed", m, time.perf_counter() - t0, k, self.policy, max_violation=max_violation
                )
            objective_value = out["objective"]
            info: dict[str, Any] = {"method": "dualized", "iterations": out["iterations"]}
        else:
            res = self.ocp.solve(
                x,
                o,
                k,
                objective=objective,
                proposal=proposal,
                extra_rows=extra_rows,
                W=W,
                w_hat=w_hat,
                points=points,
                anchor=anchor,
                fixed_u0=fixed_u0,
            )
            info = dict(res.info)
            info["method"] = "rowgen"
            if recovery:
                info["recovery"] = recovery
            if res.status != "optimal" or res.theta is None:
                return Solution.failure(res.status, m, time.perf_counter() - t0, k, self.policy, info=info)
            theta = res.theta
            objective_value = res.objective
        sol = self._solution(theta, x, o, k, w_hat, objective_value, time.perf_counter() - t0, info)
        if recovery:
            # certified, but for the recovery's problem (from an invalid x(k), or over a widened
            # W_k), not for the paper's OCP: a status of its own
            return dataclasses.replace(sol, status="recovered", info={**sol.info, "recovery": recovery})
        return sol

    def _unconstrained(
        self,
        x: np.ndarray,
        o: np.ndarray,
        k: int,
        w_hat: np.ndarray,
        objective: str,
        proposal: Any,
        anchor: np.ndarray,
        anchor_margins: np.ndarray,
        t0: float,
    ) -> Solution | None:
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
        info: dict[str, Any] = {
            "method": "unconstrained",
            "rounds": 0,
            "lp_calls": 0,
            "qp_iterations": 0,
            "qp_time": 0.0,
            "working_rows": 0,
            "min_margin": float(np.min(margins)),
        }
        if objective == "filter":
            info["filter"] = "passed"  # u_0 is the proposal itself
        return self._solution(theta, x, o, k, w_hat, st.cost_value(theta, H, f, c0), time.perf_counter() - t0, info)

    def admissible_set(self, k: int, o: np.ndarray) -> AdmissibleSet:
        """``W_k`` at ``o(k)``, or its least widening when a solve at this ``(k, o)`` found it empty
        (``settings.recovery == "resolve"``): every check of the step then uses the same set."""
        o = np.asarray(o, float)
        hit = self._widened
        if hit is not None and hit[0] == k and hit[1] == o.tobytes():
            return hit[2]
        return self.scenario.admissible.build(k, o)

    def _widen(self, W: AdmissibleSet, k: int, o: np.ndarray) -> tuple[AdmissibleSet, dict[str, Any]]:
        slack = W.least_widening(self.settings.widen_margin)
        wide = W.widened(slack)
        self._widened = (k, np.asarray(o, float).tobytes(), wide)
        return wide, {"widened": float(slack.sum()), "widened_rows": int(np.count_nonzero(slack))}

    def certify(self, mu: np.ndarray, M: np.ndarray, x: np.ndarray, o: np.ndarray, k: int) -> bool:
        """Is the policy ``u = mu + M w`` in ``Pi_k``?  Exact: every robust row is certified over ``W_k``
        (box bound, LP-duality certificate or HiGHS LP, see :mod:`dfmpc.core.worstcase`), every
        deterministic row is evaluated, both to ``settings.tol``."""
        W = self.admissible_set(k, o)
        return self._row_check(self.structure.join(mu, M), x, o, W, self.ocp.labels(k))[0]

    def _row_check(
        self, theta: np.ndarray, x: np.ndarray, o: np.ndarray, W: Any, labels: list[Hashable] | None
    ) -> tuple[bool, float]:
        """(every robust row certified over ``W`` and every deterministic row within ``settings.tol``,
        the largest robust row value); ``labels`` key the oracle's certificate cache."""
        st = self.structure
        A, b = st.rows_at(theta, x, o)
        robust = np.flatnonzero(st.robust)
        chk = self.ocp.oracle.check(W, A[robust], b[robust], None if labels is None else [labels[j] for j in robust])
        ok = chk.all_ok and np.max(-b[st.deterministic], initial=-np.inf) <= self.settings.tol
        return bool(ok), chk.max_violation

    def _solution(
        self,
        theta: np.ndarray,
        x: np.ndarray,
        o: np.ndarray,
        k: int,
        w_hat: np.ndarray,
        objective_value: float,
        elapsed: float,
        info: dict[str, Any],
    ) -> Solution:
        st = self.structure
        mu, M = st.split(theta)
        x_hat, u_hat, o_hat = st.nominal_trajectories(theta, x, o, w_hat)
        c = K = None
        if self.policy == "state":
            c, K = state_feedback_from_disturbance(st, mu, M)
        return Solution(
            status="optimal",
            feasible=True,
            u0=mu[: st.m].copy(),
            objective=objective_value,
            solve_time=elapsed,
            k=k,
            policy=self.policy,
            mu=mu,
            M=M,
            c=c,
            K=K,
            x_hat=x_hat,
            u_hat=u_hat,
            o_hat=o_hat,
            w_hat=w_hat,
            info=info,
        )

    def wrap(
        self, theta: np.ndarray, x: np.ndarray, o: np.ndarray, k: int, W: Any, info: dict[str, Any], elapsed: float
    ) -> Solution:
        """A :class:`Solution` for a policy certified in ``Pi_k`` by the caller (nominal trajectories
        along the nominal environment trajectory of ``W``, cost ``J`` of eq. nomCost).

        An empty ``W`` (the humans left the prediction sets, and every row held vacuously) is the
        status ``empty_admissible_set``: the caller then solves, with the recovery of the settings."""
        try:
            w_hat = self.scenario.nominal_chooser(W)
        except EmptySetError:
            return Solution.failure(
                "empty_admissible_set", self.scenario.m, elapsed, k, self.policy, reason="W_k is empty"
            )
        H, f, c0 = self.structure.cost(x, w_hat)
        sol = self._solution(theta, x, o, k, w_hat, self.structure.cost_value(theta, H, f, c0), elapsed, info)
        hit = self._widened
        if hit is not None and W is hit[2]:  # certified over the recovery's widened W_k
            return dataclasses.replace(sol, status="recovered")
        return sol


@dataclasses.dataclass
class _Hints:
    """What the candidate check of one step found (warm-start hints, certified margins)."""

    checked: bool = False
    feasible: bool = True
    violation: float = float("nan")
    check: CandidateCheck | None = None
    W: Any = None
    anchor: np.ndarray | None = None
    anchor_margins: np.ndarray | None = None
    extra: set[Hashable] = dataclasses.field(default_factory=set)
    points: dict[Hashable, np.ndarray] = dataclasses.field(default_factory=dict)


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
    slice_filter:
        For the filter with a single input: answer from the checked candidate's slice when its
        exactness is proved (:mod:`dfmpc.ocp.slice`), else by the QP.  Same inputs either way.
    cache_size:
        First steps (no candidate) remembered by their exact inputs ``(x, o, k)``; 0 turns the
        cache off.  With a fixed initial state every episode after the first starts from it.
    """

    def __init__(
        self,
        scenario: Scenario | str = "paper",
        policy: Policy = "disturbance",
        solver: str = "PIQP",
        method: Method = "rowgen",
        objective: Literal["mpc", "filter"] = "mpc",
        check_candidate: bool = True,
        feedback: bool = True,
        first_step_retries: int = 5,
        slice_filter: bool = True,
        cache_size: int = 64,
        **kwargs: Any,
    ) -> None:
        if isinstance(cache_size, bool) or not isinstance(cache_size, int) or cache_size < 0:
            raise ValidationError("cache_size", "an integer >= 0", cache_size)
        self.first_step_retries = int(first_step_retries)
        self.cache_size = cache_size
        self._cache: dict[Hashable, Any] = {}
        self._seen: dict[Hashable, None] = {}
        #: How the last step was answered: "slice", "cached_interval", "rowgen", "unconstrained", ... or
        #: the failed solve's status.
        self.last_method = ""
        self.dfmpc = kwargs.pop("dfmpc", None) or DFMPC(
            scenario, policy=policy, solver=solver, method=method, feedback=feedback, **kwargs
        )
        if objective not in ("mpc", "filter"):
            raise ValidationError("objective", "one of ['mpc', 'filter']", objective)
        self.objective = objective
        self.scenario = self.dfmpc.scenario
        self.structure = self.dfmpc.structure
        self.check_candidate = check_candidate
        self._slice = None
        if (
            slice_filter
            and objective == "filter"
            and self.structure.m == 1
            and check_candidate
            and self.dfmpc.method == "rowgen"
        ):
            self._slice = CandidateSlice(self.structure, self.dfmpc.settings.backoff)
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
        a = None
        if self.objective == "filter":
            if proposal is None:
                raise ValidationError("proposal", "the proposed input for the safety filter", None)
            a = np.atleast_1d(np.asarray(proposal, float))
            if a.shape != (st.m,) or not np.all(np.isfinite(a)):
                raise ValidationError("proposal", f"a finite input of shape ({st.m},)", a)
        candidate = self._candidate(o, k)
        hints = self._check(candidate, x, o, k)
        sol = self._fast(a, candidate, hints, x, o, k)
        retries = 0
        if sol is not None and sol.status == "empty_admissible_set":
            # the candidate's rows held vacuously over an empty W_k (no LP ran to notice)
            log.warning("k=%d: the admissible set W_k is empty: the humans left the prediction sets", k)
            hints = _Hints(checked=True, feasible=False, violation=float("inf"))
            sol = None
        if sol is None:
            sol = self._solve(a, hints, x, o, k)
            while (
                not sol.feasible and candidate is None and sol.status in RETRYABLE and retries < self.first_step_retries
            ):
                # no certified fallback exists yet (first step of an episode): try the solve again
                retries += 1
                log.warning(
                    "k=%d: solver status %s and no candidate yet: retrying the solve (%d/%d)",
                    k,
                    sol.status,
                    retries,
                    self.first_step_retries,
                )
                sol = self._solve(a, hints, x, o, k)
            if sol.feasible and candidate is None:
                self._remember(x, o, k, a, sol)
        self.last_method = str(sol.info.get("method", sol.status)) if sol.feasible else sol.status
        if sol.feasible:
            assert sol.mu is not None and sol.M is not None
            self._plan = (np.array(sol.mu), np.array(sol.M), x, o, k)
            u = np.array(sol.u0)
            fallback, kind = False, ""
        elif self._assumption_failed(sol, hints):
            # the humans left the prediction sets and no certified plan exists: neither the shifted
            # candidate (its guarantee assumed them inside) nor the emergency input means anything
            # now; brake to standstill, or keep the largest margin in a moving frame
            # (settings.recovery == "resolve", docs/assumptions.md)
            u = stop_input(self.scenario, x, o)
            self._plan = None
            fallback, kind = True, "stop"
            log.warning("k=%d: solver status %s after an assumption failure: minimal-risk input %s", k, sol.status, u)
        elif candidate is not None:
            mu_c, M_c = candidate
            self._plan = (mu_c, M_c, x, o, k)
            u = mu_c[: st.m].copy()
            fallback, kind = True, "candidate"
            log.info("k=%d: solver status %s; applying the shifted candidate", k, sol.status)
            # with recovery, also keep the ego's own speed rows (no braking into reverse)
            u_in = project_onto_input_set(self.scenario, u, x if self.dfmpc.settings.recovery == "resolve" else None)
            if np.max(np.abs(u_in - u)) > 1e-9:
                # only when an assumption failed (a certified candidate keeps U and the speed rows):
                # its gains react to inputs outside V and can ask for any input, or brake the ego into
                # reverse; apply the closest input in U that keeps the ego's own speed rows
                log.warning("k=%d: the candidate's input %s leaves U or the speed rows; applying %s", k, u, u_in)
                u, kind = u_in, "candidate-projected"
        else:
            u = emergency_input(self.scenario)
            self._plan = None
            fallback, kind = True, "emergency"
            log.warning("k=%d: solver status %s and no candidate: applying the emergency input %s", k, sol.status, u)
        return StepResult(
            u=u,
            status=sol.status,
            fallback=fallback,
            candidate_feasible=hints.feasible,
            solution=sol,
            fallback_kind=kind,
            candidate_checked=hints.checked,
            candidate_violation=hints.violation,
            solve_time=time.perf_counter() - t0,
            k=k,
            info={"retries": retries} if retries else {},
        )

    def _assumption_failed(self, sol: Solution, hints: _Hints) -> bool:
        """Did this step find the standing assumption broken (only with ``recovery == "resolve"``)?"""
        if self.dfmpc.settings.recovery != "resolve":
            return False
        if sol.status in ("empty_admissible_set", "invalid_state") or sol.info.get("recovery"):
            return True
        return bool(hints.checked and not hints.feasible and hints.violation > ASSUMPTION_EVIDENCE)

    def _check(self, candidate: tuple[np.ndarray, np.ndarray] | None, x: np.ndarray, o: np.ndarray, k: int) -> _Hints:
        """Check the shifted candidate over ``W_k`` (Proposition 2) and collect its warm-start hints."""
        hints = _Hints()
        if candidate is None or not self.check_candidate:
            return hints
        st = self.structure
        hints.W = W = self.dfmpc.admissible_set(k, o)
        labels = self.dfmpc.ocp.labels(k)
        chk = check_candidate(st, candidate[0], candidate[1], x, o, W, oracle=self.dfmpc.ocp.oracle, labels=labels)
        if np.any(np.isposinf(chk.margins)):
            # an LP over W_k was infeasible: W_k is empty, so no environment trajectory is admissible
            # from o(k) - the humans left the prediction sets.  The rows then hold vacuously; do not
            # build on them (the solve reports "empty_admissible_set" and the candidate is applied).
            log.warning("k=%d: the admissible set W_k is empty: the humans left the prediction sets", k)
            hints.W = None
            hints.checked, hints.feasible, hints.violation = True, False, float("inf")
            return hints
        hints.check = chk
        hints.feasible, hints.checked, hints.violation = chk.feasible, True, chk.max_violation
        near = np.flatnonzero(chk.margins <= self.dfmpc.settings.candidate_band)
        hints.extra = {labels[j] for j in near if st.robust[j]}
        hints.points = {labels[j]: w for j, w in chk.points.items()}
        hints.anchor = st.join(*candidate)
        if chk.feasible:
            hints.anchor_margins = chk.margins  # certified lower bounds (every row was certified)
        else:
            log.warning(
                "k=%d: the shifted candidate is infeasible (worst row %.3g): an assumption is violated",
                k,
                chk.max_violation,
            )
        return hints

    def _fast(
        self,
        a: np.ndarray | None,
        candidate: tuple[np.ndarray, np.ndarray] | None,
        hints: _Hints,
        x: np.ndarray,
        o: np.ndarray,
        k: int,
    ) -> Solution | None:
        """An exact answer without a QP, or ``None``: a repeated first step (the exact-input cache) or,
        for the filter, the candidate's slice (:mod:`dfmpc.ocp.slice`)."""
        t0 = time.perf_counter()
        if candidate is None:
            return self._recall(x, o, k, a)
        if a is None or self._slice is None or hints.anchor_margins is None or hints.check is None:
            return None
        if self.dfmpc.faults():  # the fault injector covers this path too (tests of the fallback)
            return Solution.failure("injected_fault", self.structure.m, time.perf_counter() - t0, k, self.dfmpc.policy)
        mu_c, M_c = candidate
        return self._on_slice(a, mu_c, M_c, hints.check, hints.W, x, o, k, t0, prove=True)

    def _on_slice(
        self,
        a: np.ndarray,
        mu_c: np.ndarray,
        M_c: np.ndarray,
        chk: CandidateCheck,
        W: Any,
        x: np.ndarray,
        o: np.ndarray,
        k: int,
        t0: float,
        prove: bool,
    ) -> Solution | None:
        """The filter's answer on the slice of the certified policy ``(mu_c, M_c)`` (see
        :meth:`~dfmpc.ocp.slice.CandidateSlice.filter`), as a :class:`Solution`."""
        assert self._slice is not None and chk.exact is not None
        st = self.structure
        rows: list[tuple[np.ndarray, np.ndarray]] = []

        def exact_row(j: int) -> tuple[float, np.ndarray] | None:
            if not rows:
                rows.append(st.rows_at(st.join(mu_c, M_c), x, o))
            A, b = rows[0]
            status, value, w = W.support(A[j])
            return None if status != "optimal" or w is None else (float(b[j] - value), w)

        res = self._slice.filter(
            float(a[0]), mu_c, M_c, chk.margins.copy(), chk.exact.copy(), dict(chk.points), exact_row, prove=prove
        )
        if res is None:
            return None
        info: dict[str, Any] = {
            "method": "slice",
            "filter": res.kind,
            "lp_calls": res.lp_calls,
            "rounds": 0,
            "qp_iterations": 0,
            "qp_time": 0.0,
            "min_margin": res.min_margin,
            **res.info,
        }
        return self.dfmpc.wrap(st.join(res.mu, M_c), x, o, k, W, info, time.perf_counter() - t0)

    def _polish(self, sol: Solution, a: np.ndarray, x: np.ndarray, o: np.ndarray, k: int) -> Solution:
        """Push a projected QP answer to the end of the safe interval along its own slice.

        The filter QP's ``(u_0 - a)^2`` is flat near its optimum, so its ``u_0`` can stop short of the
        end point by about the square root of the solver's tolerance.  The slice through the QP's
        (certified) policy reaches the end for the QP's gains exactly, and the KKT test says whether
        those gains are optimal; either way the result is a certified policy at least as close to
        ``a`` as the QP's.
        """
        if self._slice is None or sol.mu is None or sol.M is None:
            return sol
        t0 = time.perf_counter()
        W = self.dfmpc.admissible_set(k, o)
        chk = check_candidate(
            self.structure, sol.mu, sol.M, x, o, W, oracle=self.dfmpc.ocp.oracle, labels=self.dfmpc.ocp.labels(k)
        )
        if not chk.feasible:
            return sol
        out = self._on_slice(a, np.asarray(sol.mu), np.asarray(sol.M), chk, W, x, o, k, t0, prove=False)
        if out is None or abs(float(out.u0[0]) - float(a[0])) > abs(float(sol.u0[0]) - float(a[0])):
            return sol
        info = {
            **sol.info,
            "filter": out.info["filter"],
            "polished": True,
            "kkt_residual": out.info.get("kkt_residual"),
            "proved": out.info.get("proved", True),
        }
        return Solution(**{**out.__dict__, "solve_time": sol.solve_time + out.solve_time, "info": info})

    def _solve(self, a: np.ndarray | None, hints: _Hints, x: np.ndarray, o: np.ndarray, k: int) -> Solution:
        """The exact QP path (row generation): the OCP, or the filter's projection of ``a``."""
        kw: dict[str, Any] = {"extra_rows": hints.extra, "points": hints.points, "anchor": hints.anchor}
        if a is None:
            return self.dfmpc.solve(x, o, k, anchor_margins=hints.anchor_margins, **kw)
        # the predictive safety filter  min ||u_0 - a||^2 + eps ||rest - candidate||^2  over Pi_k.
        # A row that limits u_0 gives (essentially) the projection of a; a safe a comes back moved by
        # the regularizer's pull only (about eps), so a close answer is checked exactly: is there a
        # policy in Pi_k that starts with a?  First the filtered policy with u_0 := a (certified by
        # the LP oracle: no QP), else a QP with u_0 pinned to a.
        if self._slice is not None and hints.anchor_margins is not None and hints.anchor is not None:
            return self._solve_end(a, hints, x, o, k, kw)
        sol = self.dfmpc.solve(x, o, k, objective="filter", proposal=a, anchor_margins=hints.anchor_margins, **kw)
        if sol.info.get("method") == "unconstrained" or not sol.feasible:
            return sol
        if np.max(np.abs(np.asarray(sol.u0) - a)) > PASS_BAND * max(1.0, float(np.max(np.abs(a)))):
            return self._polish(sol, a, x, o, k)
        passed = self._pass_through(sol, a, x, o, k)
        if passed is not None:
            return passed
        pinned = self.dfmpc.solve(x, o, k, objective="filter", proposal=a, fixed_u0=a, **kw)
        if pinned.feasible:
            return Solution(
                **{
                    **pinned.__dict__,
                    "solve_time": pinned.solve_time + sol.solve_time,
                    "info": {**pinned.info, "filter": "passed"},
                }
            )
        return self._polish(sol, a, x, o, k)

    def _solve_end(
        self, a: np.ndarray, hints: _Hints, x: np.ndarray, o: np.ndarray, k: int, kw: dict[str, Any]
    ) -> Solution:
        """The filter by the QP when the slice could not prove its answer (a single input, a checked
        candidate): the end ``e`` of the safe interval on the proposal's side is the filter's answer
        for a proposal far beyond ``U`` on that side (where ``(u_0 - a')^2`` is steep, so the QP's
        ``u_0`` is accurate), then polished along its slice.  A proposal between the candidate's
        ``u_0`` and ``e`` is safe: it starts the policy on the segment between the two certified
        policies (``Pi_k`` is convex).  Otherwise ``e`` is the projection."""
        st = self.structure
        assert hints.anchor is not None
        box = self.scenario.U.bounding_box()
        c0 = float(hints.anchor[0])
        up = float(a[0]) > c0
        far = np.array([float(box[1][0]) + 1.0 if up else float(box[0][0]) - 1.0])
        end = self.dfmpc.solve(x, o, k, objective="filter", proposal=far, anchor_margins=hints.anchor_margins, **kw)
        if not end.feasible:
            return end
        end = self._polish(end, far, x, o, k)
        assert end.mu is not None and end.M is not None
        e = float(end.u0[0])
        if (float(a[0]) - e) * (1.0 if up else -1.0) > 0 or e == c0:
            return Solution(**{**end.__dict__, "info": {**end.info, "filter": "projected"}})
        t = (float(a[0]) - c0) / (e - c0)
        theta = (1 - t) * hints.anchor + t * st.join(end.mu, end.M)
        theta[0] = float(a[0])
        W = hints.W if hints.W is not None else self.dfmpc.admissible_set(k, o)
        info = {**end.info, "filter": "passed", "pass_check": "segment"}
        return self.dfmpc.wrap(theta, x, o, k, W, info, end.solve_time)

    # ------------------------------------------------------------------ exact-input cache
    def _key(self, x: np.ndarray, o: np.ndarray, k: int) -> Hashable:
        return (k, x.tobytes(), o.tobytes())

    def _remember(self, x: np.ndarray, o: np.ndarray, k: int, a: np.ndarray | None, sol: Solution) -> None:
        """Cache a first step (no candidate) by its exact inputs.

        The MPC's solution is a function of ``(x, o, k)``.  For the filter, a state seen for the second
        time gets its exact safe interval: the filter solved for proposals beyond either end of ``U``
        gives the end points ``lo``, ``hi`` with policies ``theta_lo``, ``theta_hi`` in ``Pi_k``, and
        every ``u in [lo, hi]`` starts the policy on the segment between them (``Pi_k`` is convex).
        """
        if self.cache_size <= 0:
            return
        key = self._key(x, o, k)
        cache = self._cache
        if a is None:
            cache[key] = sol
        elif self.structure.m == 1 and key in self._seen and key not in cache:
            ends = []
            box = self.scenario.U.bounding_box()
            for far in (float(box[0][0]) - 1.0, float(box[1][0]) + 1.0):
                end = self._solve(np.array([far]), _Hints(), x, o, k)
                if not end.feasible:
                    return
                ends.append(end)
            cache[key] = (ends[0], ends[1])
        else:
            self._seen[key] = None
            while len(self._seen) > self.cache_size:
                self._seen.pop(next(iter(self._seen)))
        while len(cache) > self.cache_size:
            cache.pop(next(iter(cache)))

    def _recall(self, x: np.ndarray, o: np.ndarray, k: int, a: np.ndarray | None) -> Solution | None:
        hit = self._cache.get(self._key(x, o, k)) if self.cache_size > 0 else None
        if hit is None or isinstance(hit, Solution) != (a is None):
            return None
        t0 = time.perf_counter()
        if self.dfmpc.faults():  # a cached answer counts as a solve for the fault injector too
            return Solution.failure("injected_fault", self.structure.m, 0.0, k, self.dfmpc.policy)
        if isinstance(hit, Solution):
            return hit
        assert a is not None  # an interval is cached for the filter only
        lo, hi = hit
        u_lo, u_hi = float(lo.u0[0]), float(hi.u0[0])
        u = min(max(float(a[0]), u_lo), u_hi)
        t = 0.0 if u_hi <= u_lo else (u - u_lo) / (u_hi - u_lo)
        st = self.structure
        theta = (1 - t) * st.join(lo.mu, lo.M) + t * st.join(hi.mu, hi.M)
        theta[0] = u
        kind = "passed" if u == float(a[0]) else "projected"
        W = self.dfmpc.admissible_set(k, o)
        info = {
            "method": "cached_interval",
            "filter": kind,
            "lp_calls": 0,
            "rounds": 0,
            "qp_iterations": 0,
            "qp_time": 0.0,
        }
        return self.dfmpc.wrap(theta, x, o, k, W, info, time.perf_counter() - t0)

    def _pass_through(self, sol: Solution, a: np.ndarray, x: np.ndarray, o: np.ndarray, k: int) -> Solution | None:
        """The filtered policy with its first input replaced by the proposal ``a``, if it is in ``Pi_k``."""
        assert sol.mu is not None and sol.M is not None and sol.w_hat is not None
        t0 = time.perf_counter()
        mu = np.array(sol.mu, float)
        mu[: self.structure.m] = a
        if not self.dfmpc.certify(mu, sol.M, x, o, k):
            return None
        theta = self.structure.join(mu, sol.M)
        info = {**sol.info, "filter": "passed", "pass_check": "certified"}
        W = self.dfmpc.admissible_set(k, o)
        return self.dfmpc.wrap(theta, x, o, k, W, info, sol.solve_time + time.perf_counter() - t0)

    def episode_state(self) -> Any:
        """The state the next step builds on (the last plan); see :meth:`restore`."""
        return self._plan

    def restore(self, state: Any) -> None:
        """Go back to an :meth:`episode_state` (e.g. to ask several questions at one step)."""
        self._plan = state

    @property
    def plan(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The current plan ``(mu, M)`` (the last solution or the candidate applied instead)."""
        return None if self._plan is None else (self._plan[0], self._plan[1])
