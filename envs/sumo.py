"""The ``sumo`` driver: the leader and the follower are SUMO vehicles driven by SUMO's car-following models.

Unlike the other drivers, these humans were not fitted to the prediction sets: by default their
inputs are SUMO's own, and whenever they leave ``V`` or ``O(t)`` the environment reports it
(``info["assumption_violation"]``).  With ``project=True`` the SUMO accelerations are instead the
targets of the viable-input projection of the ``idm`` driver, and the standing assumption holds.

**The road.**  ``netconvert`` (from the ``eclipse-sumo`` wheel) builds one straight one-lane edge
from ``-road_length`` to ``+road_length``; positions are front bumpers.  The paper's red light at
``p = 0`` turns red once the leader's front has passed it and stays red (``red_light=False``: no
light).  SUMO models it as a stop of the follower at ``p = 0`` (``vehicle.setStop``): a traffic
light would split the road into two edges, and a vehicle that the driver moves across that edge
boundary is then not seen by the vehicle behind it.  A follower that can no longer stop before
the line with its ``decel`` runs the red light, as SUMO's drivers do (``ran_red_light``).  The road
is built once per process and length, in a temporary folder.

**A step.**  At every call of :meth:`SumoDriver.act` the three vehicles are put at the
environment's exact state (``moveTo`` and ``setPreviousSpeed``, which leaves SUMO's car-following
in charge), the ego is given its next speed (``x_v + dt u``) for the step, and SUMO advances one
step of length ``dt`` with the ballistic update::

    p+ = p + dt (v + v+) / 2,

which is the environment's double integrator for ``a = (v+ - v) / dt``.  The returned input is that
``a`` for the leader and the follower.  The one exception is a vehicle that SUMO stops within a
step: the speeds still agree (``v+ = 0``), but the constant acceleration over the whole step puts
it up to ``v dt / 2`` further than SUMO's stopping point (0.55 m for a follower stopping at the red
light from 1.9 m/s); the environment's position wins and SUMO is re-synced to it.  So SUMO's
follower reacts to the ego's state, and the environment stays the single source of truth (SUMO's
state is overwritten at the next step).

**Engine.**  ``libsumo`` runs SUMO inside the process (fast, but one simulation per process);
``traci`` talks to a ``sumo`` process over a local socket (any number of drivers).  ``"auto"``
takes ``libsumo`` for the first driver of the process and ``traci`` for any further one.  Both run
the same SUMO core and give the same numbers.  SUMO's ``--seed`` is drawn from the episode's
generator at every reset, so an episode is reproducible from the environment's seed.

Install with ``pip install -e ".[sumo]"`` (``eclipse-sumo`` and ``libsumo``, from PyPI).
"""

from __future__ import annotations

import atexit
import itertools
import os
import shutil
import subprocess
import tempfile
import threading
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from dfmpc.core.errors import ValidationError
from dfmpc.core.prediction import AdmissibleSet
from dfmpc.core.scenario import Scenario

from .drivers import ReactiveDriver, closest_viable

__all__ = ["MODELS", "SumoDriver", "SumoOptions", "sumo_available"]

#: SUMO's car-following models offered here (``carFollowModel`` values).
MODELS = ("Krauss", "IDM", "EIDM")
ENGINES = ("auto", "libsumo", "traci")
_INSTALL = 'the SUMO extra: pip install -e ".[sumo]" (eclipse-sumo and libsumo from PyPI)'


def sumo_available() -> str | None:
    """``None`` when SUMO can run here, else the reason (for skipping tests and clear errors)."""
    try:
        import sumo  # noqa: F401
        import traci  # noqa: F401
    except ImportError as exc:
        return f"SUMO is not installed ({exc}); install {_INSTALL}"
    if _netconvert() is None:
        return f"SUMO's netconvert was not found; install {_INSTALL}"
    return None


def _sumo_home() -> str | None:
    try:
        import sumo

        return str(sumo.SUMO_HOME)
    except ImportError:
        return os.environ.get("SUMO_HOME")


def _binary(name: str) -> str | None:
    home = _sumo_home()
    if home:
        path = os.path.join(home, "bin", name)
        if os.path.exists(path):
            return path
    return shutil.which(name)


def _netconvert() -> str | None:
    return _binary("netconvert")


@dataclass(frozen=True)
class SumoOptions:
    """Options of the ``sumo`` driver.

    The vehicle parameters are SUMO's ``vType`` attributes; their defaults are SUMO's own defaults
    for a passenger car (accel 2.6, decel 4.5, emergencyDecel 9, tau 1, minGap 2.5, length 5), not
    values fitted to the prediction sets, except ``max_speed`` (the scenario's speed limit of 12 m/s)
    and ``speed_factor`` 1 (SUMO draws a random one per vehicle by default).
    """

    model: str = "Krauss"  # SUMO carFollowModel: Krauss, IDM or EIDM
    # SUMO's driver imperfection in [0, 1] (0: perfect driving).  SUMO applies it to Krauss only
    # (docs/assumptions.md: IDM and EIDM drive the same for every sigma)
    sigma: float = 0.5
    accel: float = 2.6  # [m/s^2]
    decel: float = 4.5  # [m/s^2], the comfortable deceleration
    emergency_decel: float = 9.0  # [m/s^2]
    tau: float = 1.0  # desired time headway [s]
    min_gap: float = 2.5  # standstill gap [m]
    length: float = 5.0  # vehicle length [m]; positions are front bumpers
    max_speed: float = 12.0  # [m/s]
    speed_factor: float = 1.0
    red_light: bool = True  # the light at p = 0 turns red once the leader has passed it
    project: bool = False  # project SUMO's accelerations onto the viable inputs (keeps the assumption)
    engine: str = "auto"  # auto, libsumo or traci
    road_length: float = 5000.0  # [m] on each side of the light
    shrink: float = 1e-6  # only with project=True: LP rows tightened by this much [row units]

    def __post_init__(self) -> None:
        if self.model not in MODELS:
            raise ValidationError("driver_options.model", f"one of {list(MODELS)}", self.model)
        if self.engine not in ENGINES:
            raise ValidationError("driver_options.engine", f"one of {list(ENGINES)}", self.engine)
        if not (np.isfinite(self.sigma) and 0.0 <= self.sigma <= 1.0):
            raise ValidationError("driver_options.sigma", "a number in [0, 1]", self.sigma)
        for name in ("accel", "decel", "emergency_decel", "tau", "length", "max_speed", "speed_factor", "road_length"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and np.isfinite(value) and value > 0):
                raise ValidationError(f"driver_options.{name}", "a positive number", value)
        if self.emergency_decel < self.decel:
            raise ValidationError(
                "driver_options.emergency_decel", f"at least decel = {self.decel} [m/s^2]", self.emergency_decel
            )
        if not (np.isfinite(self.min_gap) and self.min_gap >= 0):
            raise ValidationError("driver_options.min_gap", "a number >= 0 [m]", self.min_gap)
        if not (np.isfinite(self.shrink) and 0 <= self.shrink <= 1e-3):
            raise ValidationError("driver_options.shrink", "a number in [0, 1e-3]", self.shrink)


# ----------------------------------------------------------------------------- the road (built once)
_ROADS: dict[float, str] = {}
_LOCK = threading.Lock()
_LIBSUMO_OWNER: list[Any] = []  # the driver that holds this process' libsumo simulation
_LABELS = itertools.count()


def _road(length: float) -> str:
    """Path of a ``.net.xml`` with one straight one-lane edge ``road`` from ``-length`` to ``length``."""
    with _LOCK:
        path = _ROADS.get(length)
        if path is not None and os.path.exists(path):
            return path
        netconvert = _netconvert()
        if netconvert is None:
            raise RuntimeError(f"driver 'sumo': netconvert not found; install {_INSTALL}")
        folder = tempfile.mkdtemp(prefix="dfmpc-sumo-")
        atexit.register(shutil.rmtree, folder, True)
        with open(os.path.join(folder, "road.nod.xml"), "w") as f:
            f.write(f'<nodes><node id="A" x="{-length}" y="0"/><node id="B" x="{length}" y="0"/></nodes>')
        with open(os.path.join(folder, "road.edg.xml"), "w") as f:
            f.write('<edges><edge id="road" from="A" to="B" numLanes="1" speed="50"/></edges>')
        path = os.path.join(folder, "road.net.xml")
        cmd = [netconvert, "-n", "road.nod.xml", "-e", "road.edg.xml", "-o", "road.net.xml"]
        cmd += ["--no-internal-links", "true", "--no-turnarounds", "true"]
        out = subprocess.run(cmd, cwd=folder, capture_output=True, text=True, check=False)
        if out.returncode != 0 or not os.path.exists(path):
            raise RuntimeError(f"driver 'sumo': netconvert failed ({out.returncode}): {out.stderr[-500:]}")
        _ROADS[length] = path
        return path


def _routes(folder: str, opts: SumoOptions, ego_decel: float, ego_accel: float) -> str:
    human = (
        f'carFollowModel="{opts.model}" accel="{opts.accel}" decel="{opts.decel}" '
        f'emergencyDecel="{opts.emergency_decel}" sigma="{opts.sigma}" tau="{opts.tau}" '
        f'minGap="{opts.min_gap}" length="{opts.length}" maxSpeed="{opts.max_speed}" '
        f'speedFactor="{opts.speed_factor}" speedDev="0"'
    )
    ego = (
        f'accel="{ego_accel}" decel="{ego_decel}" emergencyDecel="{ego_decel}" sigma="0" '
        f'minGap="{opts.min_gap}" length="{opts.length}" maxSpeed="50" speedFactor="1" speedDev="0"'
    )
    path = os.path.join(folder, "platoon.rou.xml")
    with open(path, "w") as f:
        f.write(f'<routes><vType id="human" {human}/><vType id="ego" {ego}/><route id="road" edges="road"/></routes>')
    return path


class SumoDriver(ReactiveDriver):
    """The human-driven cars are SUMO vehicles (Krauss, IDM or EIDM with imperfection ``sigma``).

    See the module docstring.  ``last_sumo_acceleration`` holds SUMO's accelerations of the last
    step (before any projection) and ``engine`` the engine in use.
    """

    name = "sumo"
    Options: ClassVar[type] = SumoOptions
    VEHICLES = ("leader", "ego", "follower")

    def __init__(self, options: Any = None) -> None:
        super().__init__(options)
        self._conn: Any = None
        self.engine: str | None = None
        self._folder: str | None = None
        self._offset = 0.0
        self._stop_set = False
        #: True once the follower could not stop before the red light and drove on
        self.ran_red_light = False
        self._dt = 1.0
        self._pending: tuple[int, np.ndarray] | None = None
        self.last_sumo_acceleration: np.ndarray | None = None

    # ------------------------------------------------------------------ lifecycle
    def reset(self, rng: np.random.Generator, scenario: Scenario, o0: np.ndarray, steps: int) -> None:
        if not scenario.is_platoon:
            raise ValidationError(
                "scenario",
                "a platoon scenario for the sumo driver (it places two humans around one ego)",
                scenario.name,
            )
        if scenario.config.platoon is not None and not scenario.config.platoon.red_light:
            raise ValidationError(
                "platoon.red_light",
                "true for the sumo driver (SUMO drives in the road's frame, not in a moving one)",
                False,
            )
        reason = sumo_available()
        if reason is not None:
            raise RuntimeError(f"driver 'sumo': {reason}")
        opts: SumoOptions = self.options
        if opts.project:
            super().reset(rng, scenario, o0, steps)
        else:  # the raw SUMO humans need no admissible trajectory from o0
            self.scenario = scenario
            self.steps = int(steps)
            self.o0 = np.asarray(o0, float).copy()
        self._dt = float(scenario.dt)
        seed = int(rng.integers(2**31 - 1))
        self._start(scenario, seed)
        self._pending = None
        self.last_sumo_acceleration = None

    def _start(self, scenario: Scenario, seed: int) -> None:
        opts: SumoOptions = self.options
        net = _road(float(opts.road_length))
        if self._folder is None:
            self._folder = tempfile.mkdtemp(prefix="dfmpc-sumo-routes-")
            atexit.register(shutil.rmtree, self._folder, True)
        lo, hi = scenario.U.bounding_box()
        routes = _routes(self._folder, opts, ego_decel=max(0.1, -float(lo[0])), ego_accel=max(0.1, float(hi[0])))
        args = ["-n", net, "-r", routes, "--step-length", str(self._dt), "--step-method.ballistic", "true"]
        args += ["--seed", str(seed), "--no-step-log", "true", "--no-warnings", "true", "--collision.action", "none"]
        args += ["--time-to-teleport", "-1", "--begin", "0", "--device.rerouting.probability", "0"]
        if self._conn is None:
            self._open(args)
        else:
            self._conn.load(args)
        conn = self._conn
        # insert far apart (SUMO checks gaps on insertion), then place at the real state in act()
        for vid, pos in zip(self.VEHICLES, (300.0, 200.0, 100.0)):
            conn.vehicle.add(
                vid, "road", typeID="ego" if vid == "ego" else "human", departPos=str(pos), departSpeed="0"
            )
        conn.simulationStep()
        missing = set(self.VEHICLES) - set(conn.vehicle.getIDList())
        if missing:
            raise RuntimeError(f"driver 'sumo': SUMO did not insert {sorted(missing)}")
        conn.vehicle.setSpeedMode("ego", 0)  # the ego follows the environment, not SUMO's rules
        self._offset = float(conn.lane.getLength("road_0")) / 2.0  # lane position of p = 0
        self._stop_set = False
        self.ran_red_light = False

    def _open(self, args: list[str]) -> None:
        opts: SumoOptions = self.options
        engine = opts.engine
        with _LOCK:
            if engine in ("auto", "libsumo"):
                owner = _LIBSUMO_OWNER[0] if _LIBSUMO_OWNER else None
                if owner is None:
                    engine = "libsumo"
                elif engine == "libsumo":
                    raise RuntimeError(
                        "driver 'sumo': this process already runs a libsumo simulation (one per process); "
                        "use driver_options.engine='traci' or 'auto' for further drivers"
                    )
                else:
                    engine = "traci"
            if engine == "libsumo":
                import libsumo

                libsumo.start([_binary("sumo") or "sumo", *args])
                _LIBSUMO_OWNER.append(self)
                self._conn = libsumo
            else:
                import traci

                label = f"dfmpc-{os.getpid()}-{next(_LABELS)}"
                traci.start([_binary("sumo") or "sumo", *args], label=label)
                self._conn = traci.getConnection(label)
        self.engine = engine

    def close(self) -> None:
        """End the SUMO simulation (the environment's ``close()`` calls this)."""
        conn, self._conn = self._conn, None
        if conn is None:
            return
        try:
            conn.close()
        except Exception:  # noqa: BLE001 - closing a dead connection is not an error
            pass
        with _LOCK:
            if _LIBSUMO_OWNER and _LIBSUMO_OWNER[0] is self:
                _LIBSUMO_OWNER.clear()

    def __del__(self) -> None:  # pragma: no cover - depends on the garbage collector
        try:
            self.close()
        except Exception:  # noqa: BLE001
            pass

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        state["_conn"] = None  # a SUMO connection does not pickle; the next reset() opens one
        state["engine"] = None
        return state

    # ------------------------------------------------------------------ stepping
    def _place(self, vid: str, position: float, speed: float) -> None:
        pos = self._offset + float(position)
        if not (0.0 <= pos <= 2.0 * self._offset):
            raise RuntimeError(
                f"driver 'sumo': {vid} at p = {position:.1f} m left the road (driver_options.road_length "
                f"= {self.options.road_length} m on each side of the light)"
            )
        self._conn.vehicle.moveTo(vid, "road_0", pos)
        self._conn.vehicle.setPreviousSpeed(vid, max(0.0, float(speed)))

    def _position(self, vid: str) -> float:
        """SUMO's front-bumper position of ``vid`` in the environment's coordinate [m]."""
        return float(self._conn.vehicle.getLanePosition(vid)) - self._offset

    def _red_light(self, o: np.ndarray) -> None:
        """Once the leader has passed ``p = 0``, the follower must stop at the line (if it still can)."""
        if self._stop_set or self.ran_red_light or not self.options.red_light or o[0] <= 0.0:
            return
        if o[2] >= 0.0:
            self.ran_red_light = True  # already past the line when the light turned red
            return
        try:
            self._conn.vehicle.setStop("follower", "road", pos=self._offset, laneIndex=0, duration=1e7)
            self._stop_set = True
        except Exception:  # noqa: BLE001 - SUMO refuses a stop the vehicle cannot make: it drives on
            self.ran_red_light = True

    def sumo_accelerations(self, t: int, o: np.ndarray, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """One SUMO step from ``(o_t, x_t)`` with the ego input ``u_t``: SUMO's ``(a_o1, a_o2)`` [m/s^2]."""
        if self._pending is not None and self._pending[0] == t:
            return self._pending[1]
        if self._conn is None:
            raise RuntimeError("driver 'sumo': call reset() before act()")
        conn = self._conn
        o = np.asarray(o, float)
        x = np.asarray(x, float)
        self._place("leader", o[0], o[1])
        self._place("ego", x[0], x[1])
        self._place("follower", o[2], o[3])
        v_ego = float(x[1] + self._dt * float(np.atleast_1d(u)[0]))
        conn.vehicle.setSpeed("ego", max(0.0, v_ego))
        self._red_light(o)
        conn.simulationStep()
        v_new = np.array([conn.vehicle.getSpeed("leader"), conn.vehicle.getSpeed("follower")], float)
        v_old = np.maximum(0.0, np.array([o[1], o[3]], float))
        a = (v_new - v_old) / self._dt
        self._pending = (t, a)
        self.last_sumo_acceleration = a
        return a

    def act(self, t: int, o: np.ndarray, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        self._check_time(t)
        if self.options.project:
            return super().act(t, o, x, u)
        return self.sumo_accelerations(t, o, x, u).copy()

    def _choose(
        self, W: AdmissibleSet, shrink: float, t: int, o: np.ndarray, x: np.ndarray, u: np.ndarray
    ) -> np.ndarray | None:
        return closest_viable(W, self.sumo_accelerations(t, o, x, u), shrink)
