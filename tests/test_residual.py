"""Residual learning on the DFMPC (dfmpc.agents.residual): the base input checked against the
shield's plan shifted by hand, the proposal against base + scale * action, a zero correction behind
the shield never corrected where the base is certified (the DFMPC's policy offered to the certified
shield as an anchor), and a trained residual agent evaluated the same
way by the gym wrapper and by ``build_controller`` (the evaluation's path)."""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest
from dfmpc.agents.residual import ResidualDFMPC
from dfmpc.agents.shield import DFMPCShield
from dfmpc.agents.specs import build_controller, parse_controller
from dfmpc.agents.train import ResidualSection, build_env, load_train_config, train
from dfmpc.core.errors import ValidationError

import dfmpc  # noqa: F401  (registers the environment)


@pytest.fixture(autouse=True)
def _private_cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("DFMPC_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "dfmpc-cache"))


def _residual(
    driver: str = "uniform", steps: int = 12, base: str = "candidate", mode: str = "certified"
) -> ResidualDFMPC:
    env = gym.make("dfmpc/Platoon-v0", driver=driver, randomize_initial_state=True, episode_steps=steps)
    return ResidualDFMPC(DFMPCShield(env, mode=mode), base=base, scale=2.0)


def test_candidate_base_is_the_shields_plan_shifted_and_the_proposal_adds_the_action(paper):
    """At every k >= 1 the base input is u_1 + M_(1,0) v_0 of the plan the shield applied at k - 1,
    with v_0 = S^+ (o(k) - T o(k-1)) (written here); the proposal is clip(base + 2 a, U); the
    observation ends with the base as a normalised action."""
    env = _residual("adversarial")
    shield = env.env
    base_env = env.unwrapped
    m, m_o = paper.m, paper.m_o
    rng = np.random.default_rng(2)
    obs, _ = env.reset(seed=4)
    checked = 0
    prev = None
    done = False
    while not done:
        x, o, k = base_env.state
        assert obs[-1] == pytest.approx(float(base_env.physical_to_action(env._u_base, exact=True)[0]), abs=1e-6)
        if prev is not None:
            mu, M, o_prev = prev
            v = np.linalg.pinv(paper.S) @ (o - paper.T @ o_prev)
            shifted = mu[m : 2 * m] + M[m : 2 * m, :m_o] @ v
            assert env._u_base == pytest.approx(shifted, abs=1e-9)
            checked += 1
        a = rng.uniform(-1, 1, size=1)
        obs, _, term, trunc, info = env.step(a)
        r = info["residual"]
        assert r["base"] == "candidate"
        assert r["proposed"] == pytest.approx(np.clip(r["base_input"] + 2.0 * a, -6.0, 4.0))
        assert info["shield"]["proposed"] == pytest.approx(r["proposed"], abs=1e-6)
        mu, M = shield.controller.plan
        prev = (np.array(mu), np.array(M), o)
        done = term or trunc
    assert checked == 11


def _zero_correction_episode(base: str, mode: str) -> tuple[list[float], int]:
    """Action 0 at every step of ``uniform``'s seed 3 (10 steps): the shield's corrections [m/s²] at
    the steps it intervened, and the episode's violating steps."""
    env = _residual("uniform", steps=10, base=base, mode=mode)
    env.reset(seed=3)
    corrected, done = [], False
    while not done:
        _, _, term, trunc, info = env.step(np.zeros(1, dtype=np.float32))
        if info["shield"]["intervened"]:
            corrected.append(float(info["shield"]["correction"]))
        done = term or trunc
    return corrected, int(info["shield_episode"]["violations"])


@pytest.mark.parametrize(
    "base,mode", [("candidate", "certified"), ("candidate", "exact"), ("dfmpc", "exact"), ("dfmpc", "certified")]
)
def test_a_zero_correction_is_never_corrected_where_the_base_is_certified(base, mode):
    """Action 0 proposes the base itself: the shifted candidate (certified by Proposition 2, and the
    centre of the certified shield's slice) or the DFMPC's own input (the first input of a feasible
    policy, so inside the exact shield's interval of safe inputs; the certified shield anchors on
    the DFMPC's policy, which the base offers it): the shield passes it at every step and nothing
    is violated.  Seed 3 of ``uniform`` is an episode where the certified shield without the offer
    does correct the DFMPC's input (tests/test_certified.py)."""
    corrected, violations = _zero_correction_episode(base, mode)
    assert not corrected, (base, mode, corrected)
    assert violations == 0


def test_observations_stay_in_the_space_and_repeat_for_a_seed():
    """Every observation lies in the (extended) observation space, and two runs from one seed with
    the same actions observe the same (the info's solve times differ, so not Gymnasium's check_env)."""
    runs = []
    for _ in range(2):
        env = _residual(steps=6)
        assert env.observation_space.shape == (8,) and env.action_space.shape == (1,)
        obs, _ = env.reset(seed=3)
        seen = [obs]
        for a in (0.5, -1.0, 1.0, 0.0, -0.3, 0.2):
            obs, *_ = env.step(np.array([a], dtype=np.float32))
            seen.append(obs)
        assert all(env.observation_space.contains(o) for o in seen)
        runs.append(np.array(seen))
    assert np.array_equal(runs[0], runs[1])


def test_bad_residual_settings_name_the_field():
    with pytest.raises(ValidationError, match="residual.base"):
        ResidualDFMPC(gym.make("dfmpc/Platoon-v0"), base="candidate")  # no shield to shift
    with pytest.raises(ValidationError, match="residual.scale"):
        ResidualDFMPC(DFMPCShield(gym.make("dfmpc/Platoon-v0")), scale=-1.0)


@pytest.mark.slow
def test_a_trained_residual_agent_acts_the_same_in_the_evaluation(tmp_path):
    """A SAC residual agent (300 steps), saved: ``build_controller`` on a shielded env proposes the
    inputs that the training wrapper proposes for the same seed, step by step."""
    cfg = load_train_config("sac", timesteps=300, seed=0)
    cfg = dataclasses.replace(cfg, residual=ResidualSection(base="candidate", scale=2.0))
    cfg = dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, options={"episode_steps": 10}))
    train(cfg, tmp_path / "run", progress_bar=False)
    spec = parse_controller(f"sac:{tmp_path / 'run'}+shield")
    from dfmpc.agents.saved import load_agent

    agent = load_agent(tmp_path / "run" / "model.zip")
    assert agent.meta["residual"] == {"base": "candidate", "scale": 2.0} and agent.observation_scale.size == 8
    # the training wrapper, driven by the model
    wrapped = build_env(cfg.env, cfg.shield, residual=cfg.residual)
    obs, _ = wrapped.reset(seed=5)
    via_wrapper = []
    done = False
    while not done:
        action = agent.model.predict(obs, deterministic=True)[0]
        obs, _, term, trunc, info = wrapped.step(action)
        via_wrapper.append(info["shield"]["applied"][0])
        done = term or trunc
    # the evaluation's controller on its own shielded env
    env = DFMPCShield(gym.make("dfmpc/Platoon-v0", driver="uniform", episode_steps=10))
    ctrl = build_controller(spec, env)
    env.reset(seed=5)
    ctrl.reset(5)
    via_controller = []
    done = False
    while not done:
        x, o, k = env.unwrapped.state
        res = ctrl.act(x, o, k)
        _, _, term, trunc, info = env.step(res.info["action"])
        via_controller.append(info["shield"]["applied"][0])
        done = term or trunc
    assert np.allclose(via_wrapper, via_controller, atol=1e-5), (via_wrapper, via_controller)
