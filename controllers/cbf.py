"""A robust discrete-time control-barrier-function (CBF) filter: the one-step safety filter of most
safe-RL papers, as a baseline for the DFMPC's shield.

Every constraint row ``j`` of the scenario, ``F_j x + G_j o <= g_j``, gives a barrier
``h_j(x, o) = g_j - F_j x - G_j o`` (safe where ``h_j >= 0``).  The filter returns

    u = argmin ||u - a||^2   s.t.   h_j(A x + B u, T o + S w) >= (1 - gamma) h_j(x, o)
                                    for every w in V and every row j,   and   u in U,

a QP in ``u`` alone: the worst case over ``V`` of each row is the support function
``max_{w in V} G_j S w``, computed once (the support function of ``V``).  ``gamma`` in ``(0, 1]`` is the
barrier's decay rate (``gamma = 1``: only the next state must be safe).

The filter looks one step ahead and knows nothing of the prediction sets ``O(t)`` or of what the
ego can still do later, so it keeps no guarantee: a state where no input keeps every barrier
condition can be reached.  Then the condition is relaxed with slacks (``min ||u - a||^2 + rho
||s||^2``, ``s >= 0``), the step reports ``status="infeasible"`` and ``fallback_kind="cbf-slack"``,
and it is logged.  The DFMPC's shield (:mod:`dfmpc.controllers.filter`) is the comparison: it plans
``N`` steps ahead over every admissible environment trajectory.
"""

from __future__ import annotations

import logging
import time
from typing import Any

import numpy as np

from ..core.errors import ValidationError
from ..core.scenario import Scenario, load_scenario
from ..ocp.qp import QPSettings, solve_qp
from ..ocp.solution import Solution
from .base import StepResult, unchecked_step, validate_measurement

log = logging.getLogger("dfmpc.controllers")

__all__ = ["RobustCBFFilter"]


class RobustCBFFilter:
    """The robust CBF filter of the module docstring (a :class:`~dfmpc.controllers.base.Controller`).

    Parameters
    ----------
    scenario:
        A scenario or a built-in name.
    gamma:
        Decay rate of the barriers, in ``(0, 1]`` (default 0.5).
    slack_weight:
        ``rho`` of the relaxed problem, used only when the barrier conditions cannot all hold.
    solver:
        The QP solver (PIQP by default; Clarabel is its fallback).
    """

    name = "cbf"

    def __init__(
        self, scenario: Scenario | str = "paper", gamma: float = 0.5, slack_weight: float = 1e4, solver: str = "PIQP"
    ) -> None:
        self.scenario = sc = load_scenario(scenario) if isinstance(scenario, str) else scenario
        if isinstance(gamma, bool) or not isinstance(gamma, (int, float)) or not (0.0 < gamma <= 1.0):
            raise ValidationError("gamma", "a number in (0, 1]", gamma)
        if isinstance(slack_weight, bool) or not isinstance(slack_weight, (int, float)) or not slack_weight > 0:
            raise ValidationError("slack_weight", "a number > 0", slack_weight)
        self.gamma = float(gamma)
        self.slack_weight = float(slack_weight)
        self.qp = QPSettings(solver=solver.upper(), fallbacks=("CLARABEL",))
        #: ``F B``: how the input moves each row one step ahead
        self.FB = sc.F @ sc.B
        #: ``max_{w in V} G_j S w`` per row: the humans' worst-case effect on the row in one step
        self.worst_environment = np.array([sc.V.support(sc.S.T @ row) for row in sc.G])

    def reset(self, seed: int | None = None) -> None:
        """Nothing to forget: the filter keeps no state between steps."""

    def rows(self, x: np.ndarray, o: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(L, r)`` with the barrier conditions at ``(x, o)`` as ``L u <= r``."""
        sc = self.scenario
        h = sc.g - sc.F @ x - sc.G @ o
        r = sc.g - sc.F @ (sc.A @ x) - sc.G @ (sc.T @ o) - self.worst_environment - (1.0 - self.gamma) * h
        return self.FB, r

    def act(self, x: Any, o: Any, k: int, proposal: Any = None) -> StepResult:
        """The filtered input for ``proposal`` (an input [m/s^2]; ``None``: zero)."""
        x, o, k = validate_measurement(self.scenario, x, o, k)
        sc = self.scenario
        t0 = time.perf_counter()
        a = np.zeros(sc.m) if proposal is None else np.asarray(proposal, float).reshape(-1)
        if a.shape != (sc.m,) or not np.all(np.isfinite(a)):
            raise ValidationError("proposal", f"{sc.m} finite input value(s)", proposal)
        L, r = self.rows(x, o)
        G = np.vstack([L, sc.U.H])
        h = np.concatenate([r, sc.U.h])
        res = solve_qp(2 * np.eye(sc.m), -2 * a, None, None, G, h, None, None, self.qp)
        if res.ok:
            assert res.x is not None
            return self._step(res.x, "optimal", False, "", a, k, t0, {"method": "cbf"})
        u = self._relaxed(a, L, r)
        log.info("k=%d: no input keeps every barrier condition (%s); relaxed with slacks: %s", k, res.status, u)
        return self._step(u, res.status, True, "cbf-slack", a, k, t0, {"method": "cbf-slack"})

    def _relaxed(self, a: np.ndarray, L: np.ndarray, r: np.ndarray) -> np.ndarray:
        """``argmin ||u - a||^2 + rho ||s||^2`` s.t. ``L u - s <= r``, ``s >= 0``, ``u in U``."""
        sc = self.scenario
        m, n = sc.m, L.shape[0]
        P = np.diag(np.concatenate([2 * np.ones(m), 2 * self.slack_weight * np.ones(n)]))
        c = np.concatenate([-2 * a, np.zeros(n)])
        G = np.block([[L, -np.eye(n)], [np.zeros((n, m)), -np.eye(n)], [sc.U.H, np.zeros((sc.U.H.shape[0], n))]])
        h = np.concatenate([r, np.zeros(n), sc.U.h])
        res = solve_qp(P, c, None, None, G, h, None, None, self.qp)
        if res.ok and res.x is not None:
            return np.asarray(res.x[:m])
        # the relaxed problem is always feasible; should its solve fail, the input in U closest to a
        return np.asarray(np.clip(a, *sc.U.bounding_box()))

    def _step(
        self, u: np.ndarray, status: str, fallback: bool, kind: str, a: np.ndarray, k: int, t0: float, info: dict
    ) -> StepResult:
        elapsed = time.perf_counter() - t0
        u = np.asarray(u, float).reshape(self.scenario.m)
        sol = Solution(status, not fallback, u.copy(), float(np.sum((u - a) ** 2)), elapsed, k, info=info)
        return unchecked_step(u, sol, fallback, kind, elapsed, k)
