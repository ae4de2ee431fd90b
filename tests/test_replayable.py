"""An episode replays bit for bit: its inputs depend on its seed, not on what ran before.

Each check runs one episode after others in this process, and the same episode alone in a fresh
interpreter (tests/replaying.py), and compares every applied input exactly (``float.hex``).  With
``replayable=False`` the warm starts of earlier episodes stay, and the same comparison differs: that
is what the default's reset removes.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from replaying import episode, make

HERE = Path(__file__).parent


def cold(mode: str, driver: str, seeds: list[int]) -> list[dict]:
    """The episodes of ``seeds`` in a fresh interpreter."""
    args = json.dumps({"mode": mode, "driver": driver, "seeds": seeds})
    out = subprocess.run(
        [sys.executable, str(HERE / "replaying.py"), args], capture_output=True, text=True, timeout=600, check=True
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def check_replays(mode: str, driver: str, before: int) -> None:
    env = make(mode, driver)
    for seed in range(before):
        episode(env, seed)
    warm = episode(env, before)
    [alone] = cold(mode, driver, [before])
    assert warm["applied"] == alone["applied"]
    assert warm["env_u"] == alone["env_u"] and warm["path"] == alone["path"]
    # and the environment applied the shield's input
    np.testing.assert_allclose(
        [float.fromhex(u) for u in warm["env_u"]], [float.fromhex(u) for u in warm["applied"]], atol=1e-12
    )


@pytest.mark.parametrize(
    "mode, driver",
    [
        ("certified", "uniform"),
        pytest.param("certified", "adversarial", marks=pytest.mark.slow),
        ("exact", "uniform"),
        pytest.param("exact", "adversarial", marks=pytest.mark.slow),
    ],
)
def test_an_episode_after_others_equals_it_alone_in_a_fresh_process(mode, driver):
    check_replays(mode, driver, before=2)


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["certified", "exact"])
@pytest.mark.parametrize("driver", ["uniform", "idm", "adversarial", "vertex", "paper-A", "paper-B"])
def test_episode_7_after_six_others_equals_it_cold(mode, driver):
    check_replays(mode, driver, before=6)


@pytest.mark.slow
def test_without_replayable_the_warm_starts_of_earlier_episodes_change_the_inputs():
    """The comparison above can fail: keeping the warm starts moves some inputs by round-off."""
    import gymnasium as gym
    from dfmpc.agents.shield import DFMPCShield

    def shielded(replayable: bool) -> DFMPCShield:
        base = gym.make("dfmpc/Platoon-v0", driver="adversarial", randomize_initial_state=True)
        return DFMPCShield(base, mode="exact", replayable=replayable)

    kept, fresh = shielded(False), shielded(False)
    for seed in range(6):
        episode(kept, seed)
    assert episode(kept, 6)["applied"] != episode(fresh, 6)["applied"]
    forgot = shielded(True)
    for seed in range(6):
        episode(forgot, seed)
    assert episode(forgot, 6)["applied"] == episode(shielded(True), 6)["applied"]


@pytest.mark.slow
def test_sb3_subproc_vec_env_episodes_equal_separate_runs():
    """Two shielded envs in SB3's SubprocVecEnv, three episodes each (auto-reset): every applied
    input equals that of the same env run alone, and each third episode equals the same episode
    started cold from the env's random state at its start."""
    import functools

    import gymnasium as gym
    from dfmpc.agents.shield import DFMPCShield
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import SubprocVecEnv

    fn = functools.partial(make, "certified", "adversarial")
    steps = 3 * 30
    actions = np.random.default_rng(4).uniform(-1, 1, size=(steps, 2, 1))
    venv = make_vec_env(fn, n_envs=2, seed=20, vec_env_cls=SubprocVecEnv)
    venv.reset()
    vec = [[], []]
    for a in actions:
        *_, infos = venv.step(a)
        for i in range(2):
            vec[i].append(infos[i]["shield"]["applied"][0])
    venv.close()
    for i in range(2):
        env = fn()
        env.reset(seed=20 + i)
        alone, third, ended = [], None, 0
        for a in actions[:, i]:
            *_, term, trunc, info = env.step(a)
            alone.append(info["shield"]["applied"][0])
            if term or trunc:
                ended += 1
                if ended == 2:  # the random state the third episode starts from, for a cold start below
                    third = dict(env.unwrapped.np_random.bit_generator.state)
                env.reset()
        assert vec[i] == alone
        # the third episode again, in a new shield, from the same random state: the same inputs
        fresh = DFMPCShield(
            gym.make("dfmpc/Platoon-v0", driver="adversarial", randomize_initial_state=True), mode="certified"
        )
        fresh.reset(seed=0)
        fresh.unwrapped.np_random.bit_generator.state = third
        fresh.reset()
        again = [fresh.step(a)[4]["shield"]["applied"][0] for a in actions[60:, i]]
        assert again == alone[60:]
