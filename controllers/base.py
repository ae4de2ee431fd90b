"""The closed-loop controller interface shared by DFMPC and the baselines.

``solve(x, o, k) -> Solution`` is stateless; :class:`RecedingHorizonController` adds the state a
closed loop needs: the last plan, the candidate check of every step and the fallback.

Fallback (paper, Proposition 2): when the solver fails at time ``k``, the shifted candidate built
from the last applied plan is applied and becomes the plan; consecutive failures keep shifting
it.  For robust policies the candidate is certified feasible whenever the assumptions hold, so
the closed loop stays safe even if every later solve fails.  Without any plan (a failure at the
first step) the controller applies :meth:`emergency_input` and says so.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..core.errors import ValidationError, as_vector
from ..core.scenario import Scenario
from ..ocp.solution import Solution

log = logging.getLogger("dfmpc.controllers")


@dataclass(frozen=True, eq=False)
class StepResult:
    """What a controller did at one step.

    Attributes
    ----------
    u:
        The applied input.
    status:
        The solver status of this step (``"optimal"``, ``"infeasible"``, ...).
    fallback:
        ``True`` when ``u`` is not the optimal input of this step (candidate or emergency input).
    fallback_kind:
        ``""``, ``"candidate"`` or ``"emergency"``.
    candidate_feasible:
        Whether the shifted candidate from the previous step is feasible now (Proposition 2);
        ``True`` at the first step of an episode (nothing to check) and for controllers that do
        not check it (see ``candidate_checked``).
    candidate_checked:
        ``True`` when the candidate check actually ran at this step.
    solution:
        The :class:`Solution` of this step's solve.
    solve_time:
        Seconds for the whole step (candidate check, solve, fallback).
    """

    u: np.ndarray
    status: str
    fallback: bool
    candidate_feasible: bool
    solution: Solution
    fallback_kind: str = ""
    candidate_checked: bool = False
    candidate_violation: float = float("nan")
    solve_time: float = 0.0
    k: int = 0
    info: dict[str, Any] = field(default_factory=dict)

    def __repr__(self) -> str:
        return (
            f"StepResult(k={self.k}, u={np.asarray(self.u).tolist()}, status={self.status!r}, "
            f"fallback={self.fallback}, fallback_kind={self.fallback_kind!r}, "
            f"candidate_checked={self.candidate_checked}, candidate_feasible={self.candidate_feasible}, "
            f"solve_time={self.solve_time:.4f})"
        )


def validate_measurement(scenario: Scenario, x: Any, o: Any, k: Any) -> tuple[np.ndarray, np.ndarray, int]:
    """Check the shapes and values of ``(x, o, k)``; errors name the field."""
    x = as_vector(x, "x", scenario.n_x)
    o = as_vector(o, "o", scenario.n_o)
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 0:
        raise ValidationError("k", "a time index (integer >= 0)", k)
    return x, o, int(k)


def emergency_input(scenario: Scenario) -> np.ndarray:
    """The input in ``U`` closest to zero (used only when no certified input exists)."""
    U = scenario.U
    if U.contains(np.zeros(scenario.m)):
        return np.zeros(scenario.m)
    from ..core.prediction import least_distance_point

    return least_distance_point(U.H, U.h, field="U")


def project_onto_input_set(scenario: Scenario, u: np.ndarray, x: np.ndarray | None = None) -> np.ndarray:
    """The input closest to ``u`` (Euclidean; least-distance programming) in ``U`` and, given the
    ego state ``x``, among those that keep the ego-only state rows (``F_r x' <= g_r`` with
    ``G_r = 0``: the speed limits) at ``x' = A x + B u``.  When no input in ``U`` keeps them, ``U``
    alone is used.  A fallback input is passed through this: a certified candidate is unchanged by it."""
    from ..core.errors import EmptySetError
    from ..core.prediction import least_distance_point

    U = scenario.U
    u = np.asarray(u, float)
    H, h = U.H, U.h
    if x is not None:
        ego = np.flatnonzero(np.all(scenario.G == 0, axis=1))
        if ego.size:
            F = scenario.F[ego]
            H = np.vstack([U.H, F @ scenario.B])
            h = np.concatenate([U.h, scenario.g[ego] - F @ scenario.A @ np.asarray(x, float)])
    try:
        return u + least_distance_point(H, h - H @ u, field="U")
    except EmptySetError:
        return u + least_distance_point(U.H, U.h - U.H @ u, field="U")


def stop_input(scenario: Scenario, x: np.ndarray) -> np.ndarray:
    """The minimal-risk input when no certified plan exists because an assumption failed: for the
    platoon, brake to standstill (``u = -v / dt``) without reversing, within ``U`` and the speed rows
    (:func:`project_onto_input_set`); for other scenarios, :func:`emergency_input`."""
    if not scenario.is_platoon:
        return emergency_input(scenario)
    x = np.asarray(x, float)
    return project_onto_input_set(scenario, np.array([-x[1] / scenario.dt]), x)
