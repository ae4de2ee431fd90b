"""Layer 3 - controllers with one small interface.

``solve(x, o, k) -> Solution`` (stateless) and closed-loop ``act(x, o, k) -> StepResult``:
:class:`~dfmpc.controllers.dfmpc.DFMPC` / :class:`~dfmpc.controllers.dfmpc.DFMPCController` and the
baselines of :mod:`dfmpc.controllers.baselines`.  The safety filter is ``DFMPCController`` with
``objective="filter"`` (wrapped for Gymnasium by :class:`dfmpc.agents.DFMPCShield`).
"""

from .base import StepResult
from .baselines import (
    CONTROLLERS,
    BaselineController,
    ClairvoyantMPC,
    MultistageMPC,
    NominalMPC,
    OpenLoopRobustMPC,
    make_controller,
)
from .dfmpc import DFMPC, DFMPCController, FaultInjector

__all__ = [
    "CONTROLLERS",
    "DFMPC",
    "BaselineController",
    "ClairvoyantMPC",
    "DFMPCController",
    "FaultInjector",
    "MultistageMPC",
    "NominalMPC",
    "OpenLoopRobustMPC",
    "StepResult",
    "make_controller",
]
