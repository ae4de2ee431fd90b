"""The observation loop of ``dfmpc calibrate``: every step's environment state and inputs, for any
environment whose state a view gives (``dfmpc/Platoon-v0`` itself, or a shield's adapter)."""

from __future__ import annotations

from typing import Any

import numpy as np


def observe_loop(
    env: Any,
    view: Any,
    ctrl: Any,
    other: Any,
    episodes: int,
    seed: int,
    progress: bool,
    keep: Any = None,
) -> dict[str, Any]:
    """The observation episodes of :func:`dfmpc.experiments.calibrate.observe`: ``view`` (the env or
    a shield adapter) gives the state ``(x, o, k)`` and the action map; the ego is ``ctrl`` (a
    controller) or ``other(x, rng)`` (an action); ``keep(info)`` says whether a step counts (default:
    every step)."""
    from .backends import progress_bar

    sc = view.scenario
    rng = np.random.default_rng(seed)
    rows: list[tuple[int, int, np.ndarray, np.ndarray]] = []
    bar = progress_bar(episodes, "observe", "ep", progress)
    for ep in range(episodes):
        env.reset(seed=seed * 1_000_003 + ep)
        if ctrl is not None:
            ctrl.reset()
        done = False
        while not done:
            x, o, k = view.state
            action = view.physical_to_action(ctrl.act(x, o, k).u, exact=True) if ctrl is not None else other(x, rng)
            _, _, term, trunc, info = env.step(action)
            if keep is None or keep(info):
                rows.append((ep, int(k), o.copy(), np.asarray(info["v"], float).copy()))
            done = term or trunc
        bar.update(1)
    bar.close()
    env.close()
    t = np.array([r[1] for r in rows])
    target = sc.N if getattr(sc, "target_time", None) is None else int(sc.target_time)
    return {
        "episode": np.array([r[0] for r in rows]),
        "t": t,
        "o": np.array([r[2] for r in rows]),
        "v": np.array([r[3] for r in rows]),
        # O(t) of the driving phase applies to o_t for 1 <= t <= N - 1 (o_0 is the given start),
        # the target region from the target time on
        "driving": (t >= 1) & (t < target),
        "target": t >= target,
        "o0": np.asarray(sc.o0, float),
    }
