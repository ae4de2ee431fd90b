"""One tally of safety (envs/statistics.py): its definitions, and that every place counts through it."""

from __future__ import annotations

import json
import math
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
    answers = (  # status, fallback, intervened, correction [m/s^2], candidate's worst row
        ("optimal", False, True, 0.5, -1e-3),
        ("recovered", False, False, 0.0, -2e-3),
        ("solver_error", True, True, 1.25, 5e-9),
        ("infeasible", True, True, 2.0, float("nan")),  # an unchecked value: not a maximum
    )
    for status, fallback, intervened, correction, worst in answers:
        t.add_step({"cost": 0.0, "constraint_violation": 0.0, "stage_cost": 1.0}, reward=-1.0)
        t.add_answer(
            {
                "status": status,
                "fallback": fallback,
                "intervened": intervened,
                "correction": correction,
                "candidate_checked": True,
                "candidate_feasible": True,
                "candidate_violation": worst,
            }
        )
    t.add_step({"cost": 1.0, "constraint_violation": 0.25, "assumption_violation": 2e-9})
    s = t.summary()
    assert (s["steps"], s["answered"], s["recovered"], s["solver_failures"], s["fallbacks"]) == (5, 4, 1, 2, 2)
    assert (s["violations"], s["max_violation"], s["assumption_failures"]) == (1, 0.25, 1)
    assert s["stage_cost"] == 4.0 and s["ret"] == -4.0 and s["candidate_feasible_all"]
    # 3 of the 4 answers moved the proposal, by 3.75 m/s^2 in all: 0.9375 per answered step
    assert (s["interventions"], s["correction"], s["mean_correction"]) == (3, 3.75, 0.9375)
    assert (s["candidate_checked"], s["candidate_feasible"], s["max_candidate_violation"]) == (4, 4, 5e-9)
    # one infeasible candidate among the checked ones: not all feasible
    t.add_answer({"status": "optimal", "fallback": False, "candidate_checked": True, "candidate_feasible": False})
    t.add_answer({"status": "optimal", "fallback": False, "candidate_checked": False, "candidate_feasible": False})
    s = t.summary()
    assert (s["answered"], s["candidate_checked"], s["candidate_feasible"]) == (6, 5, 4)
    assert not s["candidate_feasible_all"] and s["mean_correction"] == 3.75 / 6


def test_the_wrapper_the_env_and_the_shield_agree_on_an_episode():
    env = SafetyStatistics(DFMPCShield(gym.make("dfmpc/Platoon-v0", driver="uniform", episode_steps=8)))
    env.reset(seed=3)
    rng = np.random.default_rng(0)
    infos, rewards, done = [], [], False
    while not done:
        _, reward, term, trunc, info = env.step(rng.uniform(-1, 1, size=1))
        infos.append(info)
        rewards.append(float(reward))
        done = term or trunc
    shield_infos = [i["shield"] for i in infos]
    # the episode's totals recounted here from the steps' infos by the definitions (docs/records.md)
    corrections = [float(np.linalg.norm(np.asarray(s["applied"]) - np.asarray(s["proposed"]))) for s in shield_infos]
    checked = [s for s in shield_infos if s["candidate_checked"]]
    expected = {
        "steps": len(infos),
        "violations": sum(float(i["cost"]) > 0 for i in infos),
        "assumption_failures": sum(float(i.get("assumption_violation", 0.0)) > 1e-9 for i in infos),
        "answered": len(shield_infos),
        "interventions": sum(c > 1e-6 for c in corrections),
        "fallbacks": sum(bool(s["fallback"]) for s in shield_infos),
        "recovered": sum(s["status"] == "recovered" for s in shield_infos),
        "solver_failures": sum(s["status"] not in ("optimal", "recovered") for s in shield_infos),
        "candidate_checked": len(checked),
        "candidate_feasible": sum(bool(s["candidate_feasible"]) for s in checked),
        "candidate_feasible_all": all(s["candidate_feasible"] for s in checked),
    }
    sums = {
        "max_violation": max(float(i["constraint_violation"]) for i in infos),
        "max_assumption_violation": max(float(i.get("assumption_violation", 0.0)) for i in infos),
        "correction": sum(corrections),
        "mean_correction": sum(corrections) / len(shield_infos),
        "max_candidate_violation": max(float(s["candidate_violation"]) for s in checked),
        "stage_cost": sum(float(i["stage_cost"]) for i in infos),
        "ret": sum(rewards),
    }
    for totals in (info["safety"], info["shield_episode"]):  # the wrapper's, and the shield's own
        assert {key: totals[key] for key in expected} == expected
        assert {key: totals[key] for key in sums} == pytest.approx(sums, rel=1e-12, abs=1e-12)
    assert expected["steps"] == 8 and expected["interventions"] > 0 and len(checked) == 7
    assert info["episode_violations"] == expected["violations"] == 0
    assert info["episode_stage_cost"] == pytest.approx(sums["stage_cost"])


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
    # one episode: every resample is that episode (scipy's bootstrap needs two); none: no interval
    assert episode_bootstrap_interval([3], [30]) == (0.1, 0.1)
    assert all(math.isnan(v) for v in episode_bootstrap_interval([], []))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a degenerate distribution (no violation) is no warning
        assert episode_bootstrap_interval([0] * 5, [30] * 5) == (0.0, 0.0)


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
