"""The shield over highway-env's highway-v0 (dfmpc.agents.highway): the adapter's state against
highway-env's own cars, the Euler model against highway-env's update, certified inputs by separate
LPs, the safety signals recounted from highway-env's positions, and the config checks."""

from __future__ import annotations

import logging

import gymnasium as gym
import highway_env  # noqa: F401 - registers highway-v0
import numpy as np
import pytest
from dfmpc.agents import DFMPCShield
from dfmpc.agents.highway import HighwayAdapter, HighwaySignals, highway_config, idm_input
from dfmpc.core.errors import ValidationError
from dfmpc.core.scenario import load_scenario
from independent import disturbance_to_state, worst_case_rows

from dfmpc import SafetyFilter

DT = 0.2  # the highway scenario's step [s], written here
ROW_TOL = 1e-7


@pytest.fixture(scope="module")
def highway():
    return load_scenario("highway")


def make(config=None):
    return gym.make("highway-v0", config=config or highway_config())


def raw(env):
    """highway-env's own numbers: the ego's and its lane neighbours' positions and speeds."""
    base = env.unwrapped
    ego = base.vehicle
    front, rear = base.road.neighbour_vehicles(ego, ego.lane_index)
    return ego, front, rear


def test_the_state_is_highway_envs_cars_in_the_moving_frame(highway):
    """Gaps and speed differences of (x, o) are those of highway-env's cars, and one step moves the ego
    as the Euler double integrator x+ = (p + dt v, v + dt u) with the shield's input."""
    shield = DFMPCShield(make())
    shield.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(4):
        x, o, k = shield.adapter.state
        ego, front, rear = raw(shield)
        assert front is not None
        assert o[0] - x[0] == pytest.approx(front.position[0] - ego.position[0], abs=1e-9)
        assert o[1] - x[1] == pytest.approx(front.speed - ego.speed, abs=1e-9)
        if rear is None:
            assert o[2:].tolist() == [-shield.adapter.far, 0.0]
        _, _, _, _, info = shield.step(rng.uniform(-1, 1, 1))
        u = info["shield"]["applied"][0]
        assert ego.action["acceleration"] == pytest.approx(u, abs=1e-12)
        x1, _, k1 = shield.adapter.state
        assert k1 == k + 1
        np.testing.assert_allclose(x1, [x[0] + DT * x[1], x[1] + DT * u], atol=1e-9)


def test_the_first_shielded_input_is_certified_by_separate_lps(highway):
    """At k = 0 the shield's input is the state-level filter's at the adapter's state, and its plan keeps
    every robust row, maximised by separate LPs over the admissible set."""
    shield = DFMPCShield(make())
    shield.reset(seed=0)
    x, o, k = shield.adapter.state
    proposal = np.array([1.0])  # full throttle, 4 m/s^2
    cert = SafetyFilter(highway).certify_action(x, o, k, u=highway.U.bounding_box()[1])
    assert cert.status == "optimal"
    _, _, _, _, info = shield.step(proposal)
    assert info["shield"]["applied"][0] == pytest.approx(cert.u[0], abs=1e-9)
    c, K = disturbance_to_state(highway, *cert.plan)
    rows = worst_case_rows(highway, highway.terminal.X_f, c, K, x, o, k)
    assert np.max(rows) <= ROW_TOL


def test_the_signals_are_recounted_from_highway_envs_positions(highway):
    """Every step's violation, recomputed from highway-env's raw gaps and the scenario's rows written
    here, matches info; the tally equals the recount of the infos; the IDM ego gets IDM's input."""
    env = HighwaySignals(make())
    env.reset(seed=2)
    g_min, ttc_gap, tau = 10.0, 8.0, 1.0
    recount = {"steps": 0, "violations": 0, "assumption_failures": 0}
    for _ in range(25):
        u = idm_input(env.adapter)
        _, _, term, trunc, info = env.step(env.adapter.physical_to_action(u, exact=True))
        ego, front, rear = raw(env)
        rows = []
        if front is not None:
            gap = front.position[0] - ego.position[0]
            rows += [g_min - gap, ttc_gap - (gap - tau * (ego.speed - front.speed))]
        if rear is not None:
            gap = ego.position[0] - rear.position[0]
            rows += [g_min - gap, ttc_gap - (gap - tau * (rear.speed - ego.speed))]
        assert info["constraint_violation"] >= max([0.0] + rows) - 1e-9
        assert info["u"][0] == pytest.approx(u[0])
        recount["steps"] += 1
        recount["violations"] += int(info["cost"] > 0)
        recount["assumption_failures"] += int(info["assumption_violation"] > 1e-9)
        if term or trunc:
            break
    t = env.adapter.tally
    assert {k: getattr(t, k) for k in recount} == recount


def test_a_cut_in_is_an_assumption_failure(highway):
    """A car that moves into the ego's lane ahead of it is a jump of o: reported, not hidden."""
    env = HighwaySignals(make())
    env.reset(seed=2)
    ego, front, _ = raw(env)
    # an IDM car of the next lane, put half-way between the ego and its leader, in the ego's lane
    other = next(v for v in env.unwrapped.road.vehicles if v is not ego and v is not front)
    other.position = np.array([(ego.position[0] + front.position[0]) / 2, ego.position[1]])
    other.lane_index, other.lane = ego.lane_index, ego.lane
    other.target_lane_index = ego.lane_index
    _, _, _, _, info = env.step(np.zeros(1))
    assert info["neighbour_change"]
    assert info["assumption_violation"] > 1.0  # the leader's position jumped by metres


@pytest.mark.parametrize(
    ("key", "change", "field"),
    [
        ("action", {"type": "ContinuousAction", "longitudinal": True, "lateral": True}, "config.action.lateral"),
        (
            "action",
            {"type": "ContinuousAction", "longitudinal": True, "lateral": False, "acceleration_range": [-5, 5]},
            "config.action.acceleration_range",
        ),
        ("simulation_frequency", 15, "config.simulation_frequency"),
    ],
)
def test_a_config_that_does_not_match_the_scenario_is_refused(key, change, field):
    config = highway_config()
    config[key] = change
    with pytest.raises(ValidationError) as err:
        DFMPCShield(make(config))
    assert err.value.field == field


def test_an_env_without_an_adapter_is_refused_with_the_way_out():
    with pytest.raises(ValidationError, match="adapter"):
        DFMPCShield(gym.make("CartPole-v1"))


def test_the_adapter_refuses_a_scenario_not_sampled_as_highway_env():
    with pytest.raises(ValidationError, match="discretization: euler"):
        HighwayAdapter(make(), scenario="car-following")


def test_calibrate_observes_highway_env(tmp_path, caplog):
    """dfmpc calibrate --driver highway-env: observations of highway-env's cars, and the fit at q = 1
    holds every observed acceleration (checked on the observations directly)."""
    from dfmpc.experiments.calibrate import PER_STEP, _row_values, fit_rows, observe

    caplog.set_level(logging.ERROR)
    data = observe("highway-env", "idm", 1, 0, "highway", False)
    assert data["o"].shape[1] == 4 and len(data["t"]) > 50
    offsets = fit_rows(_row_values(data, 1.0, 1.0), 1.0, None, PER_STEP)
    assert offsets["accel_max"] == pytest.approx(np.max(data["v"]))
    assert -offsets["accel_min"] == pytest.approx(np.min(data["v"]))


@pytest.mark.slow
def test_dfmpc_highway_writes_its_table(tmp_path):
    from dfmpc.cli import main

    out = tmp_path / "hw"
    assert main(["highway", "--episodes", "1", "--agents", "idm,random+shield", "--no-gif", "--out", str(out)]) == 0
    text = (out / "highway.md").read_text()
    assert "| idm |" in text and "| random+shield |" in text
    assert (out / "agents" / "random-shield.json").exists()
