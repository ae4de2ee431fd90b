"""One tally of safety (envs/statistics.py): its definitions, and that every place counts through it."""

from __future__ import annotations

import json
import warnings

import gymnasium as gym
import numpy as np
import pytest
from dfmpc.agents.shield import DFMPCShield
from dfmpc.envs.statistics import SafetyStatistics, SafetyTally
from dfmpc.experiments.evaluate import aggregate, episode_bootstrap_interval, evaluate, wilson_interval

import dfmpc  # noqa: F401  (registers the environment)


def test_the_definitions_count_recovered_apart_from_failures():
    t = SafetyTally()
    for status, fallback in (("optimal", False), ("recovered", False), ("solver_error", True), ("infeasible", True)):
        t.add_step({"cost": 0.0, "constraint_violation": 0.0, "stage_cost": 1.0}, reward=-1.0)
        t.add_answer({"status": status, "fallback": fallback, "candidate_checked": True, "candidate_feasible": True})
    t.add_step({"cost": 1.0, "constraint_violation": 0.25, "assumption_violation": 2e-9})
    s = t.summary()
    assert (s["steps"], s["answered"], s["recovered"], s["solver_failures"], s["fallbacks"]) == (5, 4, 1, 2, 2)
    assert (s["violations"], s["max_violation"], s["assumption_failures"]) == (1, 0.25, 1)
    assert s["stage_cost"] == 4.0 and s["ret"] == -4.0 and s["candidate_feasible_all"]


def test_the_wrapper_the_env_and_the_shield_agree_on_an_episode():
    env = SafetyStatistics(DFMPCShield(gym.make("dfmpc/Platoon-v0", driver="uniform", episode_steps=8)))
    env.reset(seed=3)
    rng = np.random.default_rng(0)
    shield_infos, done = [], False
    while not done:
        _, _, term, trunc, info = env.step(rng.uniform(-1, 1, size=1))
        shield_infos.append(info["shield"])
        done = term or trunc
    safety, shield_ep = info["safety"], info["shield_episode"]
    assert safety == shield_ep  # the shield counts through the same tally
    assert safety["steps"] == 8 == len(shield_infos)
    assert safety["interventions"] == sum(s["intervened"] for s in shield_infos) > 0
    assert safety["correction"] == pytest.approx(sum(s["correction"] for s in shield_infos))
    assert info["episode_violations"] == safety["violations"] == 0
    assert info["episode_stage_cost"] == pytest.approx(safety["stage_cost"])


def test_evaluate_rates_are_recomputed_from_the_records(tmp_path):
    """The rows of results.json follow from episodes.jsonl by the definitions (recomputed here)."""
    evaluate(["dfmpc", "brake"], ["uniform"], 3, 1, tmp_path, steps=8, random_start=True, progress=False)
    records = [json.loads(line) for line in (tmp_path / "episodes.jsonl").read_text().splitlines()]
    rows = {r["controller"]: r for r in json.loads((tmp_path / "results.json").read_text())}
    for name in ("dfmpc", "brake"):
        eps = [r for r in records if r["controller"] == name]
        steps = sum(r["steps"] for r in eps)
        viol = sum(r["violations"] for r in eps)
        row = rows[name]
        assert row["violation_rate_steps"] == viol / steps
        assert (row["violation_rate_steps_ci_low"], row["violation_rate_steps_ci_high"]) == pytest.approx(
            wilson_interval(viol, steps)
        )
        assert row["infeasible_rate"] == sum(r["infeasible"] for r in eps) / steps
        assert row["fallback_rate"] == sum(r["fallbacks"] for r in eps) / steps
        assert row["infeasible_definition"] == "not optimal or recovered"
        lo, hi = episode_bootstrap_interval([r["violations"] for r in eps], [r["steps"] for r in eps])
        assert (row["violation_rate_steps_episode_ci_low"], row["violation_rate_steps_episode_ci_high"]) == (lo, hi)
    assert rows["brake"]["violation_rate_steps"] > 0  # the metric is live
    # records of the old counting rules are named as such
    old = [{k: v for k, v in r.items() if k not in ("tally", "recovered")} for r in records]
    assert aggregate(old, ["dfmpc"], ["uniform"])[0]["infeasible_definition"] == "not optimal (recovered counted)"


def test_episode_bootstrap_interval_is_wider_than_wilson_for_correlated_steps():
    """Steps of one episode fail together: 10 episodes of 30 steps, 3 of them all violating."""
    counts, steps = [30, 30, 30] + [0] * 7, [30] * 10
    lo, hi = episode_bootstrap_interval(counts, steps)
    wlo, whi = wilson_interval(90, 300)
    assert lo <= 0.3 <= hi and (hi - lo) > 2 * (whi - wlo)


def test_observations_outside_the_space_are_clipped_and_flagged():
    env = gym.make("dfmpc/Platoon-v0", driver="uniform").unwrapped
    obs, info = env.reset(seed=0)
    assert info["observation_clipped"] == 0.0 and env.observation_space.contains(obs)
    env._o = env._o + np.array([1e4, 0.0, 0.0, 0.0])  # a human far outside O(t), as a replay can be
    obs, _, _, _, info = env.step(np.zeros(1, np.float32))
    assert env.observation_space.contains(obs) and info["observation_clipped"] > 1e3
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert env.observation_space.contains(obs)


def test_brake_decelerates_to_standstill_and_holds():
    """The evaluation's ``brake`` is a real brake: no reverse, standstill held (it was full
    deceleration, which drove backwards to about -172 m/s)."""
    from dfmpc.controllers.base import brake_input

    env = gym.make("dfmpc/Platoon-v0", driver="uniform").unwrapped
    env.reset(seed=0)
    speeds = []
    for _ in range(30):
        x, _, _ = env.state
        env.step(env.physical_to_action(brake_input(env.scenario, x), exact=True))
        speeds.append(float(env.state[0][1]))
    assert min(speeds) >= 0.0 and speeds[-1] == 0.0 and speeds[2:] == [0.0] * 28  # 8 m/s: -6, then -2 m/s^2
