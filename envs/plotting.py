"""matplotlib figures of platoon episodes (paper, section 4 and its figure of the constraint sets).

* :func:`plot_positions` - positions of the three vehicles over time, with the 6 m bands the
  ego must stay out of;
* :func:`plot_constraint_set` - the ego's (p, v) plane with the current constraint polytope
  ``X(k) = {x : F x + G o(k) <= g}`` (clipped to a plotting box, it is unbounded below in ``v``
  only through the TTC rows and may be unbounded in general), the terminal set ``X_f`` and the
  ego state.

Both take an optional ``ax``; without one they create a figure without pyplot (headless safe).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from dfmpc.core.polytope import Polytope
from dfmpc.core.scenario import Scenario

__all__ = ["constraint_polygon", "plot_constraint_set", "plot_positions"]


def _axes(ax: Any) -> Any:
    if ax is not None:
        return ax
    from matplotlib.figure import Figure

    return Figure(figsize=(7, 4)).add_subplot()


def constraint_polygon(scenario: Scenario, o: np.ndarray, box: tuple[float, float, float, float]) -> np.ndarray:
    """Vertices (counter-clockwise) of ``X(o)`` intersected with ``box = (p_min, p_max, v_min, v_max)``.

    Empty (shape ``(0, 2)``) when the intersection is empty.
    """
    p_min, p_max, v_min, v_max = box
    clip = Polytope.from_box([p_min, v_min], [p_max, v_max], name="plot box")
    return scenario.X(o).intersect(clip).vertices_2d()


def plot_positions(trajectory: Mapping[str, np.ndarray], ax: Any = None, min_gap: float = 6.0) -> Any:
    """Time series of ``p_x``, ``p_o1`` and ``p_o2`` [m] of ``env.unwrapped.trajectory()``.

    The shaded bands are the ``min_gap`` zones in front of the follower and behind the leader
    (rows 0 and 1 of ``F x + G o <= g``); the dotted line is the red light at ``p = 0``.
    """
    ax = _axes(ax)
    t = np.asarray(trajectory["t"], float)
    x = np.asarray(trajectory["x"], float)
    o = np.asarray(trajectory["o"], float)
    ax.plot(t, o[:, 0], color="tab:blue", label="leader $p_{o1}$")
    ax.plot(t, x[:, 0], color="tab:green", lw=2, label="ego $p_x$")
    ax.plot(t, o[:, 2], color="tab:orange", label="follower $p_{o2}$")
    ax.fill_between(t, o[:, 0] - min_gap, o[:, 0], color="tab:blue", alpha=0.15, lw=0)
    ax.fill_between(t, o[:, 2], o[:, 2] + min_gap, color="tab:orange", alpha=0.15, lw=0)
    ax.axhline(0.0, color="red", ls=":", lw=1, label="red light")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("position [m]")
    ax.legend(loc="best", fontsize="small")
    return ax


def plot_constraint_set(
    scenario: Scenario,
    o: np.ndarray,
    x: np.ndarray | None = None,
    ax: Any = None,
    box: tuple[float, float, float, float] | None = None,
    show_terminal: bool = True,
    label: str = "$\\mathcal{X}(k)$",
    color: str = "tab:blue",
) -> Any:
    """The (p, v) plane with ``X(k)`` for the environment state ``o`` [m, m/s], ``X_f`` and the ego ``x``.

    ``box = (p_min, p_max, v_min, v_max)`` clips the possibly unbounded ``X(k)``; by default it
    spans the two neighbours (plus 10 m) and speeds in [-1, 13] m/s.
    """
    ax = _axes(ax)
    o = np.asarray(o, float)
    if box is None:
        lows = [o[2] - 10.0] if scenario.is_platoon else [-100.0]
        highs = [o[0] + 10.0] if scenario.is_platoon else [100.0]
        if x is not None:
            lows.append(float(x[0]) - 10.0)
            highs.append(float(x[0]) + 10.0)
        box = (min(lows), max(highs), -1.0, 13.0)
    polygon = constraint_polygon(scenario, o, box)
    if polygon.shape[0] >= 3:
        ax.fill(polygon[:, 0], polygon[:, 1], color=color, alpha=0.3, label=label)
    else:
        ax.plot([], [], color=color, label=f"{label} (empty)")
    if show_terminal:
        terminal = scenario.terminal.X_f.vertices_2d()
        if terminal.shape[0] >= 3:
            ax.fill(terminal[:, 0], terminal[:, 1], color="tab:green", alpha=0.5, label="$\\mathcal{X}_f$")
    if x is not None:
        ax.plot([x[0]], [x[1]], "k*", ms=10, label="ego $x$")
    ax.set_xlim(box[0], box[1])
    ax.set_ylim(box[2], box[3])
    ax.set_xlabel("$p_x$ [m]")
    ax.set_ylabel("$v_x$ [m/s]")
    ax.legend(loc="best", fontsize="small")
    return ax
