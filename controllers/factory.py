"""The closed-loop controllers by name: :func:`make_controller` and :data:`CONTROLLERS`, the one list
the specs, the evaluation and the CLI use."""

from __future__ import annotations

from typing import Any

from ..core.errors import ValidationError
from ..core.scenario import Scenario, load_scenario
from .base import Controller
from .baselines import BaselineController, ClairvoyantMPC, MultistageMPC, NominalMPC
from .dfmpc import DFMPCController

#: The closed-loop controllers by name (:func:`make_controller`); ``multistage-dompc`` needs the
#: optional extra ``[dompc]``.
CONTROLLERS = ("dfmpc", "open-loop-rmpc", "nominal-mpc", "clairvoyant", "multistage", "multistage-dompc")


def make_controller(name: str, scenario: Scenario | str = "paper", **kwargs: Any) -> Controller:
    """Closed-loop controller by name: ``dfmpc``, ``open-loop-rmpc``, ``nominal-mpc``,
    ``clairvoyant``, ``multistage``, ``multistage-dompc`` (do-mpc's solve of the ``multistage`` tree),
    with keyword options of the class."""
    sc = load_scenario(scenario) if isinstance(scenario, str) else scenario
    if name == "dfmpc":
        return DFMPCController(sc, **kwargs)
    if name == "open-loop-rmpc":
        return DFMPCController(sc, feedback=False, **kwargs)
    if name == "nominal-mpc":
        return BaselineController(NominalMPC(sc, **kwargs))
    if name == "clairvoyant":
        return BaselineController(ClairvoyantMPC(sc, **kwargs))
    if name == "multistage":
        return BaselineController(MultistageMPC(sc, **kwargs))
    if name == "multistage-dompc":
        from .dompc import DompcMultistageMPC  # do-mpc is imported only when asked for

        return BaselineController(DompcMultistageMPC(sc, **kwargs))
    raise ValidationError("controller", f"one of {list(CONTROLLERS)}", name)
