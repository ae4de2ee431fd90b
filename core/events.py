"""Discrete events at an uncertain step, as environment states with monotone dynamics (``lane.events``).

An event (a light that turns green) happens once, at a step ``t_s`` that the controller does not
know, inside a window ``first <= t_s <= last`` given in the YAML.  It is an environment state, so the
paper's framework covers it unchanged:

* its **indicator** ``e_t`` (0 before the event, 1 from ``t_s`` on) has the input ``v_e in [0, 1]``
  and the dynamics ``e_(t+1) = e_t + v_e``; ``O(t)`` fixes ``e_t = 0`` for ``t < first`` and
  ``e_t = 1`` for ``t >= last``, and keeps ``0 <= e_t <= 1`` in between;
* its **delayed indicator** ``d_t = e_(t-1)`` (no input: ``d_(t+1) = e_t``) tells whether the event
  had happened one step earlier, which is what a row about the step just driven needs.

The set of indicator sequences that these sets allow is an integral polytope: its vertices are
exactly the sequences ``0..0 1..1``, one per switching time, so a policy that is robust over it is
robust for every switching time.  Its feedback on ``e`` lets the controller react once the event is
observed.  In simulation an event is binary: the environment draws a switching time.

**The light** (``kind: light``) turns green at ``t_s``.  It is red during ``[t, t+1)`` when
``e_t = 0`` and green when ``e_t = 1``.  For every automated vehicle that it concerns (default: all),
the stop-line row ``p(t) <= position + M d_t`` keeps the vehicle behind the line at every step that
follows a red one: a vehicle crosses during ``[t, t+1)`` only when the light was green at ``t``.
``M`` (``big_m``) is large enough for the row never to bind once the light is green (``dfmpc check``
verifies it on the terminal set).  The humans behind a concerned automated vehicle are predicted to
stay ``hold_back`` metres behind the line until the window's last step: the automated vehicle may
have to wait at the line until then, and the prediction is independent of the light, so that the
light's sequences stay the integral set above and the human drivers need not know the light.  The
target region (Assumption 3) begins after the window (``last + 1 <= target_time``), when the light
is green for certain; the automated vehicles' stops (``x = 0``) are then past the line.

**The cut-in** (``kind: cut_in``) is a human-driven car ``C`` in the next lane (``lane: 1`` in the
vehicle list) that merges in front of one automated vehicle ``a``, behind the vehicle ahead of it (the
leader ``L``), at a step of the window or not at all.  Its indicator ``m_t`` is 1 once ``C`` has merged.
``O(t)`` fixes ``m_t = 0`` before the window and ``m_t = d_t`` after it (no merge after the window's
last step), so the admissible sequences are ``0..0`` and ``0..0 1..1`` switching inside the window,
again an integral set.  The rows ``p_a - p_C <= -min_gap`` and
``(p_a + tau v_a) - (p_C + tau v_C) <= -min_ttc_gap`` hold once ``C`` has merged: they carry
``+ M m_t`` on the left and ``+ M`` on the right, so that with ``m_t = 0`` they never bind.  ``x_t`` is
set before ``m_t`` is observed, so the automated vehicle keeps room for a merge at every step where
one may happen, and closes up once the window has passed without one.  ``C`` is predicted to drive
``band = [near, far]`` metres behind ``L`` (and with the time-to-collision and speed-difference rows
of two humans at ``near``), merged or not: the prediction is independent of the merge, so the drivers
need not know it.  In the target region ``C`` is past ``a``'s stop like a leader.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, Optional

import numpy as np

from .errors import ValidationError
from .polytope import Polytope
from .prediction import TimeWindow

__all__ = ["Event", "EventConfig", "combine_windows", "event_bounds", "event_inputs", "settled"]


@dataclass(frozen=True)
class EventConfig:
    """One event of a lane (``lane.events``); a light by default."""

    window: tuple[int, int]  # first and last step at which the event may happen [steps]
    kind: Literal["light", "cut_in"] = "light"
    name: Optional[str] = None  # default: the kind
    position: float = 0.0  # light: road position of the stop line [m]
    vehicles: Optional[tuple[str, ...]] = None  # light: the automated vehicles that stop at it; null: all
    big_m: Optional[float] = None  # light: M of the stop-line rows [m]; null: 100 m past the farthest stop
    hold_back: Optional[float] = None  # light: humans behind stay this far behind the line [m]; null: 13
    vehicle: Optional[str] = None  # cut_in: the human of lane 1 that may merge
    band: Optional[tuple[float, float]] = None  # cut_in: [near, far] behind its leader [m]; null: [min_gap, 14]


@dataclass(frozen=True)
class Event:
    """A built event: its window, where its states and input sit in ``o`` and ``v``, and its rows."""

    name: str
    kind: str
    first: int  # first step at which it may happen [steps]
    last: int  # last step at which it may happen [steps]
    index: int  # o[index] is the indicator e_t, o[index + 1] the delayed indicator d_t
    input: int  # v[input] is the indicator's input v_e
    rows: tuple[int, ...]  # the rows of F x + G o <= g that the event switches off (a light) or on (a cut-in)
    position: float = 0.0  # light: the stop line [m]
    vehicles: tuple[str, ...] = ()  # the automated vehicles it concerns
    vehicle: str = ""  # cut_in: the merging human

    @property
    def optional(self) -> bool:
        """Whether the event may also not happen at all (a cut-in; a light always turns green)."""
        return self.kind == "cut_in"

    def inputs(self, steps: int, switch: int | None) -> np.ndarray:
        """The indicator's inputs ``v_e(0), ..., v_e(steps - 1)`` for the switching step ``switch``."""
        v = np.zeros(steps)
        if switch is not None and 1 <= switch <= steps:
            v[switch - 1] = 1.0
        return v

    def draw(self, rng: np.random.Generator) -> int | None:
        """A switching step drawn uniformly from the window, and for an optional event "never"
        (``None``) as one more outcome (the environment's and the bench's draw)."""
        step = int(rng.integers(self.first, self.last + 1 + int(self.optional)))
        return None if step > self.last else step

    def check_switch(self, switch: int | None, field: str) -> int | None:
        """``switch`` as a step inside the window (or ``None``, never, for an optional event), else
        :class:`ValidationError` naming ``field``."""
        if switch is None and self.optional:
            return None
        if isinstance(switch, bool) or not isinstance(switch, (int, np.integer)):
            raise ValidationError(field, f"an integer step in [{self.first}, {self.last}]", switch)
        if not self.first <= int(switch) <= self.last:
            raise ValidationError(field, f"a step in the window [{self.first}, {self.last}] of {self.name!r}", switch)
        return int(switch)


def check_window(config: EventConfig, field: str, target_time: int) -> tuple[int, int]:
    """The window as ``(first, last)``: ``1 <= first <= last`` and ``last + 1 <= target_time``."""
    if len(config.window) != 2:
        raise ValidationError(f"{field}.window", "two steps [first, last]", list(config.window))
    first, last = (int(t) for t in config.window)
    if first < 1 or first > last:
        raise ValidationError(f"{field}.window", "steps 1 <= first <= last", list(config.window))
    if last + 1 > target_time:
        raise ValidationError(
            f"{field}.window",
            f"a last step <= {target_time - 1} (the target region, from step {target_time}, needs the event done)",
            list(config.window),
        )
    return first, last


def event_bounds(event: Event, t: int) -> tuple[tuple[float, float], tuple[float, float]]:
    """``O(t)``'s bounds on ``(e_t, d_t)`` (see the module docstring); an optional event's
    indicator stays free after its window, where ``e_t = d_t`` (:func:`settled`) instead."""
    done = 0.0 if event.optional else 1.0
    e = (0.0, 0.0) if t < event.first else (done, 1.0) if t >= event.last else (0.0, 1.0)
    d = (0.0, 0.0) if t <= event.first else (done, 1.0) if t > event.last else (0.0, 1.0)
    return e, d


def settled(event: Event, t: int) -> bool:
    """Whether ``O(t)`` holds the row ``e_t = d_t``: an optional event after its window (no switch
    after the last step; a light is fixed to 1 there instead)."""
    return event.optional and t > event.last


def combine_windows(human: list[TimeWindow], events: tuple[Event, ...], n_h: int) -> list[TimeWindow]:
    """``O(t)`` of the humans' windows and the events' bounds, as one list of windows over ``o``.

    The events' states follow the humans' (``o = (o_humans, e_1, d_1, e_2, d_2, ...)``); every window
    is the product of the humans' set and the events' intervals, split at every step where one of
    them changes.
    """
    if not events:
        return human
    starts = {w.start for w in human}
    for ev in events:
        starts |= {ev.first, ev.first + 1, ev.last, ev.last + 1}
    ordered = sorted(starts)
    n_e = 2 * len(events)
    windows = []
    for i, a in enumerate(ordered):
        stop = ordered[i + 1] - 1 if i + 1 < len(ordered) else None
        base = next(w.set for w in human if w.start <= a and (w.stop is None or a <= w.stop))
        rows = [np.hstack([base.H, np.zeros((base.n_rows, n_e))])]
        bounds = [base.h]
        for j, ev in enumerate(events):
            # d_t = e_(t-1): its bounds repeat e's of the step before, so only O(0) (a start) and the
            # target region (whose rows the terminal set needs bounded) state them
            cols = (n_h + 2 * j, n_h + 2 * j + 1) if stop is None or a == 0 else (n_h + 2 * j,)
            for col, (lo, hi) in zip(cols, event_bounds(ev, a)):
                r = np.zeros((2, n_h + n_e))
                r[0, col], r[1, col] = 1.0, -1.0
                rows.append(r)
                bounds.append(np.array([hi, -lo]))
            if settled(ev, a):  # e_t - d_t = 0, as two rows
                r = np.zeros((2, n_h + n_e))
                r[0, n_h + 2 * j], r[0, n_h + 2 * j + 1] = 1.0, -1.0
                r[1] = -r[0]
                rows.append(r)
                bounds.append(np.zeros(2))
        windows.append(TimeWindow(a, stop, Polytope(np.vstack(rows), np.concatenate(bounds), name=base.name)))
    return windows


def event_inputs(events: tuple[Event, ...], steps: int, switches: list[int | None]) -> np.ndarray:
    """The events' inputs over ``steps`` steps for their switching steps, shape ``(steps, len(events))``."""
    cols = [e.inputs(steps, s) for e, s in zip(events, switches)]
    return np.stack(cols, axis=1) if cols else np.zeros((steps, 0))
