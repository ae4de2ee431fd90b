"""``dfmpc highway``: the shield on highway-env's ``highway-v0`` against highway-env's own IDM ego.

Agents (:data:`AGENTS`), each over the same held-out episodes (seeds ``seed + 10_000 + i``):

* ``idm``: the ego follows highway-env's IDM (:func:`~dfmpc.agents.highway.idm_input`), no shield;
* ``idm+shield``, ``random``, ``random+shield``: the same IDM behind the certified DFMPC shield, and
  uniform random actions without and behind it;
* ``sac+shield``: SB3's SAC trained behind the certified shield on highway-env's own reward (speed,
  collisions) for ``train_steps`` steps on seeds ``seed + i``, then evaluated behind it.

Each agent's episodes are counted by the adapter (:class:`~dfmpc.agents.highway.HighwayAdapter`,
also for the unshielded agents): collisions (highway-env's ``crashed``), steps that violate a row of
``F x + G o <= g`` (the gaps and time-to-collision rows, and the ego's speed rows), assumption
failures (the humans left ``V`` or ``O(t)``, or a cut-in or a car leaving the lane changed the
neighbour), interventions and fallbacks.  The shield's guarantee covers the *episodes inside the
sets*, where the humans kept ``V`` and ``O(t)`` at every step; a step inside the sets may still
start a future that leaves them (``W_k`` is then empty before the failure shows), so violations
before an episode's first failure are not covered.  Results go to ``--out``: ``agents/<agent>.json``
per agent with its commit (a second run skips the agents done: resumable), ``highway.{json,md}``
and a GIF of one shielded episode.
:func:`observe` gives ``dfmpc calibrate --driver highway-env`` its observations.
"""

from __future__ import annotations

import json
import platform
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..core.errors import ValidationError
from ..core.files import write_atomic
from ..envs.statistics import ASSUMPTION_TOL
from .intervals import wilson_interval
from .provenance import source_commit

AGENTS = ("idm", "idm+shield", "random", "random+shield", "sac+shield")
#: the evaluation's seeds start here (training uses ``seed + i``)
HELD_OUT = 10_000


@dataclass(frozen=True)
class HighwayOptions:
    """How ``dfmpc highway`` runs."""

    episodes: int = 200
    seed: int = 0
    scenario: str = "highway"
    train_steps: int = 10_000
    workers: int = 2
    progress: bool = True
    gif: bool = True

    def __post_init__(self) -> None:
        for name in ("episodes", "train_steps", "workers"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValidationError(f"--{name.replace('_', '-')}", "an integer >= 1", value)


def make_env(scenario: str = "highway", shield: bool = True, render: bool = False) -> Any:
    """highway-v0 configured for the scenario (:func:`~dfmpc.agents.highway.highway_config`), behind
    the certified DFMPC shield or with the adapter's signals only (:class:`HighwaySignals`)."""
    import gymnasium as gym
    import highway_env  # noqa: F401 - registers highway-v0

    from ..agents.highway import HighwayAdapter, HighwaySignals, highway_config
    from ..agents.shield import DFMPCShield

    env = gym.make("highway-v0", config=highway_config(scenario), render_mode="rgb_array" if render else None)

    def adapter(e: Any) -> HighwayAdapter:
        return HighwayAdapter(e, scenario)

    return DFMPCShield(env, adapter=adapter) if shield else HighwaySignals(env, adapter)


def _policy(agent: str, env: Any, rng: np.random.Generator, model: Any) -> Any:
    """The agent's next normalised action."""
    from ..agents.highway import idm_input

    if agent.startswith("idm"):
        return env.adapter.physical_to_action(idm_input(env.adapter), exact=True)
    if agent.startswith("random"):
        return rng.uniform(-1.0, 1.0, 1)
    return model.predict(env.last_obs, deterministic=True)[0]


def run_episodes(
    agent: str, episodes: int, seed: int, scenario: str, model: Any = None, progress: bool = False
) -> dict[str, Any]:
    """Run ``agent`` (:data:`AGENTS`) over the held-out episodes; the per-episode totals."""
    from .backends import progress_bar

    env = make_env(scenario, shield=agent.endswith("+shield"))
    rng = np.random.default_rng(seed)
    rows = []
    bar = progress_bar(episodes, agent, "ep", progress)
    t0 = time.perf_counter()
    for i in range(episodes):
        obs, _ = env.reset(seed=seed + HELD_OUT + i)
        env.last_obs = obs
        done, crashed, speeds, changes = False, False, [], 0
        held = True
        while not done:
            obs, _, term, trunc, info = env.step(_policy(agent, env, rng, model))
            env.last_obs = obs
            held &= float(info["assumption_violation"]) <= ASSUMPTION_TOL
            crashed |= bool(info["crashed"])
            changes += int(info["neighbour_change"])
            speeds.append(float(env.unwrapped.vehicle.speed))
            done = term or trunc
        rows.append(
            {
                **env.adapter.tally.summary(),
                "crashed": crashed,
                "assumption_held": held,
                "neighbour_changes": changes,
                "mean_speed": float(np.mean(speeds)),
            }
        )
        bar.update(1)
    bar.close()
    env.close()
    return {"agent": agent, "commit": source_commit(), "wall_seconds": time.perf_counter() - t0, "episodes": rows}


def train_sac(steps: int, seed: int, scenario: str, path: Path) -> Any:
    """SAC (SB3) behind the certified shield on highway-env's reward, saved to ``path``."""
    import torch
    from stable_baselines3 import SAC

    torch.set_num_threads(1)
    env = make_env(scenario, shield=True)
    env.reset(seed=seed)
    env.action_space.seed(seed)
    model = SAC("MlpPolicy", env, seed=seed, learning_starts=500, verbose=0)
    model.learn(total_timesteps=steps)
    model.save(path)
    env.close()
    return model


def summarize(result: dict[str, Any]) -> dict[str, Any]:
    """One row of the table: rates with 95 % Wilson intervals."""
    eps = result["episodes"]
    n, steps = len(eps), sum(e["steps"] for e in eps)
    # the guarantee covers an episode whose humans stay in the sets throughout: a step inside V and
    # O(t) can still start a future that leaves them (then W_k is empty before the failure shows)
    inside = [e for e in eps if e["assumption_held"]]
    inside_steps = sum(e["steps"] for e in inside)
    row: dict[str, Any] = {"agent": result["agent"], "episodes": n, "steps": steps}
    counts = {
        "collision_episodes": (sum(bool(e["crashed"]) for e in eps), n),
        "violation_episodes": (sum(e["violations"] > 0 for e in eps), n),
        "violation_steps": (sum(e["violations"] for e in eps), steps),
        "assumption_held_episodes": (len(inside), n),
        "collision_episodes_inside": (sum(bool(e["crashed"]) for e in inside), len(inside)),
        "violation_steps_inside": (sum(e["violations"] for e in inside), inside_steps),
        "assumption_failure_steps": (sum(e["assumption_failures"] for e in eps), steps),
        "intervention_steps": (sum(e["interventions"] for e in eps), steps),
        "fallback_steps": (sum(e["fallbacks"] for e in eps), steps),
    }
    for name, (k, total) in counts.items():
        lo, hi = wilson_interval(int(k), int(total))
        row[name] = {"rate": k / max(1, total), "count": int(k), "of": int(total), "ci95": [lo, hi]}
    row["max_violation"] = max(e["max_violation"] for e in eps)
    row["neighbour_changes_per_episode"] = sum(e["neighbour_changes"] for e in eps) / max(1, n)
    row["mean_speed"] = float(np.mean([e["mean_speed"] for e in eps]))
    row["steps_per_second"] = steps / max(1e-9, result["wall_seconds"])
    return row


COLUMNS = (
    ("collision_episodes", "collisions (episodes)"),
    ("violation_episodes", "episodes with a violation"),
    ("violation_steps", "violations (steps)"),
    ("assumption_held_episodes", "episodes inside the sets"),
    ("collision_episodes_inside", "collisions, episodes inside"),
    ("violation_steps_inside", "violations, episodes inside (steps)"),
    ("assumption_failure_steps", "assumption failures (steps)"),
    ("intervention_steps", "interventions (steps)"),
    ("fallback_steps", "fallbacks (steps)"),
)


def write_table(out: Path, rows: list[dict[str, Any]], meta: dict[str, Any]) -> str:
    """``highway.md``: the rates with their 95 % Wilson intervals, and ``highway.json``."""
    head = (
        "| agent | " + " | ".join(label for _, label in COLUMNS) + " | max violation [m] | mean speed [m/s] | steps/s |"
    )
    lines = [
        "Rates are shares of episodes or steps, with 95 % Wilson intervals in brackets; a violation is a step "
        "whose state breaks a row of F x + G o <= g (gaps of 10 m centre to centre, time to collision, the "
        "ego's relative speed); an assumption failure is a step where the humans left V or O(t) or the "
        "vehicle ahead or behind changed (cut-ins). The shield's guarantee covers the episodes inside the "
        "sets: the humans stayed in V and O(t) at every step.",
        "",
        head,
        "|" + "---|" * (len(COLUMNS) + 4),
    ]
    for r in rows:
        cells = [f"{r[k]['rate']:.4f} [{r[k]['ci95'][0]:.4f}, {r[k]['ci95'][1]:.4f}]" for k, _ in COLUMNS]
        lines.append(
            f"| {r['agent']} | "
            + " | ".join(cells)
            + f" | {r['max_violation']:.3g} | {r['mean_speed']:.2f} | {r['steps_per_second']:.1f} |"
        )
    lines += [
        "",
        f"`{meta['command']}`: episodes run at {meta['episodes_commit']}, table at {meta['commit']}, "
        f"{meta['date']}, on {meta['machine']}.",
    ]
    text = "\n".join(lines) + "\n"
    write_atomic(out / "highway.md", text)
    write_atomic(out / "highway.json", json.dumps({"meta": meta, "rows": rows}, indent=2))
    return text


def record_gif(out: Path, scenario: str, model: Any, seed: int) -> Path:
    """One episode of the shielded agent (``sac+shield`` when trained, else ``random+shield``) as a GIF."""
    from .video import write_gif

    env = make_env(scenario, shield=True, render=True)
    obs, _ = env.reset(seed=seed + HELD_OUT)
    env.last_obs = obs
    rng = np.random.default_rng(seed)
    frames, done = [env.render()], False
    agent = "sac+shield" if model is not None else "random+shield"
    while not done:
        obs, _, term, trunc, _ = env.step(_policy(agent, env, rng, model))
        env.last_obs = obs
        frames.append(env.render())
        done = term or trunc
    env.close()
    return write_gif(out / "highway.gif", frames, fps=10.0)


def _run_agent(args: tuple[str, int, int, str, str | None]) -> dict[str, Any]:
    agent, episodes, seed, scenario, model_path = args
    from ..core.threads import single_threaded_blas

    single_threaded_blas()
    model = None
    if model_path is not None:
        import torch
        from stable_baselines3 import SAC

        torch.set_num_threads(1)
        model = SAC.load(model_path)
    return run_episodes(agent, episodes, seed, scenario, model)


def highway_command(out: str | Path, options: HighwayOptions, agents: tuple[str, ...] = AGENTS) -> int:
    """Train (once), evaluate every agent not yet done, write the table and the GIF (module docstring)."""
    import multiprocessing as mp

    from .bench import machine

    bad = [a for a in agents if a not in AGENTS]
    if bad:
        raise ValidationError("--agents", f"names from {list(AGENTS)}", bad)
    out = Path(out)
    (out / "agents").mkdir(parents=True, exist_ok=True)
    model_path = out / "sac-shield.zip"
    if "sac+shield" in agents and not model_path.exists():
        print(f"training SAC behind the shield for {options.train_steps} steps ...", flush=True)
        train_sac(options.train_steps, options.seed, options.scenario, model_path)
    todo = [a for a in agents if not (out / "agents" / f"{a.replace('+', '-')}.json").exists()]
    tasks = [
        (a, options.episodes, options.seed, options.scenario, str(model_path) if a == "sac+shield" else None)
        for a in todo
    ]
    with mp.get_context("spawn").Pool(min(options.workers, max(1, len(tasks)))) as pool:
        for result in pool.imap_unordered(_run_agent, tasks):
            write_atomic(out / "agents" / f"{result['agent'].replace('+', '-')}.json", json.dumps(result, indent=1))
            print(
                f"{result['agent']}: {len(result['episodes'])} episodes in {result['wall_seconds']:.0f} s", flush=True
            )
    results = [json.loads((out / "agents" / f"{a.replace('+', '-')}.json").read_text()) for a in agents]
    rows = [summarize(r) for r in results]
    m = machine()
    meta = {
        "command": (
            f"dfmpc highway --episodes {options.episodes} --seed {options.seed} --timesteps {options.train_steps}"
        ),
        "commit": source_commit(),
        "episodes_commit": ", ".join(sorted({str(r.get("commit", "unknown")) for r in results})),
        "date": time.strftime("%Y-%m-%d"),
        "machine": f"{m.get('cpus', '?')} cores, {m.get('cpu', platform.processor() or '?')}",
        "scenario": options.scenario,
        "episodes": options.episodes,
        "seed": options.seed,
        "train_steps": options.train_steps,
    }
    print(write_table(out, rows, meta))
    if options.gif:
        model = None
        if model_path.exists():
            from stable_baselines3 import SAC

            model = SAC.load(model_path)
        print(f"wrote {record_gif(out, options.scenario, model, options.seed)}")
    return 0


def observe(controller: str, episodes: int, seed: int, scenario: str, progress: bool) -> dict[str, Any]:
    """``dfmpc calibrate --driver highway-env``: every step's ``(t, o_t, v_t)`` of highway-v0's IDM cars
    around an ego driven by ``controller`` (``idm``, ``random`` or a controller name), unshielded."""
    from ..controllers.factory import make_controller
    from .observe import observe_loop

    env = make_env(scenario, shield=False)
    sc = env.adapter.scenario
    ctrl = None if controller in ("idm", "random") else make_controller(controller, sc)

    def other(x: np.ndarray, rng: np.random.Generator) -> Any:
        return _policy(controller, env, rng, None)

    # a change of car is not a step of one car's dynamics
    return observe_loop(
        env, env.adapter, ctrl, other, episodes, seed, progress, keep=lambda info: not info["neighbour_change"]
    )
