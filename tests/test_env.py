"""Tests of the Gymnasium environment ``dfmpc/Platoon-v0`` (envs/platoon.py, envs/render.py, envs/plotting.py).

The constraint signals, the dynamics and the reward are recomputed here from the scenario's
matrices, independently of the environment's bookkeeping.
"""

from __future__ import annotations

import pickle
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from dfmpc.core.errors import ConfigError, ValidationError
from dfmpc.core.scenario import load_scenario
from dfmpc.envs import PlatoonEnv, PlatoonEnvConfig
from dfmpc.envs.platoon import CONSTRAINT_NAMES, REWARD_TERMS

import dfmpc  # noqa: F401  (registers dfmpc/Platoon-v0)

ENV_ID = "dfmpc/Platoon-v0"
STEP_KEYS = {
    "x",
    "o",
    "k",
    "u",
    "v",
    "action",
    "action_clipped",
    "action_clip_amount",
    "cost",
    "constraint_violation",
    "margins",
    "reward_terms",
    "episode_cost",
    "episode_violations",
    "episode_max_violation",
    "episode_return",
    "episode_stage_cost",
}


@pytest.fixture(scope="module")
def scenario():
    return load_scenario("paper")


def rollout(env, seed, actions):
    """Observations, rewards, flags and infos of one episode with the given action sequence."""
    obs, info = env.reset(seed=seed)
    out = [(obs, info)]
    for a in actions:
        obs, reward, terminated, truncated, info = env.step(a)
        out.append((obs, reward, terminated, truncated, info))
        if terminated or truncated:
            break
    return out


def assert_same(a, b):
    """Exact equality of nested tuples/dicts/arrays."""
    assert type(a) is type(b) or (np.isscalar(a) and np.isscalar(b))
    if isinstance(a, dict):
        assert a.keys() == b.keys()
        for key in a:
            assert_same(a[key], b[key])
    elif isinstance(a, (tuple, list)):
        assert len(a) == len(b)
        for x, y in zip(a, b):
            assert_same(x, y)
    elif isinstance(a, np.ndarray):
        assert a.dtype == b.dtype and a.shape == b.shape
        assert np.array_equal(a, b)
    else:
        assert a == b


# ----------------------------------------------------------------------------- registration and API
def test_registration_both_forms(scenario):
    spec = gym.spec(ENV_ID)
    assert spec.entry_point == "dfmpc.envs.platoon:PlatoonEnv"
    assert spec.max_episode_steps == scenario.config.episode_steps == 30
    for env_id in (ENV_ID, "dfmpc:dfmpc/Platoon-v0"):
        env = gym.make(env_id)
        assert isinstance(env.unwrapped, PlatoonEnv)
        env.reset(seed=0)
        env.close()


def test_check_env_warnings_as_errors(monkeypatch):
    from gymnasium.utils.env_checker import check_env

    monkeypatch.setenv("SDL_VIDEODRIVER", "offscreen")  # check_env also opens the human mode
    env = gym.make(ENV_ID)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped)
    env.close()


@pytest.mark.parametrize("driver", ["uniform", "vertex", "paper-A", "idm", "adversarial"])
def test_same_seed_rollouts_are_identical(driver):
    actions = np.random.default_rng(3).uniform(-1.2, 1.2, size=(30, 1)).astype(np.float32)
    runs = []
    for _ in range(2):
        env = gym.make(ENV_ID, driver=driver)
        runs.append(rollout(env, 123, actions))
        env.close()
    assert_same(runs[0], runs[1])
    # a third run on an env that saw another episode first gives the same result too
    env = gym.make(ENV_ID, driver=driver)
    rollout(env, 7, actions[:5])
    assert_same(rollout(env, 123, actions), runs[0])


def test_different_seeds_give_different_humans():
    env = gym.make(ENV_ID)
    a = rollout(env, 1, [np.zeros(1, np.float32)] * 10)
    b = rollout(env, 2, [np.zeros(1, np.float32)] * 10)
    assert not np.array_equal(a[-1][0], b[-1][0])


@pytest.mark.parametrize("driver", ["uniform", "idm"])
def test_pickle_round_trip(driver):
    env = gym.make(ENV_ID, driver=driver)
    env.reset(seed=5)
    actions = np.linspace(-1, 1, 20, dtype=np.float32).reshape(-1, 1)
    for a in actions[:5]:
        env.step(a)
    clone = pickle.loads(pickle.dumps(env))
    for a in actions[5:]:
        assert_same(env.step(a), clone.step(a))
    assert_same(env.reset(seed=9), clone.reset(seed=9))


@pytest.mark.parametrize("mode", ["sync", "async"])
def test_gym_make_vec(mode):
    """The vector env's sub-environment i (seeded 0 + i) steps as a single env with that seed and the
    same actions: same observations and rewards, and ``cost`` is 1 exactly when a row of
    ``F x + G o <= g`` is violated at the single env's new state (recomputed here)."""
    sc = load_scenario("paper")
    envs = gym.make_vec(ENV_ID, num_envs=2, vectorization_mode=mode)
    singles = [gym.make(ENV_ID) for _ in range(2)]
    obs, info = envs.reset(seed=0)
    for i, single in enumerate(singles):
        np.testing.assert_array_equal(obs[i], single.reset(seed=i)[0])
    actions = np.array([[[1.0], [-1.0]], [[1.0], [0.3]], [[1.0], [-0.7]]], np.float32)  # env 0 speeds into its leader
    costs = []
    for a in actions:
        obs, reward, _terminated, _truncated, info = envs.step(a)
        for i, single in enumerate(singles):
            o_i, r_i, *_ = single.step(a[i])
            np.testing.assert_array_equal(obs[i], o_i)
            assert reward[i] == r_i
            x, o, _ = single.unwrapped.state
            expected = 1.0 if np.any(sc.F @ x + sc.G @ o > sc.g) else 0.0
            assert info["cost"][i] == expected
            costs.append(expected)
    assert set(costs) == {0.0, 1.0}  # the recount sees both verdicts over the steps
    envs.close()


@pytest.mark.parametrize("vec_cls", ["dummy", "subproc"])
def test_sb3_make_vec_env(vec_cls):
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    cls = DummyVecEnv if vec_cls == "dummy" else SubprocVecEnv
    venv = make_vec_env("dfmpc:dfmpc/Platoon-v0", n_envs=2, seed=0, vec_env_cls=cls, env_kwargs={"episode_steps": 5})
    obs = venv.reset()
    assert obs.shape == (2, 7)
    for _ in range(5):
        obs, _rewards, dones, infos = venv.step(np.zeros((2, 1), np.float32))
        assert all("cost" in i and "episode_cost" in i for i in infos)
    assert dones.all() and all("terminal_observation" in i for i in infos)  # truncated by the env after 5 steps
    assert obs.shape == (2, 7) and np.all(obs[:, -1] == 0)  # auto-reset
    venv.close()


def test_class_docstring_has_gymnasium_sections():
    doc = PlatoonEnv.__doc__
    for section in ("## Action Space", "## Observation Space", "## Rewards", "## Starting State", "## Episode End"):
        assert section in doc
    for unit in ("| m ", "| m/s ", "| steps |"):
        assert unit in doc


# ----------------------------------------------------------------------------- configuration
def test_make_keywords_override_config(scenario):
    env = gym.make(ENV_ID, episode_steps=10, stage_cost_scale=1.0, driver="vertex", **{"scenario.platoon.tau": 2.0})
    u = env.unwrapped
    assert u.scenario.tau == 2.0 and u.scenario.F[4, 1] == 2.0
    assert u.config.episode_steps == 10 and u.config.driver == "vertex" and u.driver.name == "vertex"
    assert u.observation_space.high[-1] == 10
    out = rollout(env, 0, [np.zeros(1, np.float32)] * 30)
    assert len(out) == 11 and out[-1][3] is True  # truncated by the env after 10 steps
    stage = scenario.stage_cost(scenario.x0, u.action_to_physical([0.0]))
    assert out[1][1] == pytest.approx(-stage)


def test_scenario_overrides_mapping():
    env = PlatoonEnv(scenario_overrides={"platoon.tau": 1.8})
    assert env.scenario.tau == 1.8


def test_unknown_keyword_is_an_error_naming_it():
    with pytest.raises(ConfigError) as excinfo:
        gym.make(ENV_ID, stage_cost_scael=1.0)
    assert excinfo.value.field == "stage_cost_scael"
    with pytest.raises(ConfigError) as excinfo:
        gym.make(ENV_ID, **{"scenario.platoon.tauu": 1.0})
    assert "scenario.platoon.tauu" in str(excinfo.value)
    with pytest.raises(ConfigError) as excinfo:
        gym.make(ENV_ID, driver_options={"burnin": 3})
    assert excinfo.value.field == "driver_options.burnin"
    with pytest.raises(ConfigError):
        gym.make(ENV_ID, terminate_on_violation="yes")


def test_unknown_driver_names_the_field():
    with pytest.raises(ValidationError) as excinfo:
        gym.make(ENV_ID, driver="kamikaze")
    assert excinfo.value.field == "driver"
    assert "kamikaze" in str(excinfo.value)


def test_inconsistent_initial_state_names_the_field():
    with pytest.raises(ValidationError) as excinfo:
        gym.make(ENV_ID, **{"scenario.initial.x": [-44.0, 8.0]})  # ahead of the leader
    assert excinfo.value.field == "scenario.initial.x"
    env = gym.make(ENV_ID)
    with pytest.raises(ValidationError) as excinfo:
        env.reset(options={"x": [-50.0, 8.0]})  # inside the range but too close to the leader
    assert excinfo.value.field == "options.x"
    with pytest.raises(ValidationError) as excinfo:
        env.reset(options={"x": [0.0, 0.0]})  # outside the initial range of the observation bounds
    assert excinfo.value.field == "options.x"
    with pytest.raises(ValidationError) as excinfo:
        env.reset(options={"speed": 3})
    assert excinfo.value.field == "options.speed"


def test_bad_config_values():
    with pytest.raises(ValidationError) as excinfo:
        PlatoonEnvConfig(violation_weight=-1.0)
    assert excinfo.value.field == "violation_weight"
    with pytest.raises(ValidationError):
        PlatoonEnv(render_mode="ascii")
    with pytest.raises(ValidationError):
        PlatoonEnv(episode_steps=0)


# ----------------------------------------------------------------------------- actions and dynamics
def test_nan_and_inf_actions_raise_value_error():
    env = gym.make(ENV_ID)
    env.reset(seed=0)
    for bad in (np.array([np.nan], np.float32), np.array([np.inf], np.float32), np.array([-np.inf])):
        with pytest.raises(ValueError):
            env.step(bad)
    with pytest.raises(ValueError):
        env.step(np.zeros(3, np.float32))


def test_out_of_range_action_is_clipped_and_reported():
    env = PlatoonEnv()
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.array([3.0], np.float32))
    assert info["action_clipped"] is True and info["action_clip_amount"] == pytest.approx(2.0)
    assert info["u"][0] == pytest.approx(4.0) and info["action"][0] == 1.0
    _, _, _, _, info = env.step(np.array([-0.5], np.float32))
    assert info["action_clipped"] is False and info["u"][0] == pytest.approx(-3.5)


def test_action_conversion_is_affine_onto_U():
    env = PlatoonEnv()
    assert env.action_to_physical([-1.0])[0] == -6.0 and env.action_to_physical([1.0])[0] == 4.0
    assert env.action_to_physical([0.0])[0] == -1.0
    for u in (-6.0, -2.5, 0.0, 4.0):
        assert env.action_to_physical(env.physical_to_action([u]))[0] == pytest.approx(u, abs=1e-6)
    assert env.action_space.low[0] == -1 and env.action_space.high[0] == 1


def test_dynamics_are_exact_double_integrators(scenario):
    env = PlatoonEnv(driver="uniform")
    env.reset(seed=4)
    x, o, _ = env.state
    for a in np.linspace(-1, 1, 12):
        _, _, _, _, info = env.step(np.array([a], np.float32))
        u, v, dt = info["u"][0], info["v"], 1.0
        assert info["x"] == pytest.approx([x[0] + dt * x[1] + 0.5 * dt**2 * u, x[1] + dt * u], abs=1e-12)
        expected_o = [o[0] + o[1] + 0.5 * v[0], o[1] + v[0], o[2] + o[3] + 0.5 * v[1], o[3] + v[1]]
        assert info["o"] == pytest.approx(expected_o, abs=1e-12)
        x, o = info["x"], info["o"]
        assert np.array_equal(env.state[0], x) and env.state[2] == info["k"]


def test_observation_layout_and_dtype():
    env = PlatoonEnv()
    obs, _info = env.reset(seed=0)
    assert obs.dtype == np.float32 and obs.shape == (7,)
    assert np.allclose(obs, [-60, 8, -45.5, 8, -75.5, 8, 0])
    assert np.all(np.isfinite(env.observation_space.low)) and np.all(np.isfinite(env.observation_space.high))
    assert env.observation_space.contains(obs)


@pytest.mark.parametrize("driver", ["uniform", "vertex", "paper-B"])
def test_bounds_contain_every_reachable_observation(driver):
    """Bang-bang random and extreme constant policies from randomized initial states stay inside."""
    env = PlatoonEnv(driver=driver, randomize_initial_state=True)
    rng = np.random.default_rng(0)
    low, high = env.observation_space.low, env.observation_space.high
    for episode in range(12):
        obs, _ = env.reset(seed=episode)
        policy = episode % 3
        done = False
        while not done:
            if policy == 0:
                a = rng.choice([-1.0, 1.0], size=1)
            else:
                a = np.array([1.0 if policy == 1 else -1.0])
            obs, _, terminated, truncated, _ = env.step(a.astype(np.float32))
            assert env.observation_space.contains(obs), (obs, low, high)
            done = terminated or truncated


# ----------------------------------------------------------------------------- safety signals and reward
def independent_signals(scenario, x, o):
    margins = scenario.g - scenario.F @ x - scenario.G @ o
    violation = max(0.0, float(-margins.min()))
    return margins, violation, 1.0 if violation > 0 else 0.0


@pytest.mark.parametrize("policy", ["brake", "random"])
def test_constraint_signals_are_live(scenario, policy):
    env = gym.make(ENV_ID, violation_weight=0.5, unsafe_weight=2.0)
    rng = np.random.default_rng(11)
    costs, total_reward = [], 0.0
    max_violation = 0.0
    _, info = env.reset(seed=0)
    assert info["cost"] == 0.0 and set(STEP_KEYS) <= set(info)
    done = False
    stage_total = 0.0
    while not done:
        a = np.array([-1.0], np.float32) if policy == "brake" else rng.uniform(-1, 1, 1).astype(np.float32)
        x, u = env.unwrapped.state[0], env.unwrapped.action_to_physical(a)
        _obs, reward, terminated, truncated, info = env.step(a)
        assert set(STEP_KEYS) <= set(info)
        margins, violation, cost = independent_signals(scenario, info["x"], info["o"])
        assert np.allclose(info["margins"], margins, atol=1e-12) and len(info["margins"]) == len(CONSTRAINT_NAMES)
        assert info["constraint_violation"] == pytest.approx(violation, abs=1e-12)
        assert info["cost"] == cost
        terms = info["reward_terms"]
        assert set(terms) == set(REWARD_TERMS)
        assert terms["stage_cost"] == pytest.approx(-1e-3 * scenario.stage_cost(x, u))
        Q, R = np.asarray(scenario.Q, float), np.asarray(scenario.R, float)
        stage = float(x @ Q @ x + u @ R @ u)  # l(x_k, u_k) at the state before the step
        assert info["stage_cost"] == pytest.approx(stage, rel=1e-12)
        stage_total += stage
        assert info["episode_stage_cost"] == pytest.approx(stage_total, rel=1e-12)
        assert terms["violation"] == pytest.approx(-0.5 * violation)
        assert terms["unsafe"] == pytest.approx(-2.0 * cost)
        assert reward == pytest.approx(sum(terms.values()))
        costs.append(cost)
        total_reward += reward
        max_violation = max(max_violation, violation)
        assert info["episode_cost"] == sum(costs) and info["episode_violations"] == int(sum(costs))
        assert info["episode_max_violation"] == pytest.approx(max_violation)
        assert info["episode_return"] == pytest.approx(total_reward)
        done = terminated or truncated
    assert sum(costs) > 0, "a hard-braking or random ego must violate some constraint"
    assert terminated is False and truncated is True and len(costs) == 30


def test_terminate_on_violation():
    env = gym.make(ENV_ID, terminate_on_violation=True)
    env.reset(seed=0)
    steps = 0
    while True:
        _, _, terminated, truncated, info = env.step(np.array([-1.0], np.float32))
        steps += 1
        if terminated or truncated:
            break
        assert info["cost"] == 0.0
    assert terminated and info["cost"] == 1.0 and steps < 30


def test_randomized_initial_states(scenario):
    env = PlatoonEnv(randomize_initial_state=True)
    starts = []
    for seed in range(20):
        _obs, info = env.reset(seed=seed)
        x, o = info["x"], info["o"]
        assert scenario.O(0).contains(o) and scenario.X(o).contains(x)
        assert np.all(np.abs(x - scenario.x0) <= [2.0 + 1e-12, 1.0 + 1e-12])
        assert np.all(np.abs(o - scenario.o0) <= [2.0 + 1e-12, 1.0 + 1e-12] * 2)
        starts.append(np.concatenate([x, o]))
    assert len({tuple(s) for s in starts}) == 20
    again, _ = env.reset(seed=3)
    assert np.allclose(again[:6], starts[3].astype(np.float32))


def test_future_inputs_are_the_true_inputs(scenario):
    N = scenario.N
    env = PlatoonEnv(driver="uniform")
    env.reset(seed=2)
    planned = {k: env.future_inputs(k) for k in range(31 - N)}
    applied, states = [], [env.state[1]]
    for _ in range(30):
        _, _, _, _, info = env.step(np.zeros(1, np.float32))
        applied.append(info["v"])
        states.append(info["o"])
    applied = np.array(applied)
    for k, w in planned.items():
        assert w.shape == (N * 2,)
        if k + N <= 30:
            assert np.array_equal(w, applied[k : k + N].ravel())
        # the true future is an element of the controller's admissible set W_k (horizon N)
        assert scenario.admissible.build(k, states[k]).contains(w)
    reactive = PlatoonEnv(driver="adversarial")
    reactive.reset(seed=0)
    assert reactive.future_inputs() is None


# ----------------------------------------------------------------------------- rendering and plots
def test_render_rgb_array_frame(monkeypatch):
    env = gym.make(ENV_ID, render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert isinstance(frame, np.ndarray) and frame.dtype == np.uint8 and frame.shape == (200, 800, 3)
    assert frame.std() > 5 and len(np.unique(frame.reshape(-1, 3), axis=0)) > 10
    from dfmpc.envs.render import EGO_COLOR, FOLLOWER_COLOR, LEADER_COLOR

    for color in (EGO_COLOR, LEADER_COLOR, FOLLOWER_COLOR):
        assert np.any(np.all(frame == color, axis=-1)), color
    for _ in range(25):
        env.step(np.array([-1.0], np.float32))
    later = env.render()
    assert later.shape == frame.shape and not np.array_equal(later, frame)
    env.close()


def test_render_human_headless(monkeypatch):
    monkeypatch.setenv("SDL_VIDEODRIVER", "offscreen")
    env = gym.make(ENV_ID, render_mode="human")
    env.reset(seed=0)
    env.step(np.zeros(1, np.float32))
    assert env.render() is None
    env.close()


def test_render_none_and_pickle_with_renderer():
    env = PlatoonEnv(render_mode="rgb_array")
    env.reset(seed=0)
    env.render()
    clone = pickle.loads(pickle.dumps(env))
    assert clone.render().shape == (200, 800, 3)
    assert PlatoonEnv().render() is None


def test_plotting_helpers(scenario):
    import matplotlib

    matplotlib.use("Agg")
    from dfmpc.envs.plotting import constraint_polygon, plot_constraint_set, plot_positions

    env = PlatoonEnv(driver="paper-A")
    env.reset(seed=0)
    for _ in range(5):
        env.step(np.zeros(1, np.float32))
    trajectory = env.trajectory()
    assert trajectory["x"].shape == (6, 2) and trajectory["o"].shape == (6, 4) and trajectory["v"].shape == (5, 2)
    ax = plot_positions(trajectory)
    assert len(ax.lines) >= 3
    x, o, _ = env.state
    ax = plot_constraint_set(scenario, o, x=x)
    assert len(ax.patches) >= 2  # X(k) and X_f
    box = (-60.0, 20.0, -1.0, 13.0)
    polygon = constraint_polygon(scenario, o, box)
    assert polygon.shape[0] >= 3
    for vertex in polygon:  # every vertex is in X(k) and in the box
        assert scenario.X(o).contains(vertex, tol=1e-7)
        assert box[0] - 1e-7 <= vertex[0] <= box[1] + 1e-7 and box[2] - 1e-7 <= vertex[1] <= box[3] + 1e-7


# ----------------------------------------------------------------------------- layering
def test_envs_import_only_the_set_math():
    code = (
        "import sys, dfmpc.envs; "
        "bad = [m for m in sys.modules if m.split('.')[0] == 'cvxpy' or "
        "m.startswith(('dfmpc.ocp', 'dfmpc.controllers', 'dfmpc.agents'))]; "
        "lazy = [m for m in ('pygame', 'highway_env', 'matplotlib') if m in sys.modules]; "
        "assert not bad, bad; assert not lazy, lazy"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


@pytest.mark.parametrize("driver", ["uniform", "idm", "adversarial", "vertex", "paper-A"])
def test_built_in_drivers_keep_the_assumption(driver):
    env = gym.make(ENV_ID, driver=driver)
    env.reset(seed=4)
    done = False
    while not done:
        _, _, term, trunc, info = env.step(np.array([-0.2], np.float32))
        assert info["assumption_violation"] <= 1e-9
        done = term or trunc
    assert info["episode_assumption_failures"] == 0


def test_a_driver_outside_the_sets_is_reported(scenario):
    """The leader brakes at -3 m/s^2 at steps 2 and 3, outside V = [-2, 1] x [-2, 1] (the paper's V,
    read here from the scenario): 1 m/s^2 outside V, by hand."""
    assert np.allclose(scenario.V.h, [1, 1, 2, 2])
    env = gym.make(ENV_ID, driver="uniform")
    env.reset(seed=0)
    base = env.unwrapped
    inside = base.driver.act

    def reckless(k, o, x, u):
        v = np.array(inside(k, o, x, u), float)
        if k in (2, 3):
            v[0] = -3.0
        return v

    base.driver.act = reckless
    seen = []
    for _ in range(6):
        _, _, _, _, info = env.step(np.array([0.0], np.float32))
        seen.append((info["assumption_violation_v"], info["assumption_violation"]))
    assert [round(v, 12) for v, _ in seen] == [0.0, 0.0, 1.0, 1.0, 0.0, 0.0]
    assert all(total >= v for v, total in seen)
    assert info["episode_assumption_failures"] >= 2 and info["episode_max_assumption_violation"] >= 1.0


def test_a_reset_with_options_inside_the_initial_range_starts_there():
    """``reset(options={"x": ..., "o": ...})`` with states inside the initial range (and O(0), X(0),
    checked here with the scenario's matrices) starts the episode at exactly those states."""
    env = gym.make(ENV_ID)
    base = env.unwrapped
    s = base.scenario
    lo, hi = base._initial_low, base._initial_high
    for t in (0.25, 0.5, 0.75):
        z = lo + t * (hi - lo)
        x, o = z[: s.n_x], z[s.n_x :]
        assert s.O(0).contains(o) and np.all(s.g - s.F @ x - s.G @ o >= 0)
        env.reset(seed=0, options={"x": x.tolist(), "o": o.tolist()})
        x0, o0, k = base.state
        assert k == 0 and np.array_equal(x0, x) and np.array_equal(o0, o)


def test_a_driver_that_fixes_the_start_refuses_reset_options_naming_the_first():
    """A driver whose recording fixes the start (``initial_state``, here a stand-in) starts there, and
    reset options are refused, the error naming the first option in sorted order."""
    env = gym.make(ENV_ID)
    base = env.unwrapped
    s = base.scenario
    start = (np.array(s.x0, float) + np.array([0.5, 0.0]), np.array(s.o0, float))
    base.driver.initial_state = lambda rng, scenario, steps: start
    env.reset(seed=0)
    assert np.array_equal(base.state[0], start[0]) and np.array_equal(base.state[1], start[1])
    for options, field in (({"x": list(s.x0)}, "options.x"), ({"x": list(s.x0), "o": list(s.o0)}, "options.o")):
        with pytest.raises(ValidationError) as excinfo:
            env.reset(seed=0, options=options)
        assert excinfo.value.field == field
