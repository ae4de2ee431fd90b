"""Speed of ``dfmpc/Platoon-v0`` without a controller: env steps per second and reset time per driver.

Goals for the default ``uniform`` driver: at least 5,000 steps/s and a reset of at most
50 ms (the trajectory is planned at reset, the step only indexes the plan).  The reactive drivers
(``idm``, ``adversarial``) solve LPs in every step and are reported for information.

Usage::

    python benchmarks/bench_env.py --out benchmarks/results
    OPENBLAS_NUM_THREADS=1 python benchmarks/bench_env.py --out results/bench   # one BLAS thread

Prints a table and writes ``bench_env.json`` to ``--out``.  Step times exclude resets; the
``episode`` column is the throughput of whole episodes including their reset.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

PLANNED = ("uniform", "paper-A", "paper-B", "vertex")
REACTIVE = ("idm", "adversarial")


def measure(driver: str, steps: int, resets: int, wrapped: bool, randomize: bool = False) -> dict[str, Any]:
    import gymnasium as gym
    from dfmpc.envs import PlatoonEnv

    import dfmpc  # noqa: F401  (registers the env)

    t0 = time.perf_counter()
    env: Any = (
        gym.make("dfmpc/Platoon-v0", driver=driver, randomize_initial_state=randomize)
        if wrapped
        else PlatoonEnv(driver=driver, randomize_initial_state=randomize)
    )
    construct = time.perf_counter() - t0
    t0 = time.perf_counter()
    env.reset(seed=0)
    first_reset = time.perf_counter() - t0

    reset_times = []
    for seed in range(1, resets + 1):
        t0 = time.perf_counter()
        env.reset(seed=seed)
        reset_times.append(time.perf_counter() - t0)

    rng = np.random.default_rng(0)
    actions = rng.uniform(-1.0, 1.0, size=(steps, 1)).astype(np.float32)
    step_time, done_steps, episode_time, episodes = 0.0, 0, 0.0, 0
    seed = 10_000
    env.reset(seed=seed)
    episode_start = time.perf_counter()
    for a in actions:
        t0 = time.perf_counter()
        _, _, terminated, truncated, _ = env.step(a)
        step_time += time.perf_counter() - t0
        done_steps += 1
        if terminated or truncated:
            seed += 1
            env.reset(seed=seed)
            episodes += 1
            episode_time = time.perf_counter() - episode_start
    env.close()
    reset_ms = np.array(reset_times) * 1e3
    return {
        "driver": driver,
        "wrapped": wrapped,
        "randomize_initial_state": randomize,
        "construct_ms": construct * 1e3,
        "first_reset_ms": first_reset * 1e3,
        "reset_ms_mean": float(reset_ms.mean()),
        "reset_ms_median": float(np.median(reset_ms)),
        "reset_ms_p95": float(np.percentile(reset_ms, 95)),
        "steps": done_steps,
        "steps_per_s": done_steps / step_time,
        "step_us_mean": step_time / done_steps * 1e6,
        "episode_steps_per_s": (episodes * 30) / episode_time if episodes and episode_time > 0 else float("nan"),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("benchmarks/results"), help="folder for bench_env.json")
    parser.add_argument("--steps", type=int, default=6000, help="timed steps per planned driver")
    parser.add_argument("--reactive-steps", type=int, default=300, help="timed steps per reactive driver")
    parser.add_argument("--resets", type=int, default=50, help="timed resets per driver")
    parser.add_argument("--drivers", nargs="*", default=list(PLANNED + REACTIVE))
    args = parser.parse_args(argv)

    rows = []
    for driver in args.drivers:
        steps = args.steps if driver in PLANNED else args.reactive_steps
        resets = args.resets if driver in PLANNED else max(5, args.resets // 5)
        for wrapped in (False, True):
            rows.append(measure(driver, steps, resets, wrapped))
    rows.append(measure("uniform", args.steps, args.resets, wrapped=False, randomize=True))

    header = (
        f"{'driver':12s} {'env':10s} {'steps/s':>9s} {'step us':>8s} {'ep steps/s':>10s} "
        f"{'reset ms':>9s} {'p95 ms':>7s} {'1st ms':>8s}"
    )
    print(header)
    print("-" * len(header))
    for r in rows:
        kind = ("gym.make" if r["wrapped"] else "raw") + ("+rand" if r["randomize_initial_state"] else "")
        print(
            f"{r['driver']:12s} {kind:10s} {r['steps_per_s']:9.0f} {r['step_us_mean']:8.1f} "
            f"{r['episode_steps_per_s']:10.0f} {r['reset_ms_median']:9.2f} {r['reset_ms_p95']:7.2f} "
            f"{r['first_reset_ms']:8.1f}"
        )
    machine = {
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "python": sys.version.split()[0],
        "numpy": np.__version__,
        "OPENBLAS_NUM_THREADS": os.environ.get("OPENBLAS_NUM_THREADS"),
        "load_average": os.getloadavg() if hasattr(os, "getloadavg") else None,
    }
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / "bench_env.json"
    path.write_text(json.dumps({"machine": machine, "results": rows}, indent=2))
    print(f"\nwrote {path}")
    uniform = next(
        r for r in rows if r["driver"] == "uniform" and not r["wrapped"] and not r["randomize_initial_state"]
    )
    ok = uniform["steps_per_s"] >= 5000 and uniform["reset_ms_median"] <= 50
    print(f"goals for uniform (>= 5000 steps/s, reset <= 50 ms): {'met' if ok else 'NOT met'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
