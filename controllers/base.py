"""The closed-loop controller interface shared by DFMPC and the baselines.

``solve(x, o, k) -> Solution`` is stateless; :class:`~dfmpc.controllers.receding.RecedingHorizon` adds the state a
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
from typing import Any, Protocol, runtime_checkable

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
    fallback:
        ``True`` when ``u`` is not the optimal input of this step (candidate or emergency input).
    fallback_kind:
        ``""`` (no fallback) or one of :data:`~dfmpc.controllers.receding.FALLBACK_KINDS`: ``"candidate"``
        (the shifted candidate), ``"candidate-projected"`` (it, projected onto ``U`` and the speed rows
        after an assumption failure), ``"anchor"`` (a certified first-step policy of the safety
        filter), ``"stop"`` (the minimal-risk input after an assumption failure) or ``"emergency"``
        (no certified input at all); the baselines add ``"previous-plan"`` (the shifted open-loop
        sequence, :class:`~dfmpc.controllers.baselines.BaselineController`) and ``"cbf-slack"`` (the
        CBF filter's relaxed problem, :mod:`dfmpc.controllers.cbf`).
    candidate_feasible:
        Whether the shifted candidate from the previous step is feasible now (Proposition 2);
        ``True`` at the first step of an episode (nothing to check) and for controllers that do
        not check it (see ``candidate_checked``).
    candidate_checked:
        ``True`` when the candidate check actually ran at this step.
    solution:
        The :class:`Solution` of this step's solve; its ``status`` is the step's :attr:`status`.
    solve_time:
        Seconds for the whole step (candidate check, solve, fallback).
    """

    u: np.ndarray
    fallback: bool
    solution: Solution
    candidate_feasible: bool = True
    fallback_kind: str = ""
    candidate_checked: bool = False
    candidate_violation: float = float("nan")
    solve_time: float = 0.0
    k: int = 0
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def status(self) -> str:
        """The solver status of this step (``"optimal"``, ``"infeasible"``, ..., :data:`NO_SOLVE`)."""
        return self.solution.status

    def __repr__(self) -> str:
        return (
            f"StepResult(k={self.k}, u={np.asarray(self.u).tolist()}, status={self.status!r}, "
            f"fallback={self.fallback}, fallback_kind={self.fallback_kind!r}, "
            f"candidate_checked={self.candidate_checked}, candidate_feasible={self.candidate_feasible}, "
            f"solve_time={self.solve_time:.4f})"
        )


#: ``StepResult.status`` of a controller that solves nothing (a policy, random inputs, the brake):
#: the safety tally counts no solver answer for such a step.
NO_SOLVE = "no_solve"


@runtime_checkable
class Controller(Protocol):
    """What drives the ego in a closed loop: the DFMPC and its baselines
    (:func:`~dfmpc.controllers.factory.make_controller`), the safety filter, and the learned,
    random and braking policies of :mod:`dfmpc.agents.specs`.

    ``reset`` starts an episode (``seed`` seeds what draws at random; solvers ignore it), ``act``
    returns the input for the measured ``(x, o, k)``; ``proposal`` is the input a safety filter
    corrects (other controllers ignore it).  A controller that decides in the environment's
    normalised action space puts that action in ``StepResult.info["action"]``, which the closed
    loop applies as it is.
    """

    def reset(self, seed: int | None = None) -> None: ...

    def act(self, x: Any, o: Any, k: int, proposal: Any = None) -> StepResult: ...


def unchecked_step(u: Any, sol: Solution, fallback: bool, kind: str, solve_time: float, k: int) -> StepResult:
    """The :class:`StepResult` of a controller without a shifted-candidate check (a baseline or a
    filter): ``candidate_feasible`` stays True and ``candidate_checked`` False."""
    return StepResult(u=u, fallback=fallback, solution=sol, fallback_kind=kind, solve_time=solve_time, k=k)


def unsolved_step(u: Any, k: int, info: dict[str, Any] | None = None) -> StepResult:
    """The :class:`StepResult` of a controller that solves nothing (status :data:`NO_SOLVE`)."""
    u = np.asarray(u, float).reshape(-1)
    sol = Solution(status=NO_SOLVE, feasible=True, u0=u, objective=float("nan"), solve_time=0.0, k=k)
    return StepResult(u=u, fallback=False, solution=sol, k=k, info=info or {})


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
        out = u + least_distance_point(H, h - H @ u, field="U")
    except EmptySetError:
        out = u + least_distance_point(U.H, U.h - U.H @ u, field="U")
    if np.max(U.H @ out - U.h) > 0.0:  # round-off of the projection (-6.000000000000001 for U = [-6, 4])
        lower, upper = U.bounding_box()  # exact for a box U; a general U keeps the 1e-9 tolerance
        out = np.clip(out, lower, upper)
    return out


def brake_input(scenario: Scenario, x: np.ndarray) -> np.ndarray:
    """The ``brake`` policy of the evaluation: decelerate to standstill and hold (``u = -v / dt`` within
    ``U`` and the ego's speed rows, never into reverse); the input closest to zero for scenarios that
    are neither a platoon nor a lane (each automated vehicle of a lane brakes the same way)."""
    if scenario.lane is None:
        return emergency_input(scenario)
    x = np.asarray(x, float)
    return project_onto_input_set(scenario, -x[1::2] / scenario.dt, x)


def stop_input(scenario: Scenario, x: np.ndarray, o: np.ndarray | None = None) -> np.ndarray:
    """The minimal-risk input when no certified plan exists because an assumption failed.

    * The platoon in the road's frame (``platoon.red_light: true``): brake to standstill
      (``u = -v / dt``) without reversing, within ``U`` and the speed rows
      (:func:`project_onto_input_set`).
    * The platoon in a frame moving with the traffic (``red_light: false``), where the frame's
      standstill is not the road's: :func:`margin_input` (needs ``o``).
    * A lane: the same for each automated vehicle (``lane.red_light``).
    * Other scenarios: :func:`emergency_input`.
    """
    if scenario.lane is None:
        return emergency_input(scenario)
    x = np.asarray(x, float)
    if not scenario.lane.red_light and o is not None:
        return margin_input(scenario, x, o)
    return project_onto_input_set(scenario, -x[1::2] / scenario.dt, x)


def margin_input(scenario: Scenario, x: np.ndarray, o: np.ndarray) -> np.ndarray:
    """The input in ``U`` that makes the smallest margin of the next step's rows that involve the
    environment (``G_r != 0``) as large as it can be, with the environment at constant speed
    (``o' = T o``); one scipy LP::

        max_{u, s} s   s.t.   F_r (A x + B u) + G_r T o + s <= g_r  (G_r != 0),   u in U,
                              F_r (A x + B u) <= g_r  (G_r = 0, the ego's speed rows, when some u keeps them).

    With the leader too close it brakes, with the follower too close it accelerates.  Falls back to
    :func:`emergency_input` when the LP fails."""
    from scipy.optimize import linprog

    x = np.asarray(x, float)
    o = np.asarray(o, float)
    F, G, g, A, B = scenario.F, scenario.G, scenario.g, scenario.A, scenario.B
    m = scenario.m
    coupled = np.flatnonzero(np.any(G != 0, axis=1))
    ego = np.flatnonzero(np.all(G == 0, axis=1))
    U = scenario.U
    c = np.zeros(m + 1)
    c[-1] = -1.0
    rows = [np.hstack([F[coupled] @ B, np.ones((coupled.size, 1))]), np.hstack([U.H, np.zeros((U.H.shape[0], 1))])]
    rhs = [g[coupled] - F[coupled] @ A @ x - G[coupled] @ (scenario.T @ o), U.h]
    bounds = [(None, None)] * m + [(None, 1e6)]
    for with_ego in (True, False):
        A_ub = np.vstack(rows + ([np.hstack([F[ego] @ B, np.zeros((ego.size, 1))])] if with_ego else []))
        b_ub = np.concatenate(rhs + ([g[ego] - F[ego] @ A @ x] if with_ego else []))
        res = linprog(c, A_ub=A_ub, b_ub=b_ub, bounds=bounds, method="highs")
        if res.status == 0:
            return np.asarray(res.x[:m], float)
    return emergency_input(scenario)
