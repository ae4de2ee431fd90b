"""Layer 5 - what a user imports to put a learner behind the controller: the shield, the policy
wrapper, SB3 training and its callbacks, saved agents with their observation scaling, the
Lagrangian baseline (the experiments the CLI runs are in :mod:`dfmpc.experiments`).

The shields (``DFMPCShield`` and its baselines ``NominalShield`` and ``CBFShield``, built by name with
``make_shield``) and ``DFMPCPolicy`` are imported lazily so that ``import dfmpc.agents`` stays cheap.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "DFMPCShield": "dfmpc.agents.shield",
    "NominalShield": "dfmpc.agents.shield",
    "CBFShield": "dfmpc.agents.shield",
    "make_shield": "dfmpc.agents.shield",
    "Proposal": "dfmpc.agents.shield",
    "DFMPCPolicy": "dfmpc.agents.policy",
    "load_agent": "dfmpc.agents.saved",
    "save_agent": "dfmpc.agents.saved",
    "ScaledObservation": "dfmpc.agents.saved",
    "CostPenalty": "dfmpc.agents.lagrangian",
    "LagrangianCallback": "dfmpc.agents.lagrangian",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'dfmpc.agents' has no attribute {name!r}")
    return getattr(importlib.import_module(module), name)
