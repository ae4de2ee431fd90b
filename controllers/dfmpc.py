"""DFMPC: the paper's controller (eq. OCP) as a stateless solver and as a closed-loop controller.

:class:`DFMPC` solves the OCP at ``(x(k), o(k), k)`` and returns a :class:`~dfmpc.ocp.solution.Solution`.
:class:`DFMPCController` runs the receding-horizon loop: every step it builds the candidate of
Proposition 2 from the previous plan, checks it independently over ``W_k``, solves, and falls
back on the candidate when the solve fails.

The predictive safety filter ``min ||u_0 - a||^2 + eps J`` over the same policy set ``Pi_k`` is
:class:`~dfmpc.controllers.filter.SafetyFilter`: it shares the loop
(:class:`~dfmpc.controllers.receding.RecedingHorizon`) and the solver, not the answer.
"""

from __future__ import annotations

import copy
import dataclasses
import logging
import time
from collections.abc import Hashable
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from ..core.errors import EmptySetError, ValidationError
from ..core.prediction import AdmissibleSet
from ..core.scenario import Scenario, load_scenario
from ..ocp.rowgen import RowGenerationOCP, RowGenSettings
from ..ocp.solution import Solution
from ..ocp.structure import OCPStructure, state_feedback_from_disturbance
from ..ocp.warmstart import COLD, WarmStart
from .base import validate_measurement
from .plan import CachedStep, ExactInputCache, StepContext
from .receding import CandidateStep, RecedingHorizon
from .settings import ControllerSettings

log = logging.getLogger("dfmpc.controllers")

Policy = Literal["state", "disturbance"]
Method = Literal["rowgen", "dualized"]
POLICIES = ("state", "disturbance")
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


@dataclass(frozen=True)
class DFMPCConfig:
    """Every setting of :class:`DFMPC`, in one object (validated on creation).

    Attributes
    ----------
    policy:
        ``"disturbance"`` (``u = mu + M v``, default) or ``"state"`` (``u = c + K o``).  They give the
        same optimum (Remark in section 2.2); the solver works in the disturbance form and the
        ``"state"`` solution also carries ``(c, K)``.
    solver:
        QP solver for the master problems: ``"PIQP"`` with Clarabel as fallback, or any cvxpy QP
        solver name.  ``None`` (default): the one of ``rowgen.qp`` (PIQP unless set there); given both
        ways, they must agree.
    method:
        ``"rowgen"`` (exact row generation, fast; default) or ``"dualized"`` (the straightforward
        cvxpy formulation with every row dualized; slow, the reference).
    feedback:
        ``False`` gives the open-loop robust MPC (``K = 0``).
    rowgen:
        The row-generation solver's :class:`~dfmpc.ocp.rowgen.RowGenSettings` (copied; ``None``: the
        defaults).
    control:
        :class:`~dfmpc.controllers.settings.ControllerSettings`: the recovery when the humans leave
        the prediction sets, the candidate band and the shortcut before the QP.
    fault_rate, fault_seed, fault_after:
        Fault injection for tests (see :class:`FaultInjector`).
    strict:
        Check the paper's assumptions first and raise :class:`~dfmpc.core.errors.AssumptionError`
        naming the first one that fails (``dfmpc check`` prints the full report).
    """

    policy: Policy = "disturbance"
    solver: str | None = None
    method: Method = "rowgen"
    feedback: bool = True
    rowgen: RowGenSettings | None = None
    control: ControllerSettings = field(default_factory=ControllerSettings)
    fault_rate: float = 0.0
    fault_seed: int | None = None
    fault_after: int = 0
    strict: bool = False

    def __post_init__(self) -> None:
        if self.policy not in POLICIES:
            raise ValidationError("policy", f"one of {list(POLICIES)}", self.policy)
        if self.method not in METHODS:
            raise ValidationError("method", f"one of {list(METHODS)}", self.method)
        if self.rowgen is not None and not isinstance(self.rowgen, RowGenSettings):
            raise ValidationError("rowgen", "a RowGenSettings (or None)", type(self.rowgen).__name__)
        own = (self.rowgen or RowGenSettings()).qp.solver
        solver = self.solver if self.solver is not None else own
        if not isinstance(solver, str) or solver.upper() not in SOLVERS:
            raise ValidationError("solver", f"one of {list(SOLVERS)}", solver)
        if self.solver is not None and self.rowgen is not None and own.upper() != self.solver.upper():
            raise ValidationError("solver", f"the solver of rowgen.qp ({own!r}), or leave one of them unset", solver)
        if not isinstance(self.control, ControllerSettings):
            raise ValidationError("control", "a ControllerSettings", type(self.control).__name__)

    @property
    def qp_solver(self) -> str:
        """The QP solver the masters use (upper case)."""
        return (self.solver if self.solver is not None else (self.rowgen or RowGenSettings()).qp.solver).upper()


class DFMPC:
    """The DFMPC optimal control problem, eq. (OCP).

    Parameters
    ----------
    scenario:
        A :class:`~dfmpc.core.scenario.Scenario` or a built-in scenario name (``"paper"``).
    config:
        A :class:`DFMPCConfig` (default: its defaults).
    **fields:
        Fields of :class:`DFMPCConfig` that replace the config's (``DFMPC(s, solver="CLARABEL")``);
        an unknown name is an error.
    """

    def __init__(self, scenario: Scenario | str = "paper", config: DFMPCConfig | None = None, **fields: Any) -> None:
        if isinstance(scenario, str):
            scenario = load_scenario(scenario)
        if not isinstance(scenario, Scenario):
            raise ValidationError("scenario", "a Scenario or a built-in scenario name", scenario)
        if config is not None and not isinstance(config, DFMPCConfig):
            raise ValidationError("config", "a DFMPCConfig (or None)", type(config).__name__)
        known = {f.name for f in dataclasses.fields(DFMPCConfig)}
        unknown = sorted(set(fields) - known)
        if unknown:
            raise ValidationError(unknown[0], f"a field of DFMPCConfig ({', '.join(sorted(known))})", unknown[0])
        config = dataclasses.replace(config or DFMPCConfig(), **{k: v for k, v in fields.items() if v is not None})
        if config.policy == "state" and np.linalg.matrix_rank(scenario.S) < scenario.S.shape[1]:
            raise ValidationError(
                "policy",
                "'disturbance' when S has no full column rank",
                config.policy,
                "the state-feedback form cannot express every disturbance feedback then",
            )
        if config.strict:
            from ..core.checks import require_assumptions

            require_assumptions(scenario)
        self.scenario = scenario
        self.config = config
        self.policy, self.method, self.feedback = config.policy, config.method, config.feedback
        self.solver = config.qp_solver
        # a copy: the caller's settings (and a solver shared through them) stay untouched
        settings = copy.deepcopy(config.rowgen) if config.rowgen is not None else RowGenSettings()
        fallbacks = tuple(s for s in ("CLARABEL",) if s != self.solver)
        settings.qp = dataclasses.replace(settings.qp, solver=self.solver, fallbacks=fallbacks)
        #: the row-generation solver's settings (a copy of ``config.rowgen``, with the config's solver)
        self.settings = settings
        self.control = config.control
        self.ocp = RowGenerationOCP(scenario, feedback=config.feedback, settings=settings)
        self.structure: OCPStructure = self.ocp.structure
        self._reference = None
        if config.method == "dualized":
            from ..ocp.dualized import DualizedOCP

            self._reference = DualizedOCP(scenario, policy=self.policy, feedback=self.feedback, solver=self.solver)
        self.faults = FaultInjector(config.fault_rate, config.fault_seed, config.fault_after)
        self._widened: tuple[int, bytes, AdmissibleSet] | None = None

    @property
    def N(self) -> int:
        return self.structure.N

    def reset(self, seed: int | None = None) -> None:
        """Forget the warm-start working set of the previous step (certificate cache is kept)."""
        self.ocp.reset_warm_start()

    def forget(self) -> None:
        """Forget every warm start and certificate: the next solve runs as in a new process."""
        self.ocp.forget()
        self._widened = None

    def forget_widened(self) -> None:
        """Forget the widened ``W_k`` of the last recovery (its HiGHS model keeps a basis)."""
        self._widened = None

    def solve(
        self,
        x: Any,
        o: Any,
        k: int = 0,
        objective: Literal["mpc", "filter"] = "mpc",
        proposal: Any = None,
        warm: WarmStart = COLD,
        fixed_u0: Any = None,
        previous_input: Any = None,
    ) -> Solution:
        """Solve the OCP at ``(x(k), o(k), k)``.  Failures are statuses, never exceptions.

        ``warm`` holds what the step's candidate check found (:class:`~dfmpc.ocp.warmstart.WarmStart`);
        it changes the work done, never the result.  With a certified anchor and its margins, the
        unconstrained optimum is tried first (see :func:`unconstrained_optimum`).  ``previous_input``
        is ``u_(k-1)`` of a cost with an input-rate term (``cost.R_rate``; ``None``: 0, as at an
        episode's start); without one it changes nothing.
        """
        x, o, k = validate_measurement(self.scenario, x, o, k)
        if self.structure.rate is not None:
            self._set_previous_input(previous_input)
        t0 = time.perf_counter()
        if self.faults():
            return self._failure("injected_fault", k, t0)
        recovery: dict[str, Any] = {}
        failed = self._check_state(x, o, k, recovery, t0)
        if failed is not None:
            return failed
        found = self._nominal(k, o, recovery, t0)
        if isinstance(found, Solution):
            return found
        W, w_hat = found
        if recovery:
            # the candidate's margins were certified over another set
            warm = dataclasses.replace(warm, margins=None)
        if (
            warm.anchor is not None
            and warm.margins is not None
            and fixed_u0 is None
            and self._reference is None
            and self.control.unconstrained_shortcut
            and (proposal is not None or objective != "filter")
        ):
            shortcut = unconstrained_optimum(self, x, o, k, w_hat, objective, proposal, warm.anchor, warm.margins, t0)
            if shortcut is not None:
                return shortcut
        if self._reference is not None and objective == "mpc":
            out = self._solve_reference(x, o, k, W, w_hat, t0)
        else:
            out = self._solve_rowgen(x, o, k, W, w_hat, objective, proposal, warm, fixed_u0, recovery, t0)
        if isinstance(out, Solution):
            return out
        theta, objective_value, info = out
        sol = policy_solution(self, theta, x, o, k, w_hat, objective_value, time.perf_counter() - t0, info)
        if recovery:
            # certified, but for the recovery's problem (from an invalid x(k), or over a widened
            # W_k), not for the paper's OCP: a status of its own
            return dataclasses.replace(sol, status="recovered", info={**sol.info, "recovery": recovery})
        return sol

    def _set_previous_input(self, previous_input: Any) -> None:
        """``u_(-1)`` of the rate term, for both formulations (``None``: 0)."""
        u_prev = np.zeros(self.scenario.m) if previous_input is None else np.asarray(previous_input, float)
        if u_prev.shape != (self.scenario.m,) or not np.all(np.isfinite(u_prev)):
            raise ValidationError("previous_input", f"a finite vector of {self.scenario.m} inputs", previous_input)
        self.structure.previous_input = u_prev
        if self._reference is not None:
            self._reference.structure.previous_input = u_prev

    def _failure(self, status: str, k: int, t0: float, **info: Any) -> Solution:
        return Solution.failure(status, self.scenario.m, time.perf_counter() - t0, k, self.policy, **info)

    def _check_state(
        self, x: np.ndarray, o: np.ndarray, k: int, recovery: dict[str, Any], t0: float
    ) -> Solution | None:
        """``invalid_state`` when ``x(k)`` breaks its own rows (or, with recovery, a note in ``recovery``)."""
        sc = self.scenario
        margins = sc.g - sc.F @ x - sc.G @ o
        if np.min(margins) >= -self.settings.tol:
            return None
        row, by = int(np.argmin(margins)), float(-np.min(margins))
        if self.control.recovery != "resolve":
            return self._failure("invalid_state", k, t0, reason=f"x(k) violates constraint row {row} by {by:.3g}")
        # the OCP constrains steps 1..N only: solve from the measured state anyway
        recovery["invalid_state"] = by
        log.warning("k=%d: x(k) violates constraint row %d by %.3g; solving from it (recovery)", k, row, by)
        return None

    def _nominal(
        self, k: int, o: np.ndarray, recovery: dict[str, Any], t0: float
    ) -> tuple[AdmissibleSet, np.ndarray] | Solution:
        """``(W_k, the nominal environment inputs)``; with recovery, ``W_k`` widened when it is empty."""
        sc = self.scenario
        W = self.admissible_set(k, o)
        try:
            return W, sc.nominal_chooser(W)
        except EmptySetError:
            if self.control.recovery != "resolve":
                return self._failure(
                    "empty_admissible_set", k, t0, reason="no admissible environment trajectory from o(k)"
                )
        W, widened = self._widen(W, k, o)
        recovery.update(widened)
        log.warning(
            "k=%d: W_k is empty (the humans left the prediction sets); solving on W_k widened by %.3g in %d rows "
            "(recovery)",
            k,
            recovery["widened"],
            recovery["widened_rows"],
        )
        try:
            return W, sc.nominal_chooser(W)
        except EmptySetError:
            return self._failure("empty_admissible_set", k, t0, **recovery)

    def _solve_reference(
        self, x: np.ndarray, o: np.ndarray, k: int, W: AdmissibleSet, w_hat: np.ndarray, t0: float
    ) -> tuple[np.ndarray, float, dict[str, Any]] | Solution:
        """The straightforward formulation (every row dualized), its rows then certified by LPs."""
        assert self._reference is not None
        # the rows backed off as in row generation, so that the row check below confirms them
        out = self._reference.solve(x, o, k, w_hat=w_hat, margin=self.settings.backoff)
        if out["status"] not in ("optimal", "optimal_inaccurate"):
            return self._failure(out["status"], k, t0)
        # numerical honesty: the independent LP check must confirm the robust rows
        ok, max_violation = self._row_check(out["theta"], x, o, W, None)
        if not ok:
            return self._failure("numerical_check_failed", k, t0, max_violation=max_violation)
        return out["theta"], out["objective"], {"method": "dualized", "iterations": out["iterations"]}

    def _solve_rowgen(
        self,
        x: np.ndarray,
        o: np.ndarray,
        k: int,
        W: AdmissibleSet,
        w_hat: np.ndarray,
        objective: Literal["mpc", "filter"],
        proposal: Any,
        warm: WarmStart,
        fixed_u0: Any,
        recovery: dict[str, Any],
        t0: float,
    ) -> tuple[np.ndarray, float, dict[str, Any]] | Solution:
        """The row generation's answer (:mod:`dfmpc.ocp.rowgen`)."""
        res = self.ocp.solve(
            x, o, k, objective=objective, proposal=proposal, warm=warm, W=W, w_hat=w_hat, fixed_u0=fixed_u0
        )
        info = dict(res.info)
        info["method"] = "rowgen"
        if recovery:
            info["recovery"] = recovery
        if res.status != "optimal" or res.theta is None:
            return Solution.failure(res.status, self.scenario.m, time.perf_counter() - t0, k, self.policy, info=info)
        return res.theta, res.objective, info

    def admissible_set(self, k: int, o: np.ndarray) -> AdmissibleSet:
        """``W_k`` at ``o(k)``, or its least widening when a solve at this ``(k, o)`` found it empty
        (``control.recovery == "resolve"``): every check of the step then uses the same set."""
        o = np.asarray(o, float)
        hit = self._widened
        if hit is not None and hit[0] == k and hit[1] == o.tobytes():
            return hit[2]
        return self.scenario.admissible.build(k, o)

    def _widen(self, W: AdmissibleSet, k: int, o: np.ndarray) -> tuple[AdmissibleSet, dict[str, Any]]:
        slack = W.least_widening(self.control.widen_margin)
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
        sol = policy_solution(self, theta, x, o, k, w_hat, self.structure.cost_value(theta, H, f, c0), elapsed, info)
        hit = self._widened
        if hit is not None and W is hit[2]:  # certified over the recovery's widened W_k
            return dataclasses.replace(sol, status="recovered")
        return sol


def unconstrained_optimum(
    dfmpc: DFMPC,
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
    st = dfmpc.structure
    n_mu = st.n_mu
    anchor = np.asarray(anchor, float)
    H, f, c0 = st.cost(x, w_hat)
    if objective == "filter":
        mu = anchor[:n_mu].copy()
        mu[: st.m] = np.atleast_1d(np.asarray(proposal, float))
    else:
        mu = np.linalg.solve(H[:n_mu, :n_mu], -(f[:n_mu] + H[:n_mu, n_mu:] @ anchor[n_mu:]))
    margins = np.asarray(anchor_margins, float) - st.Gam @ (mu - anchor[:n_mu])
    if not np.all(np.isfinite(margins)) or np.min(margins) < dfmpc.settings.backoff:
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
    return policy_solution(dfmpc, theta, x, o, k, w_hat, st.cost_value(theta, H, f, c0), time.perf_counter() - t0, info)


def policy_solution(
    dfmpc: DFMPC,
    theta: np.ndarray,
    x: np.ndarray,
    o: np.ndarray,
    k: int,
    w_hat: np.ndarray,
    objective_value: float,
    elapsed: float,
    info: dict[str, Any],
) -> Solution:
    st = dfmpc.structure
    mu, M = st.split(theta)
    x_hat, u_hat, o_hat = st.nominal_trajectories(theta, x, o, w_hat)
    c = K = None
    if dfmpc.policy == "state":
        c, K = state_feedback_from_disturbance(st, mu, M)
    return Solution(
        status="optimal",
        feasible=True,
        u0=mu[: st.m].copy(),
        objective=objective_value,
        solve_time=elapsed,
        k=k,
        policy=dfmpc.policy,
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


class DFMPCController(RecedingHorizon):
    """Closed-loop DFMPC with the candidate certificate and fallback of Proposition 2.

    Keyword arguments other than these go to :class:`DFMPC` (``policy``, ``solver``, ``method``,
    ``feedback``, ``settings``, ``control``, the fault injection, ``strict``):

    check_candidate:
        Check the shifted candidate at every step (default ``True``).
    first_step_retries:
        Without a candidate (the first step of an episode) there is no certified fallback, so a
        solver failure (not an infeasible problem) is retried this many times before the
        emergency input is applied.
    cache_size:
        First steps (no candidate) remembered by their exact inputs ``(x, o, k)``; 0 turns the
        cache off.  With a fixed initial state every episode after the first starts from it.
    dfmpc:
        An existing :class:`DFMPC` to run (the other solver parameters are then ignored).
    replayable:
        Forget every warm start at :meth:`reset` (default ``True``), so that an episode replays bit
        for bit (:class:`~dfmpc.controllers.receding.RecedingHorizon`).  The first-step cache stays:
        its solutions are computed right after a reset, and a hit restores the warm state that the
        solve left.

    The safety filter (a proposed input projected onto the safe ones) is
    :class:`~dfmpc.controllers.filter.SafetyFilter`.
    """

    def __init__(
        self,
        scenario: Scenario | str = "paper",
        check_candidate: bool = True,
        first_step_retries: int = 5,
        cache_size: int = 64,
        dfmpc: DFMPC | None = None,
        replayable: bool = True,
        **kwargs: Any,
    ) -> None:
        if "objective" in kwargs:
            raise ValidationError(
                "objective", "no objective (the safety filter is dfmpc.controllers.SafetyFilter)", kwargs["objective"]
            )
        self._cache: ExactInputCache[CachedStep] = ExactInputCache(cache_size)
        solver_ = dfmpc or DFMPC(scenario, **kwargs)
        super().__init__(solver_, check_candidate, first_step_retries, replayable)
        self.cache_size = cache_size
        self.reset()

    def _fast(self, a: np.ndarray | None, step: CandidateStep, ctx: StepContext) -> Solution | None:
        """A first step seen before, from the exact-input cache (the MPC's solution is a function of
        ``(x, o, k)``)."""
        if step.candidate is not None:
            return None
        hit = self._cache.get(ctx.key)
        if hit is None:
            return None
        if self.dfmpc.faults():  # a cached answer counts as a solve for the fault injector too
            return Solution.failure("injected_fault", self.structure.m, 0.0, ctx.k, self.dfmpc.policy)
        if self.replayable:
            # the later steps start from what the solve left, as if it had run again: the solution was
            # computed right after a reset, so both are functions of (x, o, k) alone
            self.dfmpc.ocp.set_warm_state(hit.warm)
        return hit.solutions[0]

    def _solve(self, a: np.ndarray | None, step: CandidateStep, ctx: StepContext) -> Solution:
        return self.dfmpc.solve(ctx.x, ctx.o, ctx.k, warm=step.warm, previous_input=self.last_input)

    def _caches(self) -> dict[str, Any]:
        return {"first_steps": self._cache.items()}

    def _set_caches(self, caches: dict[str, Any]) -> None:
        self._cache.set_items(caches.get("first_steps", {}))

    def _remember(self, ctx: StepContext, a: np.ndarray | None, sol: Solution) -> None:
        if ctx.key not in self._cache:
            self._cache.put(ctx.key, CachedStep((sol,), self.dfmpc.ocp.warm_state()))


def first_step_solve(scenario: Scenario | str = "paper") -> dict[str, Any]:
    """The DFMPC's solve at ``k = 0`` from the scenario's initial state, as plain data
    (``status``, ``feasible``, ``objective``, ``u0``): ``dfmpc check`` and the evaluation's
    pre-flight ask it, since the assumptions can hold while this problem has no solution."""
    sc = load_scenario(scenario) if isinstance(scenario, str) else scenario
    sol = DFMPC(sc).solve(sc.x0, sc.o0, 0)
    return {
        "status": sol.status,
        "feasible": bool(sol.feasible),
        "objective": float(sol.objective) if sol.feasible else None,
        "u0": [float(u) for u in sol.u0] if sol.feasible else None,
    }
