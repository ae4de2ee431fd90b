"""Solving the convex QPs of the OCP: PIQP first, other cvxpy solvers as fallbacks.

The problem form is PIQP's::

    min 1/2 z'Pz + c'z   s.t.   A z = b,   G z <= h,   z_lower <= z <= z_upper.

:func:`solve_qp` calls PIQP directly (sparse backend) because cvxpy's per-solve overhead is a
large share of a small QP; when PIQP fails it retries through cvxpy with the configured fallback
solvers (Clarabel, OSQP, ...).  A failure is a status, never an exception.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
import scipy.sparse as sp

from ..core.errors import ValidationError

log = logging.getLogger("dfmpc.qp")

try:  # PIQP is a hard dependency, but keep the import error readable
    import piqp
except ImportError as exc:  # pragma: no cover
    raise ImportError("dfmpc needs the 'piqp' package (pip install piqp)") from exc


@dataclass
class QPResult:
    status: str  # "optimal", "infeasible", "max_iterations", "solver_error"
    x: np.ndarray | None
    iterations: int = 0
    solver_time: float = 0.0
    solver: str = ""
    attempts: list[str] = field(default_factory=list)
    y: np.ndarray | None = None  # duals of A z = b (PIQP sign convention)
    z: np.ndarray | None = None  # duals of G z <= h (>= 0)

    @property
    def ok(self) -> bool:
        return self.status == "optimal" and self.x is not None


@dataclass
class QPSettings:
    """Solver settings; ``fallbacks`` are cvxpy solver names tried after PIQP."""

    solver: str = "PIQP"
    fallbacks: Sequence[str] = ("CLARABEL",)
    eps_abs: float = 1e-8
    eps_rel: float = 1e-9
    max_iter: int = 300
    #: PIQP's KKT backend (a ``piqp.KKTSolver`` name).  ``sparse_ldlt`` was by far the fastest on the
    #: masters of this OCP (``benchmarks/bench_bound.py --kkt``; the figures are in docs/records.md).
    kkt_solver: str = "sparse_ldlt"
    #: confirm an "infeasible" verdict with an exact HiGHS feasibility LP (and try the fallbacks)
    confirm_infeasible: bool = True
    #: test hook: a callable () -> bool that, when True, makes the next solve fail
    fault: object | None = None

    def __post_init__(self) -> None:
        if self.kkt_solver not in KKT_SOLVERS:
            raise ValidationError("qp.kkt_solver", f"one of {list(KKT_SOLVERS)}", self.kkt_solver)


#: KKT backends of PIQP's sparse solver.
KKT_SOLVERS = tuple(name for name in dir(piqp.KKTSolver) if name.startswith("sparse"))

_PIQP_STATUS = {
    piqp.PIQP_SOLVED: "optimal",
    piqp.PIQP_PRIMAL_INFEASIBLE: "infeasible",
    piqp.PIQP_DUAL_INFEASIBLE: "unbounded",
    piqp.PIQP_MAX_ITER_REACHED: "max_iterations",
    piqp.PIQP_NUMERICS: "solver_error",
    piqp.PIQP_UNSOLVED: "solver_error",
    piqp.PIQP_INVALID_SETTINGS: "solver_error",
}


def _piqp(P, c, A, b, G, h, lo, hi, settings: QPSettings) -> QPResult:  # type: ignore[no-untyped-def]
    solver = piqp.SparseSolver()
    s = solver.settings
    s.eps_abs = settings.eps_abs
    s.eps_rel = settings.eps_rel
    s.max_iter = settings.max_iter
    s.compute_timings = True
    s.kkt_solver = getattr(piqp.KKTSolver, settings.kkt_solver)
    solver.setup(
        sp.csc_matrix(P),
        np.asarray(c, float),
        None if A is None else sp.csc_matrix(A),
        None if b is None else np.asarray(b, float),
        None if G is None else sp.csc_matrix(G),
        None,
        None if h is None else np.asarray(h, float),
        None if lo is None else np.asarray(lo, float),
        None if hi is None else np.asarray(hi, float),
    )
    status = _PIQP_STATUS.get(solver.solve(), "solver_error")
    info = solver.result.info
    ok = status == "optimal"
    x = np.asarray(solver.result.x) if ok else None
    y = np.asarray(solver.result.y) if ok and A is not None else None
    z = np.asarray(solver.result.z_u) if ok and G is not None else None
    return QPResult(status, x, int(info.iter), float(info.run_time), "PIQP", y=y, z=z)


def _cvxpy(P, c, A, b, G, h, lo, hi, name: str) -> QPResult:  # type: ignore[no-untyped-def]
    import cvxpy as cp

    n = len(c)
    z = cp.Variable(n)
    P = sp.csc_matrix(P)
    P = 0.5 * (P + P.T)
    cons = []
    if A is not None and A.shape[0]:
        cons.append(sp.csc_matrix(A) @ z == b)
    if G is not None and G.shape[0]:
        cons.append(sp.csc_matrix(G) @ z <= h)
    if lo is not None:
        idx = np.flatnonzero(np.isfinite(lo))
        if idx.size:
            cons.append(z[idx] >= np.asarray(lo)[idx])
    if hi is not None:
        idx = np.flatnonzero(np.isfinite(hi))
        if idx.size:
            cons.append(z[idx] <= np.asarray(hi)[idx])
    objective = 0.5 * cp.quad_form(z, cp.psd_wrap(P)) + c @ z
    prob = cp.Problem(cp.Minimize(objective), cons)
    t0 = time.perf_counter()
    try:
        prob.solve(solver=name)
    except Exception as exc:  # solver errors are statuses
        return QPResult("solver_error", None, 0, time.perf_counter() - t0, name, [f"{name}: {exc}"])
    status = {
        cp.OPTIMAL: "optimal",
        cp.INFEASIBLE: "infeasible",
        cp.UNBOUNDED: "unbounded",
        cp.OPTIMAL_INACCURATE: "solver_error",
        cp.INFEASIBLE_INACCURATE: "infeasible",
    }.get(prob.status, "solver_error")
    iters = int(getattr(prob.solver_stats, "num_iters", 0) or 0)
    x = None if z.value is None or status != "optimal" else np.asarray(z.value)
    return QPResult(status, x, iters, time.perf_counter() - t0, name)


#: Seconds the HiGHS feasibility LP may take to confirm an "infeasible" verdict.
CONFIRM_TIME_LIMIT = 2.0


#: HiGHS's algorithm for that LP: its interior-point method (IPX) decides the large recovery masters
#: where its dual simplex does not within the time limit (docs/assumptions.md, "Speed under
#: assumption failures").
CONFIRM_METHOD = "highs-ipm"


def confirm_infeasible(A, b, G, h, lo, hi) -> bool:  # type: ignore[no-untyped-def]
    """Decide feasibility of the constraints with a HiGHS LP (no objective); an LP that runs into
    :data:`CONFIRM_TIME_LIMIT` keeps the QP solver's verdict (True).

    Interior-point QP solvers can misreport infeasibility on degenerate problems; this check is
    cheap next to a second QP solve.
    """
    from scipy.optimize import linprog

    n = A.shape[1] if A is not None else G.shape[1]
    bounds = list(
        zip(
            [
                None if (lo is None or not np.isfinite(v)) else float(v)
                for v in (lo if lo is not None else np.full(n, -np.inf))
            ],
            [
                None if (hi is None or not np.isfinite(v)) else float(v)
                for v in (hi if hi is not None else np.full(n, np.inf))
            ],
        )
    )
    res = linprog(
        np.zeros(n),
        A_ub=None if G is None else sp.csr_matrix(G),
        b_ub=h,
        A_eq=None if A is None else sp.csr_matrix(A),
        b_eq=b,
        bounds=bounds,
        method=CONFIRM_METHOD,
        options={"time_limit": CONFIRM_TIME_LIMIT},
    )
    # status 1 (time limit): undecided -> keep the QP solver's verdict
    return bool(res.status in (1, 2))


def solve_qp(P, c, A=None, b=None, G=None, h=None, lo=None, hi=None, settings: QPSettings | None = None) -> QPResult:  # type: ignore[no-untyped-def]
    """Solve the QP; PIQP first, then the fallbacks.  Never raises for solver trouble."""
    settings = settings or QPSettings()
    attempts: list[str] = []
    fault = settings.fault
    if callable(fault) and fault():
        return QPResult("injected_fault", None, 0, 0.0, "fault", ["injected fault"])
    names = [settings.solver, *[f for f in settings.fallbacks if f != settings.solver]]
    result = QPResult("solver_error", None)
    said_infeasible: QPResult | None = None
    for name in names:
        try:
            if name.upper() == "PIQP":
                result = _piqp(P, c, A, b, G, h, lo, hi, settings)
            else:
                result = _cvxpy(P, c, A, b, G, h, lo, hi, name.upper())
        except Exception as exc:  # pragma: no cover - defensive: a crash inside a solver binding
            result = QPResult("solver_error", None, 0, 0.0, name)
            attempts.append(f"{name}: {exc}")
            continue
        attempts.append(f"{name}: {result.status}")
        if result.status == "optimal":
            break
        if result.status == "infeasible" and not settings.confirm_infeasible:
            break
        if result.status == "infeasible":
            # interior-point methods can misreport infeasibility on degenerate but feasible
            # problems (docs/scenario.md, degenerate admissible sets): confirm with an exact LP feasibility check
            if confirm_infeasible(A, b, G, h, lo, hi):
                attempts.append("HiGHS feasibility LP: infeasible")
                result.attempts = attempts
                return result
            attempts.append("HiGHS feasibility LP: feasible")
            said_infeasible = said_infeasible or result
        log.info("QP solver %s returned %s; trying the next solver", name, result.status)
    if result.status != "optimal" and said_infeasible is not None:
        result = said_infeasible
    result.attempts = attempts
    return result
