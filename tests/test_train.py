"""SB3 agents trained behind the shield: the per-episode safety log is read back from disk."""

from __future__ import annotations

import csv
import dataclasses
import json

import numpy as np
import pytest
from dfmpc.agents.train import load_train_config, train
from dfmpc.core.errors import ConfigError, ValidationError

from dfmpc.cli import main

STEPS = 150  # five 30-step episodes


def small(cfg):
    """Rollouts of 30 steps for PPO, so that a run of a few hundred steps is a few episodes."""
    if cfg.algo == "ppo":
        cfg = dataclasses.replace(cfg, ppo=dataclasses.replace(cfg.hyperparameters(), n_steps=30, batch_size=30))
    return cfg


def read_episodes(path):
    with open(path) as fh:
        return list(csv.DictReader(fh))


def record_shielded_steps(monkeypatch):
    """Every step of the shields made while the test runs: the environment's state before it, the
    step's info, and the shield's controller with its plan after it (the next step's candidate shifts it)."""
    from dfmpc.agents.shield import Shield

    steps = []
    real = Shield.step

    def step(self, action):
        x, o, k = self.env.unwrapped.state
        out = real(self, action)
        done, ctrl = out[2] or out[3], self.controller
        steps.append(dict(k=k, x=np.array(x), o=np.array(o), info=out[4], done=done, plan=ctrl.plan, controller=ctrl))
        return out

    monkeypatch.setattr(Shield, "step", step)
    return steps


def split_episodes(steps):
    episodes, current = [], []
    for s in steps:
        current.append(s)
        if s["done"]:
            episodes.append(current)
            current = []
    return episodes


@pytest.mark.parametrize("algo,driver", [("ppo", "uniform"), ("sac", "adversarial")])
def test_shielded_training_has_no_violation(tmp_path, monkeypatch, algo, driver):
    from shifted import shifted, worst_row

    steps = record_shielded_steps(monkeypatch)
    cfg = small(load_train_config(algo, timesteps=STEPS, seed=1, shield=True, driver=driver))
    cfg = dataclasses.replace(cfg, checkpoint_every=60)  # a checkpoint falls inside the run
    summary = train(cfg, tmp_path, progress_bar=False)
    rows = read_episodes(tmp_path / "episodes.csv")
    assert len(rows) == STEPS // 30
    assert list(rows[0]) == [
        "episode",
        "return",
        "env_return",
        "stage_cost",
        "length",
        "violations",
        "max_violation",
        "interventions",
        "mean_correction",
        "fallbacks",
        "solver_failures",
        "candidate_feasible_all",
        "assumption_failures",
        "timesteps",
    ]
    assert all(int(r["violations"]) == 0 and float(r["max_violation"]) == 0.0 for r in rows)
    # the log's columns recounted from the steps' infos: the episodes' violations and interventions,
    # and every checked candidate's worst row within round-off of feasible (Proposition 2)
    episodes = split_episodes(steps)
    assert len(episodes) == len(rows) and sum(map(len, episodes)) == STEPS
    for row, ep in zip(rows, episodes):
        assert int(row["violations"]) == sum(float(s["info"]["cost"]) > 0 for s in ep) == 0
        assert int(row["interventions"]) == sum(bool(s["info"]["shield"]["intervened"]) for s in ep)
        checked = [s["info"]["shield"]["candidate_violation"] for s in ep if s["info"]["shield"]["candidate_checked"]]
        assert len(checked) == len(ep) - 1 and max(checked) <= 1e-7
        assert row["candidate_feasible_all"] == "True"
    # two of the shifted candidates (the first episode's first, the last episode's last) by separate LPs
    for ep, at in ((episodes[0], 1), (episodes[-1], len(episodes[-1]) - 1)):
        before, now = ep[at - 1], ep[at]
        policy = shifted(before["controller"], before["plan"], before["x"], before["o"], now["o"])
        assert worst_row(before["controller"].scenario, policy, now["x"], now["o"], now["k"]) <= 1e-7
    assert all(r["assumption_failures"] == "0" for r in rows)  # the built-in drivers keep V and O(t)
    assert sum(int(r["interventions"]) for r in rows) > 0  # the shield did work
    assert all(int(r["length"]) == 30 for r in rows)
    assert (tmp_path / "model.zip").is_file() and (tmp_path / "config.yaml").is_file()
    assert (tmp_path / "checkpoints" / "last.zip").is_file()
    assert any((tmp_path / "tb").rglob("events.out.tfevents*"))
    assert summary["violations"] == 0


def test_unshielded_training_violates(tmp_path):
    """Same setup without the shield: an untrained agent crashes, so the metric is live."""
    code = main(["train", "--algo", "ppo", "--no-shield", "--timesteps", "256", "--seed", "1", "--out", str(tmp_path)])
    assert code == 0
    rows = read_episodes(tmp_path / "episodes.csv")
    assert sum(int(r["violations"]) for r in rows) > 0
    assert all(int(r["interventions"]) == 0 for r in rows)


def test_tensorboard_has_safety_scalars(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    cfg = small(load_train_config("ppo", timesteps=90, seed=0, shield=True))
    train(cfg, tmp_path, progress_bar=False)
    events = next((tmp_path / "tb").rglob("events.out.tfevents*"))
    acc = EventAccumulator(str(events))
    acc.Reload()
    # the per-episode scalars are the episode log's values (read back from episodes.csv), in order
    rows = read_episodes(tmp_path / "episodes.csv")
    assert len(rows) == 3
    for tag, column in (("safety/episode_violations", "violations"), ("safety/episode_interventions", "interventions")):
        logged = [e.value for e in acc.Scalars(tag)]
        assert logged == [float(r[column]) for r in rows], tag
    assert sum(float(r["interventions"]) for r in rows) > 0  # not all zeros
    # the step mean of the intervention flag: in [0, 1], and positive since the shield intervened
    means = [e.value for e in acc.Scalars("safety/intervention")]
    assert means and all(0.0 <= v <= 1.0 for v in means) and max(means) > 0


def test_config_errors_name_the_key(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("algo: ppo\nppo:\n  learning_rat: 0.1\n")
    with pytest.raises(ConfigError, match=r"ppo\.learning_rat"):
        load_train_config("ppo", str(bad))
    bad.write_text("algo: ppo\nppo:\n  n_steps: many\n")
    with pytest.raises(ConfigError, match=r"ppo\.n_steps: expected an integer"):
        load_train_config("ppo", str(bad))
    with pytest.raises(ValidationError, match="--algo"):
        load_train_config("a2c")


def test_same_seed_gives_the_same_training_log(tmp_path):
    """CPU, one torch thread: SB3 PPO is deterministic for a fixed seed (docs/reliability.md)."""
    logs = []
    for name in ("a", "b"):
        cfg = small(load_train_config("ppo", timesteps=90, seed=3, shield=False))
        train(cfg, tmp_path / name, progress_bar=False)
        rows = read_episodes(tmp_path / name / "episodes.csv")
        logs.append([(r["return"], r["violations"], r["max_violation"]) for r in rows])
    assert logs[0] == logs[1] and len(logs[0]) == 3


def test_interrupted_training_keeps_its_last_checkpoint(tmp_path, monkeypatch):
    from dfmpc.agents import callbacks

    real = callbacks.SafetyLogCallback._on_step

    def interrupt(self):
        if self.num_timesteps >= 45:
            raise KeyboardInterrupt
        return real(self)

    monkeypatch.setattr(callbacks.SafetyLogCallback, "_on_step", interrupt)
    cfg = small(load_train_config("ppo", timesteps=300, seed=0, shield=False))
    summary = train(cfg, tmp_path, progress_bar=False)
    assert summary["interrupted"] and summary["timesteps"] < 300
    assert (tmp_path / "checkpoints" / "last.zip").is_file() and (tmp_path / "model.zip").is_file()
    assert len(read_episodes(tmp_path / "episodes.csv")) == 1  # the finished episode is on disk
    from stable_baselines3 import PPO

    PPO.load(tmp_path / "checkpoints" / "last.zip")  # a valid model
    # and it carries its dfmpc.json like model.zip (scaling, algorithm, steps): it evaluates the same way
    from dfmpc.agents.saved import read_meta

    state = json.loads((tmp_path / "checkpoints" / "state.json").read_text())
    meta, final = read_meta(tmp_path / "checkpoints" / "last.zip"), read_meta(tmp_path / "model.zip")
    assert meta is not None and final is not None
    assert meta["algo"] == "ppo" and meta["timesteps"] == state["timesteps"]
    assert meta["observation_scale"] == list(cfg.env.observation_scale)
    assert {k: v for k, v in meta.items() if k != "timesteps"} == {k: v for k, v in final.items() if k != "timesteps"}


def test_sigterm_checkpoints_like_ctrl_c(tmp_path, monkeypatch):
    """``kill`` (SIGTERM, as a scheduler preempts a job) at step 45 of a real signal to this process:
    the run stops there with a checkpoint, the SIGTERM handler is put back afterwards."""
    import os
    import signal

    from dfmpc.agents import callbacks

    real = callbacks.SafetyLogCallback._on_step

    def terminate(self):
        if self.num_timesteps == 45:
            os.kill(os.getpid(), signal.SIGTERM)
        return real(self)

    monkeypatch.setattr(callbacks.SafetyLogCallback, "_on_step", terminate)
    before = signal.getsignal(signal.SIGTERM)
    cfg = small(load_train_config("ppo", timesteps=300, seed=0, shield=False))
    summary = train(cfg, tmp_path, progress_bar=False)
    assert summary["interrupted"] and summary["timesteps"] == 45
    assert (tmp_path / "checkpoints" / "state.json").is_file()
    assert signal.getsignal(signal.SIGTERM) is before


def test_a_sigint_stops_at_the_next_step_even_where_its_exception_would_be_lost(tmp_path, monkeypatch):
    """Ctrl-C (a real SIGINT to this process) at step 45: the run stops at that step with a
    checkpoint, whatever code is running when the signal arrives (the handler only sets a flag, so a
    C extension that swallows the pending exception cannot lose it), and the SIGINT handler is put
    back afterwards."""
    import os
    import signal

    from dfmpc.agents import callbacks

    real = callbacks.SafetyLogCallback._on_step

    def interrupt(self):
        if self.num_timesteps == 45:
            try:  # what such an extension does: take the pending exception, if any, and go on
                os.kill(os.getpid(), signal.SIGINT)
                [None for _ in range(1000)]
            except KeyboardInterrupt:
                pass
        return real(self)

    monkeypatch.setattr(callbacks.SafetyLogCallback, "_on_step", interrupt)
    before = signal.getsignal(signal.SIGINT)
    cfg = small(load_train_config("ppo", timesteps=300, seed=0, shield=False))
    summary = train(cfg, tmp_path, progress_bar=False)
    assert summary["interrupted"] and summary["timesteps"] == 45
    assert (tmp_path / "checkpoints" / "state.json").is_file()
    assert signal.getsignal(signal.SIGINT) is before


def _interrupt_at(monkeypatch, steps):
    from dfmpc.agents import callbacks

    real = callbacks.SafetyLogCallback._on_step

    def interrupt(self):
        if self.num_timesteps >= steps:
            raise KeyboardInterrupt
        return real(self)

    monkeypatch.setattr(callbacks.SafetyLogCallback, "_on_step", interrupt)


def test_resumed_sac_continues_from_its_checkpoint(tmp_path, monkeypatch):
    """Interrupted (Ctrl-C) at step 100, the run writes a resumable checkpoint there (the one at 60
    is replaced) and resumes from step 100: the episode log keeps the three episodes before it, the
    replay buffer its 100 transitions, and the run ends at its budget with one row per episode."""
    import json
    import pickle

    cfg = dataclasses.replace(load_train_config("sac", timesteps=150, seed=2, shield=False), checkpoint_every=60)
    _interrupt_at(monkeypatch, 100)
    first = train(cfg, tmp_path, progress_bar=False)
    assert first["interrupted"] and first["timesteps"] == 100
    ckpt = tmp_path / "checkpoints"
    state = json.loads((ckpt / "state.json").read_text())
    assert state["timesteps"] == 100 and state["episodes"] == 3 and state["buffer"] == "buffer-100.pkl"
    before = read_episodes(tmp_path / "episodes.csv")
    assert len(before) == 3  # the episode that ended at step 90
    with open(ckpt / "buffer-100.pkl", "rb") as fh:
        buffer100 = pickle.load(fh)
    assert buffer100.size() == 99  # the transition of the interrupted step is not stored

    monkeypatch.undo()
    second = train(cfg, tmp_path, progress_bar=False, resume=True)
    assert second["resumed_from"] == 100 and second["timesteps"] == 150 and not second["interrupted"]
    rows = read_episodes(tmp_path / "episodes.csv")
    assert rows[:3] == before  # kept as written
    # the resumed run starts a fresh episode at step 100 (the one in progress at the Ctrl-C is lost)
    assert [int(r["episode"]) for r in rows] == [0, 1, 2, 3]
    assert [int(r["timesteps"]) for r in rows] == [30, 60, 90, 130]
    assert second["wall_time_s"] > state["wall_time_s"] > 0.0  # the time before the checkpoint counts
    assert second["episodes"] == 4
    # the end of the resumed run is a checkpoint, with the first 100 transitions unchanged
    state = json.loads((ckpt / "state.json").read_text())
    assert state["timesteps"] == 150 and state["episodes"] == 4
    assert sorted(p.name for p in ckpt.glob("buffer-*")) == ["buffer-150.pkl"]
    with open(ckpt / "buffer-150.pkl", "rb") as fh:
        buffer150 = pickle.load(fh)
    assert buffer150.size() == 149
    np.testing.assert_array_equal(buffer150.observations[:99], buffer100.observations[:99])
    np.testing.assert_array_equal(buffer150.actions[:99], buffer100.actions[:99])
    assert not np.array_equal(buffer150.observations[99:149], np.zeros_like(buffer150.observations[99:149]))


def test_resumed_lagrangian_keeps_its_multiplier(tmp_path, monkeypatch):
    """PPO-Lagrangian, one 30-step episode per rollout: the multiplier after the resumed run is
    the projected dual ascent over the violations of the five logged episodes, recomputed here."""
    from dfmpc.agents.lagrangian import LagrangianSection

    cfg = small(load_train_config("ppo", timesteps=150, seed=4, shield=False))
    section = LagrangianSection(cost_limit=1.0, lr=0.1)
    cfg = dataclasses.replace(cfg, checkpoint_every=60, lagrangian=section)
    _interrupt_at(monkeypatch, 100)
    train(cfg, tmp_path, progress_bar=False)
    monkeypatch.undo()
    summary = train(cfg, tmp_path, progress_bar=False, resume=True)
    rows = read_episodes(tmp_path / "episodes.csv")
    assert len(rows) == 5 and summary["lagrangian_updates"] == 5
    m = 0.0
    for r in rows:
        m = min(max(m + 0.1 * (int(r["violations"]) - 1.0), 0.0), 100.0)
    assert sum(int(r["violations"]) for r in rows) > 0  # unshielded: the multiplier had work
    assert summary["lagrangian_multiplier"] == pytest.approx(m, abs=1e-12)


def test_resume_refuses_a_changed_config(tmp_path):
    cfg = dataclasses.replace(small(load_train_config("ppo", timesteps=60, seed=0, shield=False)), checkpoint_every=30)
    train(cfg, tmp_path, progress_bar=False)
    changed = dataclasses.replace(cfg, shield=dataclasses.replace(cfg.shield, beta=2.0))
    with pytest.raises(ValidationError, match=r"resume: shield"):
        train(changed, tmp_path, progress_bar=False, resume=True)
    # more steps is allowed: the run trains on from its end
    longer = dataclasses.replace(cfg, total_timesteps=90)
    summary = train(longer, tmp_path, progress_bar=False, resume=True)
    assert summary["resumed_from"] == 60 and summary["timesteps"] == 90
    assert [int(r["timesteps"]) for r in read_episodes(tmp_path / "episodes.csv")] == [30, 60, 90]


def test_the_lagrangian_multiplier_reaches_the_learners_reward(tmp_path, monkeypatch):
    """PPO-Lagrangian: from the second rollout on, the reward PPO stores is the environment's reward
    minus the multiplier times the step's cost (it fails if ``set_multiplier`` stops reaching the
    wrapper the learner sees).  In ``dfmpc experiment tiny`` (4 rollouts of 128 steps, 2 epochs)
    this reaches the rewards of rollouts 2-4, but the policy moves too little in 3 updates to change
    a violation count: plain PPO and PPO-Lagrangian then draw the same violation curves."""
    from dfmpc.agents import lagrangian
    from dfmpc.agents.lagrangian import LagrangianSection

    cfg = small(load_train_config("ppo", timesteps=90, seed=4, shield=False))
    cfg = dataclasses.replace(cfg, lagrangian=LagrangianSection(cost_limit=0.0, lr=0.1))
    seen: list[tuple[int, float, float, float, float]] = []  # (step, stored reward, env reward, penalty, cost)
    real = lagrangian.LagrangianCallback._on_step

    def watch(self):
        for info, r in zip(self.locals["infos"], self.locals["rewards"]):
            env_reward = sum(info["reward_terms"].values())
            seen.append(
                (
                    self.num_timesteps,
                    float(r),
                    float(env_reward),
                    float(info["lagrangian_penalty"]),
                    float(info["cost"]),
                )
            )
        return real(self)

    monkeypatch.setattr(lagrangian.LagrangianCallback, "_on_step", watch)
    summary = train(cfg, tmp_path, progress_bar=False)
    assert summary["lagrangian_updates"] == 3 and summary["lagrangian_multiplier"] > 0
    first = [s for s in seen if s[0] <= 30]
    later = [s for s in seen if s[0] > 30]
    assert all(s[3] == 0.0 for s in first)  # the multiplier starts at 0
    assert any(s[3] < 0 for s in later)  # then the violating steps are penalised
    # the penalty of rollout r is -lambda_r * cost with lambda_r after r dual steps over the logged
    # episodes (one 30-step episode per rollout, d = 0, lr = 0.1), recomputed here
    rows = read_episodes(tmp_path / "episodes.csv")
    lam = [0.0]
    for r in rows:
        lam.append(min(max(lam[-1] + 0.1 * int(r["violations"]), 0.0), 100.0))
    assert len(set(lam[:3])) == 3  # the multiplier moved twice: the reward must follow it
    for step, stored, env_reward, penalty, cost in seen:
        rollout = (step - 1) // 30
        assert penalty == pytest.approx(-lam[rollout] * cost, abs=1e-12)
        assert stored == pytest.approx(env_reward + penalty, rel=1e-6)  # the VecEnv keeps float32


def test_td3_loaded_gives_the_trained_models_actions(tmp_path, monkeypatch):
    """TD3 trained 300 steps (200 gradient steps after its 100 random ones), saved as model.zip and
    loaded by dfmpc.agents.saved.load_agent: on observations of a fresh episode the loaded agent's
    actions equal the trained in-memory model's on the scaled observation, to the bit."""
    import gymnasium as gym
    from dfmpc.agents import train as train_module
    from dfmpc.agents.saved import load_agent

    trained = {}
    real_save = train_module.save_agent

    def keep(model, path, meta):
        trained["model"] = model
        return real_save(model, path, meta)

    monkeypatch.setattr(train_module, "save_agent", keep)
    cfg = load_train_config("td3", timesteps=300, seed=5, shield=False)
    summary = train(cfg, tmp_path, progress_bar=False)
    assert summary["timesteps"] == 300
    model = trained["model"]
    agent = load_agent(tmp_path / "model.zip")
    assert agent.algo == "td3" and type(agent.model).__name__ == "TD3"
    scale = np.asarray(cfg.env.observation_scale, np.float32)
    env = gym.make("dfmpc/Platoon-v0", driver="uniform")
    obs, _ = env.reset(seed=9)
    actions = []
    for _ in range(20):
        a_loaded, _ = agent.predict(obs)
        a_trained, _ = model.predict(obs / scale, deterministic=True)
        np.testing.assert_array_equal(a_loaded, a_trained)
        actions.append(float(a_loaded[0]))
        obs, *_ = env.step(a_loaded)
    assert len(set(np.round(actions, 6))) > 5  # a policy that reacts to its observations
    # and the weights were trained: the actor differs from a fresh TD3 of the same seed
    from stable_baselines3 import TD3

    fresh = TD3("MlpPolicy", model.env, seed=5, policy_kwargs={"net_arch": [64, 64]}, device="cpu")
    w_fresh = np.concatenate([p.detach().numpy().ravel() for p in fresh.actor.parameters()])
    w_model = np.concatenate([p.detach().numpy().ravel() for p in agent.model.actor.parameters()])
    assert w_fresh.shape == w_model.shape and not np.allclose(w_fresh, w_model)


def test_a_misspelt_override_is_an_error():
    """``total_timesteps=`` (the config's field, not the override's name) used to train the YAML's
    budget silently: the PPO bench asked for 50,000 steps and trained 20,224."""
    with pytest.raises(ValidationError, match="overrides"):
        load_train_config("ppo", total_timesteps=50_000)
    assert load_train_config("ppo", timesteps=123).total_timesteps == 123


def test_resume_continues_the_run_as_it_was_started(tmp_path, capsys):
    """``dfmpc train --resume`` without ``--timesteps`` keeps the run's own total (not the YAML's
    default): a finished run trains nothing; a larger ``--timesteps`` trains on; PPO's progress counts
    whole rollouts."""
    from dfmpc.agents.saved import load_agent

    from dfmpc.cli import main

    yaml_path = tmp_path / "ppo.yaml"
    yaml_path.write_text("algo: ppo\nn_envs: 1\nppo: {n_steps: 32, batch_size: 32, n_epochs: 1}\n")
    argv = ["train", "--algo", "ppo", "--train-config", str(yaml_path), "--out", str(tmp_path / "run")]
    assert main([*argv, "--timesteps", "40"]) == 0  # two rollouts of 32
    first = load_agent(tmp_path / "run" / "model.zip")
    assert int(first.model.num_timesteps) == 64
    capsys.readouterr()
    assert main([*argv, "--resume"]) == 0
    assert "nothing to do" in capsys.readouterr().out
    assert int(load_agent(tmp_path / "run" / "model.zip").model.num_timesteps) == 64
    assert main([*argv, "--resume", "--timesteps", "70"]) == 0
    assert int(load_agent(tmp_path / "run" / "model.zip").model.num_timesteps) == 96  # one more rollout
