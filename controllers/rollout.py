"""The one closed-loop rollout: a controller against a given environment trajectory.

``x(k+1) = A x(k) + B u(k)`` with ``u(k) = controller.act(x(k), o(k), k).u`` and ``o(k)`` read from
the trajectory; every step records the violation of ``F x + G o <= g`` at ``(x(k), o(k))``.  The
benchmarks, the reproduction of the paper and the tests all drive controllers through it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Iterator

import numpy as np

from ..core.scenario import Scenario
from .base import StepResult


@dataclass(frozen=True)
class RolloutStep:
    """One step: the state it started from, the controller's result, and ``max(F x + G o - g, 0)`` [m]."""

    k: int
    x: np.ndarray
    o: np.ndarray
    result: StepResult
    violation: float


@dataclass
class Rollout:
    """A whole closed loop: ``x`` has ``steps + 1`` rows (the last state included)."""

    steps: list[RolloutStep] = field(default_factory=list)
    x: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    final_violation: float = 0.0

    @property
    def results(self) -> list[StepResult]:
        return [s.result for s in self.steps]

    @property
    def u(self) -> np.ndarray:
        return np.array([s.result.u for s in self.steps])

    @property
    def max_violation(self) -> float:
        return max([s.violation for s in self.steps] + [self.final_violation])


def violation(scenario: Scenario, x: np.ndarray, o: np.ndarray) -> float:
    """``max(F x + G o - g, 0)`` [m]."""
    return float(np.max(scenario.F @ x + scenario.G @ o - scenario.g, initial=0.0))


def steps(
    scenario: Scenario, controller: Any, o_traj: np.ndarray, n_steps: int, x0: np.ndarray | None = None
) -> Iterator[RolloutStep]:
    """Yield every step of the closed loop (the controller is not reset here)."""
    x = np.array(scenario.x0 if x0 is None else x0, float)
    for k in range(n_steps):
        o = np.asarray(o_traj[k], float)
        res = controller.act(x, o, k)
        yield RolloutStep(k, x.copy(), o.copy(), res, violation(scenario, x, o))
        x = scenario.A @ x + scenario.B @ np.asarray(res.u, float)


def run(scenario: Scenario, controller: Any, o_traj: np.ndarray, n_steps: int, x0: np.ndarray | None = None) -> Rollout:
    """The whole closed loop as a :class:`Rollout` (the final state's violation included)."""
    out = Rollout()
    xs = []
    for step in steps(scenario, controller, o_traj, n_steps, x0):
        out.steps.append(step)
        xs.append(step.x)
    last = out.steps[-1] if out.steps else None
    x_end = (
        np.array(scenario.x0 if x0 is None else x0, float)
        if last is None
        else (scenario.A @ last.x + scenario.B @ np.asarray(last.result.u, float))
    )
    xs.append(x_end)
    out.x = np.array(xs)
    out.final_violation = (
        violation(scenario, x_end, np.asarray(o_traj[n_steps], float)) if len(o_traj) > n_steps else 0.0
    )
    return out
