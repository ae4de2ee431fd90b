"""The task table (benchmarks/task_table.py) on a folder whose numbers are known by hand."""

from __future__ import annotations

import gzip
import json
from pathlib import Path

import pytest
from test_docs import _benchmark


def _folder(tmp_path: Path) -> Path:
    folder = tmp_path / "task-x"
    (folder / "evaluation").mkdir(parents=True)
    cfg = {
        "name": "task-x",
        "scenario": "light",
        "reward": "crossing",
        "variants": {"ppo-shield": {}},
        "evaluation": {"episodes": 3, "random_start": True, "shield_mode": "exact"},
    }
    (folder / "experiment.json").write_text(json.dumps({"config": cfg, "commit": "abc1234"}))
    rets = {
        "dfmpc": [-20.0, -22.0, -24.0],
        "dfmpc:plan.cost.R=[[10.0]]": [-18.0, -19.0, -20.0],  # the best DFMPC: mean -19
        "task-clairvoyant": [-8.0, -9.0, -10.0],  # mean -9: a gap of 10
    }
    records = []
    for c, values in rets.items():
        records += [{"controller": c, "driver": "uniform", "episode": e, "ret": v} for e, v in enumerate(values)]
    agent = "ppo:../runs/ppo-shield/uniform/seed{}/model.zip"
    for seed, values in ((0, [-12.0, -14.0, -16.0]), (1, [-16.0, -16.0, -16.0])):  # mean -15
        for e, v in enumerate(values):
            common = {"driver": "uniform", "episode": e, "steps": 30}
            records.append(
                {
                    "controller": agent.format(seed) + "+shield:mode=exact",
                    "ret": v,
                    "violations": 0,
                    "interventions": 3,
                    **common,
                }
            )
            records.append(
                {
                    "controller": agent.format(seed),
                    "ret": v - 1,
                    "violations": 1 if e == 0 else 0,
                    "interventions": 0,
                    **common,
                }
            )
    with gzip.open(folder / "evaluation" / "episodes.jsonl.gz", "wt") as fh:
        fh.write("\n".join(json.dumps(r) for r in records) + "\n")
    return folder


def test_the_task_table_is_the_hand_computed_comparison(tmp_path):
    module = _benchmark("task_table")
    text = module.table([_folder(tmp_path)])
    row = next(line for line in text.splitlines() if line.startswith("| x | ppo-shield"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[2] == "-15.00"  # the agent's mean over seeds and episodes
    assert cells[3].startswith("+4.00 [")  # -15 - (-19), against the best DFMPC (not the own weights)
    assert cells[4].startswith("40 % [")  # 4 of the gap of 10 to the clairvoyant
    assert cells[5] == f"{100 * 2 / 180:.1f} %"  # 2 violating steps of 6 x 30 without the shield
    assert cells[6] == "0.0 %" and cells[7] == f"{100 * 18 / 180:.1f} %"
    assert "best DFMPC `dfmpc:plan.cost.R=[[10.0]]` -19.00, own weights -22.00; clairvoyant -9.00" in text
    assert "`task-x` at `abc1234`" in text


def test_the_bootstrap_interval_holds_the_point_and_shrinks_to_it_without_spread():
    import numpy as np

    module = _benchmark("task_table")
    rng = np.random.default_rng(0)
    same = module.bootstrap(np.full((3, 5), -15.0), np.full(5, -19.0), np.full(5, -9.0), rng)
    assert same["diff"] == pytest.approx((4.0, 4.0, 4.0)) and same["share"] == pytest.approx((0.4, 0.4, 0.4))
    spread = module.bootstrap(rng.normal(-15, 2, (3, 20)), rng.normal(-19, 1, 20), np.full(20, -9.0), rng)
    assert spread["diff"][1] < spread["diff"][0] < spread["diff"][2]
