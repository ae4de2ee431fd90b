"""Soak run: many episodes of a random policy behind the DFMPC shield (and/or the DFMPC itself).

``dfmpc soak --episodes 10000 --jobs 2 --out DIR`` spreads the episodes round-robin over the
controllers (the shield in each mode of ``--shield-mode``, and/or the DFMPC) and the drivers
(``uniform, idm, adversarial, vertex`` by default), optionally from random initial states, and
records, in ``DIR/soak.json``: violations (the goal is 0), fallbacks (and how many were logged),
solver failures, the candidate-feasible rate, the largest worst row of a checked candidate and the
wall time.  ``--fault-rate`` injects seeded solver failures.
"""

from __future__ import annotations

import json
import logging
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..core.config import options_with
from ..core.logs import MessageLog
from .provenance import source_commit

DRIVERS = ("uniform", "idm", "adversarial", "vertex")
#: Every driver that keeps the standing assumption (the shield's guarantee applies to all of them).
IN_SET_DRIVERS = ("uniform", "idm", "adversarial", "vertex", "paper-A", "paper-B")
#: Log messages of the controllers' fallbacks (one per fallback).
FALLBACK_MESSAGES = (
    "applying the shifted candidate",
    "applying the certified",
    "emergency input",
    "minimal-risk input",
)


def _is_fallback(message: str) -> bool:
    return any(m in message for m in FALLBACK_MESSAGES)


_CACHE: dict[tuple, Any] = {}


def _episode(task: tuple[str, str, int, float, int | None, bool, str]) -> dict[str, Any]:
    """One episode; returns its totals.  Workers keep their environments between tasks.

    ``mode`` is ``"dfmpc"`` or ``"shield:<certified|exact>"``."""
    import gymnasium as gym

    from ..agents.shield import DFMPCShield
    from ..controllers.dfmpc import DFMPCController
    from .backends import single_threaded_blas

    single_threaded_blas()  # the records must not depend on the BLAS thread count of the process
    mode, driver, seed, fault_rate, steps, random_start, scenario_name = task
    t_start = time.perf_counter()
    key = (mode, driver, fault_rate, steps, random_start, scenario_name)
    if key not in _CACHE:
        kwargs: dict[str, Any] = {"driver": driver, "scenario": scenario_name}
        if steps is not None:
            kwargs["episode_steps"] = steps
        if random_start:
            kwargs["randomize_initial_state"] = True
        base = gym.make("dfmpc/Platoon-v0", **kwargs)
        handler = MessageLog(logging.INFO, keep=_is_fallback)
        logging.getLogger("dfmpc.controllers").addHandler(handler)
        logging.getLogger("dfmpc.controllers").setLevel(logging.INFO)
        if mode.startswith("shield"):
            shield_mode = mode.partition(":")[2] or "certified"
            env: Any = DFMPCShield(base, mode=shield_mode, fault_rate=fault_rate, fault_seed=seed)  # type: ignore[arg-type]
            ctrl = None
        else:
            env = base
            scenario = base.unwrapped.scenario  # type: ignore[attr-defined]
            ctrl = DFMPCController(scenario, fault_rate=fault_rate, fault_seed=seed)
        loop = ctrl if ctrl is not None else env.controller
        loop.replayable = False  # the soak keeps its own episode state (below)
        # one fixed warm-up episode without faults, and its solver state kept: every episode starts
        # from it, so that its record does not depend on the episodes before it in this worker
        rate, loop.dfmpc.faults.rate = loop.dfmpc.faults.rate, 0.0
        _run(env, ctrl, WARMUP_SEED, _counts())
        loop.dfmpc.faults.rate = rate
        _CACHE[key] = (env, ctrl, handler, loop.warm_state())
    env, ctrl, handler, warm = _CACHE[key]
    logged_before = len(handler.lines)
    loop = ctrl if ctrl is not None else env.controller
    loop.reset()
    loop.set_warm_state(warm)
    loop.dfmpc.faults.rng = np.random.default_rng(seed)
    loop.dfmpc.faults.calls = 0
    out: dict[str, Any] = {"mode": mode, "driver": driver, "seed": seed, "random_start": random_start, **_counts()}
    _run(env, ctrl, seed, out)
    out["logged_fallbacks"] = len(handler.lines) - logged_before
    out["seconds"] = time.perf_counter() - t_start
    return out


@dataclass(frozen=True)
class SoakOptions:
    """What a soak runs (``dfmpc soak``'s options but ``--out`` and ``--resume``).

    ``controller`` is ``"shield"`` (a random policy behind the shield, once per mode of
    ``shield_modes``), ``"dfmpc"`` or ``"both"``; ``random_start`` draws every episode's initial
    state; episode ``i`` uses the seed ``1000003 * seed + i``; ``scenario`` is a built-in name or a
    YAML path (any platoon or lane).
    """

    episodes: int = 10_000
    drivers: tuple[str, ...] = DRIVERS
    fault_rate: float = 0.0
    seed: int = 0
    jobs: int = 1
    controller: str = "shield"
    shield_modes: tuple[str, ...] = ("certified",)
    random_start: bool = False
    #: episode length (default: the scenario's)
    steps: int | None = None
    scenario: str = "paper"

    def __post_init__(self) -> None:
        from ..core.errors import ValidationError

        if self.controller not in ("shield", "dfmpc", "both"):
            raise ValidationError("--controller", "one of ['shield', 'dfmpc', 'both']", self.controller)
        bad = [m for m in self.shield_modes if m not in ("certified", "exact")]
        if bad or not self.shield_modes:
            raise ValidationError("--shield-mode", "modes among ['certified', 'exact']", list(self.shield_modes))
        object.__setattr__(self, "drivers", tuple(self.drivers or DRIVERS))
        object.__setattr__(self, "shield_modes", tuple(self.shield_modes))

    @property
    def modes(self) -> list[str]:
        """The controllers, round-robin: ``shield:<mode>`` for each shield mode and/or ``dfmpc``."""
        shields = [f"shield:{m}" for m in self.shield_modes]
        return {"shield": shields, "dfmpc": ["dfmpc"], "both": [*shields, "dfmpc"]}[self.controller]

    def tasks(self) -> list[tuple[str, str, int, float, int | None, bool, str]]:
        """Episode ``i``: the ``i``-th controller and driver round-robin, and its seed."""
        modes, drivers = self.modes, self.drivers
        return [
            (
                modes[i % len(modes)],
                drivers[(i // len(modes)) % len(drivers)],
                self.seed * 1_000_003 + i,
                self.fault_rate,
                self.steps,
                self.random_start,
                self.scenario,
            )
            for i in range(self.episodes)
        ]


def soak(
    options: SoakOptions | None = None,
    out: Path | None = None,
    resume: bool = False,
    progress: bool = True,
    **fields: Any,
) -> dict[str, Any]:
    """Run the soak of ``options`` (or of :class:`SoakOptions` built from ``fields``).

    With ``out``, every finished episode is appended to ``out/episodes.jsonl`` and the summary is
    written to ``out/soak.json``; ``resume=True`` skips the episodes already in ``episodes.jsonl``.
    ``invocations`` lists every call that wrote to ``out`` (start time, wall time, episodes, jobs),
    carried over from the previous ``soak.json`` on resume; ``wall_time_s`` is their sum.  Resumed
    episodes from a run that left no invocation record (an older ``soak.json``, or a run killed
    before writing it) are counted in ``unrecorded_episodes``, their per-worker seconds in
    ``unrecorded_episode_seconds``.
    """
    opts = options_with(SoakOptions, options, fields)
    tasks = opts.tasks()
    t0 = time.perf_counter()
    started = time.strftime("%Y-%m-%dT%H:%M:%S%z")
    records, invocations = _previous(out, resume)
    resumed = len(records)
    done = {(r["mode"], r["driver"], r["seed"]) for r in records}
    tasks = [t for t in tasks if (t[0], t[1], t[2]) not in done]
    recorded = sum(int(inv.get("episodes", 0)) for inv in invocations)
    unrecorded = records[: max(0, len(records) - recorded)]
    _run_tasks(tasks, opts.jobs, out, records, progress)
    invocations.append(
        {
            "started": started,
            "wall_time_s": time.perf_counter() - t0,
            "episodes": len(records) - resumed,
            "jobs": opts.jobs,
            "commit": source_commit(),
        }
    )
    summary = _summary(opts, records, invocations, resumed, unrecorded)
    if out is not None:
        from ..core.files import write_atomic

        write_atomic(out / "soak.json", json.dumps(summary, indent=2, default=float))
    return summary


def _summary(
    opts: SoakOptions,
    records: list[dict[str, Any]],
    invocations: list[dict[str, Any]],
    resumed: int,
    unrecorded: list[dict[str, Any]],
) -> dict[str, Any]:
    """What ``soak.json`` holds: the totals of ``records`` (all of them, by controller and by driver),
    the options, every invocation and its commit, the wall time and the resumed/unrecorded episodes."""
    commits = sorted({str(inv["commit"]) for inv in invocations if "commit" in inv})
    return {
        # the code of the last invocation; `commits` lists every invocation's (resumes may mix them)
        "commit": invocations[-1]["commit"],
        "commits": commits,
        "scenario": opts.scenario,
        **_totals(records),
        "fault_rate": opts.fault_rate,
        "drivers": list(opts.drivers),
        "modes": opts.modes,
        "random_start": opts.random_start,
        "by_mode": {m: _totals([r for r in records if r["mode"] == m], paths=True) for m in opts.modes},
        "jobs": opts.jobs,
        "wall_time_s": sum(float(inv["wall_time_s"]) for inv in invocations),
        "resumed_episodes": resumed,
        "invocations": invocations,
        "unrecorded_episodes": len(unrecorded),
        "unrecorded_episode_seconds": sum(float(r.get("seconds", 0.0)) for r in unrecorded),
        "by_driver": {d: _totals([r for r in records if r["driver"] == d], short=True) for d in opts.drivers},
    }


def _previous(out: Path | None, resume: bool) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """The episodes and invocations already in ``out`` (on ``resume``; a torn last line dropped), and
    ``out/episodes.jsonl`` made ready to append to."""
    if out is None:
        return [], []
    from ..core.files import write_atomic
    from .evaluate import read_records

    out.mkdir(parents=True, exist_ok=True)
    log_path = out / "episodes.jsonl"
    if not resume:
        if log_path.exists():
            log_path.unlink()
        return [], []
    records = [r for r in read_records(log_path) if "seed" in r]
    try:
        invocations = list(json.loads((out / "soak.json").read_text()).get("invocations", []))
    except (OSError, ValueError):
        invocations = []
    write_atomic(log_path, "".join(json.dumps(r, default=float) + "\n" for r in records))
    return records, invocations


def _run_tasks(tasks: list[Any], jobs: int, out: Path | None, records: list[dict[str, Any]], progress: bool) -> None:
    """Run ``tasks`` on ``jobs`` processes; each finished episode is appended to ``records`` and to
    ``out/episodes.jsonl`` (one line, flushed and synced: an interrupted soak keeps its episodes)."""
    from .backends import progress_bar

    log = open(out / "episodes.jsonl", "a") if out is not None else None
    bar = progress_bar(len(tasks), "soak", "ep", progress)
    try:
        for rec in _episodes(tasks, jobs):
            records.append(rec)
            if log is not None:
                log.write(json.dumps(rec, default=float) + "\n")
                log.flush()
                os.fsync(log.fileno())
            bar.update(1)
    finally:
        bar.close()
        if log is not None:
            log.close()


def _episodes(tasks: list[Any], jobs: int) -> Any:
    if jobs == 1:
        yield from map(_episode, tasks)
        return
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    from .backends import end_with_parent

    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    with ProcessPoolExecutor(
        max_workers=jobs, mp_context=mp.get_context("spawn"), initializer=end_with_parent, initargs=(os.getpid(),)
    ) as pool:
        yield from pool.map(_episode, tasks, chunksize=8)


def _totals(records: list[dict[str, Any]], paths: bool = False, short: bool = False) -> dict[str, Any]:
    """The sums of a set of episode records (all of them, one mode's, or one driver's: ``short``)."""
    total = {
        "episodes": len(records),
        "violations": sum(r["violations"] for r in records),
        "fallbacks": sum(r["fallbacks"] for r in records),
    }
    if short:
        return total
    checked = sum(r["candidate_checked"] for r in records)
    feasible = sum(r["candidate_feasible"] for r in records)
    worst = [r["max_candidate_violation"] for r in records if r.get("max_candidate_violation") is not None]
    total.update(
        steps=sum(r["steps"] for r in records),
        logged_fallbacks=sum(r["logged_fallbacks"] for r in records),
        solver_failures=sum(r["solver_failures"] for r in records),
        candidate_infeasible_steps=checked - feasible,
        max_candidate_violation=max(worst, default=None),
    )
    if paths:
        total["paths"] = _sum_paths(r.get("paths", {}) for r in records)
        return total
    total.update(
        episodes_with_violation=sum(r["violations"] > 0 for r in records),
        max_violation=max((r["max_violation"] for r in records), default=0.0),
        candidate_feasible_rate=feasible / checked if checked else float("nan"),
        candidate_infeasible_episodes=[
            (r["mode"], r["driver"], r["seed"]) for r in records if r["candidate_checked"] != r["candidate_feasible"]
        ][:50],
        violating_episodes=[(r["mode"], r["driver"], r["seed"]) for r in records if r["violations"]][:50],
    )
    return total


def _sum_paths(items: Any) -> dict[str, int]:
    out: dict[str, int] = {}
    for paths in items:
        for k, v in paths.items():
            out[k] = out.get(k, 0) + int(v)
    return out


def _counts() -> dict[str, Any]:
    return {
        "steps": 0,
        "violations": 0,
        "max_violation": 0.0,
        "fallbacks": 0,
        "solver_failures": 0,
        "candidate_checked": 0,
        "candidate_feasible": 0,
        "max_candidate_violation": None,  # the largest worst row of a checked candidate (None: none)
        "paths": {},  # the shield's answers by info["shield"]["path"]
    }


#: Seed of the warm-up episode of each worker and (controller, driver) before its soak episodes.
WARMUP_SEED = 0x5EED


def _run(env: Any, ctrl: Any, seed: int, out: dict[str, Any]) -> None:
    """One episode of a random policy behind the shield (``ctrl is None``) or of the DFMPC; adds
    its counts (:class:`~dfmpc.envs.statistics.SafetyTally`) to ``out``."""
    from ..envs.statistics import answer_of

    env.reset(seed=seed)
    rng = np.random.default_rng(seed + 1)
    base = env.unwrapped
    done = False
    while not done:
        res = None
        if ctrl is None:
            action = rng.uniform(-1.0, 1.0, size=base.scenario.m)
        else:
            x, o, k = base.state
            res = ctrl.act(x, o, k)
            action = base.physical_to_action(res.u, exact=True)
        _, _, term, trunc, info = env.step(action)
        if res is None:  # the shield added its answer to the environment's tally
            path = info["shield"]["path"]
            out["paths"][path] = out["paths"].get(path, 0) + 1
        else:
            base.tally.add_answer(answer_of(res))
        done = term or trunc
    tally = base.tally  # the environment's: its steps, and what answered them
    out["steps"] += tally.steps
    out["violations"] += tally.violations
    out["max_violation"] = max(out["max_violation"], tally.max_violation)
    out["fallbacks"] += tally.fallbacks
    out["solver_failures"] += tally.solver_failures
    out["recovered"] = out.get("recovered", 0) + tally.recovered
    out["candidate_checked"] += tally.candidate_checked
    out["candidate_feasible"] += tally.candidate_feasible
    if tally.max_candidate_violation is not None:
        prev = out["max_candidate_violation"]
        out["max_candidate_violation"] = (
            tally.max_candidate_violation if prev is None else max(prev, tally.max_candidate_violation)
        )
