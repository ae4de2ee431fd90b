"""``dfmpc calibrate``: fit the prediction sets to observed human drivers and report the trade-off.

The guarantees of the DFMPC hold while the humans keep ``v(t) in V`` and ``o(t) in O(t)``.  This
command fits those sets to what a driver (typically ``sumo:...``) actually does:

1. **Observe.**  Run ``--episodes`` episodes of the driver with an ego controller (``--controller``,
   default ``nominal-mpc``: fast and not robust, so it does not shape the data towards the sets it
   assumes) and record every step's inputs ``v_t`` and states ``o_t`` (``observations.csv``).
2. **Fit.**  For each quantile ``q`` of ``--quantiles``, keep the row normals of the platoon's sets
   and move their offsets so that a share ``q`` of the observed steps lies inside *every* row
   at once: each offset is the empirical ``1 - (1 - q) / R`` quantile of that row's values (a union
   bound), where ``R`` counts the values a step contributes (11: the two rows of ``V`` and the two speed
   rows hold one bound for both humans and count twice; 7 before 2026-12-17, which covered down to
   ``1 - 2 (1 - q)`` of the steps), and the coverage reached on the least-covered row is reported.  The fitted rows
   are those of ``V`` (``platoon.human_accel``, both humans) and the driving rows of ``O(t)``
   (``platoon.driving``: speeds, the gap, the TTC row through the same gap, the speed difference),
   fitted on the steps ``t <= N - 1`` in which they apply, and always keeping the scenario's
   initial state ``o(0)`` inside.  ``q = 1`` is the observed hull of the rows.  The target region
   (``t >= N``) is the red light's design (Assumption 3 with ``X_f``): it is kept as it is and its
   failures stay visible, unless ``--fit-target`` widens its rows too (leader position and speeds,
   follower position and speeds, fitted on the steps ``t >= N``, never tighter than the design;
   ``dfmpc check`` then says whether Assumption 3 still holds).  Each fit is written as a scenario YAML.
3. **Trade-off.**  For every fitted scenario: ``dfmpc check`` (the paper's assumptions), DFMPC
   feasibility at ``k = 0``, and ``--eval-episodes`` episodes of ``dfmpc`` and ``random+shield``
   on held-out seeds with the same driver: the share of steps where the assumption fails, the
   realized violation rate, fallbacks, and the mean stage cost (``tradeoff.{csv,md,png}``).

The clairvoyant bound of ``dfmpc evaluate`` needs a planned future, which reactive drivers such as
SUMO's do not have: the cost is reported as the mean stage cost.
"""

from __future__ import annotations

import csv
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ..controllers.base import brake_input
from ..core.config import load_yaml, options_with
from ..core.errors import ValidationError
from ..core.files import write_atomic
from .provenance import source_commit

#: the ``--driver`` that observes highway-env's highway-v0 instead of a dfmpc/Platoon-v0 driver
HIGHWAY = "highway-env"
#: the target region's rows that ``--fit-target`` widens
TARGET_ROWS = (
    "leader_position_min",
    "leader_speed_max",
    "leader_speed_min",
    "follower_position_max",
    "follower_speed_max",
    "follower_speed_min",
)


def _row_values(
    data: dict[str, np.ndarray], tau: float, ttc_factor: float, target: bool = False
) -> dict[str, np.ndarray]:
    """Per calibrated row, the observed values ``s`` such that the row reads ``s <= offset``; with
    ``target``, also the rows of the target region (on the steps ``t >= target_time``)."""
    a, o = data["v"], data["o"]  # (n, 2) accelerations of both humans, (n, 4) states
    od = o[data["driving"]]
    gap = od[:, 0] - od[:, 2]
    rows = {
        "accel_max": a.ravel(),  # a <= hi
        "accel_min": -a.ravel(),  # -a <= -lo
        "speed_max": od[:, [1, 3]].ravel(),
        "speed_min": -od[:, [1, 3]].ravel(),
        "gap": -gap,  # -(p1 - p2) <= -gap
        "ttc_gap": -(gap + ttc_factor * tau * (od[:, 1] - od[:, 3])),
        "speed_difference": np.abs(od[:, 1] - od[:, 3]),
    }
    if target:
        ot = o[data["target"]]
        rows.update(
            {
                "leader_position_min": -ot[:, 0],  # -p1 <= -min
                "leader_speed_max": ot[:, 1],
                "leader_speed_min": -ot[:, 1],
                "follower_position_max": ot[:, 2],
                "follower_speed_max": ot[:, 3],
                "follower_speed_min": -ot[:, 3],
            }
        )
    return rows


#: Values per step of the rows that hold one bound for both humans (``_row_values`` pools them).
PER_STEP = {"accel_max": 2, "accel_min": 2, "speed_max": 2, "speed_min": 2}


def fit_rows(
    values: dict[str, np.ndarray],
    q: float,
    keep: dict[str, np.ndarray] | None = None,
    per_step: dict[str, int] | None = None,
) -> dict[str, float]:
    """Offsets so that a share >= ``q`` of the steps lies inside all rows (union bound over every
    value a step contributes: a row with ``per_step[name]`` values per step, one per human, counts
    that many times); the values in ``keep`` (the scenario's initial state) stay inside whatever ``q``."""
    if not (0.0 < q <= 1.0):
        raise ValidationError("--quantiles", "numbers in (0, 1]", q)
    per_row = 1.0 - (1.0 - q) / sum((per_step or {}).get(name, 1) for name in values)
    out = {}
    for name, s in values.items():
        if s.size == 0:
            raise ValidationError("observations", f"steps for the row {name!r}", "none")
        out[name] = float(np.quantile(s, per_row, method="higher")) if q < 1.0 else float(np.max(s))
        if keep is not None and name in keep and keep[name].size:
            out[name] = max(out[name], float(np.max(keep[name])))
    return out


def scenario_mapping(base: dict[str, Any], offsets: dict[str, float], q: float, source: str) -> dict[str, Any]:
    """The base scenario's YAML mapping with the fitted ``human_accel`` and ``driving`` rows."""
    out = json.loads(json.dumps(base))
    plat = out["platoon"]
    drive = plat["driving"]
    plat["human_accel"] = [round(-offsets["accel_min"], 6), round(offsets["accel_max"], 6)]
    drive["speed"] = [round(-offsets["speed_min"], 6), round(offsets["speed_max"], 6)]
    # one gap serves both rows (p1 - p2 >= gap and the TTC row): the smaller fit
    drive["gap"] = round(min(-offsets["gap"], -offsets["ttc_gap"]), 6)
    drive["max_speed_difference"] = round(offsets["speed_difference"], 6)
    fitted = "V and the driving rows of O(t)"
    if "follower_position_max" in offsets:
        plat["target"] = {
            "leader_position_min": round(-offsets["leader_position_min"], 6),
            "leader_speed": [round(-offsets["leader_speed_min"], 6), round(offsets["leader_speed_max"], 6)],
            "follower_position_max": round(offsets["follower_position_max"], 6),
            "follower_speed": [round(-offsets["follower_speed_min"], 6), round(offsets["follower_speed_max"], 6)],
        }
        fitted = "V and the driving and target rows of O(t)"
    out["name"] = f"{base.get('name', 'scenario')}-calibrated-q{q:g}"
    out["description"] = (
        f"{base.get('name', 'scenario')} with {fitted} fitted to {source} "
        f"so that a share {q:g} of the observed steps lies inside (dfmpc calibrate)."
    )
    return out


def observe(
    driver: str, controller: str, episodes: int, seed: int, scenario: str, progress: bool, random_start: bool = False
) -> dict[str, Any]:
    """Run the driver with the ego controller; every step's ``(t, o_t, v_t)``; ``random_start``
    draws each episode's initial state (a deterministic driver otherwise repeats one episode).
    ``driver="highway-env"`` observes highway-env's ``highway-v0`` through the shield's adapter
    (:func:`dfmpc.experiments.highway.observe`; the controller may also be ``idm``)."""
    if driver == HIGHWAY:
        from .highway import observe as observe_highway

        return observe_highway(controller, episodes, seed, scenario, progress)
    return _observe_platoon(driver, controller, episodes, seed, scenario, progress, random_start)


def _observe_platoon(
    driver: str, controller: str, episodes: int, seed: int, scenario: str, progress: bool, random_start: bool
) -> dict[str, Any]:
    """:func:`observe` on ``dfmpc/Platoon-v0`` with the named driver."""
    import gymnasium as gym

    from ..controllers.factory import make_controller
    from ..envs.registry import parse_driver_spec

    name, options = parse_driver_spec(driver, "--driver")
    env = gym.make(
        "dfmpc/Platoon-v0",
        scenario=scenario,
        driver=name,
        driver_options=options,
        randomize_initial_state=random_start,
    )
    base: Any = env.unwrapped
    sc = base.scenario
    ctrl = make_controller(controller, sc) if controller not in ("random", "brake") else None

    def other(x: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        if controller == "random":
            return rng.uniform(-1, 1, 1).astype(np.float32)
        return base.physical_to_action(brake_input(sc, x), exact=True)  # brake to standstill and hold

    from .observe import observe_loop

    return observe_loop(env, base, ctrl, other, episodes, seed, progress)


def _write_observations(path: Path, data: dict[str, Any]) -> None:
    def write(tmp: Path) -> None:
        with open(tmp, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["episode", "t", "p_o1", "v_o1", "p_o2", "v_o2", "a_o1", "a_o2"])
            for e, t, o, v in zip(data["episode"], data["t"], data["o"], data["v"]):
                w.writerow([int(e), int(t), *[f"{z:.6g}" for z in o], *[f"{z:.6g}" for z in v]])

    write_atomic(path, write)


@dataclass(frozen=True)
class CalibrateOptions:
    """How a calibration runs (``dfmpc calibrate``'s options but the driver, ``--out`` and the quantiles).

    ``eval_steps`` shortens the evaluation episodes (default: the scenario's length); ``fit_target``
    widens the target region's rows to the observations too (``dfmpc check`` then decides whether the
    widened region still meets Assumption 3 with ``X_f``); ``random_start`` draws the initial state of
    every observed and evaluated episode (``dfmpc evaluate --random-start``): without it a
    deterministic driver gives one trajectory, however many episodes.
    """

    episodes: int = 20
    eval_episodes: int = 5
    controller: str = "nominal-mpc"
    seed: int = 0
    scenario: str = "paper"
    progress: bool = True
    eval_steps: int | None = None
    fit_target: bool = False
    random_start: bool = False

    def __post_init__(self) -> None:
        if isinstance(self.episodes, bool) or not isinstance(self.episodes, int) or self.episodes < 1:
            raise ValidationError("--episodes", "an integer >= 1", self.episodes)
        if isinstance(self.eval_episodes, bool) or not isinstance(self.eval_episodes, int) or self.eval_episodes < 0:
            raise ValidationError("--eval-episodes", "an integer >= 0", self.eval_episodes)


def calibrate(
    driver: str,
    out: Path,
    quantiles: list[float],
    options: CalibrateOptions | None = None,
    **fields: Any,
) -> list[dict[str, Any]]:
    """Observe, fit, check and evaluate (module docstring); returns the trade-off rows.  ``options``
    (or :class:`CalibrateOptions` fields as keywords) say how."""
    from ..core.scenario import load_scenario

    opts = options_with(CalibrateOptions, options, fields)
    if not load_scenario(opts.scenario).is_platoon:
        raise ValidationError("scenario", "a platoon scenario (its sets have named rows to fit)", opts.scenario)
    base_map = _base_mapping(opts.scenario)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    data = observe(driver, opts.controller, opts.episodes, opts.seed, opts.scenario, opts.progress, opts.random_start)
    _write_observations(out / "observations.csv", data)
    plat = base_map["platoon"]
    tau, ttc = float(plat.get("tau", 1.5)), float(plat["driving"].get("ttc_factor", 2.5))
    values = _row_values(data, tau, ttc, target=opts.fit_target)
    if opts.fit_target and not np.any(data["target"]):
        raise ValidationError("--fit-target", "observed steps at or after the target time", "none")
    fits = _fits(base_map, data, values, quantiles, driver, out, opts)
    rows = [_assess(label, offsets, path, values, driver, out, opts) for label, offsets, path in fits]
    write_tradeoff(out, rows)
    meta = {
        "driver": driver,
        "controller": opts.controller,
        "episodes": opts.episodes,
        "observed_steps": int(data["t"].size),
        "driving_steps": int(np.count_nonzero(data["driving"])),
        "eval_episodes": opts.eval_episodes,
        "eval_steps": opts.eval_steps,
        "quantiles": quantiles,
        "seed": opts.seed,
        "scenario": opts.scenario,
        "fit_target": opts.fit_target,
        "random_start": opts.random_start,
        "commit": source_commit(),
        "wall_seconds": time.time() - t0,
    }
    write_atomic(out / "calibration.json", json.dumps({"meta": meta, "rows": rows}, indent=2, default=float))
    return rows


def _base_offsets(plat: dict[str, Any], fit_target: bool) -> dict[str, float]:
    """The rows' offsets of the scenario as it is (the ``base`` row of the trade-off)."""
    offsets = {
        "accel_max": plat["human_accel"][1],
        "accel_min": -plat["human_accel"][0],
        "speed_max": plat["driving"]["speed"][1],
        "speed_min": -plat["driving"]["speed"][0],
        "gap": -plat["driving"]["gap"],
        "ttc_gap": -plat["driving"]["gap"],
        "speed_difference": plat["driving"]["max_speed_difference"],
    }
    if fit_target:
        tg = plat["target"]
        offsets.update(
            {
                "leader_position_min": -tg["leader_position_min"],
                "leader_speed_max": tg["leader_speed"][1],
                "leader_speed_min": -tg["leader_speed"][0],
                "follower_position_max": tg["follower_position_max"],
                "follower_speed_max": tg["follower_speed"][1],
                "follower_speed_min": -tg["follower_speed"][0],
            }
        )
    return offsets


def _fits(
    base_map: dict[str, Any],
    data: dict[str, np.ndarray],
    values: dict[str, np.ndarray],
    quantiles: list[float],
    driver: str,
    out: Path,
    opts: CalibrateOptions,
) -> list[tuple[str, dict[str, float], Path]]:
    """``(label, offsets, scenario file)``: the base scenario, then one fitted scenario per quantile
    (written to ``out/scenarios/``)."""
    plat = base_map["platoon"]
    tau, ttc = float(plat.get("tau", 1.5)), float(plat["driving"].get("ttc_factor", 2.5))
    # the fitted O(0) must contain the scenario's own initial state (else W_0 is empty)
    start = {"o": data["o0"][None, :], "v": np.zeros((0, 2)), "driving": np.array([True])}
    keep = {k: v for k, v in _row_values(start, tau, ttc).items() if not k.startswith("accel")}
    base_offsets = _base_offsets(plat, opts.fit_target)
    fits: list[tuple[str, dict[str, float], Path]] = [("base", base_offsets, Path(str(opts.scenario)))]
    (out / "scenarios").mkdir(exist_ok=True)
    for q in quantiles:
        offsets = fit_rows(values, q, keep, PER_STEP)
        for name in TARGET_ROWS if opts.fit_target else ():
            # the target rows are only widened: fitted both ways they can collapse (SUMO's leader
            # keeps its 12 m/s after the light: leader_speed fitted to [11.99993, 12], no interior)
            offsets[name] = max(offsets[name], float(base_offsets[name]))
        path = out / "scenarios" / f"calibrated-q{q:g}.yaml"
        write_atomic(path, yaml.safe_dump(scenario_mapping(base_map, offsets, q, driver), sort_keys=False))
        fits.append((f"{q:g}", offsets, path))
    return fits


def _assess(
    label: str,
    offsets: dict[str, float],
    path: Path,
    values: dict[str, np.ndarray],
    driver: str,
    out: Path,
    opts: CalibrateOptions,
) -> dict[str, Any]:
    """One trade-off row: the observations a fit covers, its assumption check and k = 0 solve, and
    (``eval_episodes``) the DFMPC's and the shield's rates on held-out episodes."""
    from ..controllers.dfmpc import DFMPC
    from ..core.checks import check_assumptions
    from ..core.scenario import load_scenario
    from .evaluate import evaluate

    row: dict[str, Any] = {
        "quantile": label,
        "scenario": str(path),
        "observed_steps_inside": _least_row_coverage(values, offsets),
    }
    row.update({f"fit_{k}": v for k, v in offsets.items()})
    scenario = str(path) if label != "base" else opts.scenario
    try:
        sc = load_scenario(scenario)
        row["check_passes"] = bool(check_assumptions(sc).holds)
        row["dfmpc_feasible_k0"] = bool(DFMPC(sc).solve(sc.x0, sc.o0, 0).feasible)
    except Exception as exc:  # noqa: BLE001 - a fitted set may not even build: report why
        row.update(check_passes=False, dfmpc_feasible_k0=False, note=f"{type(exc).__name__}: {exc}")
        return row
    if not (opts.eval_episodes and row["dfmpc_feasible_k0"]):
        return row
    if driver == HIGHWAY:
        row["note"] = "evaluated on highway-v0 by dfmpc highway --scenario FILE"
        return row
    try:
        res = evaluate(
            ["dfmpc", "random+shield"],
            [driver],
            opts.eval_episodes,
            opts.seed + 7919,  # held out: not the observation seeds
            out / "evaluation" / f"q{label}",
            scenario=scenario,
            progress=opts.progress,
            steps=opts.eval_steps,
            random_start=opts.random_start,
        )
    except ValidationError as exc:  # e.g. no random start fits a tight fitted O(0): say so, go on
        row["note"] = f"not evaluated: {exc}"
        return row
    for r in res:
        tag = "dfmpc" if r["controller"] == "dfmpc" else "shield"
        row[f"{tag}_assumption_failure_rate"] = r["assumption_failure_rate"]
        row[f"{tag}_violation_rate"] = r["violation_rate_steps"]
        row[f"{tag}_fallback_rate"] = r["fallback_rate"]
        row[f"{tag}_mean_stage_cost"] = r["mean_stage_cost"]
    return row


def _least_row_coverage(values: dict[str, np.ndarray], offsets: dict[str, float]) -> float:
    """Share of observations inside the least-covered row (each row over the steps it applies to)."""
    return float(min(np.mean(s <= offsets[k] + 1e-12) for k, s in values.items()))


def _base_mapping(scenario: str) -> dict[str, Any]:
    from importlib import resources

    path = Path(scenario)
    if path.is_file():
        return load_yaml(path)
    return load_yaml(Path(str(resources.files("dfmpc.configs").joinpath("scenarios", f"{scenario}.yaml"))))


TRADEOFF_COLUMNS = (
    ("quantile", "fitted quantile"),
    ("observed_steps_inside", "observed inside (least-covered row)"),
    ("fit_accel_min", "V: -a_min"),
    ("fit_accel_max", "V: a_max"),
    ("fit_gap", "-gap"),
    ("check_passes", "dfmpc check"),
    ("dfmpc_feasible_k0", "DFMPC feasible at k=0"),
    ("dfmpc_assumption_failure_rate", "assumption failures (DFMPC)"),
    ("dfmpc_violation_rate", "violations (DFMPC)"),
    ("dfmpc_fallback_rate", "fallbacks (DFMPC)"),
    ("dfmpc_mean_stage_cost", "stage cost (DFMPC)"),
    ("shield_assumption_failure_rate", "assumption failures (shield)"),
    ("shield_violation_rate", "violations (shield)"),
)


def _fmt(v: Any) -> str:
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return "n/a" if math.isnan(v) else f"{v:.4g}"
    return "n/a" if v is None else str(v)


def write_tradeoff(out: Path, rows: list[dict[str, Any]]) -> None:
    keys = sorted({k for r in rows for k in r})

    def write_csv(tmp: Path) -> None:
        with open(tmp, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=keys)
            w.writeheader()
            for r in rows:
                w.writerow(r)

    write_atomic(out / "tradeoff.csv", write_csv)
    lines = ["| " + " | ".join(h for _, h in TRADEOFF_COLUMNS) + " |", "|" + "---|" * len(TRADEOFF_COLUMNS)]
    for r in rows:
        lines.append("| " + " | ".join(_fmt(r.get(k)) for k, _ in TRADEOFF_COLUMNS) + " |")
    write_atomic(out / "tradeoff.md", "\n".join(lines) + "\n")
    _plot(out, rows)


def _plot(out: Path, rows: list[dict[str, Any]]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    labels = [r["quantile"] for r in rows]
    xs = np.arange(len(rows))
    for key, name, style in (
        ("dfmpc_assumption_failure_rate", "assumption failures (DFMPC)", "o-"),
        ("dfmpc_violation_rate", "violations (DFMPC)", "s-"),
        ("shield_violation_rate", "violations (shield, random policy)", "^--"),
    ):
        ys = [float(r.get(key, float("nan"))) for r in rows]
        ax.plot(xs, ys, style, label=name)
    bad = [i for i, r in enumerate(rows) if not r.get("dfmpc_feasible_k0", False)]
    for i in bad:
        ax.axvspan(i - 0.5, i + 0.5, color="0.9", zorder=0)
    if bad:
        ax.text(float(np.mean(bad)), 0.5, "DFMPC infeasible at k = 0", ha="center", fontsize=8, color="0.3")
    ax.set_xticks(xs, labels)
    ax.set_xlabel("sets fitted to the observed quantile (base = the scenario's own sets)")
    ax.set_ylabel("share of steps")
    ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    for ext in ("png", "pdf"):

        def save(tmp: Path, ext: str = ext) -> None:
            fig.savefig(tmp, dpi=130, format=ext)

        write_atomic(out / f"tradeoff.{ext}", save)
    plt.close(fig)


def parse_quantiles(text: str) -> list[float]:
    """``--quantiles``: comma-separated numbers in (0, 1]."""
    try:
        quantiles = [float(q) for q in str(text).split(",") if q.strip()]
    except ValueError:
        raise ValidationError("--quantiles", "comma-separated numbers in (0, 1]", text) from None
    for q in quantiles:
        if not (0.0 < q <= 1.0):
            raise ValidationError("--quantiles", "numbers in (0, 1]", q)
    return quantiles


def calibrate_command(driver: str, out: str | Path, overwrite: bool, quantiles: str, options: CalibrateOptions) -> int:
    """``dfmpc calibrate``: the inputs checked before ``out`` is created, then :func:`calibrate`;
    prints the trade-off table."""
    from ..core.files import out_dir

    fitted = parse_quantiles(quantiles)
    rows = calibrate(driver, out_dir(out, overwrite=overwrite), fitted, options)
    print((Path(out) / "tradeoff.md").read_text())
    return 0 if rows else 1
