"""Tests of the ``sumo`` driver (envs/sumo.py): SUMO's car-following models as the human drivers.

SUMO's own state is read back through its API and compared with the environment's double
integrator; the assumption distances are recomputed here from ``V`` and ``O(t)`` with the set math
(``Polytope``), never taken from the environment's bookkeeping.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from dfmpc.core.errors import ConfigError, ValidationError
from dfmpc.envs.registry import make_driver, parse_driver_spec
from dfmpc.envs.sumo import SumoDriver, sumo_available

REASON = sumo_available()
pytestmark = pytest.mark.skipif(REASON is not None, reason=str(REASON))


def make_env(**options):
    import dfmpc  # noqa: F401  (registers the environment)

    return gym.make("dfmpc/Platoon-v0", driver="sumo", driver_options=options)


def rollout(env, seed, actions=None, record_sumo=False):
    """One episode; returns (o_t, x_t, v_t, info) per step, and SUMO's positions after each step."""
    env.reset(seed=seed)
    base = env.unwrapped
    rng = np.random.default_rng(seed)
    out, sumo_after = [], []
    done, k = False, 0
    while not done:
        x, o, _ = base.state
        a = rng.uniform(-1, 1, 1) if actions is None else actions(k)
        _, _, term, trunc, info = env.step(np.asarray(a, np.float32))
        out.append((o.copy(), x.copy(), np.asarray(info["v"], float).copy(), info))
        if record_sumo:
            drv = base.driver
            conn = drv._conn
            sumo_after.append(
                (
                    drv._position("leader"),
                    conn.vehicle.getSpeed("leader"),
                    drv._position("follower"),
                    conn.vehicle.getSpeed("follower"),
                )
            )
        done = term or trunc
        k += 1
    return out, sumo_after


def test_environment_reproduces_sumos_motion():
    """The returned accelerations, integrated by the env's double integrator, give SUMO's own
    positions and speeds (ballistic update), at every step."""
    env = make_env(model="Krauss", sigma=0.5)
    steps, sumo_after = rollout(env, seed=4, record_sumo=True)
    base = env.unwrapped
    T, S = base.scenario.T, base.scenario.S
    for (o, _, v, _), sumo in zip(steps, sumo_after):
        o_next = T @ o + S @ v
        if o[3] > 0 and sumo[3] > 0 and o[1] > 0:  # SUMO stops within a step at v = 0: not a double integrator
            assert np.allclose(o_next, sumo, atol=1e-6), (o_next, sumo)
    env.close()


def test_seeded_deterministic_and_sigma_matters():
    env = make_env(model="Krauss", sigma=0.5)
    a, _ = rollout(env, seed=11)
    b, _ = rollout(env, seed=11)
    c, _ = rollout(env, seed=12)
    va, vb, vc = (np.array([s[2] for s in r]) for r in (a, b, c))
    env.close()
    assert np.array_equal(va, vb)
    assert not np.array_equal(va, vc)  # imperfection draws differ with the seed
    perfect = make_env(model="Krauss", sigma=0.0)
    p1, _ = rollout(perfect, seed=11)
    p2, _ = rollout(perfect, seed=12)
    # with sigma = 0 the humans are deterministic: only the (seeded) random ego changes between
    # seeds, so replaying seed 11's ego inputs under seed 12 gives seed 11's humans exactly
    ego = [perfect.unwrapped.physical_to_action(s[3]["u"], exact=True) for s in p1]
    p3, _ = rollout(perfect, seed=12, actions=lambda k: ego[k])
    perfect.close()
    v1, v2, v3 = (np.array([s[2] for s in r]) for r in (p1, p2, p3))
    assert np.array_equal(v1, v3)
    assert not np.array_equal(v1, v2)  # another ego, other reactions
    assert not np.array_equal(v1, va)  # sigma matters


ENGINES_SCRIPT = """
import json, sys
import numpy as np, gymnasium as gym, dfmpc
def roll(env):
    env.reset(seed=5)
    rng = np.random.default_rng(5)
    out, done = [], False
    while not done:
        _, _, term, trunc, info = env.step(rng.uniform(-1, 1, 1).astype(np.float32))
        out.append([float(z) for z in info["v"]])
        done = term or trunc
    return out
opts = dict(model="IDM", sigma=0.5, engine="auto")
first = gym.make("dfmpc/Platoon-v0", driver="sumo", driver_options=opts)
second = gym.make("dfmpc/Platoon-v0", driver="sumo", driver_options=opts)
r1, r2 = roll(first), roll(second)
third = gym.make("dfmpc/Platoon-v0", driver="sumo", driver_options=dict(engine="libsumo"))
try:
    third.reset(seed=0)
    error = ""
except RuntimeError as exc:
    error = str(exc)
engines = [first.unwrapped.driver.engine, second.unwrapped.driver.engine]
first.close(); second.close()
json.dump({"engines": engines, "r1": r1, "r2": r2, "error": error}, sys.stdout)
"""


def test_libsumo_and_traci_give_the_same_numbers():
    """In a fresh process (libsumo is one simulation per process, and other tests' environments may
    hold it): the first driver takes libsumo, the second traci, and both give the same inputs."""
    import json
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-c", ENGINES_SCRIPT], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    res = json.loads(out.stdout[out.stdout.rindex('{"engines"') :])  # traci prints to stdout too
    assert res["engines"] == ["libsumo", "traci"]
    assert "engine='traci'" in res["error"]
    assert res["r1"] == res["r2"] and len(res["r1"]) == 30


def test_follower_reacts_to_the_ego():
    env = make_env(model="IDM", sigma=0.0)
    brake, _ = rollout(env, seed=3, actions=lambda k: [-1.0])
    go, _ = rollout(env, seed=3, actions=lambda k: [1.0])
    env.close()
    a_brake = np.array([s[2][1] for s in brake[:3]])
    a_go = np.array([s[2][1] for s in go[:3]])
    # steps 1-2 (before the red light and the follower's standstill): it brakes behind a braking
    # ego and speeds up behind an accelerating one
    assert np.all(a_brake[1:] < -1.0) and np.all(a_go[1:] > 0.5)
    # the leader drives on a free road: the ego does not change it
    assert np.allclose([s[2][0] for s in brake[:6]], [s[2][0] for s in go[:6]])


def test_red_light_stops_the_follower_and_the_leader_passes():
    """Ego far ahead so that only the light can stop the follower: it stops at the line."""
    env = make_env(model="Krauss", sigma=0.0, decel=4.5)
    env.reset(seed=0)
    base = env.unwrapped
    done = False
    while not done:
        _, _, term, trunc, _ = env.step(np.array([1.0], np.float32))  # full throttle, ego runs ahead
        done = term or trunc
    x, o, _ = base.state
    assert o[0] > 12.0  # the leader went through
    # the follower waits at the line: SUMO stops it at p = 0 within a step, which the env's constant
    # acceleration over the step overshoots by at most v dt / 2 (here 0.55 m; module docstring)
    assert -1.0 < o[2] < 1.0 and o[3] == 0.0
    assert base.driver._position("follower") == pytest.approx(o[2])  # re-synced, and SUMO keeps it there
    assert not base.driver.ran_red_light
    env.close()
    green = make_env(model="Krauss", sigma=0.0, red_light=False)
    green.reset(seed=0)
    done = False
    while not done:
        _, _, term, trunc, _ = green.step(np.array([1.0], np.float32))
        done = term or trunc
    assert green.unwrapped.state[1][2] > 12.0  # no light: the follower drives on
    green.close()


def test_assumption_distance_is_reported_and_projection_keeps_it():
    env = make_env(model="Krauss", sigma=0.5)  # SUMO's defaults: accel 2.6 > 1 = max of V
    steps, _ = rollout(env, seed=2)
    sc = env.unwrapped.scenario
    V = sc.V
    seen = 0
    for t, (o, _, v, info) in enumerate(steps):
        # independent distance to V: max(0, max(H v - h))
        mine = max(0.0, float(np.max(V.H @ v - V.h)))
        assert info["assumption_violation_v"] == pytest.approx(mine, abs=1e-12)
        O = sc.O(t + 1)
        o_next = sc.T @ o + sc.S @ v
        assert info["assumption_violation_o"] == pytest.approx(max(0.0, float(np.max(O.H @ o_next - O.h))), abs=1e-9)
        seen += mine > 0
    assert seen > 0  # SUMO's default humans leave V (nobody fitted them to it)
    assert steps[-1][3]["episode_assumption_failures"] >= seen
    env.close()
    proj = make_env(model="Krauss", sigma=0.5, project=True)
    steps, _ = rollout(proj, seed=2)
    for t, (o, _, v, info) in enumerate(steps):
        assert V.contains(v, tol=1e-9)
        assert sc.O(t + 1).contains(sc.T @ o + sc.S @ v, tol=1e-6)
        assert info["assumption_violation"] <= 1e-6
    proj.close()


def test_check_env_passes_with_sumo():
    from gymnasium.utils.env_checker import check_env

    env = make_env(model="EIDM", sigma=0.5)
    check_env(env.unwrapped, skip_render_check=True)
    env.close()


def test_bad_options_and_specs():
    with pytest.raises(ValidationError, match="driver_options.model"):
        make_driver("sumo", model="Wiedemann")
    with pytest.raises(ValidationError, match="driver_options.sigma"):
        make_driver("sumo", sigma=1.5)
    with pytest.raises(ValidationError, match="driver_options.engine"):
        make_driver("sumo", engine="gui")
    with pytest.raises(ConfigError, match="driver_options.colour"):
        make_driver("sumo", colour="red")
    assert parse_driver_spec("sumo:model=IDM:sigma=0.5") == ("sumo", {"model": "IDM", "sigma": 0.5})
    assert parse_driver_spec("uniform") == ("uniform", {})
    with pytest.raises(ValidationError, match="--drivers"):
        parse_driver_spec("sumo:model", "--drivers")
    with pytest.raises(ValidationError, match="--drivers"):
        parse_driver_spec("sumoo", "--drivers")
    assert isinstance(make_driver("sumo"), SumoDriver)


def test_controllers_survive_humans_outside_the_sets():
    """With SUMO's default humans W_k becomes empty: every controller reports a status, no crash."""
    from dfmpc.controllers.factory import make_controller

    env = make_env(model="Krauss", sigma=0.0)
    sc = env.unwrapped.scenario
    statuses = set()
    for name in ("dfmpc", "nominal-mpc", "multistage"):
        ctrl = make_controller(name, sc)
        env.reset(seed=3)
        ctrl.reset()
        base, done = env.unwrapped, False
        while not done:
            x, o, k = base.state
            res = ctrl.act(x, o, k)
            statuses.add(res.status)
            assert np.all(np.isfinite(res.u))
            _, _, term, trunc, info = env.step(base.physical_to_action(res.u))
            done = term or trunc
        assert info["episode_assumption_failures"] > 0
    env.close()
    assert "empty_admissible_set" in statuses


def test_evaluate_reports_assumption_failures(tmp_path):
    """``dfmpc evaluate`` with a driver spec: its assumption-failure rate equals a recount of the same
    paired episodes run here by hand."""
    from dfmpc.controllers.factory import make_controller
    from dfmpc.experiments.evaluate import episode_seed, evaluate

    spec = "sumo:model=Krauss:sigma=0.0"
    rows = evaluate(["nominal-mpc"], [spec], episodes=2, seed=1, out=tmp_path, progress=False)
    env = make_env(model="Krauss", sigma=0.0)
    ctrl = make_controller("nominal-mpc", env.unwrapped.scenario)
    failures = steps = 0
    for ep in range(2):
        env.reset(seed=episode_seed(1, spec, ep))
        ctrl.reset()
        base, done = env.unwrapped, False
        while not done:
            x, o, k = base.state
            _, _, term, trunc, info = env.step(base.physical_to_action(ctrl.act(x, o, k).u))
            failures += info["assumption_violation"] > 1e-9
            steps += 1
            done = term or trunc
    env.close()
    assert rows[0]["driver"] == spec and rows[0]["steps"] == steps
    assert rows[0]["assumption_failure_rate"] == pytest.approx(failures / steps)
    assert failures > 0
    assert "assumption failure rate (steps)" in (tmp_path / "results.md").read_text()
