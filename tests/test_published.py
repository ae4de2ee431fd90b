"""The published shielded-RL evaluation is reproducible from the committed agents.

``docs/experiments/shielded-rl/runs/<variant>/uniform/seed<N>/model.zip`` are the 24 trained
agents that ``docs/experiments/shielded-rl/evaluation/`` evaluated (where they were named by the
paths of the machine that trained them).  Re-running some of their episodes with today's code must
give the committed records: the same violations, interventions and fallbacks, and the same stage
cost.  This fails if a committed model is not the evaluated one, or if the environment, the drivers
or the shield changed what these episodes do (then the published tables are stale).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

pytest.importorskip("stable_baselines3")

from dfmpc.experiments.evaluate import EpisodeRunner, episode_seed, parse_controller, read_records  # noqa: E402

DOCS = Path(__file__).resolve().parents[1] / "docs" / "experiments" / "shielded-rl"
TRAINED_AT = "/work/exp-goal/out20k/runs"  # the agents' paths in the committed records
SEED = 1000  # evaluation/run.json
COUNTS = ("steps", "violations", "interventions", "fallbacks", "infeasible", "assumption_failures")

CELLS = [  # (agent, driver, episodes)
    ("ppo:ppo/uniform/seed0/model.zip", "uniform", (0, 1)),
    ("sac:sac-shield-proposed/uniform/seed1/model.zip", "idm", (0, 1)),
    ("ppo:ppo-shield-beta/uniform/seed2/model.zip+shield", "uniform", (3,)),
]


@pytest.fixture(scope="module")
def published() -> dict[tuple[str, str, int], dict]:
    run = json.loads((DOCS / "evaluation" / "run.json").read_text())
    assert run["seed"] == SEED and run["random_start"] is True and run["scenario"] == "paper"
    records = read_records(DOCS / "evaluation" / "episodes.jsonl.gz")
    return {(r["controller"], r["driver"], r["episode"]): r for r in records}


def test_every_evaluated_agent_is_committed(published):
    agents = {c.split(":", 1)[1].removesuffix("+shield") for c, _, _ in published if c.startswith(("ppo:", "sac:"))}
    assert len(agents) == 24
    for path in agents:
        assert path.startswith(TRAINED_AT + "/"), path
        assert (DOCS / "runs" / path[len(TRAINED_AT) + 1 :]).is_file(), path


@pytest.mark.parametrize("agent,driver,episodes", CELLS, ids=[f"{a.split('/')[0]}-{d}" for a, d, _ in CELLS])
def test_committed_agents_reproduce_the_published_records(published, agent, driver, episodes):
    algo, rel = agent.split(":", 1)
    here = parse_controller(f"{algo}:{DOCS / 'runs' / rel}")
    runner = EpisodeRunner("paper", None, random_start=True)
    for e in episodes:
        new = runner.run(here, driver, e, episode_seed(SEED, driver, e))
        old = published[(f"{algo}:{TRAINED_AT}/{rel}", driver, e)]
        assert new["seed"] == old["seed"]
        for key in COUNTS:
            assert new[key] == old[key], (agent, driver, e, key)
        assert new["stage_cost"] == pytest.approx(old["stage_cost"], rel=1e-7)
        assert new["max_violation"] == pytest.approx(old["max_violation"], rel=1e-7, abs=1e-9)
        assert new["correction"] == pytest.approx(old["correction"], rel=1e-6, abs=1e-9)
