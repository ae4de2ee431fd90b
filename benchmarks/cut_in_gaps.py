"""The room the DFMPC keeps for a car that may cut in, and its gaps once the car has merged, next to a
clairvoyant MPC.

``python benchmarks/cut_in_gaps.py [--seeds 3] [--out docs/bench/cut-in/gaps.json] [--write-docs]``

For every merge step of the window (``dfmpc/CutIn-v0``, the ``uniform`` driver, the scenario's start)
and for no merge, a few driver seeds: one closed loop of 30 steps with the DFMPC and one with the
clairvoyant MPC (``ClairvoyantMPC``: told the humans' true inputs and the merge step, so it need not
be robust; it keeps the same rows).  Recorded per episode, from the cars' positions and speeds: the
smallest gap ``p_c - p_a - 6`` and time-to-collision gap ``(p_c + tau v_c) - (p_a + tau v_a) - 5`` to
the car from its merge on (both >= 0 when the rows hold), the gap ``p_c - p_a`` at the step before
the merge (the room kept), the first step at which the automated car is within 1 m and 0.5 m/s of
its stop, and the episode's stage cost.  The table goes to the block ``cut-in-gaps`` of
docs/scenarios.md (``--write-docs``).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "scenarios.md"


def episode(controller: Any, merge: int | None, seed: int, steps: int = 30) -> dict[str, Any]:
    import gymnasium as gym

    env = gym.make("dfmpc/CutIn-v0", driver="uniform", event_steps={"cut_in": merge}, episode_steps=steps)
    base = env.unwrapped
    env.reset(seed=seed)
    if hasattr(controller, "set_future"):
        controller.set_future(base.future_inputs)
    sc = base.scenario
    ev = sc.events[0]
    c = sc.lane.vehicle(ev.vehicle).index
    gaps, ttcs, room, arrived, cost = [], [], None, None, 0.0
    for _ in range(steps):
        x, o, k = base.state
        u = controller.solve(x, o, k).u0
        _, _, _, _, info = env.step(base.physical_to_action(u, exact=True))
        cost += sc.stage_cost(x, u)
        x1, o1 = info["x"], info["o"]
        if merge is not None and k + 1 == merge:
            room = float(o[c] - x[0])
        if o1[ev.index] >= 0.5:
            gaps.append(float(o1[c] - x1[0] - sc.config.lane.min_gap))
            ttcs.append(float((o1[c] + sc.tau * o1[c + 1]) - (x1[0] + sc.tau * x1[1]) - sc.config.lane.min_ttc_gap))
        if arrived is None and abs(x1[0]) <= 1.0 and abs(x1[1]) <= 0.5:
            arrived = k + 1
    return {
        "merge": merge,
        "seed": seed,
        "min_gap_margin": min(gaps) if gaps else None,
        "min_ttc_margin": min(ttcs) if ttcs else None,
        "room_before": room,
        "arrived": arrived,
        "cost": cost,
    }


def table(records: list[dict[str, Any]], commit: str) -> str:
    lines = [
        f"Commit `{commit}`; `python benchmarks/cut_in_gaps.py`; the `uniform` driver, the scenario's start, "
        f"{len({r['seed'] for r in records})} driver seeds per merge step (means; smallest margins: minima).",
        "",
        "| c merges at step | gap to c the step before [m]: DFMPC | clairvoyant | smallest gap margin after [m]: DFMPC "
        "| clairvoyant | smallest time-to-collision margin after [m]: DFMPC | DFMPC at its stop by | clairvoyant's "
        "| DFMPC cost / clairvoyant's |",
        "|---|---|---|---|---|---|---|---|---|",
    ]

    def mean(rs: list[dict[str, Any]], key: str) -> str:
        vals = [r[key] for r in rs if r[key] is not None]
        return f"{np.mean(vals):.2f}" if vals else "-"

    def least(rs: list[dict[str, Any]], key: str) -> str:
        vals = [r[key] for r in rs if r[key] is not None]
        return f"{min(vals):.2f}" if vals else "-"

    for merge in sorted({r["merge"] for r in records}, key=lambda m: (m is None, m or 0)):
        d = [r for r in records if r["merge"] == merge and r["controller"] == "dfmpc"]
        c = [r for r in records if r["merge"] == merge and r["controller"] == "clairvoyant"]
        ratio = np.mean([r["cost"] for r in d]) / np.mean([r["cost"] for r in c])
        lines.append(
            f"| {'never' if merge is None else merge} | {mean(d, 'room_before')} | {mean(c, 'room_before')} | "
            f"{least(d, 'min_gap_margin')} | {least(c, 'min_gap_margin')} | {least(d, 'min_ttc_margin')} | "
            f"{mean(d, 'arrived')} | {mean(c, 'arrived')} | {ratio:.3f} |"
        )
    return "\n".join(lines)


def measure(args: argparse.Namespace) -> list[dict[str, Any]]:
    from dfmpc.controllers.baselines import ClairvoyantMPC
    from dfmpc.controllers.dfmpc import DFMPC
    from dfmpc.core.scenario import load_scenario

    import dfmpc  # noqa: F401  (registers the ids)

    sc = load_scenario("cut-in")
    ev = sc.events[0]
    records = []
    for merge in [*range(ev.first, ev.last + 1), None]:
        for seed in range(args.seeds):
            for name, controller in (("dfmpc", DFMPC(sc)), ("clairvoyant", ClairvoyantMPC(sc))):
                rec = episode(controller, merge, seed)
                records.append({"controller": name, **rec})
                print(name, merge, seed, rec["min_gap_margin"], rec["arrived"], round(rec["cost"], 1), flush=True)
    return records


def main() -> None:
    from dfmpc.experiments.bench import record_command

    out = ROOT / "docs" / "bench" / "cut-in" / "gaps.json"
    record_command(
        __doc__.splitlines()[0],
        out,
        DOC,
        "cut-in-gaps",
        measure,
        table,
        lambda ap: ap.add_argument("--seeds", type=int, default=3),
    )


if __name__ == "__main__":
    main()
