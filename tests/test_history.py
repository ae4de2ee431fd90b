"""No hidden history: the record of an episode (controller, driver, seed) is the same, bit for bit,
whatever ran before it in the process, in whatever order, with any ``--jobs`` or backend.

Every closed loop carries state across episodes (the solver's working sets and certificates, the
exact-input caches, the slice LP's basis).  The evaluation and the soak warm it with one fixed
episode and put that state back before every episode (``RecedingHorizon.warm_state``).
"""

from __future__ import annotations

import json

import pytest
from dfmpc.experiments.evaluate import EpisodeRunner, episode_seed, evaluate, parse_controller

CONTROLLERS = ("dfmpc", "random+shield", "random+shield:mode=exact")
STEPS = 12
#: What measures the machine rather than the episode.
TIMING = ("solve_times", "seconds", "wall")


def _outcome(rec: dict) -> dict:
    return {k: v for k, v in rec.items() if k not in TIMING}


def test_an_episode_is_the_same_cold_after_twenty_others_and_in_another_order():
    seeds = [episode_seed(5, "uniform", i) for i in range(2)]
    cold = {}
    for c in CONTROLLERS:
        for i, seed in enumerate(seeds):
            cold[c, i] = _outcome(EpisodeRunner("paper", STEPS, True).run(parse_controller(c), "uniform", i, seed))
    runner = EpisodeRunner("paper", STEPS, True)
    for j in range(20):  # other episodes of the same controllers and driver (the same objects)
        c = CONTROLLERS[j % len(CONTROLLERS)]
        runner.run(parse_controller(c), "uniform", 100 + j, episode_seed(6, "uniform", j))
    for c in reversed(CONTROLLERS):
        for i in (1, 0):
            again = _outcome(runner.run(parse_controller(c), "uniform", i, seeds[i]))
            assert again == cold[c, i], (c, i)
    assert any(cold[c, 0]["interventions"] > 0 for c in CONTROLLERS[1:])


@pytest.mark.slow
def test_the_records_are_the_same_with_any_jobs_and_ray(tmp_path):
    runs = {}
    for name, kw in (("jobs1", {"jobs": 1}), ("jobs2", {"jobs": 2}), ("ray", {"jobs": 2, "backend": "ray"})):
        out = tmp_path / name
        evaluate(list(CONTROLLERS), ["adversarial"], 2, 3, out, steps=8, random_start=True, progress=False, **kw)
        records = [json.loads(line) for line in (out / "episodes.jsonl").read_text().splitlines()]
        runs[name] = {(r["controller"], r["driver"], r["episode"]): _outcome(r) for r in records}
    assert len(runs["jobs1"]) == 6
    assert runs["jobs2"] == runs["jobs1"]
    assert runs["ray"] == runs["jobs1"]
