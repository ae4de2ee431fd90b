"""``dfmpc evaluate``: constraint-violation rates across controllers and human drivers.

Each (controller, driver, episode) is one task.  Episode ``i`` of driver ``d`` uses the same seed
for every controller, so rows are paired.  Every episode starts from a fresh solver state, so
the numbers do not depend on how episodes are spread over workers (``--jobs``, ``--backend ray``).

Controllers: ``dfmpc``, ``open-loop-rmpc``, ``nominal-mpc``, ``clairvoyant``, ``multistage``,
``random``, ``brake``, ``ppo:PATH`` / ``sac:PATH`` / ``td3:PATH`` (saved SB3 models), ``dfmpc`` and
``open-loop-rmpc`` with settings (``dfmpc:recovery=none``), and any of them with ``+shield``
(wrapped in :class:`~dfmpc.agents.shield.DFMPCShield`; ``+shield:mode=exact`` for the exact
projection, the certified mode by default).  Specs are parsed once (:mod:`dfmpc.agents.specs`) and
the workers receive them as :class:`EpisodeTask`.  The clairvoyant MPC needs the true future, which
only planned drivers have; with reactive drivers (``idm``, ``adversarial``) its rows are empty and
marked ``not applicable``.

Outputs (all written atomically): ``results.csv``, ``results.json``, ``results.md``,
``episodes.jsonl`` (raw per-episode records; ``--resume`` skips the ones already there),
``failure_rates.png``, ``costs.png``, ``solve_times.png``.

The records name a learned agent given by a relative path (``ppo:runs/ppo/model.zip``, relative to
the working directory) by its path relative to the output folder (``ppo:../runs/ppo/model.zip`` for
``--out evaluation``): the records then name the same file wherever the folders are moved or cloned
together (:func:`record_name`, read back by :func:`resolve_controller`).  An absolute path is the
user's own input and is kept as given.
"""

from __future__ import annotations

import csv
import io
import json
import logging
import math
import os
import time
import zlib
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ..agents.specs import LEARNED, SIMPLE, ControllerSpec, build_controller, env_action, parse_controller, shield_env
from ..controllers.base import NO_SOLVE, Controller
from ..controllers.factory import CONTROLLERS
from ..core.config import options_with
from ..core.errors import ValidationError
from ..core.files import write_atomic
from ..core.logs import MessageLog
from ..envs.registry import DriverSpec
from ..envs.statistics import answer_of
from .backends import Workers, run_tasks

_log = logging.getLogger("dfmpc.evaluate")

MPC_NAMES = CONTROLLERS
#: The records' counting rules (``tally`` in a record): 2 is :class:`~dfmpc.envs.statistics.SafetyTally`,
#: where ``infeasible`` counts the solves that ended neither optimal nor recovered; records without the
#: field count a recovered solve as infeasible too (docs/records.md).
TALLY_VERSION = 2
SIMPLE_NAMES = SIMPLE

RESULT_FIELDS = [
    "controller",
    "driver",
    "episodes",
    "steps",
    "violation_rate_steps",
    "violation_rate_steps_ci_low",
    "violation_rate_steps_ci_high",
    "violation_rate_steps_episode_ci_low",
    "violation_rate_steps_episode_ci_high",
    "failure_rate_episodes",
    "failure_rate_episodes_ci_low",
    "failure_rate_episodes_ci_high",
    "mean_max_violation",
    "assumption_failure_rate",
    "mean_max_assumption_violation",
    "infeasible_rate",
    "recovered_rate",
    "infeasible_definition",
    "fallback_rate",
    "intervention_rate",
    "mean_correction",
    "mean_stage_cost",
    "mean_return",
    "cost_ratio_to_clairvoyant",
    "solve_time_p50_ms",
    "solve_time_p95_ms",
    "candidate_feasible_rate",
    "identical_episodes",
    "note",
]


class _captured_logs:
    """Collect the ``dfmpc`` loggers' warnings of a block instead of printing them."""

    def __enter__(self) -> list[str]:
        self.logger = logging.getLogger("dfmpc")
        self.handler = MessageLog(logging.WARNING)
        self.propagate = self.logger.propagate
        self.logger.addHandler(self.handler)
        self.logger.propagate = False
        return self.handler.lines

    def __exit__(self, *exc: Any) -> None:
        self.logger.removeHandler(self.handler)
        self.logger.propagate = self.propagate


# ----------------------------------------------------------------------------- statistics
def wilson_interval(successes: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """Wilson score interval for a binomial proportion (95 % by default); (nan, nan) for n = 0."""
    if n <= 0:
        return float("nan"), float("nan")
    if not (0 <= successes <= n):
        raise ValidationError("successes", f"an integer in [0, {n}]", successes)
    p = successes / n
    denom = 1.0 + z * z / n
    center = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    lo = 0.0 if successes == 0 else max(0.0, center - half)  # exact ends (no round-off) at 0 and n
    hi = 1.0 if successes == n else min(1.0, center + half)
    return lo, hi


def episode_bootstrap_interval(
    counts: list[int], steps: list[int], level: float = 0.95, resamples: int = 2000, seed: int = 0
) -> tuple[float, float]:
    """Percentile bootstrap interval of ``sum(counts) / sum(steps)`` over episodes (resampled with
    replacement, a fixed seed): the steps of one episode are correlated, so a rate of steps has a
    wider interval than the Wilson interval that treats them as independent.  (nan, nan) for none."""
    c = np.asarray(counts, float)
    n = np.asarray(steps, float)
    if c.size == 0 or n.sum() <= 0:
        return float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, c.size, size=(resamples, c.size))
    ratios = c[idx].sum(axis=1) / np.maximum(n[idx].sum(axis=1), 1.0)
    alpha = (1.0 - level) / 2.0
    return float(np.quantile(ratios, alpha)), float(np.quantile(ratios, 1.0 - alpha))


#: ``infeasible_definition`` of a result row (see :data:`TALLY_VERSION`).
INFEASIBLE_DEFINITIONS = {2: "not optimal or recovered", 1: "not optimal (recovered counted)"}


# ----------------------------------------------------------------------------- specs
#: Options of ``+shield`` and their values.
def episode_seed(seed: int, driver: str, episode: int) -> int:
    """Seed of episode ``episode`` of ``driver``: the same for every controller (paired rows)."""
    return int((seed * 1_000_003 + zlib.crc32(driver.encode()) * 7919 + episode) % (2**31 - 1))


# ----------------------------------------------------------------------------- one episode
class EpisodeRunner:
    """Runs evaluate's episodes: builds and caches the environments and controllers of one worker
    process, warms the solvers once per cell, and returns one record per episode (:meth:`run`).
    Public for the benchmarks that time episodes one by one (``benchmarks/bench_episodes.py``)."""

    def __init__(self, scenario: str, steps: int | None, random_start: bool = False) -> None:
        from .backends import single_threaded_blas

        single_threaded_blas()  # the records must not depend on the BLAS thread count of the process
        self.scenario_name = scenario
        self.steps = steps
        self.random_start = random_start
        self._cache: dict[tuple[str, str], Any] = {}

    def _env(self, spec: ControllerSpec, driver: DriverSpec) -> Any:
        import gymnasium as gym

        kwargs: dict[str, Any] = {"scenario": self.scenario_name, "driver": driver.name}
        if driver.options:
            kwargs["driver_options"] = driver.kwargs
        if self.steps is not None:
            kwargs["episode_steps"] = self.steps
        if self.random_start:
            kwargs["randomize_initial_state"] = True
        return shield_env(spec, gym.make("dfmpc/Platoon-v0", **kwargs))

    def get(self, spec: ControllerSpec | str, driver: DriverSpec | str) -> tuple[Any, Controller, list[Any]]:
        """The environment, controller and warm solver state of a cell (built once per worker)."""
        spec, driver = parse_controller(spec), DriverSpec.parse(driver, "--drivers")
        key = (spec.text, str(driver))
        if key not in self._cache:
            env = self._env(spec, driver)
            ctrl = build_controller(spec, env)
            warm: list[Any] = []
            for loop in _solvers(ctrl, env):
                # the evaluation keeps its own episode state (below), the same in every worker
                loop.replayable = False
            if _solvers(ctrl, env):
                # warm the solver caches with one fixed episode and keep that state: every episode
                # then starts from it (warm, and the same in every worker)
                self._episode(spec, env, ctrl, WARMUP_SEED, None)
                warm = [loop.warm_state() for loop in _solvers(ctrl, env)]
            self._cache[key] = (env, ctrl, warm)
        return self._cache[key]

    def run(self, spec: ControllerSpec | str, driver: DriverSpec | str, episode: int, seed: int) -> dict[str, Any]:
        """One episode's record.  The package's log lines of the episode (solver fallbacks, the humans
        leaving the sets) are not printed here: they travel in ``record["_log"]`` to the process that
        shows the progress bar, which prints them with the episode's controller, driver and number."""
        spec, driver = parse_controller(spec), DriverSpec.parse(driver, "--drivers")
        env, ctrl, warm = self.get(spec, driver)
        record: dict[str, Any] = {"controller": spec.text, "driver": str(driver), "episode": episode, "seed": seed}
        with _captured_logs() as lines:
            record.update(self._episode(spec, env, ctrl, seed, warm))
        record["_log"] = lines
        return record

    def _episode(
        self, spec: ControllerSpec, env: Any, ctrl: Controller, seed: int, warm: list[Any] | None
    ) -> dict[str, Any]:
        base = env.unwrapped
        record: dict[str, Any] = {}
        obs, _ = env.reset(seed=seed)
        if spec.base == "clairvoyant" and base.future_inputs(0) is None:
            record.update(applicable=False)
            return record
        _fresh(ctrl, env, warm, seed + POLICY_SEED_OFFSET)
        done = False
        while not done:
            x, o, k = base.state
            res = ctrl.act(x, o, k)
            obs, reward, terminated, truncated, info = env.step(env_action(res, env))
            if "shield" not in info and res.status != NO_SOLVE:  # a shield adds its own answer
                base.tally.add_answer(answer_of(res))
            done = terminated or truncated
        tally = base.tally  # the environment's: its steps, and what answered them
        if spec.shield:
            record["shield_mode"] = spec.shield_mode
            if spec.shield_filter != "dfmpc" or spec.shield_action != "project":
                record.update(shield_filter=spec.shield_filter, shield_action=spec.shield_action)
        record.update(
            applicable=True,
            tally=TALLY_VERSION,
            steps=tally.steps,
            violations=tally.violations,
            max_violation=tally.max_violation,
            assumption_failures=tally.assumption_failures,
            max_assumption_violation=tally.max_assumption_violation,
            infeasible=tally.solver_failures,
            recovered=tally.recovered,
            fallbacks=tally.fallbacks,
            interventions=tally.interventions,
            correction=tally.correction,
            stage_cost=tally.stage_cost,
            ret=tally.ret,
            solve_times=tally.solve_times,
            candidate_checked=tally.candidate_checked,
            candidate_feasible=tally.candidate_feasible,
            max_candidate_violation=tally.max_candidate_violation,
        )
        return record


def _solvers(ctrl: Any, env: Any) -> list[Any]:
    """The closed loops behind a controller and a shield that carry state across episodes
    (working sets, certificates, exact-input caches: :meth:`RecedingHorizon.warm_state`)."""
    return [obj for obj in (ctrl, getattr(env, "controller", None)) if hasattr(obj, "warm_state")]


def _fresh(ctrl: Controller, env: Any, warm: list[Any] | None, seed: int | None = None) -> None:
    """Put every solver in the same state before each episode, so that an episode's records do
    not depend on which episodes ran before it in this worker (``--jobs``/Ray determinism);
    ``seed`` seeds what the controller draws at random."""
    ctrl.reset(seed)
    shield = getattr(env, "controller", None)
    if shield is not None:
        shield.reset()
    for loop, state in zip(_solvers(ctrl, env), warm or []):
        loop.set_warm_state(state)


#: Seed of the warm-up episode each worker runs once per (controller, driver) before evaluating.
WARMUP_SEED = 0x5EED
#: A policy that draws (``random``) is seeded with the episode's seed plus this, so that its draws
#: are not the environment's.
POLICY_SEED_OFFSET = 17


@dataclass(frozen=True)
class EpisodeTask:
    """One episode of an evaluation, as a worker receives it (specs, not text)."""

    controller: ControllerSpec
    driver: DriverSpec
    episode: int
    seed: int
    scenario: str
    steps: int | None
    random_start: bool


_RUNNER: EpisodeRunner | None = None


def _worker(task: EpisodeTask) -> dict[str, Any]:
    global _RUNNER
    import torch

    torch.set_num_threads(1)
    if (
        _RUNNER is None
        or _RUNNER.scenario_name != task.scenario
        or _RUNNER.steps != task.steps
        or _RUNNER.random_start != task.random_start
    ):
        _RUNNER = EpisodeRunner(task.scenario, task.steps, task.random_start)
    return _RUNNER.run(task.controller, task.driver, task.episode, task.seed)


# ----------------------------------------------------------------------------- aggregation
def aggregate(records: list[dict[str, Any]], controllers: list[str], drivers: list[str]) -> list[dict[str, Any]]:
    """One result row per controller and driver (in that order) over their applicable episodes; the
    stage costs are compared with the clairvoyant MPC's on the same episodes where it ran."""
    by_key: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for r in records:
        by_key.setdefault((r["controller"], r["driver"]), []).append(r)
    clair = {
        (r["driver"], r["episode"]): r for r in records if r["controller"] == "clairvoyant" and r.get("applicable")
    }
    rows = []
    for c in controllers:
        for d in drivers:
            eps = sorted([r for r in by_key.get((c, d), []) if r.get("applicable", True)], key=lambda r: r["episode"])
            paired = [
                (r["stage_cost"], clair[(d, r["episode"])]["stage_cost"]) for r in eps if (d, r["episode"]) in clair
            ]
            rows.append(_result_row(c, d, eps, paired))
    return rows


def _result_row(
    controller: str, driver: str, eps: list[dict[str, Any]], paired: list[tuple[float, float]]
) -> dict[str, Any]:
    """The result row of one controller on one driver from its episodes ``eps`` (``paired``: their
    stage costs next to the clairvoyant MPC's), with a note when there are none or all are alike."""
    n_ep = len(eps)
    row: dict[str, Any] = {
        "controller": controller,
        "driver": driver,
        "episodes": n_ep,
        "identical_episodes": False,
        "note": "",
    }
    if n_ep == 0:
        row.update({k: float("nan") for k in RESULT_FIELDS if k not in row})
        row["steps"] = 0
        row["note"] = "not applicable (no planned future)" if controller == "clairvoyant" else "no episodes"
        return row
    row.update({**_safety_rates(eps), **_solver_rates(eps), **_costs(eps, paired), **_solve_times(eps)})
    if n_ep >= 2 and len({_outcome(r) for r in eps}) == 1:
        row["identical_episodes"] = True
        row["note"] = (
            f"all {n_ep} episodes identical: one sample, not {n_ep} (a deterministic driver and "
            "controller from the fixed start; --random-start draws each episode's start)"
        )
    return row


def _safety_rates(eps: list[dict[str, Any]]) -> dict[str, Any]:
    """Violating steps and failing episodes (with their intervals) and the humans' assumption failures."""
    steps = sum(r["steps"] for r in eps)
    viol_steps = sum(r["violations"] for r in eps)
    failed = sum(r["violations"] > 0 for r in eps)
    lo, hi = wilson_interval(viol_steps, steps)
    flo, fhi = wilson_interval(failed, len(eps))
    blo, bhi = episode_bootstrap_interval([r["violations"] for r in eps], [r["steps"] for r in eps])
    return {
        "steps": steps,
        "violation_rate_steps": viol_steps / steps,
        "violation_rate_steps_ci_low": lo,
        "violation_rate_steps_ci_high": hi,
        "violation_rate_steps_episode_ci_low": blo,
        "violation_rate_steps_episode_ci_high": bhi,
        "failure_rate_episodes": failed / len(eps),
        "failure_rate_episodes_ci_low": flo,
        "failure_rate_episodes_ci_high": fhi,
        "mean_max_violation": float(np.mean([r["max_violation"] for r in eps])),
        # older records (before assumption monitoring) count as 0
        "assumption_failure_rate": sum(r.get("assumption_failures", 0) for r in eps) / steps,
        "mean_max_assumption_violation": float(np.mean([r.get("max_assumption_violation", 0.0) for r in eps])),
    }


def _solver_rates(eps: list[dict[str, Any]]) -> dict[str, Any]:
    """Per step: the infeasible and recovered solves (by the records' counting rules), the fallbacks,
    the shield's interventions and its mean correction."""
    steps = sum(r["steps"] for r in eps)
    versions = {int(r.get("tally", 1)) for r in eps}
    return {
        "infeasible_rate": sum(r["infeasible"] for r in eps) / steps,
        "recovered_rate": sum(r["recovered"] for r in eps) / steps if versions == {2} else float("nan"),
        "infeasible_definition": INFEASIBLE_DEFINITIONS[versions.pop()] if len(versions) == 1 else "mixed",
        "fallback_rate": sum(r["fallbacks"] for r in eps) / steps,
        "intervention_rate": sum(r["interventions"] for r in eps) / steps,
        "mean_correction": sum(r["correction"] for r in eps) / steps,
    }


def _costs(eps: list[dict[str, Any]], paired: list[tuple[float, float]]) -> dict[str, Any]:
    """Mean stage cost and return per episode; the summed stage cost over the clairvoyant MPC's."""
    return {
        "mean_stage_cost": float(np.mean([r["stage_cost"] for r in eps])),
        "mean_return": float(np.mean([r["ret"] for r in eps])),
        "cost_ratio_to_clairvoyant": (sum(a for a, _ in paired) / sum(b for _, b in paired))
        if paired
        else float("nan"),
    }


def _solve_times(eps: list[dict[str, Any]]) -> dict[str, Any]:
    """Solve-time percentiles over every step, and how often the shifted candidate was feasible where
    it was checked."""
    times = np.concatenate([np.asarray(r["solve_times"], float) for r in eps]) if eps else np.zeros(0)
    checked = sum(r["candidate_checked"] for r in eps)
    return {
        "solve_time_p50_ms": float(np.percentile(times, 50) * 1e3) if times.size else float("nan"),
        "solve_time_p95_ms": float(np.percentile(times, 95) * 1e3) if times.size else float("nan"),
        "candidate_feasible_rate": (sum(r["candidate_feasible"] for r in eps) / checked) if checked else float("nan"),
    }


def _outcome(record: dict[str, Any]) -> tuple[Any, ...]:
    """What distinguishes one episode's result from another's (for the repeated-episode note)."""
    keys = ("steps", "violations", "max_violation", "stage_cost", "assumption_failures", "interventions", "fallbacks")
    return tuple(record.get(k) for k in keys)


# ----------------------------------------------------------------------------- files
def read_records(path: Path) -> list[dict[str, Any]]:
    """Records of ``episodes.jsonl`` (or of a committed ``episodes.jsonl.gz``); a torn last line
    (interrupted write) is ignored."""
    out: list[dict[str, Any]] = []
    if not path.exists():
        return out
    if path.suffix == ".gz":
        import gzip

        text = gzip.decompress(path.read_bytes()).decode()
    else:
        text = path.read_text()
    for line in text.splitlines():
        line = line.strip()
        if not line:
            continue
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return out


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        if math.isnan(v):
            return "n/a"
        return f"{v:.4g}"
    return str(v)


#: The columns of the table ``dfmpc evaluate`` prints (results.md has them all).
SHORT_COLUMNS = (
    "controller",
    "driver",
    "episodes",
    "violation_rate_steps",
    "failure_rate_episodes",
    "fallback_rate",
    "intervention_rate",
    "mean_stage_cost",
    "solve_time_p50_ms",
)


def results_markdown(rows: list[dict[str, Any]], short: bool = False) -> str:
    """The result rows as a Markdown table with its notes; ``short``: the columns of
    :data:`SHORT_COLUMNS`, without the notes (the command prints those as warnings)."""
    cols = [
        ("controller", "controller"),
        ("driver", "driver"),
        ("episodes", "episodes"),
        ("steps", "steps"),
        ("violation_rate_steps", "violation rate (steps) [95% CI]"),
        ("failure_rate_episodes", "failure rate (episodes) [95% CI]"),
        ("mean_max_violation", "mean max violation [m]"),
        ("assumption_failure_rate", "assumption failures (steps)"),
        ("infeasible_rate", "infeasible"),
        ("fallback_rate", "fallback"),
        ("intervention_rate", "intervention"),
        ("mean_return", "mean return"),
        ("mean_stage_cost", "mean stage cost"),
        ("cost_ratio_to_clairvoyant", "stage cost / clairvoyant"),
        ("solve_time_p50_ms", "solve p50 [ms]"),
        ("solve_time_p95_ms", "solve p95 [ms]"),
        ("candidate_feasible_rate", "candidate feasible"),
    ]
    if short:
        cols = [(key, head) for key, head in cols if key in SHORT_COLUMNS]
    lines = ["| " + " | ".join(h for _, h in cols) + " |", "|" + "---|" * len(cols)]
    for r in rows:
        cells = []
        for key, _ in cols:
            if key in ("violation_rate_steps", "failure_rate_episodes"):
                v = r[key]
                cells.append(
                    "n/a"
                    if isinstance(v, float) and math.isnan(v)
                    else f"{v:.4f} [{r[key + '_ci_low']:.4f}, {r[key + '_ci_high']:.4f}]"
                )
            else:
                cells.append(_fmt(r[key]))
        lines.append("| " + " | ".join(cells) + " |")
    notes = [f"- {r['controller']} on {r['driver']}: {r['note']}" for r in rows if r.get("note")]
    if notes and not short:
        lines += ["", "Notes:", *notes]
    return "\n".join(lines) + "\n"


def write_results(out: Path, rows: list[dict[str, Any]], records: list[dict[str, Any]]) -> None:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=RESULT_FIELDS)
    w.writeheader()
    for r in rows:
        w.writerow({k: r.get(k, "") for k in RESULT_FIELDS})
    write_atomic(out / "results.csv", buf.getvalue())
    write_atomic(out / "results.json", json.dumps(rows, indent=2, default=float))
    write_atomic(out / "results.md", results_markdown(rows))
    plot_results(out, rows, records)


def plot_results(out: Path, rows: list[dict[str, Any]], records: list[dict[str, Any]]) -> None:
    """``failure_rates.png`` (failing episodes per controller and driver), ``costs.png`` (stage cost per
    episode) and ``solve_times.png`` (solve time per step) in ``out``."""
    import matplotlib

    matplotlib.use("Agg")
    controllers = list(dict.fromkeys(r["controller"] for r in rows))
    drivers = list(dict.fromkeys(r["driver"] for r in rows))
    _plot_failure_rates(out / "failure_rates.png", rows, controllers, drivers)
    _plot_costs(out / "costs.png", records, controllers, drivers)
    _plot_solve_times(out / "solve_times.png", records, controllers)


def _plot_failure_rates(path: Path, rows: list[dict[str, Any]], controllers: list[str], drivers: list[str]) -> None:
    import matplotlib.pyplot as plt

    colors = plt.get_cmap("tab10")
    fig, ax = plt.subplots(figsize=(max(6, 1.1 * len(controllers) * len(drivers) / 2), 3.8))
    width = 0.8 / max(1, len(drivers))
    for j, d in enumerate(drivers):
        xs, ys, lo, hi = [], [], [], []
        for i, c in enumerate(controllers):
            r = next(r for r in rows if r["controller"] == c and r["driver"] == d)
            if r["episodes"] == 0:
                continue
            xs.append(i + (j - (len(drivers) - 1) / 2) * width)
            ys.append(r["failure_rate_episodes"])
            lo.append(r["failure_rate_episodes"] - r["failure_rate_episodes_ci_low"])
            hi.append(r["failure_rate_episodes_ci_high"] - r["failure_rate_episodes"])
        ax.bar(xs, ys, width=width, yerr=[lo, hi], capsize=2, color=colors(j), label=d)
    ax.set_xticks(range(len(controllers)))
    ax.set_xticklabels([_label(c) for c in controllers], rotation=30, ha="right", fontsize=8)
    ax.set_ylabel("failing episodes\n(95 % Wilson CI)")
    ax.set_ylim(0, 1.05)
    ax.legend(title="driver", fontsize=7)
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)


def _plot_costs(path: Path, records: list[dict[str, Any]], controllers: list[str], drivers: list[str]) -> None:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(max(6, 0.9 * len(controllers)), 3.6))
    data = [
        [r["stage_cost"] for r in records if r["controller"] == c and r.get("applicable", True) and "stage_cost" in r]
        for c in controllers
    ]
    ax.boxplot([d if d else [np.nan] for d in data], showfliers=False)
    ax.set_xticks(range(1, len(controllers) + 1))
    ax.set_xticklabels([_label(c) for c in controllers], rotation=30, ha="right", fontsize=8)
    ax.set_ylabel("closed-loop stage cost  sum l(x_k, u_k)")
    ax.set_yscale("log")
    ax.set_title(f"per episode, all drivers pooled ({', '.join(drivers)})", fontsize=9)
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)


def _plot_solve_times(path: Path, records: list[dict[str, Any]], controllers: list[str]) -> None:
    import matplotlib.pyplot as plt

    colors = plt.get_cmap("tab10")
    fig, ax = plt.subplots(figsize=(6, 3.6))
    for i, c in enumerate(controllers):
        t = np.concatenate(
            [np.asarray(r.get("solve_times", []), float) for r in records if r["controller"] == c] or [np.zeros(0)]
        )
        if t.size:
            ax.hist(
                t * 1e3, bins=np.logspace(-1, 4, 60).tolist(), histtype="step", color=colors(i % 10), label=_label(c)
            )
    ax.set_xscale("log")
    ax.set_xlabel("solve time per step [ms]")
    ax.set_ylabel("steps")
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7)
    else:  # no controller of this evaluation solves anything (random, brake, agents without the shield)
        ax.text(0.5, 0.5, "no solver ran", transform=ax.transAxes, ha="center", va="center")
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)


def _label(controller: str) -> str:
    """A short plot label: ``ppo:runs/ppo_shield/model.zip+shield`` -> ``ppo:ppo_shield+shield``."""
    head, sep, rest = controller.partition(":")
    if not sep or head not in LEARNED:
        return controller
    path, plus, shield = rest.partition("+")
    p = Path(path)
    name = p.parent.name if p.stem == "model" and p.parent.name else p.stem
    return f"{head}:{name}{plus}{shield}"


def _save(fig: Any, path: Path) -> None:
    write_atomic(path, lambda tmp: fig.savefig(tmp, dpi=130, bbox_inches="tight"))


# ----------------------------------------------------------------------------- driver
@dataclass(frozen=True)
class EvaluateOptions:
    """How an evaluation runs: ``dfmpc evaluate``'s options but the controllers, the drivers and
    ``--out``.  ``random_start`` draws every episode's initial state from the environment's initial
    range (from the episode's seed) instead of the scenario's fixed one: without it a deterministic
    driver (SUMO's Krauss with ``sigma`` 0, IDM) repeats one episode."""

    episodes: int = 10
    seed: int = 0
    scenario: str = "paper"
    #: episode length (default: the scenario's)
    steps: int | None = None
    random_start: bool = False
    jobs: int = 1
    backend: str = "process"
    ray_address: str | None = None
    #: keep the episodes already in ``out`` (the settings must be the same)
    resume: bool = False
    progress: bool = True
    #: do not print the episodes' log lines
    quiet: bool = False
    #: the folder the relative model paths of ``ALGO:PATH`` controllers start from (default: the working
    #: directory); the records name them relative to ``out`` whatever this is
    relative_to: str | None = None

    def settings(self) -> dict[str, Any]:
        """What a resumed evaluation must share with the one it continues (``run.json``)."""
        return {
            "seed": self.seed,
            "scenario": str(self.scenario),
            "scenario_sha256": scenario_sha256(self.scenario),
            "steps": self.steps,
            "random_start": self.random_start,
        }


def evaluate(
    controllers: Sequence[str | ControllerSpec],
    drivers: Sequence[str | DriverSpec],
    episodes: int,
    seed: int,
    out: Path,
    options: EvaluateOptions | None = None,
    **fields: Any,
) -> list[dict[str, Any]]:
    """Evaluate every controller on every driver for ``episodes`` paired episodes; returns the result
    rows (also written to ``out``).  ``options`` (or :class:`EvaluateOptions` fields as keywords)
    say how."""
    opts = options_with(EvaluateOptions, options, {**fields, "episodes": episodes, "seed": seed})
    specs = [resolve_controller(record_name(c, out, opts.relative_to), out) for c in controllers]
    driver_specs = [DriverSpec.parse(d, "--drivers") for d in drivers]
    check_inputs(opts.episodes, opts.jobs, opts.scenario)
    records = _start(out, opts, specs)
    done = {(r["controller"], r["driver"], r["episode"]) for r in records}
    tasks = [
        EpisodeTask(s, d, i, episode_seed(opts.seed, str(d), i), opts.scenario, opts.steps, opts.random_start)
        for s in specs
        for d in driver_specs
        for i in range(opts.episodes)
        if (s.text, str(d), i) not in done
    ]
    records += _collect(tasks, opts, out / "episodes.jsonl")
    return _finish(out, specs, [str(d) for d in driver_specs], opts, records)


def _start(out: Path, opts: EvaluateOptions, specs: Sequence[ControllerSpec] = ()) -> list[dict[str, Any]]:
    """``run.json`` (unfinished) and ``episodes.jsonl`` ready to append to; the records already there
    on ``resume`` (with the same settings; a torn last line dropped; an agent that older records name
    by another path to the same model file renamed as ``specs`` name it, see :func:`_renamed`)."""
    out.mkdir(parents=True, exist_ok=True)
    settings = opts.settings()
    if opts.resume:
        _check_same_settings(out / "run.json", settings)
    write_atomic(out / "run.json", json.dumps({**settings, "finished": None}, indent=2))
    log_path = out / "episodes.jsonl"
    if not opts.resume:
        if log_path.exists():
            log_path.unlink()
        return []
    records = _renamed(read_records(log_path), specs, out)
    write_atomic(log_path, "".join(json.dumps(r, default=float) + "\n" for r in records))
    return records


def _learned_parts(text: str) -> tuple[str, str, str] | None:
    """``(algo, path, shield suffix)`` of a learned agent's spec ``ALGO:PATH[+shield...]`` (split as
    :func:`~dfmpc.agents.specs.parse_controller` does), ``None`` for the other specs."""
    core, sep, tail = text.strip().rpartition("+shield")
    if not sep:
        core, tail = text.strip(), ""
    base, colon, path = core.partition(":")
    if base not in LEARNED or not colon or not path:
        return None
    return base, path, sep + tail


def record_name(controller: str | ControllerSpec, out: str | Path, relative_to: str | Path | None = None) -> str:
    """The name the records of an evaluation in ``out`` give ``controller``: a learned agent's relative
    model path, read from ``relative_to`` (default: the working directory), restated relative to
    ``out``; an absolute path (the user's own input) and the other specs as given."""
    text = controller.text if isinstance(controller, ControllerSpec) else str(controller)
    parts = _learned_parts(text)
    if parts is None or Path(parts[1]).is_absolute():
        return text.strip()
    algo, path, tail = parts
    # abspath normalizes too: "evaluation/../runs" is "runs" even before "evaluation" exists
    model = os.path.abspath(os.path.join(os.fspath(relative_to) if relative_to is not None else os.getcwd(), path))
    try:
        rel = os.path.relpath(model, os.path.abspath(out))
    except ValueError:  # another drive than ``out`` (Windows): no relative path exists
        return f"{algo}:{model}{tail}"
    return f"{algo}:{Path(rel).as_posix()}{tail}"


def resolve_controller(name: str, folder: str | Path) -> ControllerSpec:
    """The spec of a controller as the records in ``folder`` name it (:func:`record_name`): a relative
    model path is read from ``folder``; ``text`` stays the name, ``path`` is the model file's absolute
    path (the workers load it whatever their working directory)."""
    parts = _learned_parts(name)
    if parts is None:
        return parse_controller(name)
    algo, path, tail = parts
    # normalized: ``folder`` need not exist yet (``../runs/...`` of an evaluation folder not yet made)
    spec = parse_controller(f"{algo}:{os.path.normpath(os.path.join(os.path.abspath(folder), path))}{tail}")
    return replace(spec, text=name.strip(), path=os.path.abspath(spec.path) if spec.path else None)


def _model_key(text: str, folder: str | Path) -> tuple[str, str] | None:
    """The model file (absolute, normalized) and shield suffix a learned spec names, its relative path
    read from ``folder``; ``None`` for the other specs."""
    parts = _learned_parts(text)
    if parts is None:
        return None
    _, path, tail = parts
    model = os.path.abspath(os.path.join(os.fspath(folder), path))
    if os.path.isdir(model):
        model = os.path.join(model, "model.zip")
    return os.path.normcase(os.path.normpath(model)), tail


def _renamed(records: list[dict[str, Any]], specs: Sequence[ControllerSpec], out: Path) -> list[dict[str, Any]]:
    """``records`` with the agents that ``specs`` name otherwise renamed as ``specs`` name them.  Records
    written before the names were relative to ``out`` hold the path as given (relative to the working
    directory, or absolute: an experiment's): the same model file and shield is the same agent, so its
    evaluated episodes are kept on ``--resume`` instead of run again."""
    names = {s.text for s in specs}
    keys = {k: s.text for s in specs if s.learned and (k := _model_key(s.text, out)) is not None}
    if not keys:
        return records
    renamed = []
    for r in records:
        name = r.get("controller", "")
        if name not in names:
            key = _model_key(name, os.getcwd())  # an older record: relative to where it was run, or absolute
            if key in keys:
                r = {**r, "controller": keys[key]}
        renamed.append(r)
    return renamed


def _collect(tasks: list[EpisodeTask], opts: EvaluateOptions, log_path: Path) -> list[dict[str, Any]]:
    """Run the tasks; every record is appended to ``log_path`` as it arrives (flushed and synced), its
    log lines printed through the progress bar with the episode they come from."""
    from tqdm.auto import tqdm

    records = []
    with open(log_path, "a") as log:
        workers = Workers(opts.jobs, opts.backend, opts.ray_address)
        for rec in run_tasks(tasks, _worker, workers, desc="episodes", unit="ep", progress=opts.progress):
            for line in rec.pop("_log", []):
                if not opts.quiet:
                    tqdm.write(f"{rec['controller']} | {rec['driver']} | episode {rec['episode']}: {line}")
            log.write(json.dumps(rec, default=float) + "\n")
            log.flush()
            os.fsync(log.fileno())
            records.append(rec)
    return records


def _finish(
    out: Path, specs: list[ControllerSpec], drivers: list[str], opts: EvaluateOptions, records: list[dict[str, Any]]
) -> list[dict[str, Any]]:
    """The result rows of this evaluation's episodes, written with its figures and ``run.json``."""
    keys = {(s.text, d, i) for s in specs for d in drivers for i in range(opts.episodes)}
    records = _dedupe([r for r in records if (r["controller"], r["driver"], r["episode"]) in keys])
    rows = aggregate(records, [s.text for s in specs], drivers)
    for row in rows:
        if row["identical_episodes"]:
            _log.warning("%s on %s: %s", row["controller"], row["driver"], row["note"])
    write_results(out, rows, records)
    from .provenance import source_commit

    run = {
        "commit": source_commit(),
        "finished": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "controllers": [s.text for s in specs],
        "shield_modes": {s.text: s.shield_mode for s in specs if s.shield},
        "drivers": drivers,
        "episodes": opts.episodes,
        **opts.settings(),
    }
    write_atomic(out / "run.json", json.dumps(run, indent=2))
    return rows


def check_inputs(episodes: int, jobs: int, scenario: str) -> None:
    """What an evaluation checks before it writes anything: the counts, and that the DFMPC's OCP has a
    solution from the scenario's initial state (the assumptions can hold while it has none)."""
    from ..controllers.dfmpc import first_step_solve

    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ValidationError("--episodes", "an integer >= 1", episodes)
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise ValidationError("--jobs", "an integer >= 1", jobs)
    first = first_step_solve(scenario)
    if first["status"] in ("infeasible", "empty_admissible_set", "invalid_state"):  # verdicts, not solver trouble
        raise ValidationError(
            "--scenario",
            "a scenario whose OCP has a solution from its initial state at k = 0",
            f"{scenario} (status {first['status']})",
            "see dfmpc check; every episode would run on fallbacks",
        )


def scenario_sha256(scenario: str) -> str:
    """SHA-256 of a scenario's content (its resolved configuration), not of its name or path."""
    import hashlib

    from ..core.scenario import load_scenario

    text = json.dumps(load_scenario(scenario).to_dict(), sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()


def _check_same_settings(path: Path, settings: dict[str, Any]) -> None:
    """A resumed evaluation keeps the settings its episodes were run with (seed, scenario,
    episode length, random start): else the resumed table would mix two evaluations."""
    try:
        saved = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return  # an evaluation from before run.json was written at the start: nothing to compare
    for key, value in settings.items():
        if key in saved and saved[key] != value:
            raise ValidationError(
                f"--resume: {key}",
                f"{saved[key]!r} (the evaluation's in {path})",
                value,
                "a resumed evaluation keeps its settings; evaluate into another --out DIR",
            )


def _dedupe(records: list[dict[str, Any]]) -> list[dict[str, Any]]:
    seen: dict[tuple[str, str, int], dict[str, Any]] = {}
    for r in records:
        seen[(r["controller"], r["driver"], r["episode"])] = r
    return list(seen.values())


def evaluate_command(controllers: str, drivers: str, out: str | Path, overwrite: bool, options: EvaluateOptions) -> int:
    """``dfmpc evaluate``: the comma-separated specs parsed (and validated) once, the inputs checked
    before ``out`` is created, then :func:`evaluate`; prints the table."""
    from ..core.files import out_dir

    specs = [parse_controller(c) for c in controllers.split(",") if c.strip()]
    driver_specs = [DriverSpec.parse(d, "--drivers") for d in drivers.split(",") if d.strip()]
    check_inputs(options.episodes, options.jobs, options.scenario)
    folder = out_dir(out, resume=options.resume, overwrite=overwrite)
    t0 = time.perf_counter()
    rows = evaluate(specs, driver_specs, options.episodes, options.seed, folder, options)
    print(results_markdown(rows, short=True))
    print(f"{len(rows)} rows in {time.perf_counter() - t0:.0f} s -> {folder}/results.{{csv,json,md}} (every column)")
    return 0
