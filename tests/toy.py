"""The toy linear scenario the tests share (a double integrator next to a 1-D environment)."""

from __future__ import annotations

import copy
from typing import Any

TOY: dict[str, Any] = {
    "name": "toy",
    "kind": "linear",
    "horizon": 5,
    "linear": {
        "A": [[1.0, 1.0], [0.0, 1.0]],
        "B": [[0.5], [1.0]],
        "T": [[1.0]],
        "S": [[1.0]],
        "F": [[1.0, 0.0]],
        "G": [[-1.0]],
        "g": [0.0],
        "input_set": {"H": [[1.0], [-1.0]], "h": [1.0, 1.0]},
        "environment_input_set": {"H": [[1.0], [-1.0]], "h": [0.1, 0.1]},
        "state_sets": [{"from": 0, "to": None, "H": [[1.0], [-1.0]], "h": [5.0, 5.0]}],
    },
    "terminal": {"box": {"lower": [-1.0, -1.0], "upper": [1.0, 1.0]}},
    "initial": {"x": [0.0, 0.0], "o": [1.0]},
}


def toy_config(**changes: Any) -> dict[str, Any]:
    """A fresh copy of :data:`TOY`; ``"section.field"`` keys replace one field, plain keys a section."""
    base = copy.deepcopy(TOY)
    for key, value in changes.items():
        section, _, name = key.partition(".")
        if name:
            base[section][name] = value
        else:
            base[section] = value
    return base


def binding_toy_config() -> dict[str, Any]:
    """The toy with a follower behind the ego instead of a leader ahead, whose robust rows bind at
    the start (the plain toy's terminal set leaves them slack): tests of the baselines and the CLI."""
    return toy_config(
        **{
            "linear.F": [[-1.0, 0.0]],
            "linear.G": [[1.0]],
            "linear.environment_input_set": {"H": [[1.0], [-1.0]], "h": [0.25, 0.1]},
            "linear.state_sets": [{"from": 0, "to": None, "H": [[1.0], [-1.0]], "h": [-0.5, 5.0]}],
            "initial": {"x": [-2.0, 0.0], "o": [-2.0]},
            "cost": {"Q": [[0.1, 0.0], [0.0, 1.0]], "R": [[10.0]]},
        }
    )
