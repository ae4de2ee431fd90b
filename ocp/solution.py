"""The result type of every controller: :class:`Solution` (frozen), and what its ``info`` holds
(:data:`INFO_KEYS`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

#: The keys of :attr:`Solution.info`, by who writes them.  Every key is optional: a solve writes
#: those of the path that answered it.
INFO_KEYS: dict[str, str] = {
    # every path
    "method": "what answered: 'rowgen' (the QP, row generation), 'unconstrained' (no row binds), "
    "'dualized' (the straightforward reference), 'slice' or 'first_step' (the filter's slice of the "
    "candidate or of a first-step policy), 'cached_interval', 'replaced', 'replace-failed', a baseline's name",
    "lp_calls": "LPs solved to certify rows [count]",
    "rounds": "row-generation master solves [count]",
    "qp_iterations": "iterations of the QP solver, summed over rounds [count]",
    "qp_time": "seconds in the QP solver, summed over rounds [s]",
    "solve_time": "seconds of the row generation's own loop [s]",
    # the row generation (dfmpc.ocp.rowgen)
    "solver": "the QP solver that answered the last round ('PIQP', or its fallback)",
    "attempts": "QP solves of the last round (a fallback solver counts) [count]",
    "warm_rows": "rows dualized in the first master (the warm start) [count]",
    "working_rows": "rows dualized in the last master [count]",
    "active_rows": "rows near active at the accepted policy (kept for the next step) [count]",
    "max_violation": "the worst row of a policy the certification rejected [constraint units]",
    "retried_on_all_rows": "status of a failed master that was retried with every row dualized",
    "chebyshev_radius": "radius of a degenerate W_k whose solve was retried on the inflated set",
    "iterations": "iterations of the straightforward reference's QP (method 'dualized') [count]",
    "recovery": "what the recovery did when the humans left the prediction sets: 'invalid_state' (by how "
    "much x(k) violated its rows), 'widened' and 'widened_rows' (the least widening of an empty W_k)",
    # the safety filter (dfmpc.controllers.filter and its rooms)
    "filter": "'passed' (the proposal is applied) or 'projected' (moved onto the safe set)",
    "pass_check": "how a pass was proved: 'certified' (the filtered plan with u_0 := a), 'segment' or "
    "'hull' (a convex combination of certified policies)",
    "anchor": "the certified policy that answered ('candidate', 'first-step:<objective>', an offer's "
    "source, or two joined by '|' for a hull)",
    "certified": "True for the certified mode's answers (no KKT proof)",
    "min_margin": "a certified lower bound on the applied policy's smallest row margin [constraint units]",
    "proved": "whether the KKT certificate proved an end point exact",
    "kkt_residual": "the KKT certificate's residual at an end point",
    "polished": "True when a QP answer was pushed to the interval's end along its slice",
    "interval": "(lo, hi) of a slice whose policy missed the back-off by round-off",
    "offset_candidate": "True for such a slice's answer",
    "replace": "the status of the DFMPC's solve that did not replace the filtered input",
}


@dataclass(frozen=True, eq=False)
class Solution:
    """One solve of an OCP at time ``k``.

    Attributes
    ----------
    status:
        ``"optimal"``; ``"infeasible"``; ``"solver_error"``; ``"max_iterations"``;
        ``"numerical_check_failed"`` (solver said optimal, but the independent LP check of the
        robust rows failed); ``"invalid_state"`` (x(k) violates its own constraints);
        ``"injected_fault"`` (test hook: ``fault_rate`` of :class:`~dfmpc.controllers.dfmpc.DFMPC`);
        ``"recovered"`` (feasible: the humans left the prediction sets and the policy is certified for
        the recovery's problem, from an invalid ``x(k)`` or over a widened ``W_k``, see
        ``ControllerSettings.recovery``), and
        ``"empty_admissible_set"`` (no admissible environment trajectory, without recovery).
    feasible:
        ``True`` only when the policy was certified robustly feasible.
    u0:
        First input ``u_{0|k}`` (the one to apply).  NaN when not feasible.
    objective:
        Optimal cost ``J`` (eq. nomCost), NaN when not feasible.
    solve_time:
        Wall-clock seconds of the whole solve (data update, solve, checks, unpacking).
    mu, M:
        Disturbance-feedback policy ``u = mu + M w`` (always given when feasible).
    c, K:
        State-feedback policy ``u = c + K o`` (given for ``policy="state"``).
    x_hat, u_hat, o_hat:
        Nominal predicted trajectories (``(N+1, n)``, ``(N, m)``, ``(N+1, n_o)``).
    k:
        Time index of the solve.
    info:
        Diagnostics: how the solve was answered, iterations, LP calls, ... (:data:`INFO_KEYS`).
    """

    status: str
    feasible: bool
    u0: np.ndarray
    objective: float
    solve_time: float
    k: int = 0
    policy: str = "disturbance"
    mu: np.ndarray | None = None
    M: np.ndarray | None = None
    c: np.ndarray | None = None
    K: np.ndarray | None = None
    x_hat: np.ndarray | None = None
    u_hat: np.ndarray | None = None
    o_hat: np.ndarray | None = None
    w_hat: np.ndarray | None = None
    info: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for name in ("u0", "mu", "M", "c", "K", "x_hat", "u_hat", "o_hat", "w_hat"):
            value = getattr(self, name)
            if isinstance(value, np.ndarray):
                value.setflags(write=False)

    def __repr__(self) -> str:
        return (
            f"Solution(status={self.status!r}, feasible={self.feasible}, u0={np.asarray(self.u0).tolist()}, "
            f"objective={self.objective:.6g}, k={self.k}, solve_time={self.solve_time:.4f}, "
            f"method={self.info.get('method')!r})"
        )

    @property
    def solved(self) -> bool:
        return self.feasible

    @classmethod
    def failure(
        cls,
        status: str,
        m: int,
        elapsed: float,
        k: int = 0,
        policy: str = "disturbance",
        info: dict[str, Any] | None = None,
        **extra: Any,
    ) -> "Solution":
        """A failed solve: ``feasible=False``, NaN input and objective."""
        details = dict(info or {})
        details.update(extra)
        details.pop("solve_time", None)
        return cls(
            status=status,
            feasible=False,
            u0=np.full(m, np.nan),
            objective=float("nan"),
            solve_time=elapsed,
            k=k,
            policy=policy,
            info=details,
        )
