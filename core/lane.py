"""A lane of vehicles written as a list (``kind: lane``): the paper's platoon for any number of cars.

The vehicles are listed front to back.  Each is ``human`` (an environment state: its acceleration
set ``V`` and speed range enter the prediction sets) or ``automated`` (a double integrator of the
controlled state, with its own input bounds).  Everything else follows from the list, by the rules
of the paper's section 4:

* **Rows** ``F x + G o <= g`` for every pair of consecutive vehicles of which at least one is
  automated: the gap ``p_back - p_front <= -min_gap`` and the time-to-collision gap
  ``(p_back + tau v_back) - (p_front + tau v_front) <= -min_ttc_gap``; and the speed range of every
  automated vehicle.  Order: the gap rows front to back, the speed rows (maximum, minimum) of each
  automated vehicle, the time-to-collision rows front to back.
* **The driving set** ``O(t)``, ``t < target_time``: the speed range of every human, and for every
  two humans with no other human between them (``front``, ``back``, with ``j`` automated vehicles
  between them) ``p_front - p_back >= gap_j``, ``(p_front - p_back) + c (v_front - v_back) >= gap_j``
  (``c = ttc_factor tau``) and ``|v_front - v_back| <= max_speed_difference``, where
  ``gap_j = min_gap + j (gap - min_gap)``: the paper's ``gap`` around one automated car, ``min_gap``
  between adjacent humans.
* **The target region** ``O(t)``, ``t >= target_time`` (Assumption 3): a human with an automated
  vehicle behind it is past that vehicle's stop by ``leader_position_min``; one with an automated
  vehicle ahead is behind that vehicle's stop by ``-follower_position_max`` and moves at
  ``follower_speed`` (it waits at the light), the others at ``leader_speed``; adjacent humans keep
  ``min_gap``.
* **The state** of automated vehicle ``i`` is ``(p_i - stop_i, v_i)``: ``x = 0`` puts every automated
  vehicle at its stop.  The front one stops at the light (``p = 0``); each next one
  ``stop_spacing`` metres behind the one ahead per human between them plus one.

The list ``[human, automated, human]`` with the paper's values is the paper's scenario: the same
matrices, row by row, as ``kind: platoon`` (tested).

A human with ``lane: 1`` drives in the next lane: it has its speed range in ``O(t)`` and no rows of
the lane's pairs; it must be the car of a cut-in event (``events: [{kind: cut_in, vehicle: ...}]``,
:mod:`dfmpc.core.events`), whose rows and prediction it gets.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Literal, Optional

import numpy as np

from .errors import ConfigError, EmptySetError, ValidationError
from .events import Event, EventConfig, check_window, combine_windows
from .polytope import Polytope
from .prediction import TimeWindow

__all__ = ["Lane", "LaneConfig", "LaneDrivingConfig", "LaneTargetConfig", "Vehicle", "VehicleConfig", "lane_pieces"]

#: Row names of a lane with one automated vehicle (the paper's: ``CONSTRAINT_NAMES``).
SINGLE_NAMES = ("leader_gap", "follower_gap", "max_speed", "min_speed", "leader_ttc", "follower_ttc")


@dataclass(frozen=True)
class VehicleConfig:
    """One vehicle of the lane.  ``accel`` and ``speed`` default to the lane's values for its role."""

    role: Literal["human", "automated"]
    initial: tuple[float, float]  # (p [m], v [m/s]) on the road at k = 0
    name: Optional[str] = None  # default: h1, h2, ... and a1, a2, ... front to back
    accel: Optional[tuple[float, float]] = None  # automated: its input set U; human: its V [m/s^2]
    speed: Optional[tuple[float, float]] = None  # automated: its speed rows; human: its O(t) speed range [m/s]
    stop: Optional[float] = None  # automated: road position of its state's origin [m]
    lane: int = 0  # 0: the lane; 1: the next lane (a human that may cut in, ``kind: cut_in``)


@dataclass(frozen=True)
class LaneDrivingConfig:
    """The driving set's rows between humans (see the module's docstring)."""

    gap: float = 20.0  # p_front - p_back >= gap around one automated vehicle [m]
    ttc_factor: float = 2.5  # c = ttc_factor tau in the time-to-collision row between humans
    max_speed_difference: float = 4.0  # |v_front - v_back| <= [m/s]


@dataclass(frozen=True)
class LaneTargetConfig:
    """The target region (Assumption 3), relative to the stops of the automated vehicles."""

    leader_position_min: float = 12.0  # p >= stop + [m], for a human ahead of an automated vehicle
    leader_speed: tuple[float, float] = (0.0, 12.0)  # [m/s]
    follower_position_max: float = -13.0  # p <= stop + [m], for a human behind an automated vehicle
    follower_speed: tuple[float, float] = (0.0, 0.5)  # [m/s]


@dataclass(frozen=True)
class LaneConfig:
    """A lane of vehicles (``kind: lane``); the defaults are the paper's values."""

    vehicles: tuple[VehicleConfig, ...]
    dt: float = 1.0  # sampling time [s]
    tau: float = 1.5  # time-to-collision constant [s]
    min_gap: float = 6.0  # between consecutive vehicles [m]
    min_ttc_gap: float = 5.0  # gap left after tau seconds at constant speed [m]
    accel: tuple[float, float] = (-6.0, 4.0)  # automated vehicles' input bounds [m/s^2]
    speed: tuple[float, float] = (-0.05, 12.0)  # automated vehicles' speed rows [m/s]
    human_accel: tuple[float, float] = (-2.0, 1.0)  # humans' V [m/s^2]
    human_speed: tuple[float, float] = (0.0, 12.0)  # humans' speed range in O(t) [m/s]
    target_time: Optional[int] = None  # first step of the target region; null: N
    stop_spacing: Optional[float] = None  # [m]; null: leader_position_min - follower_position_max
    driving: LaneDrivingConfig = LaneDrivingConfig()
    target: LaneTargetConfig = LaneTargetConfig()
    red_light: bool = True  # as platoon.red_light: the road's frame with the light at p = 0
    discretization: Literal["exact", "euler"] = "exact"
    events: tuple[EventConfig, ...] = ()  # events at uncertain steps (dfmpc.core.events): a light


@dataclass(frozen=True)
class Vehicle:
    """A vehicle of a built lane: its (p, v) pair is ``x[index:index+2]`` (automated) or ``o[index:index+2]``."""

    name: str
    role: str
    index: int
    stop: float  # road position of x's origin (automated); 0 for humans
    lane: int = 0  # 1: the next lane, until its cut-in (if any) has happened
    follows: str = ""  # a car of the next lane: the leader it may cut in behind


@dataclass(frozen=True)
class Lane:
    """The layout of a built lane: which state holds which vehicle, and the rows' names."""

    vehicles: tuple[Vehicle, ...]  # front to back
    row_names: tuple[str, ...]
    red_light: bool = True
    events: tuple[Event, ...] = ()  # their states follow the humans' in o, their inputs in v

    @property
    def automated(self) -> tuple[Vehicle, ...]:
        return tuple(v for v in self.vehicles if v.role == "automated")

    @property
    def humans(self) -> tuple[Vehicle, ...]:
        return tuple(v for v in self.vehicles if v.role == "human")

    def vehicle(self, name: str) -> Vehicle:
        """The vehicle called ``name``."""
        return next(v for v in self.vehicles if v.name == name)

    def ahead(self, i: int) -> int | None:
        """The place in :attr:`vehicles` of the vehicle that vehicle ``i`` follows: the one ahead of it
        in the lane; for a car of the next lane, the leader it may cut in behind (``None``: none)."""
        v = self.vehicles[i]
        if v.lane == 1:
            return self.vehicles.index(self.vehicle(v.follows))
        before = [j for j, w in enumerate(self.vehicles) if w.lane == 0 and j < i]
        return before[-1] if before else None

    def behind_automated(self, i: int) -> bool:
        """Whether an automated vehicle is ahead of vehicle ``i``, following :meth:`ahead`."""
        j = self.ahead(i)
        while j is not None:
            if self.vehicles[j].role == "automated":
                return True
            j = self.ahead(j)
        return False

    def pair_rows(self) -> list[tuple[int, int, int, int]]:
        """``(front, back, gap_row, ttc_row)`` for every consecutive pair with an automated vehicle:
        the vehicles' places in :attr:`vehicles` and their two rows of ``F x + G o <= g``."""
        order = list(self.vehicles)
        pairs = _pairs(self.vehicles)
        speed_rows = 2 * len(self.automated)
        return [(order.index(f), order.index(b), i, len(pairs) + speed_rows + i) for i, (f, b) in enumerate(pairs)]

    def positions(self, x: np.ndarray, o: np.ndarray) -> np.ndarray:
        """Road positions [m] of the vehicles, front to back."""
        return np.array([_pair(v, x, o)[0] for v in self.vehicles])

    def speeds(self, x: np.ndarray, o: np.ndarray) -> np.ndarray:
        """Speeds [m/s] of the vehicles, front to back."""
        return np.array([_pair(v, x, o)[1] for v in self.vehicles])


def _pair(v: Vehicle, x: np.ndarray, o: np.ndarray) -> tuple[float, float]:
    s = x if v.role == "automated" else o
    return float(s[v.index]) + v.stop, float(s[v.index + 1])


def platoon_lane(red_light: bool = True) -> Lane:
    """The paper's platoon as a lane: leader (o 0:2), ego (x), follower (o 2:4)."""
    vehicles = (
        Vehicle("leader", "human", 0, 0.0),
        Vehicle("ego", "automated", 0, 0.0),
        Vehicle("follower", "human", 2, 0.0),
    )
    return Lane(vehicles, SINGLE_NAMES, red_light)


# ----------------------------------------------------------------------------- building
def _interval(value: tuple[float, float], field: str) -> tuple[float, float]:
    lo, hi = float(value[0]), float(value[1])
    if lo > hi:
        raise EmptySetError(field, "lower <= upper", list(value))
    return lo, hi


def _layout(c: LaneConfig) -> tuple[Lane, list[tuple[float, float]], list[tuple[float, float]]]:
    """The built lane, and each vehicle's acceleration and speed bounds."""
    if not c.vehicles:
        raise ConfigError("lane.vehicles", "a list of vehicles front to back", [])
    roles = [v.role for v in c.vehicles]
    if "automated" not in roles or "human" not in roles:
        raise ValidationError("lane.vehicles", "at least one automated and one human vehicle", roles)
    spacing = c.stop_spacing
    if spacing is None:
        spacing = c.target.leader_position_min - c.target.follower_position_max
    counts = {"human": 0, "automated": 0}
    built, accels, speeds = [], [], []
    stop, humans_since, names = None, 0, set()
    for i, v in enumerate(c.vehicles):
        field = f"lane.vehicles[{i}]"
        k = counts[v.role]
        counts[v.role] += 1
        name = v.name or f"{v.role[0]}{k + 1}"
        if name in names:
            raise ValidationError(f"{field}.name", "a name no other vehicle has", name)
        names.add(name)
        auto = v.role == "automated"
        if v.stop is not None and not auto:
            raise ConfigError(f"{field}.stop", "no stop for a human vehicle", v.stop)
        if v.lane not in (0, 1) or (v.lane == 1 and auto):
            raise ValidationError(f"{field}.lane", "0, or 1 for a human that may cut in", v.lane)
        if auto:
            default = 0.0 if stop is None else stop - spacing * (humans_since + 1)
            stop = default if v.stop is None else float(v.stop)
            humans_since = 0
        elif v.lane == 0:  # a human of the next lane is not between the lane's vehicles
            humans_since += 1
        built.append(Vehicle(name, v.role, 2 * k, stop if auto else 0.0, int(v.lane)))  # type: ignore[arg-type]
        accels.append(_interval(v.accel or (c.accel if auto else c.human_accel), f"{field}.accel"))
        speeds.append(_interval(v.speed or (c.speed if auto else c.human_speed), f"{field}.speed"))
    nexts = {b.name for b in built if b.lane == 1 and b.role == "human"}
    merging = {e.vehicle for e in c.events if e.kind == "cut_in"}
    for j, e in enumerate(c.events):
        if e.kind == "cut_in" and e.vehicle not in nexts:
            raise ValidationError(
                f"lane.events[{j}].vehicle", f"the name of a human in lane 1 among {sorted(nexts)}", e.vehicle
            )
    for i, b in enumerate(built):
        if b.lane == 1 and b.name not in merging:
            raise ValidationError(f"lane.vehicles[{i}].lane", "1 only for the vehicle of a cut_in event", b.lane)
    autos = [b for b in built if b.role == "automated"]
    lane = Lane(tuple(built), _row_names(tuple(built), len(autos) == 1), c.red_light)
    return lane, accels, speeds


def _pairs(vehicles: tuple[Vehicle, ...]) -> list[tuple[Vehicle, Vehicle]]:
    """Consecutive (front, back) pairs of the lane (not the next one) with an automated vehicle."""
    own = [v for v in vehicles if v.lane == 0]
    return [(f, b) for f, b in zip(own, own[1:]) if "automated" in (f.role, b.role)]


def _row_names(vehicles: tuple[Vehicle, ...], single: bool) -> tuple[str, ...]:
    if single:
        return SINGLE_NAMES
    pairs = _pairs(vehicles)
    autos = [v for v in vehicles if v.role == "automated"]
    names = [f"{f.name}-{b.name}_gap" for f, b in pairs]
    names += [f"{a.name}_{kind}_speed" for a in autos for kind in ("max", "min")]
    return tuple(names + [f"{f.name}-{b.name}_ttc" for f, b in pairs])


class _Rows:
    """Rows ``a x + b o <= h`` collected from road positions and speeds of vehicles."""

    def __init__(self, n: int, n_o: int) -> None:
        self.n, self.n_o = n, n_o
        self.a: list[np.ndarray] = []
        self.b: list[np.ndarray] = []
        self.h: list[float] = []

    def add(self, terms: list[tuple[Vehicle, float, float]], bound: float) -> None:
        """``sum coef_p p_v + coef_v v_v <= bound`` over ``terms = [(vehicle, coef_p, coef_v)]``."""
        a, b = np.zeros(self.n), np.zeros(self.n_o)
        for v, cp, cv in terms:
            row = a if v.role == "automated" else b
            row[v.index] += cp
            row[v.index + 1] += cv
            bound -= cp * v.stop  # p = x_p + stop
        self.a.append(a)
        self.b.append(b)
        self.h.append(bound)


def _constraint_rows(c: LaneConfig, lane: Lane, speeds: list[tuple[float, float]]) -> _Rows:
    n, n_o = 2 * len(lane.automated), 2 * len(lane.humans)
    rows = _Rows(n, n_o)
    pairs = _pairs(lane.vehicles)
    for f, b in pairs:
        rows.add([(b, 1.0, 0.0), (f, -1.0, 0.0)], -c.min_gap)
    auto_speeds = [s for v, s in zip(lane.vehicles, speeds) if v.role == "automated"]
    for a, (lo, hi) in zip(lane.automated, auto_speeds):
        rows.add([(a, 0.0, 1.0)], hi)
        rows.add([(a, 0.0, -1.0)], -lo)
    for f, b in pairs:
        rows.add([(b, 1.0, c.tau), (f, -1.0, -c.tau)], -c.min_ttc_gap)
    return rows


def _driving_set(c: LaneConfig, lane: Lane, speeds: list[tuple[float, float]]) -> Polytope:
    rows = _Rows(0, 2 * len(lane.humans))
    human_speeds = [s for v, s in zip(lane.vehicles, speeds) if v.role == "human"]
    for h, (lo, hi) in zip(lane.humans, human_speeds):
        rows.add([(h, 0.0, 1.0)], hi)
        rows.add([(h, 0.0, -1.0)], -lo)
    order = [v for v in lane.vehicles if v.lane == 0]
    humans = [h for h in order if h.role == "human"]
    for f, b in zip(humans, humans[1:]):
        between = order.index(b) - order.index(f) - 1  # automated vehicles between two consecutive humans
        _follow(rows, c, f, b, c.min_gap + between * (c.driving.gap - c.min_gap))
    return Polytope(np.array(rows.b), np.array(rows.h), name="O(driving)")


def _follow(rows: _Rows, c: LaneConfig, front: Vehicle, back: Vehicle, gap: float) -> None:
    """The driving set's rows of a human ``back`` behind a human ``front``: ``p_f - p_b >= gap``, the
    time-to-collision row ``(p_f - p_b) + c (v_f - v_b) >= gap`` and ``|v_f - v_b| <= max_speed_difference``."""
    d = c.driving
    cf = d.ttc_factor * c.tau
    rows.add([(front, -1.0, 0.0), (back, 1.0, 0.0)], -gap)
    rows.add([(front, -1.0, -cf), (back, 1.0, cf)], -gap)
    rows.add([(front, 0.0, 1.0), (back, 0.0, -1.0)], d.max_speed_difference)
    rows.add([(front, 0.0, -1.0), (back, 0.0, 1.0)], d.max_speed_difference)


def _target_set(c: LaneConfig, lane: Lane) -> Polytope:
    rows = _Rows(0, 2 * len(lane.humans))
    t = c.target
    order = [v for v in lane.vehicles if v.lane == 0]  # the next lane's rows: its cut-in's (_cut_in)
    for h in (v for v in order if v.role == "human"):
        i = order.index(h)
        behind = next((v for v in order[i + 1 :] if v.role == "automated"), None)
        ahead = next((v for v in reversed(order[:i]) if v.role == "automated"), None)
        if behind is not None:
            rows.add([(h, -1.0, 0.0)], -(behind.stop + t.leader_position_min))
        if ahead is not None:
            rows.add([(h, 1.0, 0.0)], ahead.stop + t.follower_position_max)
        lo, hi = t.follower_speed if ahead is not None else t.leader_speed
        rows.add([(h, 0.0, 1.0)], hi)
        rows.add([(h, 0.0, -1.0)], -lo)
    for f, b in zip(order, order[1:]):
        if f.role == b.role == "human":
            rows.add([(f, -1.0, 0.0), (b, 1.0, 0.0)], -c.min_gap)
    return Polytope(np.array(rows.b), np.array(rows.h), name="O(target)")


def lane_pieces(c: LaneConfig, N: int):  # type: ignore[no-untyped-def]
    """``(A, B, T, S, F, G, g, U, V, windows, dt, tau, target_time)``, the lane, ``x0`` and ``o0``."""
    if c.dt <= 0:
        raise ValidationError("lane.dt", "a positive sampling time [s]", c.dt)
    if c.tau <= 0:
        raise ValidationError("lane.tau", "a positive time-to-collision constant [s]", c.tau)
    lane, accels, speeds = _layout(c)
    dt = c.dt
    A1 = np.array([[1.0, dt], [0.0, 1.0]])
    B1 = np.array([[dt**2 / 2 if c.discretization == "exact" else 0.0], [dt]])
    na, nh = len(lane.automated), len(lane.humans)
    A, B = np.kron(np.eye(na), A1), np.kron(np.eye(na), B1)
    T, S = np.kron(np.eye(nh), A1), np.kron(np.eye(nh), B1)
    rows = _constraint_rows(c, lane, speeds)
    target_time = N if c.target_time is None else c.target_time
    if target_time < 1:
        raise ValidationError("lane.target_time", "an integer >= 1", target_time)
    driving = _driving_set(c, lane, speeds)
    windows = [TimeWindow(0, target_time - 1, driving), TimeWindow(target_time, None, _target_set(c, lane))]
    human_accels = [a for v, a in zip(lane.vehicles, accels) if v.role == "human"]
    if c.events:
        lane, windows = _with_events(c, lane, rows, windows, target_time)
        T = np.kron(np.eye(nh + len(lane.events)), np.eye(2))
        T[: 2 * nh, : 2 * nh] = np.kron(np.eye(nh), A1)
        S = np.zeros((T.shape[0], nh + len(lane.events)))
        S[: 2 * nh, :nh] = np.kron(np.eye(nh), B1)
        for ev in lane.events:
            T[ev.index + 1, ev.index + 1], T[ev.index + 1, ev.index] = 0.0, 1.0  # d_(t+1) = e_t
            S[ev.index, ev.input] = 1.0  # e_(t+1) = e_t + v_e
        human_accels += [(0.0, 1.0)] * len(lane.events)
    F, G, g = np.array(rows.a), np.array(rows.b), np.array(rows.h)
    U = _box([a for v, a in zip(lane.vehicles, accels) if v.role == "automated"], "U")
    V = _box(human_accels, "V")
    x0, o0 = np.zeros(2 * na), np.zeros(T.shape[0])
    for v, vc in zip(lane.vehicles, c.vehicles):
        p, s = (float(z) for z in vc.initial)
        state = x0 if v.role == "automated" else o0
        state[v.index : v.index + 2] = (p - v.stop, s)
    pieces = (A, B, T, S, F, G, g, U, V, windows, dt, c.tau, target_time)
    return pieces, lane, x0, o0


def _with_events(
    c: LaneConfig, lane: Lane, rows: _Rows, windows: list[TimeWindow], target_time: int
) -> tuple[Lane, list[TimeWindow]]:
    """The lane with its events (:mod:`dfmpc.core.events`): their rows appended to ``rows`` (``G``
    padded with the events' columns), the humans' rows that they add to ``O(t)``, and ``O(t)`` over ``o``."""
    nh = len(lane.humans)
    n_h = 2 * nh
    autos = {a.name: a for a in lane.automated}
    events, names = [], list(lane.row_names)
    extra, follows = _Extra(n_h), {}
    rows.n_o = n_h + 2 * len(c.events)
    rows.b = [np.concatenate([b, np.zeros(2 * len(c.events))]) for b in rows.b]
    for j, e in enumerate(c.events):
        field = f"lane.events[{j}]"
        first, last = check_window(e, field, target_time)
        concerned = tuple(e.vehicles) if e.vehicles is not None else tuple(autos)
        for name in concerned:
            if name not in autos:
                raise ValidationError(f"{field}.vehicles", f"names of automated vehicles among {sorted(autos)}", name)
        index, start = n_h + 2 * j, len(rows.h)
        single = len(autos) == 1 and len(c.events) == 1
        name = e.name or e.kind
        if e.kind == "cut_in":
            merging, leader = _cut_in(c, lane, e, field, concerned, rows, index, extra)
            follows[merging] = leader
            names += (
                ["merged_gap", "merged_ttc"] if single else [f"{concerned[0]}-{merging}_{k}" for k in ("gap", "ttc")]
            )
        else:
            merging = ""
            _light(e, field, [autos[n] for n in concerned], rows, index)
            names += ["stop_line" if single else f"{n}_{name}" for n in concerned]
            hold_back = 13.0 if e.hold_back is None else float(e.hold_back)
            order = [v for v in lane.vehicles if v.lane == 0]
            for h in (v for v in order if v.role == "human"):  # behind a concerned vehicle: wait behind the line
                if any(v.name in concerned for v in order[: order.index(h)]):
                    extra.hold.append((h, e.position - hold_back, last))
        switched = tuple(range(start, len(rows.h)))
        events.append(Event(name, e.kind, first, last, index, nh + j, switched, e.position, concerned, merging))
    if len({e.name for e in events}) != len(events):
        raise ValidationError("lane.events", "events with distinct names", [e.name for e in events])
    vehicles = tuple(dataclasses.replace(v, follows=follows.get(v.name, "")) for v in lane.vehicles)
    lane = Lane(vehicles, tuple(names), lane.red_light, tuple(events))
    windows = extra.apply(_held_back(windows, extra.hold, n_h), target_time)
    return lane, combine_windows(windows, lane.events, n_h)


def _light(e: EventConfig, field: str, concerned: list[Vehicle], rows: _Rows, index: int) -> None:
    """A light's stop-line rows ``p_a - M d_t <= position`` for the automated vehicles it concerns."""
    big_m = e.big_m if e.big_m is not None else max(a.stop for a in concerned) - e.position + 100.0
    if not (np.isfinite(big_m) and big_m > 0):
        raise ValidationError(f"{field}.big_m", "a positive length [m]", big_m)
    for a in concerned:
        rows.add([(a, 1.0, 0.0)], e.position)
        rows.b[-1][index + 1] = -big_m


class _Extra:
    """Rows that events add to the humans' ``O(t)``: a light's hold-back rows, a cut-in's band
    (while driving) and its car's target rows (in the target region)."""

    def __init__(self, n_h: int) -> None:
        self.hold: list[tuple[Vehicle, float, int]] = []
        self.driving, self.target = _Rows(0, n_h), _Rows(0, n_h)

    def apply(self, windows: list[TimeWindow], target_time: int) -> list[TimeWindow]:
        out = []
        for w in windows:
            extra = self.target if w.start >= target_time else self.driving
            s = w.set
            if extra.h:
                s = Polytope(np.vstack([s.H, np.array(extra.b)]), np.concatenate([s.h, extra.h]), name=s.name)
            out.append(TimeWindow(w.start, w.stop, s))
        return out


def _cut_in(
    c: LaneConfig,
    lane: Lane,
    e: EventConfig,
    field: str,
    concerned: tuple[str, ...],
    rows: _Rows,
    index: int,
    extra: _Extra,
) -> tuple[str, str]:
    """A cut-in's rows (see :mod:`dfmpc.core.events`); returns the names of the merging human and of
    the leader it may merge behind."""
    names = {v.name: v for v in lane.vehicles}
    car = names[str(e.vehicle)]  # a human of lane 1 (_layout)
    if len(concerned) != 1:
        raise ValidationError(
            f"{field}.vehicles", "the one automated vehicle that the car merges in front of", list(concerned)
        )
    a = names[concerned[0]]
    own = [v for v in lane.vehicles if v.lane == 0]
    i = own.index(a)
    if i == 0 or own[i - 1].role != "human":
        raise ValidationError(f"{field}.vehicles", "an automated vehicle with a human directly ahead of it", a.name)
    leader = own[i - 1]
    near, far = (c.min_gap, 14.0) if e.band is None else (float(e.band[0]), float(e.band[1]))
    if not (0.0 < near <= far and np.isfinite(far)):
        raise ValidationError(f"{field}.band", "[near, far] metres with 0 < near <= far", list(e.band or ()))
    big_m = e.big_m if e.big_m is not None else far + 100.0
    if not (np.isfinite(big_m) and big_m > 0):
        raise ValidationError(f"{field}.big_m", "a positive length [m]", big_m)
    # once merged (m_t = 1): p_a - p_C <= -min_gap and the time-to-collision row, each + M m_t <= + M
    rows.add([(a, 1.0, 0.0), (car, -1.0, 0.0)], big_m - c.min_gap)
    rows.b[-1][index] = big_m
    rows.add([(a, 1.0, c.tau), (car, -1.0, -c.tau)], big_m - c.min_ttc_gap)
    rows.b[-1][index] = big_m
    # the car drives between near and far metres behind the leader, merged or not
    _follow(extra.driving, c, leader, car, near)
    extra.driving.add([(leader, 1.0, 0.0), (car, -1.0, 0.0)], far)
    # a human behind a keeps far metres more from the leader: room for the car, a and their gaps
    behind = own[i + 1] if i + 1 < len(own) else None
    if behind is not None and behind.role == "human":
        gap = c.driving.gap + far
        cf = c.driving.ttc_factor * c.tau
        extra.driving.add([(leader, -1.0, 0.0), (behind, 1.0, 0.0)], -gap)
        extra.driving.add([(leader, -1.0, -cf), (behind, 1.0, cf)], -gap)
    # in the target region it is past a's stop like a leader, and behind the leader
    t = c.target
    extra.target.add([(car, -1.0, 0.0)], -(a.stop + t.leader_position_min))
    extra.target.add([(car, 0.0, 1.0)], t.leader_speed[1])
    extra.target.add([(car, 0.0, -1.0)], -t.leader_speed[0])
    extra.target.add([(leader, -1.0, 0.0), (car, 1.0, 0.0)], -c.min_gap)
    return car.name, leader.name


def _held_back(windows: list[TimeWindow], hold: list[tuple[Vehicle, float, int]], n_h: int) -> list[TimeWindow]:
    """The humans' windows with ``p_h <= bound`` for ``t <= until``, for each ``(h, bound, until)``."""
    if not hold:
        return windows
    out = []
    for w in windows:
        cuts = sorted({u + 1 for _, _, u in hold if w.start <= u and (w.stop is None or u < w.stop)})
        bounds = [w.start, *cuts]
        for i, a in enumerate(bounds):
            stop = bounds[i + 1] - 1 if i + 1 < len(bounds) else w.stop
            extra = _Rows(0, n_h)
            for h, bound, until in hold:
                if a <= until:
                    extra.add([(h, 1.0, 0.0)], bound)
            s = w.set
            if extra.h:
                s = Polytope(np.vstack([s.H, np.array(extra.b)]), np.concatenate([s.h, extra.h]), name=s.name)
            out.append(TimeWindow(a, stop, s))
    return out


def _box(bounds: list[tuple[float, float]], name: str) -> Polytope:
    """``{a : lo <= a <= hi}`` written as ``[I; -I] a <= [hi; -lo]`` (the platoon's form)."""
    lo = np.array([b[0] for b in bounds])
    hi = np.array([b[1] for b in bounds])
    k = len(bounds)
    return Polytope(np.vstack([np.eye(k), -np.eye(k)]), np.concatenate([hi, -lo]), name=name)


def lane_mapping(cars: int, automated: int = 1, horizon: int = 12) -> dict:
    """A ``kind: lane`` scenario mapping of ``cars`` vehicles, ``automated`` of them in the middle,
    with the paper's values: the automated cars from ``p = -60`` m back and the humans behind them
    15.5 m apart, the humans ahead from -45.5 m forward 15.5 m apart (the paper's spacing), all at
    8 m/s.  ``lane_mapping(3)`` is the paper's platoon; ``lane_mapping(5)`` and
    ``lane_mapping(5, 2)`` are the built-in ``lane-5`` and ``lane-5-two``."""
    if automated < 1 or cars - automated < 1:
        raise ValidationError("cars", f"at least {automated + 1} cars for {automated} automated", cars)
    ahead = (cars - automated + 1) // 2
    vehicles = []
    for i in range(cars):
        role = "automated" if ahead <= i < ahead + automated else "human"
        p = -45.5 + 15.5 * (ahead - 1 - i) if i < ahead else -60.0 - 15.5 * (i - ahead)
        vehicles.append({"role": role, "initial": [p, 8.0]})
    return {
        "name": f"lane-{cars}" + (f"-{automated}" if automated > 1 else ""),
        "kind": "lane",
        "horizon": horizon,
        "lane": {"vehicles": vehicles},
    }
