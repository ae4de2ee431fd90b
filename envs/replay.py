"""The ``replay`` driver: the leader and the follower replay recorded trajectories (CommonRoad format).

Like the ``sumo`` driver, these humans were not fitted to the prediction sets: the environment
reports every step where they leave ``V`` or ``O(t)`` (``info["assumption_violation"]``).

**The recording.**  ``driver_options.path`` is a CommonRoad scenario file (``.xml``) or a folder of
them, read with ``commonroad-io`` (the ``[replay]`` extra); the recorded NGSIM US-101 scenarios of
CommonRoad are one source.  Nothing recorded ships with this package: the driver reads the path the
user gives.

**Pairs.**  Lanes are the lanelets merged with their successors (``commonroad-io``'s
``Lanelet.all_lanelets_by_merging_successors_from_lanelet``); a vehicle's longitudinal position is
the arc length of its centre projected on its lane's centre line (``shapely``), plus half its length
(positions are front bumpers, as in the other drivers).  Every recorded vehicle whose lane holds a
vehicle just ahead (the leader) and one just behind (the follower) for the whole episode, the three
in that lane and in that order at every recorded step, gives one *pair*: the first such window of
``episode_steps`` steps of the scenario's ``dt`` (a multiple of the recording's time step).  The
recorded vehicle in the middle is replaced by the ego, which starts from its recorded state.

**The frame.**  The environment's coordinates are those of the scenario: with
``platoon.red_light: false`` (the car-following scenario) they are relative to a frame moving with
the traffic at ``frame_speed``.  The frame starts at the recorded ego's initial front bumper and
moves at the recorded ego's initial speed (``driver_options.frame_speed: null``) or at a given
speed.  With the paper's red-light scenario the frame is the road's (the light at ``p = 0``), and
the recording is placed so that the ego starts at the scenario's initial position.

**A step.**  The replayed input of each human is the one that reaches its recorded speed at the
next step from its current speed, ``v_t = (v_rec(t+1) - v(t)) / dt``: speeds match the recording
exactly, and positions up to the difference between the environment's double integrator and the
recorded positions (``position_error``, the largest so far in the episode, metres).  The replay does
not react to the ego: a recorded follower does not brake for an ego that drives differently from
the recorded one.

Install with ``pip install -e ".[replay]"``.
"""

from __future__ import annotations

import os
import threading
from dataclasses import dataclass
from typing import Any, ClassVar, Optional

import numpy as np
from dfmpc.core.errors import ValidationError
from dfmpc.core.scenario import Scenario

from .drivers import Driver

__all__ = ["RecordedPair", "ReplayDriver", "ReplayOptions", "recorded_pairs", "replay_available"]

_INSTALL = 'the replay extra: pip install -e ".[replay]" (commonroad-io from PyPI)'


def replay_available() -> str | None:
    """``None`` when CommonRoad files can be read here, else the reason."""
    try:
        from commonroad.common.file_reader import CommonRoadFileReader  # noqa: F401
    except ImportError as exc:
        return f"commonroad-io is not installed ({exc}); install {_INSTALL}"
    except Exception as exc:  # noqa: BLE001 - e.g. a protobuf that does not fit commonroad-io's generated code
        return f"commonroad-io cannot be imported ({type(exc).__name__}: {exc}); install {_INSTALL}"
    return None


@dataclass(frozen=True)
class RecordedPair:
    """A leader and a follower around a recorded vehicle (the ego's place), sampled at ``dt``.

    ``position`` and ``speed`` have shape ``(3, steps + 1)``: rows leader, ego, follower; positions
    are front bumpers along the lane [m], speeds [m/s]; column ``t`` is time ``start + t dt``.
    """

    source: str  # the file
    scenario_id: str
    lane: int  # the first lanelet of the merged lane
    ego_id: int
    leader_id: int
    follower_id: int
    start: float  # [s] from the recording's start
    dt: float
    position: np.ndarray
    speed: np.ndarray

    @property
    def label(self) -> str:
        return f"{self.scenario_id}:{self.ego_id}"


# ----------------------------------------------------------------------------- reading (cached)
_CACHE: dict[tuple[str, float, int], list[RecordedPair]] = {}
_LOCK = threading.Lock()


def _files(path: str) -> list[str]:
    if os.path.isdir(path):
        files = sorted(os.path.join(path, f) for f in os.listdir(path) if f.endswith(".xml"))
        if not files:
            raise ValidationError(
                "driver_options.path", "a CommonRoad .xml file or a folder with some", path, "no .xml files"
            )
        return files
    if os.path.isfile(path):
        return [path]
    raise ValidationError("driver_options.path", "an existing CommonRoad .xml file or folder", path, "not found")


def recorded_pairs(path: str, dt: float, steps: int) -> list[RecordedPair]:
    """Every pair of ``steps`` steps of length ``dt`` in the CommonRoad file or folder ``path``."""
    key = (os.path.abspath(path), float(dt), int(steps))
    with _LOCK:
        if key not in _CACHE:
            pairs: list[RecordedPair] = []
            for file in _files(path):
                pairs.extend(_pairs_of(file, float(dt), int(steps)))
            _CACHE[key] = pairs
        return _CACHE[key]


def _lanes(network: Any) -> list[tuple[int, set[int], Any]]:
    """``(first lanelet id, lanelet ids, centre line)`` of every lane (lanelets merged with their successors)."""
    from commonroad.scenario.lanelet import Lanelet
    from shapely.geometry import LineString

    lanes = []
    for lanelet in network.lanelets:
        if lanelet.predecessor:
            continue
        merged, ids = Lanelet.all_lanelets_by_merging_successors_from_lanelet(lanelet, network)
        if not merged:  # no successors: the lanelet alone
            merged, ids = [lanelet], [[lanelet.lanelet_id]]
        for lane, lane_ids in zip(merged, ids):
            lanes.append((int(lanelet.lanelet_id), {int(i) for i in lane_ids}, LineString(lane.center_vertices)))
    return lanes


#: Per vehicle and recorded time step: (lane index, front-bumper arc length, speed).
_Tracks = dict[int, dict[int, tuple[int, float, float]]]


def _pairs_of(file: str, dt: float, steps: int) -> list[RecordedPair]:
    """The pairs of one CommonRoad file: for every recorded vehicle, its first window of ``steps`` steps."""
    from commonroad.common.file_reader import CommonRoadFileReader

    scenario, _ = CommonRoadFileReader(file).open()
    stride = _stride(file, dt, float(scenario.dt))
    recording = _Recording.of(file, scenario)
    pairs = []
    window = [stride * j for j in range(steps + 1)]
    for ego, ego_track in sorted(recording.tracks.items()):
        for t0 in sorted(ego_track):
            pair = recording.pair_at(ego, t0, window, dt)
            if pair is not None:
                pairs.append(pair)
                break  # one window per recorded ego vehicle: its first
    return pairs


def _stride(file: str, dt: float, rec_dt: float) -> int:
    """``dt`` in recorded time steps ``rec_dt`` (it must be a multiple)."""
    stride_f = dt / rec_dt
    stride = int(round(stride_f))
    if stride < 1 or abs(stride - stride_f) > 1e-6:
        raise ValidationError(
            "dt", f"a multiple of the recording's time step {rec_dt} s ({os.path.basename(file)})", dt
        )
    return stride


@dataclass(frozen=True)
class _Recording:
    """A CommonRoad file read: its lanes (:func:`_lanes`) and the vehicles' tracks along them."""

    file: str
    scenario_id: str
    dt: float  # the recording's time step [s]
    lanes: list[tuple[int, set[int], Any]]
    tracks: _Tracks

    @classmethod
    def of(cls, file: str, scenario: Any) -> "_Recording":
        """The lanes of ``scenario`` (read from ``file``) and every dynamic obstacle's track."""
        network = scenario.lanelet_network
        lanes = _lanes(network)
        polygons = [(int(l.lanelet_id), l.polygon) for l in network.lanelets]
        lane_of_lanelet = {i: n for n, (_, ids, _) in enumerate(lanes) for i in ids}
        tracks: _Tracks = {}
        for obstacle in scenario.dynamic_obstacles:
            tracks[int(obstacle.obstacle_id)] = _track(obstacle, lanes, polygons, lane_of_lanelet)
        scenario_id = str(getattr(scenario, "scenario_id", getattr(scenario, "benchmark_id", "")))
        return cls(file, scenario_id, float(scenario.dt), lanes, tracks)

    def pair_at(self, ego: int, t0: int, window: list[int], dt: float) -> RecordedPair | None:
        """The pair around ``ego`` over the recorded steps ``t0 + window`` (``None`` if there is none)."""
        found = _pair_at(self.tracks, ego, t0, window)
        if found is None:
            return None
        leader, follower = found
        ids = (leader, ego, follower)
        times = [t0 + w for w in window]
        position = np.array([[self.tracks[i][t][1] for t in times] for i in ids])
        speed = np.array([[self.tracks[i][t][2] for t in times] for i in ids])
        position.setflags(write=False)
        speed.setflags(write=False)
        return RecordedPair(
            source=self.file,
            scenario_id=self.scenario_id,
            lane=self.lanes[self.tracks[ego][t0][0]][0],
            ego_id=ego,
            leader_id=leader,
            follower_id=follower,
            start=t0 * self.dt,
            dt=dt,
            position=position,
            speed=speed,
        )


def _track(
    obstacle: Any,
    lanes: list[tuple[int, set[int], Any]],
    polygons: list[tuple[int, Any]],
    lane_of_lanelet: dict[int, int],
) -> dict[int, tuple[int, float, float]]:
    """``(lane index, front-bumper arc length, speed)`` of ``obstacle`` at every recorded time step
    where it is on a lanelet."""
    from shapely.geometry import Point

    states = [obstacle.initial_state, *getattr(obstacle.prediction.trajectory, "state_list", [])]
    half = 0.5 * float(getattr(obstacle.obstacle_shape, "length", 0.0))
    track: dict[int, tuple[int, float, float]] = {}
    for state in states:
        position = np.asarray(state.position, float)
        lane = next((lane_of_lanelet[i] for i, poly in polygons if poly.contains_point(position)), None)
        if lane is None:
            continue
        s = float(lanes[lane][2].project(Point(position))) + half
        track[int(state.time_step)] = (lane, s, float(state.velocity))
    return track


def _neighbours(tracks: _Tracks, ego: int, t: int) -> tuple[int | None, int | None]:
    lane, s, _ = tracks[ego][t]
    ahead: tuple[float, int] | None = None
    behind: tuple[float, int] | None = None
    for other, track in tracks.items():
        if other == ego or t not in track or track[t][0] != lane:
            continue
        d = track[t][1] - s
        if d > 0 and (ahead is None or d < ahead[0]):
            ahead = (d, other)
        elif d <= 0 and (behind is None or -d < behind[0]):
            behind = (-d, other)
    return (None if ahead is None else ahead[1]), (None if behind is None else behind[1])


def _pair_at(tracks: _Tracks, ego: int, t0: int, window: list[int]) -> tuple[int, int] | None:
    if any(t0 + w not in tracks[ego] for w in window):
        return None
    leader, follower = _neighbours(tracks, ego, t0)
    if leader is None or follower is None:
        return None
    for w in window[1:]:  # window[0] = 0 was the step above
        if _neighbours(tracks, ego, t0 + w) != (leader, follower):
            return None
    return leader, follower


# ----------------------------------------------------------------------------- the driver
@dataclass(frozen=True)
class ReplayOptions:
    """Options of the ``replay`` driver."""

    path: str = ""  # a CommonRoad .xml file or a folder of them (required)
    pair: Optional[int] = None  # index into the pairs (sorted by file and ego id); null: drawn at every reset
    frame_speed: Optional[float] = None  # [m/s] with platoon.red_light false; null: the recorded ego's initial speed

    def __post_init__(self) -> None:
        if not isinstance(self.path, str) or not self.path:
            raise ValidationError("driver_options.path", "the path of a CommonRoad .xml file or folder", self.path)
        if self.pair is not None and not (isinstance(self.pair, int) and self.pair >= 0):
            raise ValidationError("driver_options.pair", "null or an integer >= 0", self.pair)
        if self.frame_speed is not None and not (
            isinstance(self.frame_speed, (int, float)) and np.isfinite(self.frame_speed) and self.frame_speed >= 0
        ):
            raise ValidationError("driver_options.frame_speed", "null or a number >= 0 [m/s]", self.frame_speed)


class ReplayDriver(Driver):
    """The human-driven cars replay a recorded leader/follower pair; see the module docstring.

    After :meth:`reset`, ``pair`` is the replayed :class:`RecordedPair`, ``frame_speed`` the frame's
    speed [m/s] and ``position_error`` the largest gap between the environment's and the recorded
    positions so far [m].
    """

    name = "replay"
    Options: ClassVar[type] = ReplayOptions

    def __init__(self, options: Any = None) -> None:
        if options is None:
            raise ValidationError("driver_options.path", "the path of a CommonRoad .xml file or folder", None)
        super().__init__(options)
        self.pair: RecordedPair | None = None
        self.frame_speed = 0.0
        self.position_error = 0.0
        self._origin = 0.0
        self._dt = 1.0

    def initial_state(
        self, rng: np.random.Generator, scenario: Scenario, episode_steps: int
    ) -> tuple[np.ndarray, np.ndarray]:
        """Choose the pair and return the recorded initial ``(x0, o0)`` in the scenario's frame."""
        if not scenario.is_platoon:
            raise ValidationError(
                "scenario",
                "a platoon scenario for the replay driver (it replays a leader and a follower)",
                scenario.name,
            )
        self._dt = float(scenario.dt)
        reason = replay_available()
        if reason is not None:
            raise RuntimeError(f"driver 'replay': {reason}")
        pairs = recorded_pairs(self.options.path, self._dt, int(episode_steps))
        if not pairs:
            raise ValidationError(
                "driver_options.path",
                f"recorded leader/ego/follower triples in one lane for {episode_steps} steps of {self._dt} s",
                self.options.path,
                "none found",
            )
        index = self.options.pair
        if index is None:
            index = int(rng.integers(len(pairs)))
        elif index >= len(pairs):
            raise ValidationError("driver_options.pair", f"an index in [0, {len(pairs) - 1}]", index)
        pair = pairs[index]
        self.pair = pair
        moving = not bool(scenario.config.platoon.red_light) if scenario.config.platoon is not None else False
        if moving:
            self.frame_speed = float(pair.speed[1, 0] if self.options.frame_speed is None else self.options.frame_speed)
            self._origin = float(pair.position[1, 0])
        else:
            self.frame_speed = 0.0
            self._origin = float(pair.position[1, 0]) - float(scenario.x0[0])
        p, v = self._frame(0)
        x0 = np.array([p[1], v[1]])
        o0 = np.array([p[0], v[0], p[2], v[2]])
        return x0, o0

    def _frame(self, t: int) -> tuple[np.ndarray, np.ndarray]:
        """Recorded positions and speeds (leader, ego, follower) at step ``t`` in the scenario's frame."""
        assert self.pair is not None
        p = self.pair.position[:, t] - self._origin - self.frame_speed * self._dt * t
        v = self.pair.speed[:, t] - self.frame_speed
        return p, v

    def reset(self, rng: np.random.Generator, scenario: Scenario, o0: np.ndarray, steps: int) -> None:
        super().reset(rng, scenario, o0, steps)
        if self.pair is None:
            raise RuntimeError("driver 'replay': the environment must call initial_state() before reset()")
        self.position_error = 0.0

    def act(self, t: int, o: np.ndarray, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        self._check_time(t)
        assert self.pair is not None
        last = self.pair.speed.shape[1] - 1
        if t >= last:
            raise ValidationError("t", f"a step in [0, {last - 1}] (the replayed pair's length)", t)
        o = np.asarray(o, float)
        p, _ = self._frame(t)
        self.position_error = max(self.position_error, float(np.max(np.abs(o[[0, 2]] - p[[0, 2]]))))
        _, v_next = self._frame(t + 1)
        return (v_next[[0, 2]] - o[[1, 3]]) / self._dt
