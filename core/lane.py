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
"""

from __future__ import annotations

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
        if auto:
            default = 0.0 if stop is None else stop - spacing * (humans_since + 1)
            stop = default if v.stop is None else float(v.stop)
            humans_since = 0
        else:
            humans_since += 1
        built.append(Vehicle(name, v.role, 2 * k, stop if auto else 0.0))  # type: ignore[arg-type]
        accels.append(_interval(v.accel or (c.accel if auto else c.human_accel), f"{field}.accel"))
        speeds.append(_interval(v.speed or (c.speed if auto else c.human_speed), f"{field}.speed"))
    autos = [b for b in built if b.role == "automated"]
    lane = Lane(tuple(built), _row_names(tuple(built), len(autos) == 1), c.red_light)
    return lane, accels, speeds


def _pairs(vehicles: tuple[Vehicle, ...]) -> list[tuple[Vehicle, Vehicle]]:
    """Consecutive (front, back) pairs with at least one automated vehicle."""
    return [(f, b) for f, b in zip(vehicles, vehicles[1:]) if "automated" in (f.role, b.role)]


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
    d = c.driving
    cf = d.ttc_factor * c.tau
    order = list(lane.vehicles)
    humans = lane.humans
    for f, b in zip(humans, humans[1:]):
        between = order.index(b) - order.index(f) - 1  # automated vehicles between two consecutive humans
        gap = c.min_gap + between * (d.gap - c.min_gap)
        rows.add([(f, -1.0, 0.0), (b, 1.0, 0.0)], -gap)
        rows.add([(f, -1.0, -cf), (b, 1.0, cf)], -gap)
        rows.add([(f, 0.0, 1.0), (b, 0.0, -1.0)], d.max_speed_difference)
        rows.add([(f, 0.0, -1.0), (b, 0.0, 1.0)], d.max_speed_difference)
    return Polytope(np.array(rows.b), np.array(rows.h), name="O(driving)")


def _target_set(c: LaneConfig, lane: Lane) -> Polytope:
    rows = _Rows(0, 2 * len(lane.humans))
    t = c.target
    order = list(lane.vehicles)
    for h in lane.humans:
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
    """The lane with its events (:mod:`dfmpc.core.events`): their stop-line rows appended to ``rows``
    (``G`` padded with the events' columns), the humans' hold-back rows, and ``O(t)`` over ``o``."""
    nh = len(lane.humans)
    n_h = 2 * nh
    autos = {a.name: a for a in lane.automated}
    events, names, hold = [], list(lane.row_names), []
    rows.n_o = n_h + 2 * len(c.events)
    rows.b = [np.concatenate([b, np.zeros(2 * len(c.events))]) for b in rows.b]
    for j, e in enumerate(c.events):
        field = f"lane.events[{j}]"
        first, last = check_window(e, field, target_time)
        concerned = tuple(e.vehicles) if e.vehicles is not None else tuple(autos)
        for name in concerned:
            if name not in autos:
                raise ValidationError(f"{field}.vehicles", f"names of automated vehicles among {sorted(autos)}", name)
        big_m = e.big_m if e.big_m is not None else max(autos[n].stop for n in concerned) - e.position + 100.0
        if not (np.isfinite(big_m) and big_m > 0):
            raise ValidationError(f"{field}.big_m", "a positive length [m]", big_m)
        index = n_h + 2 * j
        start = len(rows.h)
        for name in concerned:  # p_a - M d_t <= position
            a = autos[name]
            rows.add([(a, 1.0, 0.0)], e.position)
            rows.b[-1][index + 1] = -big_m
            names.append("stop_line" if len(autos) == 1 and len(c.events) == 1 else f"{name}_{e.name or e.kind}")
        switched = tuple(range(start, len(rows.h)))
        events.append(Event(e.name or e.kind, e.kind, first, last, index, nh + j, switched, e.position, concerned))
        hold_back = 13.0 if e.hold_back is None else float(e.hold_back)
        order = list(lane.vehicles)
        for h in lane.humans:  # a human with a concerned automated vehicle ahead waits behind the line
            if any(v.name in concerned for v in order[: order.index(h)]):
                hold.append((h, e.position - hold_back, last))
    if len({e.name for e in events}) != len(events):
        raise ValidationError("lane.events", "events with distinct names", [e.name for e in events])
    lane = Lane(lane.vehicles, tuple(names), lane.red_light, tuple(events))
    windows = _held_back(windows, hold, n_h)
    return lane, combine_windows(windows, lane.events, n_h)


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
