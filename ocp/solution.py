"""The result type of every controller: :class:`Solution` (frozen)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

#: Statuses that mean "the returned policy is certified feasible for the robust OCP".
SOLVED_STATUSES = ("optimal", "optimal_inaccurate_certified")


@dataclass(frozen=True, eq=False)
class Solution:
    """One solve of an OCP at time ``k``.

    Attributes
    ----------
    status:
        ``"optimal"``; ``"infeasible"``; ``"solver_error"``; ``"max_iterations"``;
        ``"numerical_check_failed"`` (solver said optimal, but the independent LP check of the
        robust rows failed); ``"invalid_state"`` (x(k) violates its own constraints);
        ``"injected_fault"`` (test hook, see :mod:`dfmpc.ocp.faults`); ``"recovered"`` (feasible: the
        humans left the prediction sets and the policy is certified for the recovery's problem, from
        an invalid ``x(k)`` or over a widened ``W_k``, see ``RowGenSettings.recovery``), and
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
        Diagnostics: iterations, working-set size, LP calls, solver used, ...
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
