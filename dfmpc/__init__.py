"""dfmpc - disturbance-feedback MPC in uncertain dynamic environments.

Public API (imported lazily, so that ``import dfmpc.core`` stays free of cvxpy and gymnasium)::

    import dfmpc
    scenario = dfmpc.load_scenario("paper")
    controller = dfmpc.DFMPC(scenario)
    solution = controller.solve(scenario.x0, scenario.o0, k=0)

``import dfmpc`` also registers the Gymnasium environment ``dfmpc/Platoon-v0`` (as soon as
gymnasium is imported, see :mod:`dfmpc._registration`).
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

_EXPORTS = {
    "load_scenario": "dfmpc.core.scenario",
    "Scenario": "dfmpc.core.scenario",
    "Polytope": "dfmpc.core.polytope",
    "DFMPC": "dfmpc.controllers.dfmpc",
    "DFMPCController": "dfmpc.controllers.dfmpc",
    "SafetyFilter": "dfmpc.controllers.filter",
    "Certificate": "dfmpc.controllers.filter",
    "Solution": "dfmpc.ocp.solution",
    "StepResult": "dfmpc.controllers.dfmpc",
    "OpenLoopRobustMPC": "dfmpc.controllers.baselines",
    "NominalMPC": "dfmpc.controllers.baselines",
    "ClairvoyantMPC": "dfmpc.controllers.baselines",
    "MultistageMPC": "dfmpc.controllers.baselines",
    "check_assumptions": "dfmpc.core.checks",
    "DFMPCPolicy": "dfmpc.agents.policy",
    "DFMPCShield": "dfmpc.agents.shield",
    "load_agent": "dfmpc.agents.saved",
    "PlatoonEnv": "dfmpc.envs.platoon",
    "SafetyStatistics": "dfmpc.envs.statistics",
    "SafetyTally": "dfmpc.envs.statistics",
}

__all__ = sorted(_EXPORTS) + ["__version__"]


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'dfmpc' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return __all__


from . import _registration  # noqa: E402  (registers dfmpc/Platoon-v0 with gymnasium)

_registration.install()
