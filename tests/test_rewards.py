"""Task rewards (dfmpc.envs.rewards): each term against a hand computation on a short fixed
trajectory, the energy model against SUMO's own implementation, and bad specs naming the field."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from dfmpc.core.errors import ValidationError
from dfmpc.envs.rewards import REWARDS, EnergyModel

import dfmpc  # noqa: F401  (registers the environments)

#: every built-in term that the paper's platoon has, unscaled
ALL = {"stage_cost": 1.0, "jerk": 1.0, "accel": 1.0, "progress": 1.0, "energy": 1.0}


def _drive(env_id: str, inputs, **kwargs):
    env = gym.make(env_id, **kwargs)
    base = env.unwrapped
    env.reset(seed=0)
    out = []
    for u in inputs:
        _, reward, _, _, info = env.step(base.physical_to_action(np.array([u], float), exact=True))
        out.append((float(reward), info))
    return out


def test_each_term_is_its_formula_on_a_fixed_trajectory():
    """From the paper's start ``x = (-60, 8)`` with inputs 2, 1, -3 m/s² (dt = 1 s, Q = I, R = 1):
    speeds 10, 11, 8, distances 9, 10.5, 9.5 m; each term below is worked out by hand."""
    steps = _drive("dfmpc/Platoon-v0", [2.0, 1.0, -3.0], reward=ALL)
    # x_k before each step: (-60, 8), (-51, 10), (-40.5, 11)
    stage = [60**2 + 8**2 + 2**2, 51**2 + 10**2 + 1**2, 40.5**2 + 11**2 + 3**2]
    jerk = [4.0, 1.0, 16.0]  # ((u_k - u_{k-1}) / dt)^2 with u_{-1} = 0
    accel = [4.0, 1.0, 9.0]
    progress = [9.0, 10.5, 9.5]
    for i, (reward, info) in enumerate(steps):
        terms = info["reward_terms"]
        assert terms["stage_cost"] == pytest.approx(-stage[i], rel=1e-12)
        assert terms["jerk"] == pytest.approx(-jerk[i], rel=1e-12)
        assert terms["accel"] == pytest.approx(-accel[i], rel=1e-12)
        assert terms["progress"] == pytest.approx(progress[i], rel=1e-12)
        assert reward == pytest.approx(sum(terms.values()), rel=1e-12)
    # the energy of the first step by hand: 10 m/s at its end, 2 m/s² (SUMO's default car, no recovery)
    m, area, cd, cr = 1830.0, 2.6, 0.35, 0.01
    power = (m + 0.01) * (10**2 - 8**2) / 2 + 0.5 * 1.2041 * area * cd * 10**3 + cr * 9.80665 * m * 10
    assert steps[0][1]["reward_terms"]["energy"] == pytest.approx(-(power / 0.98 + 100.0) / 3600, rel=1e-12)
    # braking by 3 m/s² from 11 to 8 m/s: the traction power is negative, only the auxiliaries count
    assert steps[2][1]["reward_terms"]["energy"] == pytest.approx(-100.0 / 3600, rel=1e-12)


def test_the_default_reward_is_the_scaled_stage_cost_as_before():
    """``reward="stage-cost"`` (the default): ``-stage_cost_scale * l`` and the safety terms only."""
    (reward, info), *_ = _drive("dfmpc/Platoon-v0", [2.0], stage_cost_scale=1e-2)
    assert set(info["reward_terms"]) == {"stage_cost", "violation", "unsafe", "action_clip"}
    assert reward == pytest.approx(-1e-2 * (60**2 + 8**2 + 2**2), rel=1e-12)
    (reward, info), *_ = _drive("dfmpc/Platoon-v0", [2.0], reward="comfort")
    weight = REWARDS["comfort"]["jerk"]
    assert reward == pytest.approx(-1e-3 * (60**2 + 8**2 + 2**2) - weight * 4.0, rel=1e-12)


def test_the_crossing_term_counts_the_seconds_before_the_stop_line():
    """The uncertain light (its stop line at 0): the automated car held at its start speed ``v_0``
    from ``p_0`` is at ``p_0 + v_0 (k + 1)`` after step ``k``; each step that ends at or before the
    line is -1 s, and the first one past it and those after are 0."""
    env = gym.make("dfmpc/UncertainLight-v0", reward={"crossing": 1.0})
    base = env.unwrapped
    env.reset(seed=0)
    (p0, v0), _, _ = base.state
    terms, positions = [], []
    for _ in range(12):
        _, _, _, _, info = env.step(base.physical_to_action(np.array([0.0]), exact=True))
        terms.append(info["reward_terms"]["crossing"])
        positions.append(float(info["x"][0]))
    want = [p0 + v0 * (k + 1) for k in range(12)]
    assert positions == pytest.approx(want, abs=1e-12) and want[0] < 0 < want[-1]
    assert terms == [-1.0 if p <= 0 else 0.0 for p in want]


def test_a_term_of_your_own_is_a_function_of_the_step():
    """A mapping value that is a function ``f(step)``: its value enters the reward with weight 1."""
    steps = _drive("dfmpc/Platoon-v0", [2.0, 1.0], reward={"stage_cost": 0.0, "speed": lambda s: s.x_next[1]})
    assert [info["reward_terms"]["speed"] for _, info in steps] == [10.0, 11.0]
    assert [r for r, _ in steps] == [10.0, 11.0]


def test_the_energy_model_is_sumos_energy_model(tmp_path):
    """The same speeds and accelerations through SUMO's ``emissionsDrivingCycle`` (its ``Energy``
    emission model, the vehicle's parameters given as a vType, recuperation 0): the same energy per
    step [Wh] to SUMO's printed precision (6 significant digits)."""
    sumo = pytest.importorskip("sumo")
    tool = Path(sumo.SUMO_HOME) / "bin" / "emissionsDrivingCycle"
    if not tool.exists():
        pytest.skip("SUMO's emissionsDrivingCycle is not installed")
    model = EnergyModel()
    rng = np.random.default_rng(0)
    a = rng.uniform(-6.0, 4.0, 40)
    v = np.clip(8.0 + np.cumsum(a), 0.5, 12.0)
    a = np.diff(np.concatenate([[8.0], v]))  # accelerations that reach those speeds in 1 s steps
    (tmp_path / "timeline.csv").write_text("".join(f"{t};{float(v[t])!r};{float(a[t])!r}\n" for t in range(v.size)))
    params = {
        "vehicleMass": model.mass,
        "frontSurfaceArea": model.front_area,
        "airDragCoefficient": model.drag_coefficient,
        "internalMomentOfInertia": model.internal_inertia,
        "rollDragCoefficient": model.roll_coefficient,
        "constantPowerIntake": model.auxiliary_power,
        "propulsionEfficiency": model.propulsion_efficiency,
        "recuperationEfficiency": model.recuperation_efficiency,
    }
    lines = "".join(f'    <param key="{k}" value="{float(val)!r}"/>\n' for k, val in params.items())
    head = f'<vType id="ev" emissionClass="Energy/unknown" mass="{model.mass}">'
    vtype = f"<additional>\n  {head}\n{lines}  </vType>\n</additional>\n"
    (tmp_path / "vtype.xml").write_text(vtype)
    cmd = [str(tool), "-t", "timeline.csv", "--additional-files", "vtype.xml", "--vtype", "ev", "-o", "out.csv"]
    subprocess.run(cmd, cwd=tmp_path, check=True, capture_output=True)
    sumo_wh = np.array([float(row.split(";")[-1]) for row in (tmp_path / "out.csv").read_text().split()])
    ours = np.array([model.step(np.array([v[t]]), np.array([a[t]]), 1.0) for t in range(v.size)])
    assert sumo_wh.size == v.size and np.any(a < 0) and np.any(a > 0)
    np.testing.assert_allclose(ours, sumo_wh, rtol=2e-6, atol=1e-6)


@pytest.mark.parametrize(
    ("reward", "field"),
    [
        ("fastest", "reward"),
        ({}, "reward"),
        ({"jerk": "a lot"}, "reward.jerk"),
        ({"jerk": float("nan")}, "reward.jerk"),
        ({"smoothness": 1.0}, "reward.smoothness"),
        ({"jerk": lambda s: 0.0}, "reward.jerk"),
    ],
)
def test_a_bad_reward_names_the_field(reward, field):
    with pytest.raises(ValidationError) as excinfo:
        gym.make("dfmpc/Platoon-v0", reward=reward)
    assert excinfo.value.field == field


def test_a_term_the_scenario_cannot_give_is_refused_naming_it():
    """``crossing`` needs a light: on the paper's platoon (a red light that never turns green, no
    light event) the error names the reward, the term and the scenario."""
    with pytest.raises(ValidationError) as excinfo:
        gym.make("dfmpc/Platoon-v0", reward="crossing")
    assert excinfo.value.field == "reward" and "crossing" in str(excinfo.value) and "paper" in str(excinfo.value)


def test_every_named_reward_passes_gymnasiums_checker_where_it_applies():
    from gymnasium.utils.env_checker import check_env

    for env_id, reward in (("dfmpc/Platoon-v0", "energy"), ("dfmpc/UncertainLight-v0", "crossing")):
        check_env(gym.make(env_id, reward=reward).unwrapped, skip_render_check=True)


@pytest.mark.slow
def test_an_evaluation_under_a_task_reward_records_that_return(tmp_path):
    """``evaluate(..., reward="comfort")``: the DFMPC's episodes keep their inputs (the reward changes
    nothing it solves), and each record's return is ``-1e-3`` times its stage cost minus 0.2 times the
    squared jerk of those inputs, worked out here from a loop of the same controller."""
    from dfmpc.controllers.dfmpc import DFMPCController
    from dfmpc.experiments.evaluate import evaluate
    from dfmpc.experiments.runner import episode_seed

    rows = evaluate(["dfmpc"], ["uniform"], 2, 0, tmp_path / "ev", reward="comfort", steps=6, progress=False)
    assert rows
    lines = (tmp_path / "ev" / "episodes.jsonl").read_text().splitlines()
    records = [json.loads(line) for line in lines if line.strip()]
    assert len(records) == 2
    for rec in records:
        env = gym.make("dfmpc/Platoon-v0", episode_steps=6)
        base = env.unwrapped
        ctrl = DFMPCController(base.scenario)
        env.reset(seed=episode_seed(0, "uniform", rec["episode"]))
        ctrl.reset()
        inputs, stage = [], 0.0
        for _ in range(6):
            x, o, k = base.state
            u = float(ctrl.act(x, o, k).u[0])
            _, _, _, _, info = env.step(base.physical_to_action(np.array([u]), exact=True))
            inputs.append(u)
            stage += info["stage_cost"]
        jerk = sum((b - a) ** 2 for a, b in zip([0.0, *inputs[:-1]], inputs))
        assert rec["stage_cost"] == pytest.approx(stage, rel=1e-6)
        assert rec["ret"] == pytest.approx(-1e-3 * stage - 0.2 * jerk, rel=1e-6)


def test_an_experiment_trains_and_evaluates_under_its_reward(tmp_path):
    """An experiment's ``reward`` reaches every run's training env (its gym.make options) and is
    checked on the experiment's scenario when the file is read."""
    from dfmpc.core.errors import ConfigError
    from dfmpc.experiments.experiment_config import Run, load_experiment, train_config

    text = (
        "name: t\ntimesteps: 256\nseeds: [0]\nscenario: {scenario}\nreward: {reward}\n"
        "variants:\n  ppo-shield: {{algo: ppo, shield: {{enabled: true}}}}\n"
    )
    (tmp_path / "a.yaml").write_text(text.format(scenario="light", reward="crossing"))
    cfg = load_experiment(tmp_path / "a.yaml")
    assert cfg.reward == "crossing"
    assert train_config(cfg, Run("ppo-shield", "uniform", 0)).env.options["reward"] == "crossing"
    (tmp_path / "b.yaml").write_text(text.format(scenario="paper", reward="crossing"))
    with pytest.raises((ValidationError, ConfigError)) as excinfo:
        load_experiment(tmp_path / "b.yaml")
    assert excinfo.value.field == "reward" and "crossing" in str(excinfo.value)


def test_observe_input_appends_the_last_applied_input_and_keeps_the_api():
    """With ``observe_input`` the observation ends with ``u_(k-1)`` [m/s^2] (0 at reset): the jerk
    term is then a function of the observation and the action (checked by recomputing it)."""
    from gymnasium.utils.env_checker import check_env

    env = gym.make("dfmpc/UncertainLight-v0", reward="crossing", observe_input=True)
    check_env(env.unwrapped, skip_render_check=True)
    plain = gym.make("dfmpc/UncertainLight-v0", reward="crossing")
    obs, _ = env.reset(seed=3)
    base, _ = plain.reset(seed=3)
    assert obs.shape == (base.shape[0] + 1,) and obs[-1] == 0.0
    np.testing.assert_array_equal(obs[:-1], base)
    lo, hi = env.observation_space.low[-1], env.observation_space.high[-1]
    assert (lo, hi) == (-6.0, 4.0)  # the light's U = [-6, 4] m/s^2
    for action in (0.5, -1.0, 0.25):
        prev = float(obs[-1])
        obs, _, _, _, info = env.step(np.array([action], np.float32))
        u = -6.0 + (action + 1.0) * 5.0  # U's affine map of the normalized action
        assert obs[-1] == pytest.approx(u)
        assert info["reward_terms"]["jerk"] == pytest.approx(-0.05 * (u - prev) ** 2)
    assert env.unwrapped.observation_of(env.unwrapped.state[0], env.unwrapped.state[1], 3, [1.5])[-1] == 1.5


def test_the_training_scale_of_events_and_of_the_observed_input():
    """Event indicators are in [0, 1] and are scaled by 1 (not as positions); ``u_(k-1)`` by U's
    largest magnitude."""
    from dfmpc.agents.train import EnvSection, observation_scale

    light = observation_scale(EnvSection(scenario="light", options={"observe_input": True}), None)
    assert light == (100.0, 10.0) * 3 + (1.0, 1.0, 30.0, 6.0)
    assert observation_scale(EnvSection(scenario="paper"), None) == (100.0, 10.0) * 3 + (30.0,)


def test_an_agent_that_saw_the_previous_input_gets_it_back_in_evaluation(tmp_path):
    """A saved agent trained with ``observe_input`` (its ``dfmpc.json`` says so) is evaluated on an env
    built without it: :class:`LearnedController` appends the loop's last applied input, so the policy
    sees what it saw in training (checked against the policy on the env that observes it)."""
    from dfmpc.agents.saved import load_agent, save_agent
    from dfmpc.agents.specs import LearnedController
    from stable_baselines3 import PPO

    seen = gym.make("dfmpc/Platoon-v0", reward="comfort", observe_input=True)
    model = PPO("MlpPolicy", seen, n_steps=32, batch_size=32, seed=0)
    scale = [100.0, 10.0, 100.0, 10.0, 100.0, 10.0, 30.0, 6.0]
    save_agent(
        model,
        tmp_path / "model.zip",
        {"algo": "ppo", "observation_scale": scale, "env": {"options": {"observe_input": True}}},
    )
    agent = load_agent(tmp_path / "model.zip")
    plain = gym.make("dfmpc/Platoon-v0", reward="comfort")
    ctrl = LearnedController(agent, plain.unwrapped)
    plain.reset(seed=4)
    obs, _ = seen.reset(seed=4)
    for _ in range(4):
        x, o, k = plain.unwrapped.state
        res = ctrl.act(x, o, k)
        expected = agent.predict(obs, deterministic=True)[0]
        np.testing.assert_allclose(res.info["action"], expected)
        plain.step(res.info["action"])
        obs, *_ = seen.step(res.info["action"])
        assert obs[-1] == pytest.approx(float(plain.unwrapped.last_input[0]))
