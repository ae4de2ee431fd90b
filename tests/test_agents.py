"""Saved agents carry their scaling; the Lagrangian baseline's dual update; what off-policy
learners store behind the shield.  Checked against the physics and hand computations, not
against the code under test."""

from __future__ import annotations

import csv
import dataclasses
import json
import shutil
import zipfile

import gymnasium as gym
import numpy as np
import pytest
from dfmpc.agents.lagrangian import CostPenalty, LagrangianSection, dual_step
from dfmpc.agents.saved import META_NAME, load_agent, read_meta, saved_algo
from dfmpc.agents.train import load_train_config, train
from dfmpc.core.errors import ConfigError, ValidationError
from dfmpc.experiments.evaluate import parse_controller


def small_ppo(cfg, n_steps=30):
    return dataclasses.replace(cfg, ppo=dataclasses.replace(cfg.hyperparameters(), n_steps=n_steps, batch_size=30))


@pytest.fixture(scope="module")
def sac_run(tmp_path_factory):
    """A short unshielded SAC run (no gradient step needed for these tests)."""
    out = tmp_path_factory.mktemp("sac")
    cfg = load_train_config("sac", timesteps=60, seed=3, shield=False)
    cfg = dataclasses.replace(
        cfg,
        env=dataclasses.replace(cfg.env, observation_scale=(50.0, 5.0, 50.0, 5.0, 50.0, 5.0, 10.0)),
        sac=dataclasses.replace(cfg.hyperparameters(), learning_starts=30),
    )
    train(cfg, out, progress_bar=False)
    return out


# ----------------------------------------------------------------------------- saved agents
def test_model_zip_carries_its_scaling_and_moves_alone(sac_run, tmp_path):
    meta = read_meta(sac_run / "model.zip")
    assert meta is not None and meta["algo"] == "sac"
    assert meta["observation_scale"] == [50.0, 5.0, 50.0, 5.0, 50.0, 5.0, 10.0]
    moved = tmp_path / "elsewhere" / "agent.zip"  # without config.yaml next to it
    moved.parent.mkdir()
    shutil.copy(sac_run / "model.zip", moved)
    agent = load_agent(moved)
    assert agent.algo == "sac" and np.allclose(agent.observation_scale, [50, 5, 50, 5, 50, 5, 10])
    # predict on a raw observation = the network on the observation divided by the scale, by hand
    env = gym.make("dfmpc/Platoon-v0")
    obs, _ = env.reset(seed=5)
    by_hand, _ = agent.model.predict((obs / np.array([50, 5, 50, 5, 50, 5, 10], np.float32)), deterministic=True)
    assert np.allclose(agent.predict(obs)[0], by_hand)
    unscaled, _ = agent.model.predict(obs, deterministic=True)
    assert not np.allclose(unscaled, by_hand)  # the scaling matters, so carrying it matters
    # the wrapper applies the same scaling to an environment
    wrapped = agent.wrap(gym.make("dfmpc/Platoon-v0"))
    wobs, _ = wrapped.reset(seed=5)
    assert np.allclose(wobs * agent.observation_scale, obs, rtol=1e-6)


def test_plain_sb3_loads_a_dfmpc_model(sac_run):
    import torch
    from stable_baselines3 import SAC

    model = SAC.load(str(sac_run / "model.zip"), device="cpu")  # SB3 ignores dfmpc.json
    scale = np.array([50, 5, 50, 5, 50, 5, 10], np.float32)
    # it was trained on the scaled observations: its space is the environment's divided by the scale
    env = gym.make("dfmpc/Platoon-v0")
    raw = env.observation_space
    assert np.allclose(model.observation_space.low, raw.low / scale, rtol=1e-6)
    assert np.allclose(model.observation_space.high, raw.high / scale, rtol=1e-6)
    assert np.array_equal(model.action_space.low, [-1.0]) and np.array_equal(model.action_space.high, [1.0])
    assert model.num_timesteps == 60
    # the same network as dfmpc's loader gives, parameter for parameter, and the same actions
    agent = load_agent(sac_run / "model.zip")
    ours, theirs = agent.model.policy.state_dict(), model.policy.state_dict()
    assert ours.keys() == theirs.keys() and all(torch.equal(ours[k], theirs[k]) for k in ours)
    obs, _ = env.reset(seed=7)
    assert np.array_equal(model.predict(obs / scale, deterministic=True)[0], agent.predict(obs)[0])


def test_wrong_prefix_and_missing_scaling_are_clear_errors(sac_run, tmp_path):
    with pytest.raises(ValidationError, match=r"--controllers.*sac:.*SAC model"):
        parse_controller(f"ppo:{sac_run / 'model.zip'}")
    assert parse_controller(f"sac:{sac_run}+shield").path == str(sac_run / "model.zip")
    with pytest.raises(ValidationError, match="algo.*'sac'"):
        load_agent(sac_run, algo="td3")
    # a model saved by SB3 itself: no dfmpc.json, no config.yaml -> taken as trained on raw
    # observations (the documented default), or the scaling given
    agent = load_agent(sac_run)
    bare = tmp_path / "bare.zip"
    agent.model.save(str(bare))
    assert read_meta(bare) is None and saved_algo(bare) == "sac"  # detected from SB3's own data
    plain = load_agent(bare)
    assert np.array_equal(plain.observation_scale, np.ones(7, np.float32))
    obs = np.array([-60.0, 8.0, -45.5, 8.0, -75.5, 8.0, 0.0], np.float32)
    action, state = plain.predict(obs)  # SB3's (action, state)
    assert state is None and np.array_equal(action, plain.model.predict(obs, deterministic=True)[0])
    with pytest.raises(ValidationError, match="observation.*shape"):
        plain.predict(obs[:5])
    with pytest.raises(ValidationError, match="observation.*finite"):
        plain.predict(np.full(7, np.nan))
    assert np.allclose(load_agent(bare, observation_scale=[2.0] * 7).observation_scale, 2.0)
    with pytest.raises(ValidationError, match="observation_scale.*7 entries"):
        load_agent(bare, observation_scale=[1.0] * 3)
    # an older dfmpc model: its config.yaml next to it still gives the scaling
    (tmp_path / "config.yaml").write_text("env:\n  observation_scale: [2, 2, 2, 2, 2, 2, 2]\n")
    assert np.allclose(load_agent(bare).observation_scale, 2.0)
    not_zip = tmp_path / "model.zip"
    not_zip.write_text("hello")
    with pytest.raises(ValidationError, match="model.*not a zip"):
        load_agent(not_zip)


def test_meta_member_is_json(sac_run):
    with zipfile.ZipFile(sac_run / "model.zip") as zf:
        data = json.loads(zf.read(META_NAME))
    assert {"format", "algo", "observation_scale", "env", "shield", "timesteps", "dfmpc_version"} <= set(data)
    assert data["timesteps"] == 60 and data["shield"]["enabled"] is False


# ----------------------------------------------------------------------------- Lagrangian
def test_dual_step_by_hand():
    sec = LagrangianSection(cost_limit=2.0, lr=0.5, max_multiplier=3.0)
    assert dual_step(1.0, 4.0, sec) == pytest.approx(1.0 + 0.5 * 2.0)
    assert dual_step(1.0, 0.0, sec) == pytest.approx(0.0)  # 1 - 0.5 * 2 = 0
    assert dual_step(0.2, 0.0, sec) == 0.0  # projected onto lambda >= 0
    assert dual_step(2.9, 30.0, sec) == 3.0  # clipped at max_multiplier
    with pytest.raises(ValidationError, match="lagrangian.lr"):
        LagrangianSection(lr=-1.0)


def test_cost_penalty_subtracts_multiplier_times_cost():
    env = CostPenalty(gym.make("dfmpc/Platoon-v0"), multiplier=2.5)
    ref = gym.make("dfmpc/Platoon-v0")
    env.reset(seed=1)
    ref.reset(seed=1)
    seen_cost = False
    for _ in range(30):
        a = np.array([1.0], np.float32)  # full throttle: the gap rows fail soon
        _, r, term, trunc, info = env.step(a)
        _, r_ref, *_ = ref.step(a)
        assert r == pytest.approx(r_ref - 2.5 * info["cost"])
        seen_cost |= info["cost"] > 0
        if term or trunc:
            break
    assert seen_cost


def test_lagrangian_training_follows_the_dual_update(tmp_path):
    """Recompute the multiplier from the episode log: after each PPO rollout that finished
    episodes, lambda <- clip(lambda + lr (mean episode cost - limit), 0, max)."""
    sec = LagrangianSection(cost_limit=3.0, lr=0.1)
    cfg = small_ppo(load_train_config("ppo", timesteps=180, seed=2, shield=False), n_steps=60)
    cfg = dataclasses.replace(cfg, lagrangian=sec)
    summary = train(cfg, tmp_path, progress_bar=False)
    rows = list(csv.DictReader(open(tmp_path / "episodes.csv")))
    lam = 0.0
    for end in (60, 120, 180):  # rollout ends
        costs = [float(r["violations"]) for r in rows if end - 60 < int(r["timesteps"]) <= end]
        if costs:
            lam = min(max(lam + 0.1 * (np.mean(costs) - 3.0), 0.0), sec.max_multiplier)
    assert sum(float(r["violations"]) for r in rows) > 0  # the unshielded agent violates
    assert summary["lagrangian_multiplier"] == pytest.approx(lam)
    assert summary["lagrangian_updates"] == 3
    meta = read_meta(tmp_path / "model.zip")
    assert meta is not None and meta["lagrangian"]["cost_limit"] == 3.0


# ----------------------------------------------------------------------------- learner action
def _buffer_vs_physics(out_dir, learner_action, beta):
    """Train SAC behind the shield with random actions only (learning_starts > steps) and return
    the stored actions and the accelerations the environment applied, read from the stored
    observations: v(k+1) = v(k) + dt u(k)."""
    from dfmpc.agents.learners import learner_class

    cfg = load_train_config("sac", timesteps=40, seed=4, shield=True)
    cfg = dataclasses.replace(
        cfg,
        shield=dataclasses.replace(cfg.shield, learner_action=learner_action, beta=beta),
        sac=dataclasses.replace(cfg.hyperparameters(), learning_starts=1000),
    )
    stored = {}
    cls = learner_class("sac", learner_action)
    orig = cls.learn

    def learn(self, *args, **kwargs):
        out = orig(self, *args, **kwargs)
        stored["buffer"] = self.replay_buffer
        return out

    import unittest.mock as um

    with um.patch.object(cls, "learn", learn):
        train(cfg, out_dir, progress_bar=False)
    buf = stored["buffer"]
    n = buf.pos
    scale = np.asarray(cfg.env.observation_scale)
    obs = buf.observations[:n, 0] * scale
    nxt = buf.next_observations[:n, 0] * scale
    act = buf.actions[:n, 0, 0]
    env = gym.make("dfmpc/Platoon-v0")
    A, B = np.asarray(env.unwrapped.scenario.A, float), np.asarray(env.unwrapped.scenario.B, float)
    # the ego's speed row of x(k+1) = A x(k) + B u(k), solved for u(k)
    u_from_physics = (nxt[:, 1] - obs[:, :2] @ A[1]) / B[1, 0]
    u_from_action = env.unwrapped.action_to_physical(act.reshape(-1, 1)).reshape(-1)
    return u_from_physics, u_from_action


def test_applied_learner_stores_what_the_environment_applied(tmp_path):
    u_phys, u_act = _buffer_vs_physics(tmp_path / "a", "applied", 0.0)
    assert np.allclose(u_act, u_phys, atol=1e-4)
    u_phys, u_act = _buffer_vs_physics(tmp_path / "p", "proposed", 1.0)
    assert not np.allclose(u_act, u_phys, atol=1e-4)  # the shield corrected some proposals


def test_applied_action_needs_an_off_policy_learner_behind_the_shield():
    cfg = load_train_config("ppo", timesteps=10)
    from dfmpc.agents.learners import learner_class

    with pytest.raises(ValidationError, match="shield.learner_action.*PPO"):
        learner_class("ppo", "applied")
    with pytest.raises(ValidationError, match="shield.learner_action"):
        learner_class("sac", "both")
    assert cfg.shield.learner_action == "proposed"
    with pytest.raises(ConfigError, match="shield.learner_action"):
        from dfmpc.agents.train import TrainConfig
        from dfmpc.core.config import from_mapping, to_mapping

        data = to_mapping(cfg)
        data["shield"]["learner_action"] = "whatever"
        from_mapping(TrainConfig, data)


def test_shield_reports_humans_outside_the_sets(caplog):
    """A leader braking at -3 m/s^2 (outside V = [-2, 1]) at steps 3..8: o(k) leaves O(k), W_k
    becomes empty and x(k) leaves X.  The shield keeps running (it used to raise EmptySetError
    on the empty W_k), reports the statuses, applies the logged candidate fallback, counts the
    steps in its episode totals and logs the cause."""
    import logging

    from dfmpc.agents.shield import DFMPCShield

    env = DFMPCShield(gym.make("dfmpc/Platoon-v0", driver="uniform"), recovery="none")
    env.reset(seed=100)
    base = env.unwrapped
    inside = base.driver.act

    def reckless(k, o, x, u):
        v = np.array(inside(k, o, x, u), float)
        if 3 <= k <= 8:
            v[0] = -3.0
        return v

    base.driver.act = reckless
    rng = np.random.default_rng(0)
    statuses, done = [], False
    with caplog.at_level(logging.WARNING):
        while not done:
            _, _, term, trunc, info = env.step(rng.uniform(-1, 1, 1).astype(np.float32))
            sh = info["shield"]
            assert np.isfinite(sh["applied"]).all()
            statuses.append((sh["status"], sh["fallback_kind"]))
            done = term or trunc
    totals = info["shield_episode"]
    assert totals["assumption_failures"] >= 6 and totals["max_assumption_violation"] >= 1.0 - 1e-12
    assert ("empty_admissible_set", "candidate") in statuses
    assert all(kind in ("candidate", "candidate-projected") for status, kind in statuses if status != "optimal")
    assert totals["fallbacks"] == sum(status != "optimal" for status, _ in statuses)
    messages = " ".join(r.message for r in caplog.records)
    assert "left the prediction sets" in messages and "W_k is empty" in messages


def test_a_plain_sb3_zip_is_loaded_raw_with_a_warning_that_names_the_scale(tmp_path):
    """A model saved with SB3 alone carries no scaling: load_agent says which one it uses, and an
    explicit observation_scale is taken as given."""
    import gymnasium as gym
    from dfmpc.agents.saved import load_agent
    from stable_baselines3 import PPO

    import dfmpc  # noqa: F401  (registers the environment)

    PPO("MlpPolicy", gym.make("dfmpc/Platoon-v0"), n_steps=32, batch_size=32, seed=0).save(tmp_path / "mine.zip")
    with pytest.warns(UserWarning, match=r"observation_scale=1.*\[100, 10, 100, 10, 100, 10, 30\]"):
        raw = load_agent(tmp_path / "mine.zip")
    assert raw.observation_scale.tolist() == [1.0] * 7
    scaled = load_agent(tmp_path / "mine.zip", observation_scale=[100, 10, 100, 10, 100, 10, 30])
    assert scaled.observation_scale.tolist() == [100, 10, 100, 10, 100, 10, 30]
