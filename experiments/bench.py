"""``dfmpc bench``: speed of the exact DFMPC step, recorded in ``bench.json``.

Measured in one run, on the same random admissible closed-loop states of the paper scenario:

* ``dfmpc`` - the optimized exact solver (row generation, PIQP), end to end per closed-loop step
  (candidate check, parameter update, solve, certification, unpacking) and per solve;
* ``reference`` - the straightforward exact formulation (every row dualized, cvxpy + PIQP);
* ``casadi`` - the same OCP written the way the paper did it, CasADi + IPOPT (optional extra);
* ``scaling`` - solve time against the horizon N, with the fitted exponent;
* ``shield`` - shielded environment steps per second;
* ``family`` - how the cost grows with the lane's cars and automated cars (:mod:`.bench_family`);
* ``memory`` - peak resident memory of the process.

Benchmarks print and record figures; they never assert them (tests check correctness).
"""

from __future__ import annotations

import dataclasses
import os
import platform
import resource
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from ..controllers import rollout
from ..controllers.base import StepResult
from ..controllers.dfmpc import DFMPC, DFMPCController
from ..core.config import options_with
from ..core.errors import ValidationError
from ..core.files import write_json
from ..core.scenario import Scenario, load_scenario
from ..core.trajectories import episode_set, random_trajectory
from ..ocp.dualized import DualizedOCP
from .provenance import source_commit

PARTS = ("dfmpc", "reference", "casadi", "scaling", "shield", "conservatism", "family", "ppo", "memory")
#: Parts run by ``--include all`` (the PPO run is asked for by name: it trains for minutes).
DEFAULT_PARTS = ("dfmpc", "reference", "casadi", "scaling", "shield", "conservatism", "memory")


def machine() -> dict[str, Any]:
    info = {"python": platform.python_version(), "platform": platform.platform(), "cpus": os.cpu_count()}
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    info["cpu"] = line.split(":", 1)[1].strip()
                    break
    except OSError:  # pragma: no cover
        pass
    try:
        import piqp

        info["piqp"] = getattr(piqp, "__version__", "?")
    except Exception:  # pragma: no cover
        pass
    import cvxpy

    info["cvxpy"] = cvxpy.__version__
    info["commit"] = source_commit()
    return info


def record_command(
    description: str,
    default_out: Path,
    doc: Path,
    block: str,
    measure: Callable[[Any], list[dict[str, Any]]],
    table: Callable[[list[dict[str, Any]], str], str],
    arguments: Callable[[Any], None] | None = None,
) -> None:
    """The command line of a benchmark script that measures a record and prints its table:
    ``measure(args)`` gives the records, written with :func:`machine` and the date to ``--out``;
    ``--from-file`` only remakes the table from it; ``--write-docs`` puts the table into the ``block``
    of ``doc``.  ``arguments(parser)`` adds the script's own options."""
    import argparse
    import json

    from ..core.files import print_or_replace_block

    ap = argparse.ArgumentParser(description=description)
    if arguments is not None:
        arguments(ap)
    ap.add_argument("--out", type=Path, default=default_out)
    ap.add_argument("--write-docs", action="store_true", help=f"replace the {block} block of {doc.name}")
    ap.add_argument("--from-file", action="store_true", help="only remake the table from --out")
    args = ap.parse_args()
    if args.from_file:
        data = json.loads(args.out.read_text())
    else:
        data = {"machine": machine(), "date": time.strftime("%Y-%m-%d"), "records": measure(args)}
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(data, indent=1) + "\n")
    text = table(data["records"], data["machine"]["commit"])
    print(text)
    if args.write_docs:
        print_or_replace_block(text, doc, block)


def percentiles(times: list[float]) -> dict[str, float]:
    a = np.asarray(times) * 1e3
    if a.size == 0:
        return {"p50_ms": float("nan"), "p95_ms": float("nan"), "mean_ms": float("nan"), "n": 0}
    return {
        "p50_ms": float(np.percentile(a, 50)),
        "p95_ms": float(np.percentile(a, 95)),
        "mean_ms": float(a.mean()),
        "max_ms": float(a.max()),
        "n": int(a.size),
    }


def closed_loop(
    scenario: Scenario, ctrl: DFMPCController, episodes: int, steps: int, rng: np.random.Generator
) -> Iterator[tuple[int, int, np.ndarray, np.ndarray, StepResult]]:
    """Yield ``(episode, k, x, o, step)`` along closed loops of ``ctrl`` on random admissible
    environments (the ``uniform`` driver's distribution), each from the scenario's initial state."""
    H = steps + scenario.N
    W = episode_set(scenario, H)
    for ep in range(episodes):
        o_traj = W.states(random_trajectory(scenario, rng, steps=H))
        ctrl.reset()
        for step in rollout.steps(scenario, ctrl, o_traj, steps):
            yield ep, step.k, step.x, step.o, step.result


def closed_loop_states(scenario: Scenario, episodes: int, steps: int, seed: int) -> tuple[list, dict[str, Any]]:
    """Run DFMPC closed loops on random admissible environments; return the visited states and
    the per-step timings of the optimized controller."""
    rng = np.random.default_rng(seed)
    episode_set(scenario, steps + scenario.N)  # cached: built before the controller is timed
    t0 = time.perf_counter()
    ctrl = DFMPCController(scenario)
    compile_time = time.perf_counter() - t0
    states: list[tuple[np.ndarray, np.ndarray, int]] = []
    step_times: list[float] = []
    solve_times: list[float] = []
    first_times: list[float] = []
    lp_calls: list[int] = []
    rounds: list[int] = []
    fallbacks = unsolved = 0
    per_k: dict[int, list[float]] = {}
    for ep, k, x, o, res in closed_loop(scenario, ctrl, episodes, steps, rng):
        states.append((x.copy(), o.copy(), k))
        (first_times if (ep == 0 and k == 0) else step_times).append(res.solve_time)
        per_k.setdefault(k, []).append(res.solve_time)
        solve_times.append(res.solution.solve_time)
        lp_calls.append(res.solution.info.get("lp_calls", 0))
        rounds.append(res.solution.info.get("rounds", 0))
        fallbacks += res.fallback
        unsolved += not res.solution.feasible
    return states, {
        "construct_s": compile_time,
        "first_step_s": first_times[0] if first_times else float("nan"),
        "step": percentiles(step_times),
        "solve": percentiles(solve_times),
        "mean_lp_calls": float(np.mean(lp_calls)),
        "mean_rounds": float(np.mean(rounds)),
        "fallbacks": fallbacks,
        "unsolved_steps": unsolved,
        "steps": len(states),
        "p50_ms_by_k": {k: 1e3 * float(np.median(v)) for k, v in sorted(per_k.items())},
        "mean_ms_all_steps": 1e3 * float(np.mean(first_times + step_times)),
    }


#: Objectives are compared relatively; below this (states at the origin, J ~ 1e-14) absolutely.
OBJECTIVE_FLOOR = 1e-3
#: PIQP settings of the reference solves (passed through cvxpy).
REFERENCE_TOLERANCES: dict[str, Any] = {
    "eps_abs": 1e-11,
    "eps_rel": 1e-12,
    "eps_duality_gap_abs": 1e-11,
    "eps_duality_gap_rel": 1e-12,
}


def bench_reference(scenario: Scenario, states: list, limit: int) -> dict[str, Any]:
    """Straightforward formulation vs the optimized solver on the same states (cold solves)."""
    t0 = time.perf_counter()
    ref = DualizedOCP(scenario, policy="disturbance")
    build = time.perf_counter() - t0
    fast = DFMPC(scenario)
    times_ref, times_fast, rel, absd, iters, verdict_mismatch = [], [], [], [], [], 0
    for x, o, k in states[:limit]:
        # PIQP's default tolerances leave up to ~4e-5 absolute error on objectives of ~0.05 (states near
        # the origin); the reference is solved tightly, and with the defaults only if that fails
        out = ref.solve(x, o, k, **REFERENCE_TOLERANCES)
        if out["status"] not in ("optimal", "infeasible"):
            out = ref.solve(x, o, k)
        fast.ocp.forget()  # cold: no warm start from the closed loop
        sol = fast.solve(x, o, k)
        times_ref.append(out["solve_time"])
        times_fast.append(sol.solve_time)
        iters.append(out.get("iterations") or 0)
        ok_ref = out["status"] in ("optimal", "optimal_inaccurate")
        if ok_ref != sol.feasible:
            verdict_mismatch += 1
        if ok_ref and sol.feasible:
            rel.append(abs(sol.objective - out["objective"]) / max(abs(out["objective"]), OBJECTIVE_FLOOR))
            absd.append(abs(sol.objective - out["objective"]))
    return {
        "build_s": build,
        "first_solve_s": ref.compile_time,
        "solve": percentiles(times_ref),
        "optimized_cold_solve": percentiles(times_fast),
        "iterations_mean": float(np.mean(iters)) if iters else float("nan"),
        "objective_rel_diff_max": float(max(rel)) if rel else float("nan"),
        "objective_abs_diff_max": float(max(absd)) if absd else float("nan"),
        "reference_tolerances": REFERENCE_TOLERANCES,
        "verdict_mismatches": verdict_mismatch,
        "states": min(limit, len(states)),
        "size": ref.size(),
    }


def bench_scaling(horizons: list[int], seed: int, episodes: int = 1, steps: int = 8) -> dict[str, Any]:
    """Closed-loop solve time against the horizon; fit time ~ N^p by least squares in log-log."""
    rows, skipped = [], []
    for N in horizons:
        sc = load_scenario("paper", horizon=N)
        try:
            _, stats = closed_loop_states(sc, episodes, steps, seed)
        except ValidationError as exc:  # e.g. N = 6: the human-driven cars cannot reach the target region O(N)
            skipped.append({"N": N, "reason": str(exc)})
            continue
        rows.append({"N": N, **stats["step"], "unsolved_steps": stats["unsolved_steps"]})
    # fit only horizons whose closed loop solved every step: an infeasible step times a verdict, not a solve
    fit = [r for r in rows if r["unsolved_steps"] == 0]
    Ns = np.array([r["N"] for r in fit], float)
    t = np.array([r["p50_ms"] for r in fit], float)
    slope = float(np.polyfit(np.log(Ns), np.log(t), 1)[0]) if len(fit) >= 2 else float("nan")
    return {"rows": rows, "skipped": skipped, "fitted_horizons": [r["N"] for r in fit], "fitted_exponent": slope}


#: (proposals, random start) of the shield rows; each runs in both modes on the same seeds.
SHIELD_CASES = (("random", True), ("random", False), ("safe", False), ("safe", True))
SHIELD_MODES = ("certified", "exact")


def bench_shield(
    episodes: int,
    seed: int,
    proposals: str = "random",
    randomize: bool = False,
    fast: bool = True,
    mode: str = "certified",
    scenario: Scenario | str = "paper",
) -> dict[str, Any]:
    """Shielded ``dfmpc/Platoon-v0`` steps per second over whole episodes (k = 0 included), on ``scenario``.

    ``proposals="random"`` draws uniform actions; ``"safe"`` proposes the DFMPC's own input (computed
    by a separate controller, whose time is not counted).  ``randomize`` sets the env's
    ``randomize_initial_state``; ``mode`` the shield's mode; ``fast=False`` turns the slices and the
    first-step cache off (every step by the QP).  Also reported: the p50 step time per time index
    ``k`` and how each step was answered (``info["shield"]["path"]``).  The first-step policies are
    computed (or read from the disk cache) before the clock starts.
    """
    import gymnasium as gym

    from ..agents.shield import DFMPCShield

    env = DFMPCShield(
        gym.make("dfmpc/Platoon-v0", scenario=scenario, driver="uniform", randomize_initial_state=randomize),
        mode=mode,  # type: ignore[arg-type]
        slice_filter=fast,
        cache_size=64 if fast else 0,
    )
    env.controller.first_step_policies  # noqa: B018  (computed or loaded before the clock)
    base: Any = env.unwrapped
    # the DFMPC's own input at the shielded state (the stateless solver: the shield's input, not its
    # own, is applied, so a closed-loop controller's candidate would not follow the state)
    mpc = DFMPC(base.scenario) if proposals == "safe" else None
    rng = np.random.default_rng(seed)
    tally = _ShieldSteps()
    for ep in range(episodes):
        env.reset(seed=seed + ep)
        done = False
        while not done:
            x, o, k = base.state
            if mpc is None:
                action = rng.uniform(-1, 1, size=base.scenario.m)
            else:
                action = base.physical_to_action(mpc.solve(x, o, k).u0, exact=True)
            t0 = time.perf_counter()
            _, _, term, trunc, info = env.step(action)
            tally.add(int(k), time.perf_counter() - t0, info)
            done = term or trunc
    env.close()
    head = {"mode": mode, "proposals": proposals, "randomize_initial_state": randomize, "fast_paths": fast}
    return {**head, "episodes": episodes, **tally.record()}


@dataclasses.dataclass
class _ShieldSteps:
    """The timed shielded steps of :func:`bench_shield`: their time per ``k``, how each was answered,
    and the interventions, violations and fallbacks among them."""

    per_k: dict[int, list[float]] = dataclasses.field(default_factory=dict)
    paths: dict[str, int] = dataclasses.field(default_factory=dict)
    elapsed: float = 0.0
    n: int = 0
    interventions: int = 0
    violations: int = 0
    fallbacks: int = 0

    def add(self, k: int, dt: float, info: dict[str, Any]) -> None:
        self.elapsed += dt
        self.per_k.setdefault(k, []).append(dt)
        path = info["shield"]["path"]
        self.paths[path] = self.paths.get(path, 0) + 1
        self.interventions += bool(info["shield"]["intervened"])
        self.fallbacks += bool(info["shield"]["fallback"])
        self.violations += int(info["cost"] > 0)
        self.n += 1

    def record(self) -> dict[str, Any]:
        n = self.n
        return {
            "steps": n,
            "seconds": self.elapsed,
            "steps_per_s": n / self.elapsed,
            "intervention_rate": self.interventions / n,
            "violations": self.violations,
            "fallbacks": self.fallbacks,
            "methods": self.paths,
            "first_step": percentiles(self.per_k.get(0, [])),
            "p50_ms_by_k": {k: 1e3 * float(np.median(v)) for k, v in sorted(self.per_k.items())},
        }


def _interval(
    ctrl: Any, state: Any, x: np.ndarray, o: np.ndarray, k: int, far: tuple[float, float]
) -> tuple[float, float]:
    """``[lo, hi]`` of a filter at ``(x, o, k)`` from the plan ``state``: its answers to proposals
    beyond either end of ``U`` (the filter's plan is put back afterwards)."""
    ends = []
    for a in far:
        ctrl.restore(state)
        ends.append(float(ctrl.act(x, o, k, proposal=[a]).u[0]))
    ctrl.restore(state)
    return ends[0], ends[1]


def bench_conservatism(
    episodes: int, seed: int, drivers: tuple[str, ...] = ("uniform", "adversarial"), starts: int = 0
) -> dict[str, Any]:
    """How much of the exact safe interval the certified mode keeps, on the states of certified
    closed loops with random proposals from random starts.

    At every state both filters answer proposals beyond either end of ``U`` from the same plan (so
    from the same shifted candidate): their answers are the interval ends ``[lo', hi']``
    (certified) and ``[lo, hi]`` (exact).  Reported per ``k = 0`` and ``k > 0``: the width ratio
    ``(hi' - lo') / (hi - lo)`` (p50, p10, minimum), how often each end is exact, and the share of
    the steps' random proposals where the certified input differs from the exact one by more than
    1e-3 m/s^2.  Every applied input is also checked to lie in the exact interval.  ``starts`` more
    random initial states add to the ``k = 0`` sample (an episode has one first step).
    """
    import gymnasium as gym

    from ..agents.shield import DFMPCShield
    from ..controllers.filter import SafetyFilter

    widths = _Widths()
    for d, driver in enumerate(drivers):
        env = DFMPCShield(gym.make("dfmpc/Platoon-v0", driver=driver, randomize_initial_state=True))
        cert = env.controller
        base: Any = env.unwrapped
        exact = SafetyFilter(base.scenario, mode="exact", start_box=cert.start_box)
        box = base.scenario.U.bounding_box()
        far = (float(box[0][0]) - 1.0, float(box[1][0]) + 1.0)
        rng = np.random.default_rng(seed + d)
        for ep in range(episodes):
            env.reset(seed=seed + 1000 * d + ep)
            exact.reset()
            _conservatism_episode(env, exact, far, rng, widths)
        for i in range(starts if d == 0 else 0):
            env.reset(seed=seed + 500_000 + i)
            exact.reset()
            x, o, k = base.state
            lo_c, hi_c, lo_e, hi_e = widths.compare("k0", cert, exact, (x, o, k), far)
            a = float(rng.uniform(float(box[0][0]), float(box[1][0])))
            u = min(max(a, lo_c), hi_c)
            widths.differs["k0"].append(abs(u - min(max(a, lo_e), hi_e)) > 1e-3)
        env.close()
    out: dict[str, Any] = {"drivers": list(drivers), "episodes_per_driver": episodes, "outside_exact": widths.outside}
    return {**out, **widths.record()}


def _conservatism_episode(
    env: Any, exact: Any, far: tuple[float, float], rng: np.random.Generator, widths: _Widths
) -> None:
    """One certified closed loop of random proposals from the state ``env`` was reset to: at every
    state both intervals compared, the applied input checked against the exact one."""
    cert, base = env.controller, env.unwrapped
    done = False
    while not done:
        x, o, k = base.state
        group = "k0" if k == 0 else "k>0"
        _, _, lo_e, hi_e = widths.compare(group, cert, exact, (x, o, k), far)
        action = rng.uniform(-1, 1, size=1)
        a = float(base.action_to_physical(action)[0])
        _, _, term, trunc, info = env.step(action)
        u = float(info["shield"]["applied"][0])
        widths.differs[group].append(abs(u - min(max(a, lo_e), hi_e)) > 1e-3)
        widths.outside += int(u < lo_e - 1e-6 or u > hi_e + 1e-6)
        done = term or trunc


@dataclasses.dataclass
class _Widths:
    """What :func:`bench_conservatism` collects per group (``"k0"``, ``"k>0"``): the width ratios, whether
    each end is exact, whether the certified answer differs; and the applied inputs outside."""

    ratios: dict[str, list[float]] = dataclasses.field(default_factory=lambda: {"k0": [], "k>0": []})
    ends_exact: dict[str, list[bool]] = dataclasses.field(default_factory=lambda: {"k0": [], "k>0": []})
    differs: dict[str, list[bool]] = dataclasses.field(default_factory=lambda: {"k0": [], "k>0": []})
    outside: int = 0

    def compare(
        self, group: str, cert: Any, exact: Any, at: tuple[np.ndarray, np.ndarray, int], far: tuple[float, float]
    ) -> tuple[float, float, float, float]:
        """Both filters' intervals at ``at = (x, o, k)`` from the certified filter's plan, recorded in
        ``group``: ``(lo', hi', lo, hi)``."""
        x, o, k = at
        state = cert.episode_state()
        lo_c, hi_c = _interval(cert, state, x, o, k, far)
        lo_e, hi_e = _interval(exact, state, x, o, k, far)
        width = hi_e - lo_e
        self.ratios[group].append(1.0 if width <= 1e-9 else (hi_c - lo_c) / width)
        self.ends_exact[group] += [abs(lo_c - lo_e) <= 1e-6, abs(hi_c - hi_e) <= 1e-6]
        return lo_c, hi_c, lo_e, hi_e

    def record(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for group in self.ratios:
            r = np.asarray(self.ratios[group])
            ends, differs = self.ends_exact[group], self.differs[group]
            out[group] = {
                "states": int(r.size),
                "width_ratio_p50": float(np.percentile(r, 50)) if r.size else float("nan"),
                "width_ratio_p10": float(np.percentile(r, 10)) if r.size else float("nan"),
                "width_ratio_min": float(r.min()) if r.size else float("nan"),
                "ends_exact": float(np.mean(ends)) if ends else float("nan"),
                "differs_share": float(np.mean(differs)) if differs else float("nan"),
            }
        return out


def bench_ppo(timesteps: int, seed: int, n_envs: int = 1) -> dict[str, Any]:
    """Wall time of ``dfmpc train --algo ppo`` for ``timesteps`` steps behind the certified shield
    (the training YAML's defaults otherwise; no checkpoints)."""
    import tempfile

    from ..agents.train import load_train_config, train

    cfg = load_train_config("ppo", timesteps=timesteps, seed=seed, n_envs=n_envs)
    cfg = dataclasses.replace(cfg, vec_env="subproc" if n_envs > 1 else "dummy", checkpoint_every=10 * timesteps)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        summary = train(cfg, Path(tmp), progress_bar=False)
        wall = time.perf_counter() - t0
    return {
        "timesteps": timesteps,
        "n_envs": n_envs,
        "seconds": wall,
        "steps_per_s": int(summary.get("timesteps", timesteps)) / wall,
        "shield_mode": cfg.shield.mode,
        "summary": summary,
    }


def bench_casadi(scenario: Scenario, states: list, limit: int) -> dict[str, Any]:
    try:
        from ..ocp.casadi_ocp import CasadiOCP
    except ImportError as exc:
        return {"skipped": f"casadi not installed ({exc}); pip install -e '.[bench]'"}
    ocp = CasadiOCP(scenario)
    times, rel, iters = [], [], []
    ref = DualizedOCP(scenario)
    statuses: dict[str, int] = {}
    for x, o, k in states[:limit]:
        out = ocp.solve(x, o, k)
        statuses[out["return_status"]] = statuses.get(out["return_status"], 0) + 1
        times.append(out["solve_time"])
        iters.append(out.get("iterations", 0))
        r = ref.solve(x, o, k, **REFERENCE_TOLERANCES)
        if out["status"] == "optimal" and r["status"] == "optimal":
            rel.append(abs(out["objective"] - r["objective"]) / max(abs(r["objective"]), OBJECTIVE_FLOOR))
    return {
        "solve": percentiles(times),
        "objective_rel_diff_max": float(max(rel)) if rel else float("nan"),
        "iterations_mean": float(np.mean(iters)) if iters else float("nan"),
        "states": len(times),
        "ipopt_statuses": statuses,
    }


@dataclasses.dataclass(frozen=True)
class BenchOptions:
    """What ``dfmpc bench`` measures (its options but ``--out``): ``quick`` is the small run (a few
    minutes), ``include`` the comma-separated parts of :data:`PARTS` (``all``: :data:`DEFAULT_PARTS`),
    ``seed`` the seed of the closed loops."""

    quick: bool = False
    scenario: str = "paper"
    seed: int = 0
    include: str = "all"

    def parts(self) -> set[str]:
        """The parts to run (an unknown one is a :class:`ValidationError`)."""
        parts = set(DEFAULT_PARTS) if self.include == "all" else {p.strip() for p in self.include.split(",")}
        unknown = parts - set(PARTS)
        if unknown:
            raise ValidationError("--include", f"parts among {list(PARTS)}", sorted(unknown))
        return parts


def run_bench(out: Path, options: BenchOptions | None = None, **fields: Any) -> dict[str, Any]:
    """Run the benchmark's parts, printing each result, and write ``out/bench.json``; returns its
    content.  ``options`` (or :class:`BenchOptions` fields as keywords) say what is measured."""
    opts = options_with(BenchOptions, options, fields)
    parts, quick, seed = opts.parts(), opts.quick, opts.seed
    sc = load_scenario(opts.scenario)
    episodes, steps = (3, 20) if quick else (10, 30)
    result: dict[str, Any] = {"machine": machine(), "quick": quick, "scenario": sc.name, "N": sc.N, "seed": seed}
    t_start = time.perf_counter()
    print(
        f"dfmpc bench ({'quick' if quick else 'full'}) on {result['machine'].get('cpu', '?')}, "
        f"{result['machine']['cpus']} cores"
    )
    states, stats = closed_loop_states(sc, episodes, steps, seed)
    # the process's peak RSS here covers the DFMPC alone (the reference, CasADi and N = 30 come later)
    stats["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    result["dfmpc"] = stats
    _print_dfmpc(stats)
    rng = np.random.default_rng(seed + 1)
    sample = [states[i] for i in rng.permutation(len(states))]
    if "reference" in parts:
        result["reference"] = ref = bench_reference(sc, sample, 6 if quick else 30)
        result["speedup_p50_vs_reference"] = ref["solve"]["p50_ms"] / stats["step"]["p50_ms"]
        _print_reference(ref, result["speedup_p50_vs_reference"])
    if "casadi" in parts:
        result["casadi"] = cas = bench_casadi(sc, sample, 3 if quick else 15)
        if "solve" in cas:
            result["speedup_p50_vs_casadi"] = cas["solve"]["p50_ms"] / stats["step"]["p50_ms"]
        _print_casadi(cas)
    if "scaling" in parts:
        horizons = [7, 12, 18] if quick else [6, 7, 9, 12, 15, 18, 24, 30]
        result["scaling"] = bench_scaling(horizons, seed, episodes=1, steps=6 if quick else 10)
        _print_scaling(result["scaling"])
    if "shield" in parts:
        result["shield"] = _shield_rows(2 if quick else 10, seed, floor=not quick)
    if "conservatism" in parts:
        result["conservatism"] = bench_conservatism(1 if quick else 4, seed, starts=6 if quick else 40)
        _print_conservatism(result["conservatism"])
    if "family" in parts:
        from .bench_family import bench_family

        print("  the scenario family (lanes of cars):")
        only = None if sc.name == "paper" else (opts.scenario,)  # --scenario S: the family part measures S alone
        result["family"] = bench_family(quick, seed, closed_loop_states, bench_shield, lanes=only)
    if "ppo" in parts:
        result["ppo"] = [bench_ppo(2_000 if quick else 50_000, seed, n) for n in (1, 2)]
        _print_ppo(result["ppo"])
    if "memory" in parts:
        peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
        result["memory"] = {"peak_rss_mb": peak_mb}
        print(f"  peak memory (RSS) of the whole run {peak_mb:.0f} MB")
    result["wall_time_s"] = time.perf_counter() - t_start
    path = write_json(Path(out) / "bench.json", result)
    print(f"wrote {path} ({result['wall_time_s']:.0f} s)")
    return result


def _shield_rows(episodes: int, seed: int, floor: bool) -> list[dict[str, Any]]:
    """:func:`bench_shield` for every case of :data:`SHIELD_CASES` in both modes, printed as they come;
    with ``floor``, also the QP-only shield once (the floor; it is slow)."""
    rows = []
    for proposals, randomize in SHIELD_CASES:
        for mode in SHIELD_MODES:
            rows.append(bench_shield(episodes, seed, proposals, randomize, True, mode))
            _print_shield(rows[-1])
    if floor:
        rows.append(bench_shield(episodes, seed, "random", False, False, "exact"))
        _print_shield(rows[-1])
    return rows


def _print_dfmpc(stats: dict[str, Any]) -> None:
    print_timing_rows([("optimized DFMPC step", stats["step"]), ("optimized DFMPC solve", stats["solve"])])
    print(
        f"  construct {stats['construct_s']:.3f} s, first step (cold) {stats['first_step_s']:.3f} s, "
        f"LP calls/step {stats['mean_lp_calls']:.1f}, master rounds/step {stats['mean_rounds']:.2f}, "
        f"peak RSS {stats['peak_rss_mb']:.0f} MB"
    )
    print("    p50 per k [ms]: " + " ".join(f"{k}:{v:.0f}" for k, v in stats["p50_ms_by_k"].items()))


def _print_reference(ref: dict[str, Any], speedup: float) -> None:
    print_timing_rows(
        [("reference (all rows dualized)", ref["solve"]), ("optimized, cold, same states", ref["optimized_cold_solve"])]
    )
    print(
        f"  objective agreement: max rel diff {ref['objective_rel_diff_max']:.2e} "
        f"(abs {ref['objective_abs_diff_max']:.2e}); "
        f"verdict mismatches {ref['verdict_mismatches']}; size {ref['size']}"
    )
    print(f"  speed-up (p50, reference solve / optimized step): {speedup:.1f}x")


def _print_casadi(cas: dict[str, Any]) -> None:
    if "solve" in cas:
        print_timing_rows([("CasADi + IPOPT (paper's toolchain)", cas["solve"])])
    else:
        print(f"  casadi: {cas['skipped']}")


def _print_scaling(scal: dict[str, Any]) -> None:
    print(
        "  solve time against N: "
        + ", ".join(
            f"N={r['N']}: {r['p50_ms']:.1f} ms"
            + (f" ({r['unsolved_steps']} unsolved steps)" if r["unsolved_steps"] else "")
            for r in scal["rows"]
        )
        + f"; fitted exponent {scal['fitted_exponent']:.2f} over N in {scal['fitted_horizons']}"
    )
    for sk in scal["skipped"]:
        print(f"  N={sk['N']} skipped: {sk['reason']}")


def _print_conservatism(cons: dict[str, Any]) -> None:
    for group in ("k0", "k>0"):
        c = cons[group]
        print(
            f"  certified / exact interval width, {group}: p50 {c['width_ratio_p50']:.4f}, p10 "
            f"{c['width_ratio_p10']:.4f}, min {c['width_ratio_min']:.4f} over {c['states']} states; ends exact "
            f"{100 * c['ends_exact']:.0f} %; output differs by > 1e-3 at "
            f"{100 * c['differs_share']:.1f} % of the steps"
        )
    print(f"  applied inputs outside the exact interval: {cons['outside_exact']}")


def _print_ppo(rows: list[dict[str, Any]]) -> None:
    for row in rows:
        print(
            f"  PPO {row['timesteps']} steps behind the certified shield, {row['n_envs']} env(s): "
            f"{row['seconds']:.0f} s ({row['steps_per_s']:.0f} steps/s)"
        )


def _print_shield(sh: dict[str, Any]) -> None:
    print(
        f"  shielded env, {sh['mode']}, {sh['proposals']} proposals, "
        f"{'random' if sh['randomize_initial_state'] else 'fixed'} start{'' if sh['fast_paths'] else ', QP only'}: "
        f"{sh['steps_per_s']:.1f} steps/s over {sh['steps']} steps, intervened {100 * sh['intervention_rate']:.0f} %, "
        f"first step p50 {sh['first_step']['p50_ms']:.0f} ms, violations {sh['violations']}, "
        f"answered by {sh['methods']}"
    )
    print("    p50 per k [ms]: " + " ".join(f"{k}:{v:.0f}" for k, v in sh["p50_ms_by_k"].items()))


def print_timing_rows(rows: list[tuple[str, dict[str, float] | None]], width: int = 40) -> None:
    """One line per ``(name, timing)``: p50 and p95 [ms] and the count (rows without a timing left out)."""
    for name, p in rows:
        if p:
            print(f"  {name:<{width}s} p50 {p['p50_ms']:8.1f} ms   p95 {p['p95_ms']:8.1f} ms   (n={p['n']})")
