"""The events' switching steps in simulation (:mod:`dfmpc.core.events`): a light that turns green,
a car that cuts in.

In simulation an event is binary: at every reset the environment draws each event's switching step
``t_s`` uniformly from its window, and for an event that may not happen (a cut-in) "never"
(``None``) as one more outcome, or takes the step that ``event_steps`` fixes; the event's
input is ``v_e(t) = 1`` at ``t = t_s - 1`` and 0 otherwise, so its indicator is 0 before ``t_s`` and 1
from it on.  Every such sequence is a vertex of the events' admissible set, so the standing
assumption holds whatever the draw.  The scenario's ``O(t)`` and ``V`` are products of a humans'
part and the events' part (:attr:`~dfmpc.core.scenario.Scenario.without_events`), so the human
drivers move the humans in the scenario without events, and the two draws are independent.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from dfmpc.core.errors import ValidationError
from dfmpc.core.events import Event, event_inputs
from dfmpc.core.scenario import Scenario

__all__ = ["EventSchedule"]


class EventSchedule:
    """The switching steps of a scenario's events for one episode, and the inputs they give."""

    def __init__(self, scenario: Scenario, fixed: Mapping[str, Any] | None = None, field: str = "event_steps") -> None:
        self.events: tuple[Event, ...] = scenario.events
        self.fixed = self.checked(fixed or {}, field)
        self.switch: dict[str, int | None] = {}
        self._inputs = np.zeros((0, len(self.events)))

    def checked(self, steps: Mapping[str, Any], field: str) -> dict[str, int | None]:
        """``steps`` (event name -> switching step) validated against the events and their windows."""
        if not isinstance(steps, Mapping):
            raise ValidationError(field, "a mapping of event names to switching steps", steps)
        by_name = {e.name: e for e in self.events}
        out = {}
        for name, step in steps.items():
            if name not in by_name:
                raise ValidationError(f"{field}.{name}", f"the name of an event among {sorted(by_name)}", name)
            out[name] = by_name[name].check_switch(step, f"{field}.{name}")
        return out

    def reset(self, rng: np.random.Generator, steps: int, fixed: Mapping[str, Any] | None = None) -> None:
        """Draw the episode's switching steps (in the order of the events) for ``steps`` steps."""
        chosen = {**self.fixed, **(self.checked(fixed, "options.event_steps") if fixed else {})}
        self.switch = {}
        for e in self.events:
            drawn = e.draw(rng)  # drawn even when fixed: the same stream either way
            self.switch[e.name] = chosen.get(e.name, drawn)
        self._inputs = event_inputs(self.events, steps, [self.switch[e.name] for e in self.events])
        self._inputs.setflags(write=False)

    def join(self, humans: np.ndarray, t: int) -> np.ndarray:
        """The environment input ``v(t)``: the humans' inputs, then the events' ``v_e(t)``."""
        return np.concatenate([humans, self._inputs[t]]) if self.events else humans

    def join_future(self, humans: np.ndarray | None, k: int, N: int) -> np.ndarray | None:
        """The flattened ``v(k), ..., v(k + N - 1)`` of the humans' planned inputs (``None`` for a
        reactive driver) and the events' inputs."""
        if humans is None or not self.events:
            return humans
        return np.hstack([humans.reshape(N, -1), self._inputs[k : k + N]]).ravel()

    def states(self, o: np.ndarray) -> dict[str, dict[str, float]]:
        """``info["events"]``: each event's indicator and delayed indicator in ``o``."""
        return {e.name: {"happened": float(o[e.index]), "before": float(o[e.index + 1])} for e in self.events}
