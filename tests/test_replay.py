"""Tests of the ``replay`` driver (envs/replay.py): recorded CommonRoad trajectories as the humans.

The tests write their own small CommonRoad scenario with ``commonroad-io`` (nothing recorded is
shipped): one lane of two lanelets and a second lane, five cars with piecewise-constant
accelerations written with the exact kinematics ``p+ = p + dt v + dt^2 a / 2``.  The expected pairs,
frames and inputs are worked out here from that construction, not read from the driver.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from dfmpc.core.errors import ValidationError
from dfmpc.envs.replay import ReplayDriver, recorded_pairs, replay_available

REASON = replay_available()
pytestmark = pytest.mark.skipif(REASON is not None, reason=str(REASON))

REC_DT = 0.1
REC_STEPS = 40  # 41 recorded states, 4 s
LENGTH = 4.0
LANE_WIDTH = 3.5
WRITTEN = 1e-4  # CommonRoad files hold 4 decimals
DRIFT = 3e-3  # positions integrated over 30 steps from speeds rounded to 4 decimals [m]
# id: (lane, initial centre x [m], initial speed [m/s], acceleration per recorded step [m/s^2])
CARS = {
    1: (0, 190.0, 12.0, lambda t: -0.5 if t < 15 else 1.0),  # crosses the lanelet boundary at x = 200
    2: (0, 170.0, 11.0, lambda t: 0.5),
    3: (0, 150.0, 10.0, lambda t: 0.0 if t < 20 else -1.5),
    4: (0, 130.0, 10.0, lambda t: -0.5),
    5: (1, 160.0, 15.0, lambda t: 0.0),  # the other lane: never a neighbour
}


def kinematics(x0, v0, accel, steps=REC_STEPS, dt=REC_DT):
    x, v = [x0], [v0]
    for t in range(steps):
        a = accel(t)
        x.append(x[-1] + dt * v[-1] + 0.5 * dt**2 * a)
        v.append(v[-1] + dt * a)
    return np.array(x), np.array(v)


def _lanelet(Lanelet, lanelet_id, x0, x1, lane, successor=None, predecessor=None):
    xs = np.linspace(x0, x1, 5)
    y0 = lane * LANE_WIDTH
    right = np.column_stack([xs, np.full(5, y0)])
    left = np.column_stack([xs, np.full(5, y0 + LANE_WIDTH)])
    center = np.column_stack([xs, np.full(5, y0 + LANE_WIDTH / 2)])
    from commonroad.scenario.lanelet import LaneletType

    return Lanelet(
        left,
        center,
        right,
        lanelet_id,
        predecessor=predecessor or [],
        successor=successor or [],
        lanelet_type={LaneletType.HIGHWAY},
    )


def write_scenario(path):
    """The test scenario, written with commonroad-io's own writer (versions 2022.1 and later)."""
    from commonroad.common.file_writer import CommonRoadFileWriter, OverwriteExistingFile
    from commonroad.geometry.shape import Rectangle
    from commonroad.planning.planning_problem import PlanningProblemSet
    from commonroad.prediction.prediction import TrajectoryPrediction
    from commonroad.scenario.lanelet import Lanelet, LaneletNetwork
    from commonroad.scenario.obstacle import DynamicObstacle, ObstacleType
    from commonroad.scenario.scenario import Scenario, ScenarioID
    from commonroad.scenario.trajectory import Trajectory

    try:  # commonroad-io >= 2023.1
        from commonroad.scenario.state import InitialState, KSState

        def initial(**kw):
            return InitialState(**kw, yaw_rate=0.0, slip_angle=0.0, acceleration=0.0)

        def state(**kw):
            return KSState(**kw, steering_angle=0.0)
    except ImportError:  # 2022.x
        from commonroad.scenario.trajectory import State

        def initial(**kw):
            return State(**kw, yaw_rate=0.0, slip_angle=0.0)

        state = State

    scenario = Scenario(REC_DT, scenario_id=ScenarioID(country_id="ZAM", map_name="ReplayTest", map_id=1))
    network = LaneletNetwork()
    network.add_lanelet(_lanelet(Lanelet, 10, 0.0, 200.0, 0, successor=[11]))
    network.add_lanelet(_lanelet(Lanelet, 11, 200.0, 400.0, 0, predecessor=[10]))
    network.add_lanelet(_lanelet(Lanelet, 20, 0.0, 400.0, 1))
    scenario.add_objects(network)
    for car, (lane, x0, v0, accel) in CARS.items():
        xs, vs = kinematics(x0, v0, accel)
        y = lane * LANE_WIDTH + LANE_WIDTH / 2
        shape = Rectangle(LENGTH, 1.8)
        init = initial(position=np.array([xs[0], y]), velocity=vs[0], orientation=0.0, time_step=0)
        states = [
            state(position=np.array([xs[t], y]), velocity=vs[t], orientation=0.0, time_step=t)
            for t in range(1, REC_STEPS + 1)
        ]
        prediction = TrajectoryPrediction(Trajectory(1, states), shape)
        scenario.add_objects(DynamicObstacle(car, ObstacleType.CAR, shape, init, prediction))
    CommonRoadFileWriter(scenario, PlanningProblemSet(), "dfmpc tests", "dfmpc", "synthetic", set()).write_to_file(
        str(path), OverwriteExistingFile.ALWAYS
    )
    return path


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    return str(write_scenario(tmp_path_factory.mktemp("replay") / "ZAM_ReplayTest-1_1_T-1.xml"))


def front(car):
    """Recorded front-bumper positions and speeds of ``car`` (from the construction)."""
    _, x0, v0, accel = CARS[car]
    xs, vs = kinematics(x0, v0, accel)
    return xs + LENGTH / 2, vs


def make_env(recording, **options):
    import dfmpc  # noqa: F401  (registers the environment)

    return gym.make(
        "dfmpc/Platoon-v0", scenario="car-following", driver="replay", driver_options={"path": recording, **options}
    )


def test_pairs_are_the_lanes_neighbours(recording):
    """Cars 2 and 3 have a leader and a follower in their lane (1, 3 and 2, 4); 1 has no leader, 4
    no follower, 5 is alone in its lane.  Positions are front bumpers along the lane, also across
    the lanelet boundary at x = 200, sampled at the scenario's dt."""
    pairs = recorded_pairs(recording, 0.1, 30)
    assert [(p.leader_id, p.ego_id, p.follower_id) for p in pairs] == [(1, 2, 3), (2, 3, 4)]
    for p in pairs:
        for row, car in enumerate((p.leader_id, p.ego_id, p.follower_id)):
            xs, vs = front(car)
            np.testing.assert_allclose(p.position[row], xs[:31], atol=WRITTEN)
            np.testing.assert_allclose(p.speed[row], vs[:31], atol=WRITTEN)
    coarse = recorded_pairs(recording, 0.2, 20)  # every second recorded state
    assert len(coarse) == 2
    np.testing.assert_allclose(coarse[0].position[0], front(1)[0][::2][:21], atol=WRITTEN)
    assert recorded_pairs(recording, 0.1, 41) == []  # longer than the recording


def test_episode_replays_the_recording_in_the_moving_frame(recording):
    """The frame starts at the recorded ego and moves at its initial speed: the environment's
    humans follow the recorded positions and speeds in that frame at every step (exact kinematics
    in, so up to the file's 4 decimals), and the ego starts at the frame's origin at rest relative to it."""
    env = make_env(recording, pair=0)
    env.reset(seed=3)
    base = env.unwrapped
    drv = base.driver
    p_l, v_l = front(1)
    p_e, v_e = front(2)
    p_f, v_f = front(3)
    c = v_e[0]
    x, o, _ = base.state
    np.testing.assert_allclose(x, [0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(o, [p_l[0] - p_e[0], v_l[0] - c, p_f[0] - p_e[0], v_f[0] - c], atol=2 * WRITTEN)
    done, t = False, 0
    sc = base.scenario  # this recording stays inside the sets: the recomputed excess is 0 at every step
    while not done:
        _, o_prev, k = base.state
        _, _, term, trunc, info = env.step(np.zeros(1, np.float32))
        t += 1
        _, o, _ = base.state
        shift = p_e[0] + c * 0.1 * t
        np.testing.assert_allclose(o, [p_l[t] - shift, v_l[t] - c, p_f[t] - shift, v_f[t] - c], atol=DRIFT)
        # how far the recorded humans left V and O(k+1), recomputed from the states: v = S^+ (o' - T o)
        v = np.linalg.pinv(sc.S) @ (o - sc.T @ o_prev)
        out_v = max(0.0, float(np.max(sc.V.H @ v - sc.V.h)))
        O = sc.O(k + 1)
        out_o = max(0.0, float(np.max(O.H @ o - O.h)))
        assert info["assumption_violation_v"] == pytest.approx(out_v, abs=1e-9)
        assert info["assumption_violation_o"] == pytest.approx(out_o, abs=1e-9)
        assert info["assumption_violation"] == pytest.approx(max(out_v, out_o), abs=1e-9)
        done = term or trunc
    assert t == 30
    assert drv.position_error < DRIFT
    env.close()


def test_frame_speed_option_and_pair_draws(recording):
    env = make_env(recording, pair=1, frame_speed=5.0)
    env.reset(seed=0)
    x, o, _ = env.unwrapped.state
    _, v_e = front(3)
    _, v_l = front(2)
    np.testing.assert_allclose(x[1], v_e[0] - 5.0, atol=WRITTEN)
    np.testing.assert_allclose(o[1], v_l[0] - 5.0, atol=WRITTEN)
    env = make_env(recording)  # pair drawn from the episode's seed
    drawn = set()
    for seed in range(12):
        env.reset(seed=seed)
        drawn.add(env.unwrapped.driver.pair.ego_id)
    assert drawn == {2, 3}
    env.reset(seed=5)
    first = env.unwrapped.driver.pair.ego_id
    env.reset(seed=5)
    assert env.unwrapped.driver.pair.ego_id == first  # reproducible from the seed


def test_paper_scenario_places_the_recording_at_the_initial_state(recording):
    """In the road frame (red light) the ego starts at the scenario's initial position; speeds stay
    absolute; the steps are the scenario's (every tenth recorded state)."""
    import dfmpc  # noqa: F401

    env = gym.make(  # the paper's 1 s steps: 3 of them fit in the 4 s recording
        "dfmpc/Platoon-v0",
        driver="replay",
        driver_options={"path": recording, "pair": 0},
        episode_steps=3,
        max_episode_steps=3,
    )
    env.reset(seed=0)
    x, o, _ = env.unwrapped.state
    s = env.unwrapped.scenario
    p_l, v_l = front(1)
    p_e, v_e = front(2)
    np.testing.assert_allclose(x, [s.x0[0], v_e[0]], atol=WRITTEN)
    np.testing.assert_allclose(o[:2], [s.x0[0] + p_l[0] - p_e[0], v_l[0]], atol=2 * WRITTEN)
    env.step(np.zeros(1, np.float32))
    _, o, _ = env.unwrapped.state
    np.testing.assert_allclose(o[1], v_l[10], atol=WRITTEN)


def test_bad_input_names_the_field(recording, tmp_path):
    with pytest.raises(ValidationError, match="driver_options.path"):
        ReplayDriver()
    with pytest.raises(ValidationError, match="driver_options.path"):
        make_env(str(tmp_path / "missing.xml")).reset(seed=0)
    with pytest.raises(ValidationError, match="driver_options.path"):
        make_env(str(tmp_path)).reset(seed=0)  # a folder without .xml files
    with pytest.raises(ValidationError, match="driver_options.pair"):
        make_env(recording, pair=7).reset(seed=0)
    with pytest.raises(ValidationError, match="driver_options.frame_speed"):
        make_env(recording, frame_speed=-1.0)
    import dfmpc  # noqa: F401

    long_env = gym.make(
        "dfmpc/Platoon-v0",
        scenario="car-following",
        driver="replay",
        driver_options={"path": recording},
        episode_steps=45,
        max_episode_steps=45,
    )
    with pytest.raises(ValidationError, match="none found"):
        long_env.reset(seed=0)
    with pytest.raises(ValidationError, match="options.o"):
        make_env(recording, pair=0).reset(seed=0, options={"o": [15.0, 0.0, -15.0, 0.0]})


def run_dfmpc(recording, **options):
    """One DFMPC episode on the replay; per step: (inside the sets?, violated?, fallback?, reported distance)."""
    from dfmpc.controllers.dfmpc import DFMPCController
    from dfmpc.core.scenario import load_scenario

    scenario = load_scenario("car-following")
    env = make_env(recording, **options)
    env.reset(seed=0)
    base = env.unwrapped
    ctrl = DFMPCController(scenario)
    steps, done = [], False
    while not done:
        x, o, k = base.state
        res = ctrl.act(x, o, k)
        _, _, term, trunc, info = env.step(base.physical_to_action(res.u))
        x1, o1, _ = base.state
        v = np.asarray(info["v"], float)
        # the sets and the constraint rows checked here with the set math
        inside = scenario.V.contains(v, tol=1e-9) and scenario.O(k + 1).contains(o1, tol=1e-9)
        violated = bool(np.any(scenario.F @ x1 + scenario.G @ o1 > scenario.g + 1e-7))
        steps.append((inside, violated, bool(res.fallback), float(info["assumption_violation"])))
        done = term or trunc
    env.close()
    return steps


def test_dfmpc_on_a_replay_inside_the_sets_keeps_the_constraints(recording):
    """Pair 0 of the synthetic recording stays inside the car-following scenario's sets (by
    construction, checked here): the DFMPC then never violates a constraint or falls back."""
    steps = run_dfmpc(recording, pair=0)
    assert len(steps) == 30
    assert all(inside for inside, _, _, _ in steps)
    assert not any(violated or fallback for _, violated, fallback, _ in steps)
    assert all(d == 0.0 for _, _, _, d in steps)


def test_a_replay_outside_the_sets_is_reported(recording):
    """In a frame at rest the recorded speeds (10-12 m/s) leave the sets' relative speeds [-6, 6]:
    every such step reports a positive assumption distance, and the episode runs to its end."""
    steps = run_dfmpc(recording, pair=0, frame_speed=0.0)
    assert len(steps) == 30
    assert any(not inside for inside, _, _, _ in steps)
    for inside, _, _, distance in steps:
        assert (distance > 1e-9) == (not inside)
