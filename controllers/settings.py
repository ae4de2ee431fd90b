"""Settings that only the closed-loop controllers read (the solver's are :class:`~dfmpc.ocp.rowgen.RowGenSettings`).

Kept apart in the manner of do-mpc's ``MPCSettings``: what the receding-horizon loop and the
safety filter do around a solve (the candidate band, the shortcut before the QP, the recovery
when the humans leave the prediction sets) is not an option of the row-generation solver.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.errors import ValidationError

#: Values of :attr:`ControllerSettings.recovery`.
RECOVERY = ("resolve", "none")


@dataclass(frozen=True)
class ControllerSettings:
    """Settings of :class:`~dfmpc.controllers.dfmpc.DFMPC` and the closed loops built on it.

    Attributes
    ----------
    recovery:
        What the DFMPC does when the standing assumption has failed (the humans left ``V`` or
        ``O(t)``): ``"resolve"`` solves from the measured state anyway (an ``x(k)`` outside
        ``X(o(k))`` does not make the OCP over steps 1..N infeasible) and, when ``W_k`` is empty,
        on the least widening of ``W_k`` that is not empty
        (:meth:`~dfmpc.core.prediction.AdmissibleSet.least_widening`); ``"none"`` reports
        ``invalid_state`` / ``empty_admissible_set`` and leaves the step to the fallback (the
        shifted candidate, else the emergency input).
    widen_margin:
        Extra widening of every row the recovery moves, so that the widened ``W_k`` keeps an
        interior along it [m/s^2 for rows of ``V``, m and m/s for rows of ``O(t)``].
    candidate_band:
        Rows whose certified margin under the shifted candidate is below this value join the first
        master's working set [constraint units: m, m/s, m/s^2].
    unconstrained_shortcut:
        Before any QP, try the unconstrained optimum built from the checked candidate's gains
        (:meth:`~dfmpc.controllers.dfmpc.DFMPC.solve`): when it keeps every row's back-off it is
        the exact optimum, certified by one matrix-vector product.
    """

    recovery: str = "resolve"
    widen_margin: float = 1e-3
    candidate_band: float = 0.5
    unconstrained_shortcut: bool = True

    def __post_init__(self) -> None:
        if self.recovery not in RECOVERY:
            raise ValidationError("recovery", f"one of {list(RECOVERY)}", self.recovery)
        for name in ("widen_margin", "candidate_band"):
            value = getattr(self, name)
            if (
                isinstance(value, bool)
                or not isinstance(value, (int, float))
                or not (np.isfinite(value) and value >= 0)
            ):
                raise ValidationError(name, "a finite number >= 0", value)
        if not isinstance(self.unconstrained_shortcut, bool):
            raise ValidationError("unconstrained_shortcut", "true or false", self.unconstrained_shortcut)
