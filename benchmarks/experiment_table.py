"""The README's RL table from an experiment folder (``dfmpc experiment ... --out DIR``).

``python benchmarks/experiment_table.py DIR`` prints it; ``--readme FILE`` writes it between the
``<!-- rl:begin -->`` / ``<!-- rl:end -->`` markers.  Per variant (mean over seeds, evaluation
on the held-out seeds of the driver ``--driver``): the violation rate in training, without the
shield, behind it (with its intervention rate), and the stage cost against the DFMPC's."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

from dfmpc.core.files import print_or_replace_block


def _f(v: float | None, pct: bool = False) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    return f"{100 * v:.1f} %" if pct else f"{v:.2f}"


def table(folder: Path, driver: str) -> str:
    summary = json.loads((folder / "summary.json").read_text())["rows"]
    info = json.loads((folder / "experiment.json").read_text())
    cfg = info["config"]
    variants = list(cfg["variants"])
    lines = [
        f"`{cfg['name']}` at commit `{info['commit']}`: {cfg['timesteps']} steps per run, seeds {cfg['seeds']}, "
        f"trained on `{', '.join(cfg['drivers'])}`, evaluated on {cfg['evaluation']['episodes']} held-out episodes "
        f"of `{driver}`{' from random starts' if cfg['evaluation'].get('random_start') else ''} (stage cost behind "
        "the shield where the agent was evaluated with it); training "
        f"{info['training_wall_time_s_sum_of_runs'] / 60:.0f} min summed over runs.",
        "",
        "| variant | violations in training | violations, no shield | violations / interventions, shield "
        "| stage cost / DFMPC |",
        "|---|---|---|---|---|",
    ]
    for v in variants:
        rows = [r for r in summary if r["variant"] == v and r["eval_driver"] == driver]
        off = next((r for r in rows if not r["eval_shield"]), None)
        on = next((r for r in rows if r["eval_shield"]), None)
        shielded = f"{_f(on['violation_rate'], True)} / {_f(on['intervention_rate'], True)}" if on is not None else "-"
        train = rows[0]["train_violation_rate"] if rows else None
        cost = on["stage_cost_to_dfmpc"] if on is not None else (off["stage_cost_to_dfmpc"] if off else None)
        lines.append(
            f"| {v} | {_f(train, True)} | {_f(off['violation_rate'], True) if off else '-'} | {shielded} | {_f(cost)} |"
        )
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("folder", type=Path)
    ap.add_argument("--driver", default="uniform")
    ap.add_argument("--readme", type=Path)
    args = ap.parse_args()
    text = table(args.folder, args.driver)
    print_or_replace_block(text, args.readme, "rl")


if __name__ == "__main__":
    main()
