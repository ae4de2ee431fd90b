"""Nothing between the shield and the environment may change the shield's input.

An action wrapper inside the shield would apply something else than the certified input (the
shield would then blame the humans for the violations that follow); outside the shield it only
changes what the policy proposes.  Every applied input is checked against what the environment
itself recorded (``env.unwrapped.trajectory()``), not against the shield's own record.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from dfmpc.agents.shield import DFMPCShield, check_wrappers
from dfmpc.core.errors import ValidationError
from dfmpc.envs.statistics import SafetyStatistics

import dfmpc  # noqa: F401  (registers the environment)


class Discrete5(gym.ActionWrapper):
    """Five actions, mapped onto the normalised accelerations -1, -0.5, 0, 0.5, 1."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.action_space = gym.spaces.Discrete(5)

    def action(self, action):  # type: ignore[no-untyped-def]
        return np.array([np.linspace(-1.0, 1.0, 5)[int(action)]], np.float32)


class Halving(gym.Wrapper):
    """Not an ActionWrapper, same action space, but it halves every action in its step."""

    def step(self, action):  # type: ignore[no-untyped-def]
        return self.env.step(np.asarray(action, np.float32) * 0.5)


ACTION_WRAPPERS = {
    "RescaleAction": lambda env: gym.wrappers.RescaleAction(env, -6.0, 4.0),
    "ClipAction": gym.wrappers.ClipAction,
    "TransformAction": lambda env: gym.wrappers.TransformAction(env, lambda a: 0.5 * a, env.action_space),
    "Discrete5": Discrete5,
}


def platoon(driver: str = "adversarial") -> gym.Env:
    return gym.make("dfmpc/Platoon-v0", driver=driver)


@pytest.mark.parametrize("name", sorted(ACTION_WRAPPERS))
def test_an_action_wrapper_inside_the_shield_is_refused_by_name(name):
    inner = ACTION_WRAPPERS[name](platoon())
    with pytest.raises(ValidationError, match=f"{name}, which changes actions") as err:
        DFMPCShield(inner)
    assert err.value.field == "env" and "outside the shield" in str(err.value)


@pytest.mark.parametrize("name", sorted(ACTION_WRAPPERS))
def test_the_same_wrapper_outside_the_shield_keeps_every_constraint(name):
    """Random actions through the wrapper, the shield inside it, adversarial humans: no violation,
    and every input the environment recorded is the shield's applied one (the wrapper changed only
    the proposal)."""
    env = ACTION_WRAPPERS[name](DFMPCShield(platoon()))
    env.action_space.seed(0)
    for seed in (0, 1):
        env.reset(seed=seed)
        applied, margins, done = [], [], False
        while not done:
            _, _, term, trunc, info = env.step(env.action_space.sample())
            applied.append(info["shield"]["applied"][0])
            margins.append(info["margins"])
            done = term or trunc
        traj = env.unwrapped.trajectory()
        np.testing.assert_allclose(traj["u"][:, 0], applied, rtol=0, atol=1e-9)
        # the rows recomputed from the recorded states: g - F x - G o >= 0 at every step
        sc = env.unwrapped.scenario
        F, G, g = (np.asarray(a, float) for a in (sc.F, sc.G, sc.g))
        rows = g[None, :] - traj["x"][1:] @ F.T - traj["o"][1:] @ G.T
        np.testing.assert_allclose(rows, np.array(margins), atol=1e-9)
        assert rows.min() >= 0.0


@pytest.mark.parametrize(
    "wrap",
    [
        lambda e: gym.wrappers.TransformObservation(e, lambda o: 2.0 * o, e.observation_space),
        lambda e: gym.wrappers.TransformReward(e, lambda r: 10.0 * r),
        gym.wrappers.RecordEpisodeStatistics,
        lambda e: gym.wrappers.TimeLimit(e, 5),
    ],
    ids=["observation", "reward", "episode-statistics", "time-limit"],
)
def test_wrappers_that_leave_actions_untouched_may_sit_inside(wrap):
    env = DFMPCShield(wrap(platoon("uniform")))
    assert env.wrappers[0] == type(env.env).__name__
    env.reset(seed=0)
    *_, info = env.step(np.ones(1, np.float32))
    assert info["shield"]["intervened"]  # full throttle at the start is unsafe
    assert env.unwrapped.trajectory()["u"][0, 0] == pytest.approx(info["shield"]["applied"][0], abs=1e-12)


def test_a_wrapper_that_changes_the_action_in_its_step_is_caught_at_that_step():
    env = DFMPCShield(Halving(platoon("uniform")))
    assert check_wrappers(env.env)[0] == "Halving"
    env.reset(seed=0)
    with pytest.raises(ValidationError, match="changed the action: Halving") as err:
        env.step(np.full(1, 0.5, np.float32))
    # the message names both inputs: the shield's and the one the environment applied
    u = env.unwrapped.trajectory()["u"][0, 0]
    assert f"{u}" in str(err.value) and err.value.field == "env"


def test_safety_statistics_refuses_an_env_without_safety_signals():
    env = SafetyStatistics(gym.make("Pendulum-v1"))
    env.reset(seed=0)
    with pytest.raises(ValidationError, match="constraint_violation") as err:
        env.step(env.action_space.sample())
    assert "PendulumEnv" in str(err.value)


def test_safety_statistics_counts_what_the_info_dicts_say():
    """The wrapper's totals, recounted from the step infos it saw (full throttle, unshielded,
    violates the leader's rows)."""
    env = SafetyStatistics(platoon("paper-B"))
    env.reset(seed=0)
    infos, rewards, done = [], [], False
    while not done:
        _, r, term, trunc, info = env.step(np.ones(1, np.float32))
        infos.append(info)
        rewards.append(r)
        done = term or trunc
    total = infos[-1]["safety"]
    violating = [float(np.max(np.maximum(0.0, -i["margins"]))) for i in infos]
    assert total["steps"] == len(infos) == 30
    assert total["violations"] == sum(v > 0 for v in violating) > 0
    assert total["max_violation"] == pytest.approx(max(violating))
    assert total["ret"] == pytest.approx(sum(rewards))
    assert total["answered"] == 0 and total["interventions"] == 0


def test_the_episode_totals_have_one_owner_the_environment():
    """The shield and SafetyStatistics read the environment's own tally: one object, each step and
    each answer counted once (recounted from the step infos)."""
    from dfmpc.agents.shield import DFMPCShield

    env = SafetyStatistics(DFMPCShield(platoon("uniform")))
    env.reset(seed=0)
    shield = env.env
    assert env.tally is shield.tally is env.unwrapped.tally
    infos, done = [], False
    while not done:
        *_, term, trunc, info = env.step(np.ones(1, np.float32))
        infos.append(info)
        done = term or trunc
    total = infos[-1]["safety"]
    assert total == infos[-1]["shield_episode"]
    assert total["steps"] == total["answered"] == len(infos)
    assert total["interventions"] == sum(i["shield"]["intervened"] for i in infos) > 0
    assert total["correction"] == pytest.approx(sum(i["shield"]["correction"] for i in infos))
    env.reset(seed=1)
    assert env.tally.steps == 0 and env.tally is env.unwrapped.tally


@pytest.mark.parametrize("mode", ["certified", "exact"])
def test_gymnasiums_check_env_passes_on_the_shield(mode):
    """Same seed and actions, the same step infos (the solve time is in info only with timing=True)."""
    import warnings

    from gymnasium.utils.env_checker import check_env

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # check_env's own notes (float32 bounds, a wrapped env)
        check_env(DFMPCShield(platoon("uniform"), mode=mode), skip_render_check=True)
    timed = DFMPCShield(platoon("uniform"), timing=True)
    timed.reset(seed=0)
    *_, info = timed.step(np.zeros(1, np.float32))
    assert 0 < info["shield"]["solve_time"] and timed.tally.solve_times == [info["shield"]["solve_time"]]
    plain = DFMPCShield(platoon("uniform"))
    plain.reset(seed=0)
    *_, info = plain.step(np.zeros(1, np.float32))
    assert "solve_time" not in info["shield"] and plain.tally.solve_times[0] > 0


class _SafetySignals(gym.Env):
    """Not dfmpc's env, but it says its safety signals: a violation at every third step."""

    observation_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
    action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

    def reset(self, *, seed=None, options=None):  # type: ignore[no-untyped-def]
        super().reset(seed=seed)
        self.t = 0
        return np.zeros(1, np.float32), {}

    def step(self, action):  # type: ignore[no-untyped-def]
        self.t += 1
        bad = self.t % 3 == 0
        info = {"cost": float(bad), "constraint_violation": 0.5 * bad, "assumption_violation": 0.0, "stage_cost": 2.0}
        return np.zeros(1, np.float32), 1.0, False, self.t >= 7, info


def test_safety_statistics_counts_an_env_of_its_own_from_its_infos():
    """An environment without a tally of its own: the wrapper counts the steps from their infos, and a
    controller's answer handed to attach (a fallback at the fifth step)."""
    from types import SimpleNamespace

    env = SafetyStatistics(_SafetySignals())
    for episode in range(2):  # the second episode starts from zero
        env.reset(seed=episode)
        done = False
        while not done:
            if env.tally.steps == 4:
                env.attach(
                    SimpleNamespace(
                        status="infeasible",
                        fallback=True,
                        candidate_checked=False,
                        candidate_feasible=True,
                        candidate_violation=float("nan"),
                        solve_time=0.25,
                    )
                )
            *_, term, trunc, info = env.step(np.zeros(1, np.float32))
            done = term or trunc
        total = info["safety"]
        assert (total["steps"], total["violations"], total["max_violation"]) == (7, 2, 0.5)
        assert (total["answered"], total["fallbacks"], total["solver_failures"]) == (1, 1, 1)
        assert total["stage_cost"] == 14.0 and total["ret"] == 7.0


def test_a_scenario_infeasible_at_its_start_is_refused_by_the_shield_as_dfmpc_check_does():
    """A 12 m gap between the humans (the paper's own; no robust input exists at k = 0, dfmpc check
    exits 1): the shield refuses it, naming the scenario and the way to shield it anyway."""
    from dfmpc.cli import main

    env = gym.make("dfmpc/Platoon-v0", **{"scenario.platoon.driving.gap": 12.0})
    with pytest.raises(ValidationError, match=r"scenario: .*solution from its initial state.*allow_infeasible_start"):
        DFMPCShield(env)
    shielded = DFMPCShield(env, allow_infeasible_start=True)
    shielded.reset(seed=0)
    *_, info = shielded.step(np.zeros(1, np.float32))
    assert info["shield"]["fallback"]  # what the refusal spares a user: no certified input at all
    assert main(["check", "--scenario", "paper"]) == 0
