"""The published shielded-RL evaluation is reproducible from the committed agents.

``docs/experiments/<grid>/runs/<variant>/uniform/seed<N>/model.zip`` are the trained agents that
``docs/experiments/<grid>/evaluation/`` evaluated (where they were named by the paths of the
machine that trained them), for the 20k grid (``shielded-rl``), the 100k one
(``shielded-rl-100k``), its PPO at beta = 5 (``shielded-rl-100k-beta5``) and the residual agent on
the DFMPC's input (``shielded-rl-residual-dfmpc``, and ``-offered`` behind the shield that takes
the DFMPC's policy).  Re-running some of
their episodes with today's code must give the committed records: the same violations,
interventions and fallbacks, and the same stage cost.  This fails if a committed model is not the
evaluated one, or if the environment, the drivers or the shield changed what these episodes do
(then the published tables are stale).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

pytest.importorskip("stable_baselines3")

from dfmpc.experiments.evaluate import EpisodeRunner, episode_seed, parse_controller, read_records  # noqa: E402

EXPERIMENTS = Path(__file__).resolve().parents[1] / "docs" / "experiments"
SEED = 1000  # evaluation/run.json of both grids
COUNTS = ("steps", "violations", "interventions", "fallbacks", "infeasible", "assumption_failures")

#: grid folder -> (the agents' paths in its committed records, how many agents it evaluated)
GRIDS = {
    "shielded-rl": ("/work/exp-goal/out20k/runs", 24),
    "shielded-rl-100k": ("/work/rl100k/out/runs", None),  # the finished runs of its experiment.json
    "shielded-rl-100k-beta5": ("/work/ppobeta5/out/runs", None),
    "shielded-rl-residual-dfmpc": ("/work/resdfmpc/out/runs", None),
    "shielded-rl-residual-dfmpc-offered": ("/work/frozen-R/run/out/runs", None),
}
CELLS = [  # (grid, agent, driver, episodes)
    ("shielded-rl", "ppo:ppo/uniform/seed0/model.zip", "uniform", (0, 1)),
    ("shielded-rl", "sac:sac-shield-proposed/uniform/seed1/model.zip", "idm", (0, 1)),
    ("shielded-rl", "ppo:ppo-shield-beta/uniform/seed2/model.zip+shield", "uniform", (3,)),
    ("shielded-rl-100k", "ppo:ppo-shield-beta/uniform/seed1/model.zip", "uniform", (0, 1)),
    ("shielded-rl-100k", "sac:sac-residual/uniform/seed0/model.zip+shield:mode=exact", "uniform", (2,)),
    ("shielded-rl-100k-beta5", "ppo:ppo-shield-beta5/uniform/seed0/model.zip", "uniform", (7,)),  # 2 violations
    ("shielded-rl-100k-beta5", "ppo:ppo-shield-beta5/uniform/seed0/model.zip+shield:mode=exact", "uniform", (7,)),
    ("shielded-rl-residual-dfmpc", "sac:sac-residual-dfmpc/uniform/seed0/model.zip", "uniform", (59,)),  # 1 violation
    ("shielded-rl-residual-dfmpc", "sac:sac-residual-dfmpc/uniform/seed0/model.zip+shield:mode=exact", "uniform", (1,)),
    (
        "shielded-rl-residual-dfmpc-offered",
        "sac:sac-residual-dfmpc/uniform/seed0/model.zip",
        "uniform",
        (2,),
    ),  # 2 violations
    (
        "shielded-rl-residual-dfmpc-offered",
        "sac:sac-residual-dfmpc/uniform/seed0/model.zip+shield:mode=exact",
        "uniform",
        (2,),
    ),  # 3 interventions
]


def _published(grid: str) -> dict[tuple[str, str, int], dict]:
    docs = EXPERIMENTS / grid
    run = json.loads((docs / "evaluation" / "run.json").read_text())
    assert run["seed"] == SEED and run["random_start"] is True and run["scenario"] == "paper"
    records = read_records(docs / "evaluation" / "episodes.jsonl.gz")
    return {(r["controller"], r["driver"], r["episode"]): r for r in records}


@pytest.fixture(scope="module")
def published() -> dict[str, dict[tuple[str, str, int], dict]]:
    return {grid: _published(grid) for grid in GRIDS}


def _agent_path(controller: str) -> str:
    path = controller.split(":", 1)[1]
    return path[: path.index("+shield")] if "+shield" in path else path


@pytest.mark.parametrize("grid", list(GRIDS))
def test_every_evaluated_agent_is_committed(published, grid):
    trained_at, count = GRIDS[grid]
    agents = {_agent_path(c) for c, _, _ in published[grid] if c.startswith(("ppo:", "sac:", "td3:"))}
    if count is None:  # every finished run of the grid was evaluated
        info = json.loads((EXPERIMENTS / grid / "experiment.json").read_text())
        total = info["config"]["timesteps"]
        runs = info["runs"].values()
        count = sum(1 for r in runs if int(r.get("timesteps", 0)) >= total and not r.get("interrupted"))
    assert len(agents) == count
    for path in agents:
        assert path.startswith(trained_at + "/"), path
        assert (EXPERIMENTS / grid / "runs" / path[len(trained_at) + 1 :]).is_file(), path


@pytest.mark.parametrize(
    "grid,agent,driver,episodes", CELLS, ids=[f"{g}-{a.split('/')[0]}-{d}" for g, a, d, _ in CELLS]
)
def test_committed_agents_reproduce_the_published_records(published, grid, agent, driver, episodes):
    trained_at, _ = GRIDS[grid]
    algo, rel = agent.split(":", 1)
    here = parse_controller(f"{algo}:{EXPERIMENTS / grid / 'runs' / rel}")
    runner = EpisodeRunner("paper", None, random_start=True)
    for e in episodes:
        new = runner.run(here, driver, e, episode_seed(SEED, driver, e))
        old = published[grid][(f"{algo}:{trained_at}/{rel}", driver, e)]
        assert new["seed"] == old["seed"]
        for key in COUNTS:
            assert new[key] == old[key], (agent, driver, e, key)
        assert new["stage_cost"] == pytest.approx(old["stage_cost"], rel=1e-7)
        assert new["max_violation"] == pytest.approx(old["max_violation"], rel=1e-7, abs=1e-9)
        assert new["correction"] == pytest.approx(old["correction"], rel=1e-6, abs=1e-9)
