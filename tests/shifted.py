"""The shifted candidates of a closed loop (Proposition 2), kept to be checked by the LPs of
tests/independent.py instead of by the controller's own candidate check.

The candidate of step ``k`` is the plan applied at ``k - 1`` (``controller.plan``: the solution or the
fallback policy) moved on by the measured environment input, as the controller builds it; whether it
is feasible is then decided here, every row of ``Pi_k`` maximised by its own scipy LP.
"""

from __future__ import annotations

import numpy as np
from dfmpc.ocp.candidate import realized_input, shift_disturbance_policy
from independent import disturbance_to_state, worst_case_rows


def shifted(controller, plan, x_prev, o_prev, o):  # type: ignore[no-untyped-def]
    """The candidate ``(mu, M)`` at the step after ``(x_prev, o_prev)`` whose plan was ``plan``."""
    st = controller.structure
    mu, M = plan
    return shift_disturbance_policy(st, mu, M, x_prev, realized_input(st, o_prev, o))


class KeepsCandidates:
    """A controller that also keeps, at the steps ``at``, the shifted candidate with its ``(x, o)``:
    ``kept[k] = ((mu, M), x, o)``.  It drives :func:`dfmpc.controllers.rollout.run` like the controller."""

    def __init__(self, controller, at) -> None:  # type: ignore[no-untyped-def]
        self.controller, self.at, self.kept = controller, set(at), {}
        self._last = None

    def act(self, x, o, k, proposal=None):  # type: ignore[no-untyped-def]
        x, o = np.array(x, float), np.array(o, float)
        if k in self.at and self._last is not None and self._last[3] == k - 1:
            self.kept[k] = (shifted(self.controller, *self._last[:3], o), x, o)
        res = self.controller.act(x, o, k) if proposal is None else self.controller.act(x, o, k, proposal=proposal)
        plan = self.controller.plan
        self._last = None if plan is None else (plan, x, o, k)
        return res


def worst_row(scenario, policy, x, o, k) -> float:  # type: ignore[no-untyped-def]
    """The largest row of ``Pi_k`` minus its bound for the policy ``(mu, M)``, every row by its own LP."""
    c, K = disturbance_to_state(scenario, *policy)
    return float(np.max(worst_case_rows(scenario, scenario.terminal.X_f, c, K, x, o, k)))
