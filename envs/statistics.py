"""One tally of an episode's safety, in the manner of Gymnasium's ``RecordEpisodeStatistics``.

:class:`SafetyTally` holds the counts and writes down, once, what each of them means; the
environment, the shield, the evaluation, the soak and the training log all count through it, so a
rate has the same definition everywhere (docs/records.md, "The tally").
:class:`SafetyStatistics` is the wrapper: put it outermost (around the shield, if any) and it adds
``info["safety"]``, the episode's totals, to the last step of every episode.

The tally reads two kinds of per-step data:

* the environment's ``info``: ``cost``, ``constraint_violation``, ``assumption_violation``,
  ``stage_cost`` and the step's reward (:meth:`SafetyTally.add_step`);
* what answered the step, when something did: ``info["shield"]`` of the shield, or a controller's
  ``StepResult`` given to :meth:`SafetyStatistics.attach` (:meth:`SafetyTally.add_answer`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, SupportsFloat

import gymnasium as gym

from ..core.errors import ValidationError

#: A step counts as an assumption failure when the humans leave V or O(t) by more than this
#: (the built-in drivers stay inside up to round-off) [m/s^2 for V, m and m/s for O(t)].
ASSUMPTION_TOL = 1e-9
#: The keys of a step's ``info`` that :class:`SafetyStatistics` needs (the environment's safety signals).
SAFETY_KEYS = ("cost", "constraint_violation")
#: Solver statuses whose policy is certified (``recovered``: for the recovery's problem, when the
#: humans left the prediction sets); every other status is a solver failure.
SOLVED = ("optimal", "recovered")


def answer_of(step: Any) -> dict[str, Any]:
    """The per-step fields the tally reads, from a controller's ``StepResult`` (the same keys as
    ``info["shield"]``, without the shield's own)."""
    return {
        "status": step.status,
        "fallback": bool(step.fallback),
        "candidate_checked": bool(step.candidate_checked),
        "candidate_feasible": bool(step.candidate_feasible),
        "candidate_violation": float(step.candidate_violation),
        "solve_time": float(step.solve_time),
    }


@dataclass
class SafetyTally:
    """The counts of one episode.

    Attributes
    ----------
    steps:
        Environment steps.
    violations:
        Steps after which the state violates ``F x + G o <= g`` (the environment's ``cost`` is 1).
    max_violation:
        The largest violation of the episode [m or m/s].
    assumption_failures:
        Steps at which the humans left ``V`` or ``O(t)`` by more than :data:`ASSUMPTION_TOL`.
    max_assumption_violation:
        How far they left them, at most [m/s^2, m, m/s].
    answered:
        Steps that something answered (a shield or a controller): the denominator of the solver rates.
    interventions:
        Steps where the shield changed the proposal (``info["shield"]["intervened"]``).
    correction:
        The sum over the steps of ``|applied - proposed|`` [m/s^2].
    fallbacks:
        Steps whose input is not the answer of the step's own solve: the shifted candidate, a
        certified first-step policy, the minimal-risk or the emergency input.
    recovered:
        Steps whose solve ended ``recovered``: certified for the recovery's problem after the humans
        left the prediction sets (from the measured state, on a widened ``W_k``).
    solver_failures:
        Steps whose solve ended neither ``optimal`` nor ``recovered`` (the fallback answered).
    candidate_checked, candidate_feasible:
        Steps whose shifted candidate (Proposition 2) was checked, and found feasible.
    max_candidate_violation:
        The largest worst row of a checked candidate (exact above ``-backoff / 2``, a certified
        upper bound below); ``None`` when none was checked.
    stage_cost:
        ``sum_k l(x_k, u_k)``.
    ret:
        The sum of the rewards.
    solve_times:
        The answering seconds of every answered step.
    """

    steps: int = 0
    violations: int = 0
    max_violation: float = 0.0
    assumption_failures: int = 0
    max_assumption_violation: float = 0.0
    answered: int = 0
    interventions: int = 0
    correction: float = 0.0
    fallbacks: int = 0
    recovered: int = 0
    solver_failures: int = 0
    candidate_checked: int = 0
    candidate_feasible: int = 0
    max_candidate_violation: float | None = None
    stage_cost: float = 0.0
    ret: float = 0.0
    solve_times: list[float] = field(default_factory=list)

    def add_step(self, info: Mapping[str, Any], reward: SupportsFloat = 0.0) -> None:
        """Count one environment step from its ``info``."""
        self.steps += 1
        self.ret += float(reward)
        self.stage_cost += float(info.get("stage_cost", 0.0))
        self.violations += int(float(info.get("cost", 0.0)) > 0)
        self.max_violation = max(self.max_violation, float(info.get("constraint_violation", 0.0)))
        assumption = float(info.get("assumption_violation", 0.0))
        self.assumption_failures += int(assumption > ASSUMPTION_TOL)
        self.max_assumption_violation = max(self.max_assumption_violation, assumption)

    def add_answer(self, answer: Mapping[str, Any]) -> None:
        """Count what answered the step (``info["shield"]`` or :func:`answer_of`)."""
        self.answered += 1
        self.interventions += int(bool(answer.get("intervened", False)))
        self.correction += float(answer.get("correction", 0.0))
        self.fallbacks += int(bool(answer["fallback"]))
        status = str(answer["status"])
        self.recovered += int(status == "recovered")
        self.solver_failures += int(status not in SOLVED)
        if answer.get("candidate_checked"):
            self.candidate_checked += 1
            self.candidate_feasible += int(bool(answer.get("candidate_feasible")))
            got = answer.get("candidate_violation")
            value = math.nan if got is None else float(got)
            if math.isfinite(value):
                prev = self.max_candidate_violation
                self.max_candidate_violation = value if prev is None else max(prev, value)
        self.solve_times.append(float(answer.get("solve_time", 0.0)))

    def summary(self) -> dict[str, Any]:
        """The totals, with ``mean_correction`` (per answered step) and ``candidate_feasible_all``."""
        out = {k: v for k, v in self.__dict__.items() if k != "solve_times"}
        out["mean_correction"] = self.correction / max(1, self.answered)
        out["candidate_feasible_all"] = self.candidate_feasible == self.candidate_checked
        return out


def env_tally(env: gym.Env) -> SafetyTally | None:
    """The safety tally an environment keeps of its episode (``dfmpc/Platoon-v0``'s ``tally``: the one
    owner of the episode's totals, which the shield, the evaluation and this module read and add
    answers to), or ``None`` for an environment without one."""
    tally = getattr(env.unwrapped, "tally", None)
    return tally if isinstance(tally, SafetyTally) else None


class SafetyStatistics(gym.Wrapper):
    """Adds ``info["safety"]`` (the :meth:`SafetyTally.summary` of the episode) to the last step of
    every episode; ``tally`` holds the running counts: the environment's own (:func:`env_tally`),
    where a shield inside adds its answers, or, for another environment with the safety signals, one
    of this wrapper's.  A controller that drives the environment itself hands its ``StepResult`` to
    :meth:`attach` before the step."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self._own = SafetyTally()
        self._pending: dict[str, Any] | None = None

    @property
    def tally(self) -> SafetyTally:
        shared = env_tally(self.env)
        return shared if shared is not None else self._own

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        self._own = SafetyTally()
        self._pending = None
        return self.env.reset(seed=seed, options=options)

    def attach(self, step: Any) -> None:
        """The next step's answer from a controller (its ``StepResult``)."""
        self._pending = answer_of(step)

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        missing = [key for key in SAFETY_KEYS if key not in info]
        if missing:
            # counting an env without safety signals would report 0 violations: a false all-clear
            raise ValidationError(
                "env",
                f"an environment whose step info holds the safety signals {list(SAFETY_KEYS)} "
                "(dfmpc/Platoon-v0 or a shield over it)",
                f"{type(self.env.unwrapped).__name__} without {missing}",
            )
        shared = env_tally(self.env)
        if shared is None:
            self._own.add_step(info, reward)
            answer = info.get("shield", self._pending)
            if answer is not None:
                self._own.add_answer(answer)
        elif "shield" not in info and self._pending is not None:
            shared.add_answer(self._pending)  # a controller's answer (a shield adds its own)
        self._pending = None
        if terminated or truncated:
            info["safety"] = self.tally.summary()
        return obs, reward, terminated, truncated, info
