"""How soon the DFMPC crosses the uncertain light after it turns green, next to a clairvoyant MPC.

``python benchmarks/light_crossing.py [--seeds 3] [--out docs/bench/light/crossing.json]``

For every switching step of the light's window (``dfmpc/UncertainLight-v0``, the ``uniform`` driver,
the scenario's start) and a few driver seeds, one closed loop of 30 steps with the DFMPC and one with
the clairvoyant MPC (``ClairvoyantMPC``: told the humans' true inputs and the switching step, so it
need not be robust; it keeps the same rows).  Recorded per episode: the step ``k`` during which the car
crosses the stop line (``p(k) <= line < p(k + 1)``: it may cross only once the light is green at
``k``), its speed then, the first step at which it is within 1 m and 0.5 m/s of its stop, the
episode's stage cost ``sum l(x, u)``, whether it crossed on red (never, for either), and the
DFMPC's solve times.  The summary table goes to the README block ``light-crossing`` of
docs/scenarios.md (``--write-docs``).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "scenarios.md"


def episode(controller: Any, switch: int, seed: int, steps: int = 30) -> dict[str, Any]:
    import gymnasium as gym

    env = gym.make("dfmpc/UncertainLight-v0", driver="uniform", event_steps={"light": switch}, episode_steps=steps)
    base = env.unwrapped
    env.reset(seed=seed)
    if hasattr(controller, "set_future"):
        controller.set_future(base.future_inputs)
    controller.reset() if hasattr(controller, "reset") else None
    sc = base.scenario
    ev = sc.events[0]
    stop = sc.lane.automated[0].stop
    crossed, speed, arrived, on_red, cost, times = None, None, None, False, 0.0, []
    for _ in range(steps):
        x, o, k = base.state
        t0 = time.perf_counter()
        sol = controller.solve(x, o, k)
        times.append(time.perf_counter() - t0)
        _, _, _, _, info = env.step(base.physical_to_action(sol.u0, exact=True))
        cost += sc.stage_cost(x, sol.u0)
        p_before, p_after = x[0] + stop, info["x"][0] + stop
        if p_before <= ev.position < p_after and crossed is None:
            crossed, speed = k, float(x[1])
            on_red = on_red or bool(o[ev.index] < 0.5)
        if arrived is None and abs(info["x"][0]) <= 1.0 and abs(info["x"][1]) <= 0.5:
            arrived = k + 1
    return {
        "switch": switch,
        "seed": seed,
        "crossed": crossed,
        "speed_at_line": speed,
        "arrived": arrived,
        "crossed_on_red": on_red,
        "cost": cost,
        "solve_ms": [1e3 * t for t in times],
    }


def table(records: list[dict[str, Any]], commit: str) -> str:
    lines = [
        f"Commit `{commit}`; `python benchmarks/light_crossing.py`; the `uniform` driver, the scenario's start, "
        f"{len({r['seed'] for r in records})} driver seeds per switching step (means).",
        "",
        "| green at step | DFMPC crosses during step | clairvoyant crosses | DFMPC speed as it starts across [m/s] "
        "| clairvoyant's | DFMPC at its stop by | clairvoyant's | DFMPC cost / clairvoyant's | crossed on red |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for s in sorted({r["switch"] for r in records}):
        d = [r for r in records if r["switch"] == s and r["controller"] == "dfmpc"]
        c = [r for r in records if r["switch"] == s and r["controller"] == "clairvoyant"]

        def mean(rs: list[dict[str, Any]], key: str) -> float:
            return float(np.mean([r[key] for r in rs]))

        red = sum(r["crossed_on_red"] for r in d + c)
        lines.append(
            f"| {s} | {mean(d, 'crossed'):.1f} | {mean(c, 'crossed'):.1f} | {mean(d, 'speed_at_line'):.2f} | "
            f"{mean(c, 'speed_at_line'):.2f} | {mean(d, 'arrived'):.1f} | {mean(c, 'arrived'):.1f} | "
            f"{mean(d, 'cost') / mean(c, 'cost'):.3f} | {red} |"
        )
    return "\n".join(lines)


def measure(args: argparse.Namespace) -> list[dict[str, Any]]:
    from dfmpc.controllers.baselines import ClairvoyantMPC
    from dfmpc.controllers.dfmpc import DFMPC
    from dfmpc.core.scenario import load_scenario

    import dfmpc  # noqa: F401  (registers the ids)

    sc = load_scenario("light")
    ev = sc.events[0]
    records = []
    for switch in range(ev.first, ev.last + 1):
        for seed in range(args.seeds):
            for name, controller in (("dfmpc", DFMPC(sc)), ("clairvoyant", ClairvoyantMPC(sc))):
                rec = episode(controller, switch, seed)
                records.append({"controller": name, **rec})
                print(name, switch, seed, rec["crossed"], rec["arrived"], round(rec["cost"], 1), flush=True)
    return records


def main() -> None:
    from dfmpc.experiments.bench import record_command

    out = ROOT / "docs" / "bench" / "light" / "crossing.json"
    record_command(
        __doc__.splitlines()[0],
        out,
        DOC,
        "light-crossing",
        measure,
        table,
        lambda ap: ap.add_argument("--seeds", type=int, default=3),
    )


if __name__ == "__main__":
    main()
