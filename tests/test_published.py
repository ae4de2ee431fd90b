"""The published shielded-RL evaluation is reproducible from the committed agents.

``docs/experiments/<grid>/runs/<variant>/uniform/seed<N>/model.zip`` are the trained agents that
``docs/experiments/<grid>/evaluation/`` evaluated, and its records name them relative to that folder
(``ppo:../runs/<variant>/uniform/seed<N>/model.zip``), so they name the same files in any clone: the
20k grid (``shielded-rl``), the 100k one (``shielded-rl-100k``), its PPO at beta = 5
(``shielded-rl-100k-beta5``) and the residual agent on the DFMPC's input
(``shielded-rl-residual-dfmpc``, and ``-offered`` behind the shield that takes the DFMPC's policy).
Re-running some of their episodes, from the agent a record names, with today's code must give the
committed records: the same violations, interventions and fallbacks, and the same stage cost.  This
fails if a committed model is not the evaluated one, or if the environment, the drivers or the
shield changed what these episodes do (then the published tables are stale).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

pytest.importorskip("stable_baselines3")

from dfmpc.experiments.evaluate import EpisodeRunner, episode_seed, read_records, resolve_controller  # noqa: E402

EXPERIMENTS = Path(__file__).resolve().parents[1] / "docs" / "experiments"
SEED = 1000  # evaluation/run.json of both grids
COUNTS = ("steps", "violations", "interventions", "fallbacks", "infeasible", "assumption_failures")

#: grid folder -> how many agents it evaluated (None: the finished runs of its experiment.json)
GRIDS = {
    "shielded-rl": 24,
    "shielded-rl-100k": None,
    "shielded-rl-100k-beta5": None,
    "shielded-rl-residual-dfmpc": None,
    "shielded-rl-residual-dfmpc-offered": None,
    "task-light-crossing": None,
}
#: a grid's scenario and reward, where they are not the paper's platoon and its stage cost
TASKS = {"task-light-crossing": ("light", "crossing")}
#: where the records name the agents: relative to their folder, ``evaluation/``
RUNS = "../runs"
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
    ("task-light-crossing", "ppo:ppo-shield/uniform/seed0/model.zip", "uniform", (0,)),
    ("task-light-crossing", "sac:sac-residual/uniform/seed1/model.zip+shield", "uniform", (1,)),
]


def _published(grid: str) -> dict[tuple[str, str, int], dict]:
    docs = EXPERIMENTS / grid
    run = json.loads((docs / "evaluation" / "run.json").read_text())
    assert run["seed"] == SEED and run["random_start"] is True and run["scenario"] == TASKS.get(grid, ("paper",))[0]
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
    count = GRIDS[grid]
    agents = {_agent_path(c) for c, _, _ in published[grid] if c.startswith(("ppo:", "sac:", "td3:"))}
    if count is None:  # every finished run of the grid was evaluated
        info = json.loads((EXPERIMENTS / grid / "experiment.json").read_text())
        total = info["config"]["timesteps"]
        runs = info["runs"].values()
        count = sum(1 for r in runs if int(r.get("timesteps", 0)) >= total and not r.get("interrupted"))
    assert len(agents) == count
    evaluation = EXPERIMENTS / grid / "evaluation"
    for path in agents:
        assert path.startswith(RUNS + "/"), path  # relative to the records' folder, not a machine's path
        model = (evaluation / path).resolve()
        assert model.is_file() and model.is_relative_to((EXPERIMENTS / grid / "runs").resolve()), path


@pytest.mark.parametrize(
    "grid,agent,driver,episodes",
    # the residual agents' cells (a DFMPC solve per step, about 6 s each) in the long tier
    [pytest.param(*c, marks=pytest.mark.slow) if c[0].startswith("shielded-rl-residual") else c for c in CELLS],
    ids=[f"{g}-{a.split('/')[0]}-{d}" for g, a, d, _ in CELLS],
)
def test_committed_agents_reproduce_the_published_records(published, grid, agent, driver, episodes):
    algo, rel = agent.split(":", 1)
    name = f"{algo}:{RUNS}/{rel}"  # the record's own name, read from the records' folder as written
    here = resolve_controller(name, EXPERIMENTS / grid / "evaluation")
    assert here.text == name
    scenario, reward = TASKS.get(grid, ("paper", None))
    runner = EpisodeRunner(scenario, None, random_start=True, reward=reward)
    for e in episodes:
        new = runner.run(here, driver, e, episode_seed(SEED, driver, e))
        old = published[grid][(name, driver, e)]
        assert new["controller"] == old["controller"] and new["seed"] == old["seed"]
        for key in COUNTS:
            assert new[key] == old[key], (agent, driver, e, key)
        assert new["stage_cost"] == pytest.approx(old["stage_cost"], rel=1e-7)
        assert new["ret"] == pytest.approx(old["ret"], rel=1e-7, abs=1e-9)
        assert new["max_violation"] == pytest.approx(old["max_violation"], rel=1e-7, abs=1e-9)
        assert new["correction"] == pytest.approx(old["correction"], rel=1e-6, abs=1e-9)
