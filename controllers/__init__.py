"""Layer 3 - controllers with one small interface.

``solve(x, o, k) -> Solution`` (stateless) and closed-loop ``act(x, o, k) -> StepResult``:
:class:`~dfmpc.controllers.dfmpc.DFMPC` / :class:`~dfmpc.controllers.dfmpc.DFMPCController` and the
baselines of :mod:`dfmpc.controllers.baselines`.  The safety filter is
:class:`~dfmpc.controllers.filter.SafetyFilter` (``act(x, o, k, proposal)``, wrapped for Gymnasium
by :class:`dfmpc.agents.DFMPCShield`).  The controller and the filter share the receding-horizon
loop of :mod:`dfmpc.controllers.receding`; :class:`~dfmpc.controllers.settings.ControllerSettings`
holds what only they read.
"""

from .base import StepResult
from .baselines import BaselineController, ClairvoyantMPC, MultistageMPC, NominalMPC, OpenLoopRobustMPC
from .dfmpc import DFMPC, DFMPCController, FaultInjector
from .factory import CONTROLLERS, make_controller
from .filter import SafetyFilter
from .settings import ControllerSettings

__all__ = [
    "CONTROLLERS",
    "DFMPC",
    "BaselineController",
    "ClairvoyantMPC",
    "ControllerSettings",
    "DFMPCController",
    "FaultInjector",
    "MultistageMPC",
    "NominalMPC",
    "OpenLoopRobustMPC",
    "SafetyFilter",
    "StepResult",
    "make_controller",
]
