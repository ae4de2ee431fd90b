"""Problem data of the paper (section 2) and the YAML scenario files that describe it.

Two YAML forms are accepted:

* ``kind: platoon`` - the paper's platoon of section 4 in physical parameters (what users edit);
* ``kind: lane`` - a lane of human and automated vehicles listed front to back (:mod:`.lane`),
  of which the paper's platoon is ``[human, automated, human]``;
* ``kind: linear`` - any system of the paper's form, with the matrices written out.

Both are turned into a validated, immutable :class:`Scenario` holding the matrices of the paper:
``x+ = A x + B u``, ``o+ = T o + S v``, ``F x + G o <= g``, ``u in U`` and the prediction sets.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from functools import cached_property
from importlib import resources
from pathlib import Path
from typing import Any, Literal, Mapping, Optional

import numpy as np

from .config import from_mapping, load_yaml, replace_path, to_mapping
from .errors import ConfigError, EmptySetError, ValidationError, as_matrix, as_vector
from .events import Event
from .lane import Lane, LaneConfig, lane_pieces, platoon_lane
from .linear import check_stabilizable, dlqr, maximal_invariant_set
from .polytope import Polytope
from .prediction import NOMINALS, AbsoluteTimeSets, AdmissibleSetBuilder, TimeWindow

#: Allowed range of the prediction horizon N.
HORIZON_RANGE = (2, 60)


# ----------------------------------------------------------------------------- config sections
@dataclass(frozen=True)
class HalfSpaceConfig:
    """``{z : H z <= h}`` written out."""

    H: tuple[tuple[float, ...], ...]
    h: tuple[float, ...]


@dataclass(frozen=True)
class BoxConfig:
    """An axis-aligned box; ``null`` bounds are infinite."""

    lower: tuple[Optional[float], ...]
    upper: tuple[Optional[float], ...]


@dataclass(frozen=True)
class WindowConfig:
    """``O(t)`` for ``from <= t <= to`` (``to: null`` means for ever)."""

    _aliases = {"from": "start", "to": "stop"}
    start: int
    stop: Optional[int]
    H: tuple[tuple[float, ...], ...]
    h: tuple[float, ...]


@dataclass(frozen=True)
class DrivingConfig:
    """Environment set O(t) while driving (t < target_time)."""

    speed: tuple[float, float] = (0.0, 12.0)  # [m/s] both human-driven vehicles
    gap: float = 20.0  # p_o1 - p_o2 >= gap [m]
    ttc_factor: float = 2.5  # (p_o1 - p_o2) + ttc_factor * tau * (v_o1 - v_o2) >= gap
    max_speed_difference: float = 4.0  # |v_o1 - v_o2| <= [m/s]


@dataclass(frozen=True)
class TargetConfig:
    """Environment target region O(t) for t >= target_time (Assumption 3)."""

    leader_position_min: float = 12.0  # p_o1 >= [m]
    leader_speed: tuple[float, float] = (0.0, 12.0)  # [m/s]
    follower_position_max: float = -13.0  # p_o2 <= [m]
    follower_speed: tuple[float, float] = (0.0, 0.5)  # [m/s]


@dataclass(frozen=True)
class PlatoonConfig:
    """The paper's platoon: ego between a leader (vehicle 1) and a follower (vehicle 2)."""

    dt: float = 1.0  # sampling time delta [s]
    tau: float = 1.5  # time-to-collision constant [s]
    min_gap: float = 6.0  # to leader and follower [m]
    min_ttc_gap: float = 5.0  # gap left after tau seconds at constant speed [m]
    max_speed: float = 12.0  # ego v_x <= [m/s]
    min_speed: float = -0.05  # ego v_x >= [m/s]
    accel: tuple[float, float] = (-6.0, 4.0)  # ego input set U [m/s^2]
    human_accel: tuple[float, float] = (-2.0, 1.0)  # V for each human-driven vehicle [m/s^2]
    target_time: Optional[int] = None  # first step of the target region [steps]; null: N
    driving: DrivingConfig = DrivingConfig()
    target: TargetConfig = TargetConfig()
    # true: the road's frame, with the red light at p = 0 (the paper).  false: car following, with
    # positions and speeds relative to a frame moving with the traffic (no light; the ego's target
    # x = 0 is a point moving at the frame's speed)
    red_light: bool = True
    # how the double integrators are sampled: "exact" (zero-order hold, p+ = p + dt v + dt^2/2 a: the
    # paper) or "euler" (p+ = p + dt v, v+ = v + dt a: the update of highway-env's vehicles, so that
    # its states follow the model exactly)
    discretization: Literal["exact", "euler"] = "exact"


@dataclass(frozen=True)
class LinearConfig:
    """A general scenario with the matrices of the paper written out."""

    A: tuple[tuple[float, ...], ...]
    B: tuple[tuple[float, ...], ...]
    T: tuple[tuple[float, ...], ...]
    S: tuple[tuple[float, ...], ...]
    F: tuple[tuple[float, ...], ...]
    G: tuple[tuple[float, ...], ...]
    g: tuple[float, ...]
    input_set: HalfSpaceConfig
    environment_input_set: HalfSpaceConfig
    state_sets: tuple[WindowConfig, ...]


@dataclass(frozen=True)
class CostConfig:
    """Stage cost l(x, u) = x'Qx + u'Ru, and an optional input-rate term ``(u_i - u_(i-1))' R_rate
    (u_i - u_(i-1))`` of the planned inputs (``u_(-1)``: the input applied before the solve)."""

    Q: tuple[tuple[float, ...], ...] = ((1.0, 0.0), (0.0, 1.0))
    R: tuple[tuple[float, ...], ...] = ((1.0,),)
    #: the rate term's weight (``None``: no rate term, the paper's cost)
    R_rate: Optional[tuple[tuple[float, ...], ...]] = None


@dataclass(frozen=True)
class TerminalConfig:
    """X_f: maximal invariant set of A + B kappa inside this box, U and the target constraints."""

    box: BoxConfig = BoxConfig(lower=(-4.0, -2.0), upper=(4.0, 2.0))


@dataclass(frozen=True)
class InitialConfig:
    x: tuple[float, ...] = (-60.0, 8.0)  # ego (p_x [m], v_x [m/s])
    o: tuple[float, ...] = (-45.5, 8.0, -75.5, 8.0)  # (p_o1, v_o1, p_o2, v_o2) [m, m/s]


@dataclass(frozen=True)
class ScenarioConfig:
    """Top level of a scenario YAML file."""

    name: str = "custom"
    kind: Literal["platoon", "lane", "linear"] = "platoon"
    horizon: int = 12  # N [steps]
    episode_steps: int = 30  # default episode length of the environment [steps]
    nominal: Literal["min-norm", "chebyshev"] = "min-norm"
    platoon: Optional[PlatoonConfig] = None
    lane: Optional[LaneConfig] = None
    linear: Optional[LinearConfig] = None
    cost: CostConfig = CostConfig()
    terminal: TerminalConfig = TerminalConfig()
    initial: InitialConfig = InitialConfig()
    description: str = ""


# ----------------------------------------------------------------------------- problem data
@dataclass(frozen=True)
class Terminal:
    """Terminal ingredients (Assumptions 2, 3 and 6)."""

    kappa: np.ndarray  # u = kappa x
    P: np.ndarray  # V_f(x) = x' P x
    X_f: Polytope
    target_bounds: np.ndarray  # max_{o in O_f} G_r o for every constraint row (inf if unbounded)


@dataclass(frozen=True, eq=False)
class Scenario:
    """Validated problem data of the paper.  Arrays are read-only.

    Build it with :func:`load_scenario` or :meth:`from_config`.
    """

    name: str
    config: ScenarioConfig
    A: np.ndarray
    B: np.ndarray
    T: np.ndarray
    S: np.ndarray
    F: np.ndarray
    G: np.ndarray
    g: np.ndarray
    U: Polytope
    prediction: AbsoluteTimeSets
    Q: np.ndarray
    R: np.ndarray
    N: int
    x0: np.ndarray
    o0: np.ndarray
    terminal_box: Polytope
    target_time: int
    dt: float = 1.0
    tau: float = 1.5
    is_platoon: bool = False
    #: the vehicles and the rows' names of a platoon or lane scenario; None for ``kind: linear``
    lane: Optional[Lane] = None

    # ------------------------------------------------------------------ dimensions
    @property
    def n_x(self) -> int:
        return int(self.A.shape[0])

    @property
    def m(self) -> int:
        return int(self.B.shape[1])

    @property
    def n_o(self) -> int:
        return int(self.T.shape[0])

    @property
    def m_o(self) -> int:
        return int(self.S.shape[1])

    @property
    def n_rows(self) -> int:
        return int(self.F.shape[0])

    @property
    def constraint_names(self) -> tuple[str, ...]:
        """A name for each row of ``F x + G o <= g``: the lane's (the paper's six for the platoon), or
        ``row_0, row_1, ...`` for ``kind: linear``."""
        if self.lane is not None:
            return self.lane.row_names
        return tuple(f"row_{i}" for i in range(self.n_rows))

    @cached_property
    def R_rate(self) -> np.ndarray:
        """The input-rate weight of the planned inputs (``cost.R_rate``; zeros without one)."""
        m = self.B.shape[1]
        Rr = rate_matrix(_per_vehicle_cost(self.config, self.A.shape[0], m), m)
        Rr.setflags(write=False)
        return Rr

    @property
    def events(self) -> tuple[Event, ...]:
        """The events at uncertain steps (:mod:`dfmpc.core.events`); their states close ``o``."""
        return self.lane.events if self.lane is not None else ()

    @cached_property
    def without_events(self) -> "Scenario":
        """The scenario of the humans alone: ``o``, ``v`` and every set without the events' parts.

        The environment's drivers move the humans in it while the events' switching steps are drawn
        apart; that needs ``O(t)`` and ``V`` to be products of a humans' part and an events' part
        (:func:`~dfmpc.core.events.combine_windows` builds them so), which is checked here.
        """
        if not self.events:
            return self
        n_h = min(e.index for e in self.events)
        m_h = min(e.input for e in self.events)
        h, hv = np.arange(n_h), np.arange(m_h)
        if np.any(self.T[:n_h, n_h:]) or np.any(self.S[:n_h, m_h:]) or np.any(self.S[n_h:, :m_h]):
            raise ValidationError("lane.events", "events whose dynamics do not involve the humans", self.name)
        windows = [TimeWindow(w.start, w.stop, _part(w.set, n_h, "O(t)")) for w in self.prediction.windows]
        T, S = self.T[np.ix_(h, h)].copy(), self.S[np.ix_(h, hv)].copy()
        G, o0 = self.G[:, :n_h].copy(), self.o0[:n_h].copy()
        for a in (T, S, G, o0):
            a.setflags(write=False)
        prediction = AbsoluteTimeSets(_part(self.V, m_h, "V"), windows, self.N)
        assert self.lane is not None
        lane = dataclasses.replace(self.lane, events=())
        return dataclasses.replace(self, prediction=prediction, lane=lane, T=T, S=S, G=G, o0=o0)

    @property
    def V(self) -> Polytope:
        return self.prediction.V

    def O(self, t: int) -> Polytope:
        """Absolute-time environment set ``O(t)``."""
        return self.prediction.O(t)

    @property
    def target_region(self) -> Polytope:
        """``O_f``: the environment set from ``target_time`` on."""
        return self.prediction.windows[-1].set

    def X(self, o: np.ndarray) -> Polytope:
        """Ego constraint set ``X(k) = {x : F x + G o(k) <= g}``."""
        return Polytope(self.F, self.g - self.G @ np.asarray(o, float), name="X(k)")

    def stage_cost(self, x: np.ndarray, u: np.ndarray) -> float:
        x = np.asarray(x, float)
        u = np.atleast_1d(np.asarray(u, float))
        return float(x @ self.Q @ x + u @ self.R @ u)

    @cached_property
    def terminal(self) -> Terminal:
        """LQR terminal controller and cost, and X_f (computed once)."""
        kappa, P = dlqr(self.A, self.B, self.Q, self.R)
        target = self.target_region
        bounds = np.array([target.support(Gr) if np.any(Gr) else 0.0 for Gr in self.G])
        if not np.all(np.isfinite(bounds)):
            bad = int(np.flatnonzero(~np.isfinite(bounds))[0])
            raise ValidationError(
                "terminal",
                "a target region on which every constraint row is bounded",
                f"row {bad} unbounded",
                "Assumption 3 cannot hold",
            )
        # X_f must lie in the terminal box, keep kappa x in U and satisfy F x <= g - max G o on O_f
        H = np.vstack([self.terminal_box.H, self.U.H @ kappa, self.F])
        h = np.concatenate([self.terminal_box.h, self.U.h, self.g - bounds])
        constraint = Polytope(H, h, name="terminal constraint")
        if constraint.is_empty():
            raise EmptySetError("terminal", "a non-empty terminal constraint set", "an empty set")
        X_f = maximal_invariant_set(self.A + self.B @ kappa, constraint)
        for a in (kappa, P, bounds):
            a.setflags(write=False)
        return Terminal(kappa=kappa, P=P, X_f=X_f, target_bounds=bounds)

    @cached_property
    def admissible(self) -> AdmissibleSetBuilder:
        """Builder of the admissible environment-trajectory sets ``W_k``."""
        return AdmissibleSetBuilder(self.T, self.S, self.prediction)

    @property
    def nominal_chooser(self):  # type: ignore[no-untyped-def]
        return NOMINALS[self.config.nominal]

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_config(cls, config: ScenarioConfig) -> "Scenario":
        """Validate a :class:`ScenarioConfig` and build the matrices."""
        N = _checked_horizon(config)
        pieces, is_platoon, lane, initial = _system_pieces(config, N)
        _, _, _, _, _, _, _, U, V, windows, dt, tau, target_time = pieces
        A, B, T, S, F, G, g = _checked_system(pieces)
        _check_input_sets(A, B, S, U, V)
        n, m = B.shape
        Q, R = _checked_cost(_per_vehicle_cost(config, n, m), n, m)
        prediction = AbsoluteTimeSets(V, windows, N)
        terminal_box = _terminal_box(_per_vehicle_box(config, n), n)
        if initial is None:
            x0 = as_vector(config.initial.x, "initial.x", n)
            o0 = as_vector(config.initial.o, "initial.o", T.shape[0])
        else:
            x0, o0 = initial
        scenario = cls(
            name=config.name,
            config=config,
            A=A,
            B=B,
            T=T,
            S=S,
            F=F,
            G=G,
            g=g,
            U=U,
            prediction=prediction,
            Q=Q,
            R=R,
            N=N,
            x0=x0,
            o0=o0,
            terminal_box=terminal_box,
            target_time=target_time,
            dt=dt,
            tau=tau,
            is_platoon=is_platoon,
            lane=lane,
        )
        for a in (A, B, T, S, F, G, g, Q, R, x0, o0):
            a.setflags(write=False)
        scenario.validate_initial_state(x0, o0, field="initial")
        return scenario

    def validate_initial_state(self, x: np.ndarray, o: np.ndarray, field: str = "initial") -> None:
        """Raise when ``o`` is outside ``O(0)`` or ``x`` outside ``X(0)``."""
        O0 = self.O(0)
        if not O0.contains(o, tol=1e-9):
            worst = int(np.argmin(O0.margins(o)))
            raise ValidationError(
                f"{field}.o",
                "a state inside O(0)",
                np.asarray(o),
                f"row {worst} of O(0) violated by {-O0.margins(o)[worst]:.4g}",
            )
        margins = self.g - self.F @ x - self.G @ o
        if np.any(margins < -1e-9):
            worst = int(np.argmin(margins))
            raise ValidationError(
                f"{field}.x",
                "an ego state inside X(0) = {x : F x + G o(0) <= g}",
                np.asarray(x),
                f"constraint row {worst} violated by {-margins[worst]:.4g}",
            )

    def with_overrides(self, **overrides: Any) -> "Scenario":
        """A copy with dotted config keys replaced, e.g. ``with_overrides(**{"platoon.tau": 2.0})``."""
        config = self.config
        for key, value in overrides.items():
            config = replace_path(config, key, value)
        return Scenario.from_config(config)

    def to_dict(self) -> dict[str, Any]:
        return to_mapping(self.config)


def _part(P: Polytope, n: int, field: str) -> Polytope:
    """The rows of ``P`` on its first ``n`` coordinates, when every other row involves only the rest."""
    humans = np.any(P.H[:, :n], axis=1)
    if np.any(P.H[humans, n:]):
        raise ValidationError(f"lane.events ({field})", "sets that do not couple the humans and the events", P.name)
    return Polytope(P.H[humans, :n], P.h[humans], name=P.name)


# ----------------------------------------------------------------------------- validation
def _checked_horizon(config: ScenarioConfig) -> int:
    """The horizon ``N``, after checking it and the episode length."""
    N = config.horizon
    lo, hi = HORIZON_RANGE
    if not (lo <= N <= hi):
        raise ValidationError("horizon", f"an integer in [{lo}, {hi}]", N)
    if config.episode_steps < 1:
        raise ValidationError("episode_steps", "an integer >= 1", config.episode_steps)
    return N


def _system_pieces(
    config: ScenarioConfig, N: int
) -> tuple[tuple[Any, ...], bool, Optional[Lane], Optional[tuple[np.ndarray, np.ndarray]]]:
    """The unchecked problem data of the config's ``kind`` (:func:`_platoon_matrices`,
    :func:`~dfmpc.core.lane.lane_pieces` or :func:`_linear_matrices`), whether it is the platoon, its
    lane layout and, for a lane, its initial ``(x0, o0)`` (the vehicles' own)."""
    sections = {"platoon": config.platoon, "lane": config.lane, "linear": config.linear}
    for name, section in sections.items():
        if name != config.kind and section is not None:
            raise ConfigError(name, f"no '{name}' section when kind is '{config.kind}'", f"a '{name}' section")
    if config.kind == "platoon":
        p = config.platoon or PlatoonConfig()
        return _platoon_matrices(p, N), True, platoon_lane(p.red_light), None
    if config.kind == "lane":
        if config.lane is None:
            raise ConfigError("lane", "a 'lane' section with its vehicles when kind is 'lane'", None)
        if config.initial != InitialConfig():
            raise ConfigError(
                "initial", "no 'initial' section when kind is 'lane' (each vehicle has its own)", "a value"
            )
        pieces, lane, x0, o0 = lane_pieces(config.lane, N)
        return pieces, False, lane, (x0, o0)
    if config.linear is None:
        raise ConfigError("linear", "a 'linear' section when kind is 'linear'", None)
    return _linear_matrices(config.linear), False, None, None


def _per_vehicle_cost(config: ScenarioConfig, n: int, m: int) -> CostConfig:
    """A lane's cost: a ``Q`` of one vehicle (2 x 2) and an ``R`` of one input (1 x 1) are repeated on
    the block diagonal for every automated vehicle."""
    cost = config.cost
    if config.kind != "lane" or m == 1:
        return cost
    Q, R = np.asarray(cost.Q, float), np.asarray(cost.R, float)
    if Q.shape == (2, 2):
        Q = np.kron(np.eye(m), Q)
    if R.shape == (1, 1):
        R = np.kron(np.eye(m), R)
    rate = None
    if cost.R_rate is not None:
        Rr = np.asarray(cost.R_rate, float)
        rate = tuple(map(tuple, (np.kron(np.eye(m), Rr) if Rr.shape == (1, 1) else Rr).tolist()))
    return CostConfig(Q=tuple(map(tuple, Q.tolist())), R=tuple(map(tuple, R.tolist())), R_rate=rate)


def _per_vehicle_box(config: ScenarioConfig, n: int) -> BoxConfig:
    """A lane's terminal box: a box of one vehicle (2 bounds a side) is repeated for every automated one."""
    box = config.terminal.box
    if config.kind == "lane" and len(box.lower) == 2 and len(box.upper) == 2 and n > 2:
        return BoxConfig(lower=tuple(box.lower) * (n // 2), upper=tuple(box.upper) * (n // 2))
    return box


def _checked_system(pieces: tuple[Any, ...]) -> tuple[np.ndarray, ...]:
    """``(A, B, T, S, F, G, g)`` of ``pieces`` as float arrays of consistent shapes."""
    A, B, T, S, F, G, g = pieces[:7]
    n = B.shape[0]
    A = as_matrix(A, "system.A", (n, n))
    B = as_matrix(B, "system.B", (n, None))
    n_o = T.shape[0]
    T = as_matrix(T, "environment.T", (n_o, n_o))
    S = as_matrix(S, "environment.S", (n_o, None))
    nu = F.shape[0]
    F = as_matrix(F, "constraints.F", (None, n))
    G = as_matrix(G, "constraints.G", (nu, n_o))
    g = as_vector(g, "constraints.g", nu)
    return A, B, T, S, F, G, g


def _check_input_sets(A: np.ndarray, B: np.ndarray, S: np.ndarray, U: Polytope, V: Polytope) -> None:
    """``U`` and ``V`` fit ``B`` and ``S`` and are non-empty and bounded; ``(A, B)`` is stabilizable."""
    m = B.shape[1]
    if U.dim != m:
        raise ValidationError("input_set.H", f"{m} columns (inputs of B)", U.H)
    if V.dim != S.shape[1]:
        raise ValidationError("environment_input_set.H", f"{S.shape[1]} columns (inputs of S)", V.H)
    check_stabilizable(A, B)
    if U.is_empty():
        raise EmptySetError("input_set", "a non-empty input set U", "an empty set")
    if not U.is_bounded():
        raise ValidationError("input_set", "a bounded input set U (compact, as the paper assumes)", "unbounded")
    if V.is_empty():
        raise EmptySetError("environment_input_set", "a non-empty set V", "an empty set")
    if not V.is_bounded():
        raise ValidationError("environment_input_set", "a bounded set V", "unbounded")


def _checked_cost(cost: CostConfig, n: int, m: int) -> tuple[np.ndarray, np.ndarray]:
    """``(Q, R)``: ``Q`` symmetric positive semidefinite, ``R`` symmetric positive definite."""
    Q = as_matrix(cost.Q, "cost.Q", (n, n))
    R = as_matrix(cost.R, "cost.R", (m, m))
    if not np.allclose(Q, Q.T) or np.min(np.linalg.eigvalsh(0.5 * (Q + Q.T))) < -1e-12:
        raise ValidationError("cost.Q", "a symmetric positive semidefinite matrix", Q)
    if not np.allclose(R, R.T) or np.min(np.linalg.eigvalsh(0.5 * (R + R.T))) <= 0:
        raise ValidationError("cost.R", "a symmetric positive definite matrix", R)
    rate_matrix(cost, m)
    return Q, R


def rate_matrix(cost: CostConfig, m: int) -> np.ndarray:
    """The input-rate weight ``R_rate`` (m x m, symmetric positive semidefinite; zeros without one)."""
    if cost.R_rate is None:
        return np.zeros((m, m))
    Rr = as_matrix(cost.R_rate, "cost.R_rate", (m, m))
    if not np.allclose(Rr, Rr.T) or np.min(np.linalg.eigvalsh(0.5 * (Rr + Rr.T))) < -1e-12:
        raise ValidationError("cost.R_rate", "a symmetric positive semidefinite matrix", Rr)
    return Rr


def _terminal_box(box: BoxConfig, n: int) -> Polytope:
    """The terminal box of ``n`` bounds each side (``None`` is infinite)."""
    if len(box.lower) != n or len(box.upper) != n:
        raise ValidationError("terminal.box", f"{n} lower and {n} upper bounds", (box.lower, box.upper))
    lower = [(-np.inf if v is None else v) for v in box.lower]
    upper = [(np.inf if v is None else v) for v in box.upper]
    return Polytope.from_box(lower, upper, name="terminal.box")


# ----------------------------------------------------------------------------- matrices
def _platoon_matrices(p: PlatoonConfig, N: int):  # type: ignore[no-untyped-def]
    """The matrices of section 4 from physical parameters."""
    dt, tau = p.dt, p.tau
    if dt <= 0:
        raise ValidationError("platoon.dt", "a positive sampling time [s]", dt)
    if tau <= 0:
        raise ValidationError("platoon.tau", "a positive time-to-collision constant [s]", tau)
    A = np.array([[1.0, dt], [0.0, 1.0]])
    B = np.array([[dt**2 / 2 if p.discretization == "exact" else 0.0], [dt]])
    T = np.kron(np.eye(2), A)
    S = np.kron(np.eye(2), B)
    F = np.array([[1, 0], [-1, 0], [0, 1], [0, -1], [1, tau], [-1, -tau]], float)
    G = np.array([[-1, 0, 0, 0], [0, 0, 1, 0], [0, 0, 0, 0], [0, 0, 0, 0], [-1, -tau, 0, 0], [0, 0, 1, tau]], float)
    g = np.array([-p.min_gap, -p.min_gap, p.max_speed, -p.min_speed, -p.min_ttc_gap, -p.min_ttc_gap])
    a_lo, a_hi = p.accel
    if a_lo > a_hi:
        raise EmptySetError("platoon.accel", "lower <= upper", p.accel)
    U = Polytope(np.array([[1.0], [-1.0]]), np.array([a_hi, -a_lo]), name="U")
    v_lo, v_hi = p.human_accel
    if v_lo > v_hi:
        raise EmptySetError("platoon.human_accel", "lower <= upper", p.human_accel)
    V = Polytope(np.vstack([np.eye(2), -np.eye(2)]), np.array([v_hi, v_hi, -v_lo, -v_lo]), name="V")
    d = p.driving
    s_lo, s_hi = d.speed
    c = d.ttc_factor * tau
    Hd = np.array(
        [
            [0, 1, 0, 0],
            [0, -1, 0, 0],
            [0, 0, 0, 1],
            [0, 0, 0, -1],  # speeds
            [-1, 0, 1, 0],  # p1 - p2 >= gap
            [-1, -c, 1, c],  # (p1 - p2) + c (v1 - v2) >= gap
            [0, 1, 0, -1],
            [0, -1, 0, 1],  # |v1 - v2| <= max difference
        ],
        float,
    )
    hd = np.array([s_hi, -s_lo, s_hi, -s_lo, -d.gap, -d.gap, d.max_speed_difference, d.max_speed_difference])
    t = p.target
    Ht = np.array([[-1, 0, 0, 0], [0, 1, 0, 0], [0, -1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1], [0, 0, 0, -1]], float)
    ht = np.array(
        [
            -t.leader_position_min,
            t.leader_speed[1],
            -t.leader_speed[0],
            t.follower_position_max,
            t.follower_speed[1],
            -t.follower_speed[0],
        ]
    )
    target_time = N if p.target_time is None else p.target_time
    if target_time < 1:
        raise ValidationError("platoon.target_time", "an integer >= 1", target_time)
    windows = [
        TimeWindow(0, target_time - 1, Polytope(Hd, hd, name="O(driving)")),
        TimeWindow(target_time, None, Polytope(Ht, ht, name="O(target)")),
    ]
    return A, B, T, S, F, G, g, U, V, windows, dt, tau, target_time


def _linear_matrices(c: LinearConfig):  # type: ignore[no-untyped-def]
    A = as_matrix(c.A, "linear.A")
    if A.shape[0] != A.shape[1]:
        raise ValidationError("linear.A", "a square matrix", A)
    n = A.shape[0]
    B = as_matrix(c.B, "linear.B", (n, None))
    T = as_matrix(c.T, "linear.T")
    if T.shape[0] != T.shape[1]:
        raise ValidationError("linear.T", "a square matrix", T)
    n_o = T.shape[0]
    S = as_matrix(c.S, "linear.S", (n_o, None))
    F = as_matrix(c.F, "linear.F", (None, n))
    G = as_matrix(c.G, "linear.G", (F.shape[0], n_o))
    g = as_vector(c.g, "linear.g", F.shape[0])
    U = Polytope(
        as_matrix(c.input_set.H, "linear.input_set.H", (None, B.shape[1])),
        as_vector(c.input_set.h, "linear.input_set.h"),
        name="linear.input_set",
    )
    V = Polytope(
        as_matrix(c.environment_input_set.H, "linear.environment_input_set.H", (None, S.shape[1])),
        as_vector(c.environment_input_set.h, "linear.environment_input_set.h"),
        name="linear.environment_input_set",
    )
    windows = []
    for i, w in enumerate(c.state_sets):
        H = as_matrix(w.H, f"linear.state_sets[{i}].H", (None, n_o))
        windows.append(
            TimeWindow(
                w.start,
                w.stop,
                Polytope(H, as_vector(w.h, f"linear.state_sets[{i}].h"), name=f"linear.state_sets[{i}]"),
            )
        )
    target_time = max(w.start for w in windows)
    return A, B, T, S, F, G, g, U, V, windows, 1.0, 0.0, target_time


# ----------------------------------------------------------------------------- loading
def builtin_scenarios() -> list[str]:
    """Names of the scenarios shipped in ``dfmpc.configs.scenarios``."""
    folder = resources.files("dfmpc.configs").joinpath("scenarios")
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".yaml"))


def scenario_config(source: "str | Path | Mapping[str, Any] | ScenarioConfig") -> ScenarioConfig:
    """Resolve a built-in name, a YAML path or a mapping to a :class:`ScenarioConfig`."""
    if isinstance(source, ScenarioConfig):
        return source
    if isinstance(source, Mapping):
        return from_mapping(ScenarioConfig, source)
    text = str(source)
    path = Path(text)
    if text.endswith((".yaml", ".yml")) or path.is_file():
        return from_mapping(ScenarioConfig, load_yaml(path), prefix="")
    names = builtin_scenarios()
    if text not in names:
        raise ConfigError("scenario", f"a YAML path or one of the built-in scenarios {names}", text)
    data = load_yaml(Path(str(resources.files("dfmpc.configs").joinpath("scenarios", f"{text}.yaml"))))
    return from_mapping(ScenarioConfig, data)


def load_scenario(source: "str | Path | Mapping[str, Any] | ScenarioConfig" = "paper", **overrides: Any) -> Scenario:
    """Load a scenario: ``load_scenario("paper")``, a YAML path or a mapping.

    Keyword overrides use dotted keys with ``__`` or ``.``: ``load_scenario("paper", horizon=8)``.
    """
    from .threads import single_threaded_blas

    single_threaded_blas()  # results must not depend on the process's BLAS thread count (core/threads.py)
    config = scenario_config(source)
    for key, value in overrides.items():
        config = replace_path(config, key.replace("__", "."), value)
    return Scenario.from_config(config)
