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


def _same_after(others: int) -> None:
    """Two episodes per controller run cold, then ``others`` other episodes on one runner (the
    same controller objects), then the two again in reverse order: bit-identical records."""
    seeds = [episode_seed(5, "uniform", i) for i in range(2)]
    cold = {}
    for c in CONTROLLERS:
        for i, seed in enumerate(seeds):
            cold[c, i] = _outcome(EpisodeRunner("paper", STEPS, True).run(parse_controller(c), "uniform", i, seed))
    runner = EpisodeRunner("paper", STEPS, True)
    for j in range(others):  # other episodes of the same controllers and driver
        c = CONTROLLERS[j % len(CONTROLLERS)]
        runner.run(parse_controller(c), "uniform", 100 + j, episode_seed(6, "uniform", j))
    for c in reversed(CONTROLLERS):
        for i in (1, 0):
            again = _outcome(runner.run(parse_controller(c), "uniform", i, seeds[i]))
            assert again == cold[c, i], (c, i)
    assert any(cold[c, 0]["interventions"] > 0 for c in CONTROLLERS[1:])


@pytest.mark.slow
def test_an_episode_is_the_same_cold_after_three_others_and_in_another_order():
    _same_after(3)


@pytest.mark.slow
def test_an_episode_is_the_same_cold_after_twenty_others_and_in_another_order():
    _same_after(20)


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


SCRIPT = """
import functools, sys, numpy as np, gymnasium as gym
import dfmpc
from dfmpc.agents.shield import DFMPCShield
from dfmpc.agents.train import EnvSection, ShieldSection, build_env
if sys.argv[1] == "after-others":  # two other shielded episodes first, in this process
    env = DFMPCShield(gym.make("dfmpc/Platoon-v0", driver="uniform"))
    rng = np.random.default_rng(0)
    for s in range(2):
        env.reset(seed=s)
        done = False
        while not done:
            *_, term, trunc, _ = env.step(rng.uniform(-1, 1, 1).astype(np.float32))
            done = term or trunc
env = build_env(EnvSection(driver="uniform"), ShieldSection(enabled=True))
from threadpoolctl import threadpool_info
print(max(i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"))
env.reset(seed=10)
for a in np.random.default_rng(3).uniform(-1, 1, size=(4, 1)).astype(np.float32):
    print(repr(float(env.step(a)[-1]["shield"]["applied"][0])))
"""


@pytest.mark.slow  # about 12 s; the default tier's fresh-process replays (test_replayable) are its siblings
def test_a_new_shield_answers_the_same_after_other_envs_in_its_process():
    """Environments of one process share per-scenario caches.  Values cached by shielded episodes
    that ran under the process's threaded BLAS moved a later training env's applied input by 8.5e-12
    (that env's builder then limited BLAS to one thread).  Every scenario, env and closed loop now
    limits BLAS to one thread when built (core/threads.py): a fresh process and one that ran other
    episodes first agree bit for bit."""
    import subprocess
    import sys

    runs = {
        how: subprocess.run(
            [sys.executable, "-c", SCRIPT, how], capture_output=True, text=True, check=True, env=_env()
        ).stdout
        for how in ("fresh", "after-others")
    }
    threads, *inputs = runs["fresh"].split()
    assert threads == "1" and len(inputs) == 4
    assert runs["after-others"] == runs["fresh"]


def _env() -> dict[str, str]:
    """The test process's environment without BLAS thread settings (the package sets its own)."""
    import os

    return {
        k: v for k, v in os.environ.items() if k not in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
    }
