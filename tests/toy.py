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
