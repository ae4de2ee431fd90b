"""``dfmpc experiment``: a grid of training runs behind and without the shield, learning curves,
and the evaluation of the trained agents next to the DFMPC.

One YAML file (``configs/experiments/*.yaml``) describes the grid::

    name: shielded-rl
    timesteps: 20000        # per training run
    curve_every: 2000       # learning-curve bin width [training steps]
    seeds: [0, 1, 2]
    drivers: [uniform]      # training drivers
    variants:               # name -> overrides of configs/train/<algo>.yaml
      ppo-shield: {algo: ppo, shield: {enabled: true}}
      ppo-lagrangian: {algo: ppo, shield: {enabled: false}, lagrangian: {cost_limit: 0.0}}
    evaluation:
      episodes: 100
      drivers: [uniform, idm, adversarial]
      seed: 1000            # held out: the evaluation's episode seeds are not training seeds
      shield: [false, true] # every agent with and without the shield
      references: [dfmpc, clairvoyant]
      random_start: true    # each episode's initial state drawn from its seed (default)

``extends: NAME_OR_PATH`` makes a file a variant of another: its keys override the parent's, and
mappings merge key by key (``shielded-rl-20k.yaml`` is ``shielded-rl.yaml`` at 20k steps).

Outputs in ``--out DIR`` (resumable with ``--resume``: a finished run is kept, an unfinished one
continues from its last checkpoint, taken every ``checkpoint_every`` steps, and the evaluation
skips the episodes it has):

* ``runs/<variant>/<driver>/seed<k>/``: ``dfmpc train``'s folder (``model.zip`` with its scaling,
  ``episodes.csv``) and ``run.json`` (summary, wall time);
* ``curves.csv`` and ``curves.png``/``.pdf``: per training-step bin, the mean and the 95 % CI
  (Student t over seeds) of the episode return, the realized stage cost ``sum l(x_k, u_k)``, the
  violating steps per episode, the intervention rate and the mean correction [m/s^2];
* ``evaluation/``: ``dfmpc evaluate``'s results for every agent and the references; the agents are
  named by their model's path relative to ``evaluation/`` (``ppo:../runs/ppo/uniform/seed0/model.zip``),
  so the folder can be moved or cloned and still be resumed, summarized and re-evaluated;
* ``summary.md``/``summary.json``: one row per (variant, shield at evaluation, driver), averaged
  over seeds, with the training violation rate next to the evaluation's;
* ``training.md``/``training.json``: where training stands (steps, training violation rate, the
  curve metrics over each run's last ``curve_every`` steps), at every call and stage;
* ``experiment.json``: the resolved grid, the commit, the wall times.

The files of ``--out`` name its folders relative to themselves, not by the machine's paths: a run
trains in its own folder, so its ``run.json`` names it ``"out": "."``, ``experiment.json``
``"runs/<variant>/<driver>/seed<k>"`` and its ``model.zip`` the TensorBoard folder ``tb``.

Runs are independent tasks (:func:`~dfmpc.experiments.backends.run_tasks`): ``--jobs N`` local
processes or ``--backend ray`` (one Ray task per run; ``RAY_ADDRESS`` or ``--ray-address`` for an
existing cluster), each in a fresh single-thread process, so a run's numbers depend only on its
seed, not on where it ran.
"""

from __future__ import annotations

import copy
import csv
import io
import json
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional

import numpy as np

from ..core.config import from_mapping, load_yaml, options_with, to_mapping
from ..core.errors import ConfigError, ValidationError
from ..core.files import write_atomic, write_json
from .backends import Workers, run_tasks
from .provenance import source_commit

CURVE_METRICS = ("return", "stage_cost", "violations", "intervention_rate", "mean_correction")
#: The range of each metric: a t-interval over a few seeds is clipped to it (a rate below 0, a
#: return above 0 or a negative cost cannot be).  Returns are sums of non-positive rewards.
CURVE_RANGES = {
    "return": (-math.inf, 0.0),
    "stage_cost": (0.0, math.inf),
    "violations": (0.0, math.inf),
    "intervention_rate": (0.0, 1.0),
    "mean_correction": (0.0, math.inf),
}
#: Line styles and markers of the variants (identical curves stay visible over each other).
_STYLES = ("-", "--", ":", "-.")
_MARKERS = ("o", "s", "^", "v", "D", "x")
CURVE_LABELS = {
    "return": "episode return",
    "stage_cost": "stage cost  sum l(x_k, u_k)",
    "violations": "violating steps / episode",
    "intervention_rate": "intervention rate",
    "mean_correction": "mean correction [m/s$^2$]",
}


@dataclass(frozen=True)
class EvaluationSection:
    episodes: int = 100
    drivers: tuple[str, ...] = ("uniform", "idm", "adversarial")
    seed: int = 1000
    shield: tuple[bool, ...] = (False, True)
    #: also evaluate the agents trained without the shield behind it (else without it only)
    shield_unshielded_agents: bool = True
    #: the DFMPC shield's mode at evaluation (``+shield:mode=...``): ``exact`` measures the minimal
    #: intervention, whatever mode the agent trained with; ``certified`` is the training default
    shield_mode: str = "certified"
    references: tuple[str, ...] = ("dfmpc", "clairvoyant")
    steps: Optional[int] = None  # episode length (default: the scenario's)
    #: every episode starts from the environment's random initial state of its seed; from the
    #: fixed start a deterministic driver (``idm``, ``adversarial``) repeats one episode for a
    #: deterministic agent, whatever the seeds
    random_start: bool = True


@dataclass(frozen=True)
class ExperimentConfig:
    name: str
    timesteps: int
    seeds: tuple[int, ...]
    variants: dict[str, dict[str, Any]]
    curve_every: int = 2000
    #: steps between a run's resumable checkpoints (``--resume`` continues a run from its last one)
    checkpoint_every: int = 5000
    drivers: tuple[str, ...] = ("uniform",)
    scenario: str = "paper"
    evaluation: EvaluationSection = field(default_factory=EvaluationSection)


@dataclass(frozen=True)
class Run:
    variant: str
    driver: str
    seed: int

    def folder(self, out: Path) -> Path:
        return out / "runs" / self.variant / self.driver / f"seed{self.seed}"

    @property
    def key(self) -> str:
        """The run's name in ``experiment.json`` and its folder relative to ``out/runs``."""
        return f"{self.variant}/{self.driver}/seed{self.seed}"


#: The evaluation's folder in ``--out``: its records name the agents relative to it.
EVALUATION = "evaluation"


# ----------------------------------------------------------------------------- config
def experiment_path(name_or_path: str | Path) -> Path:
    """A YAML path, or the built-in ``configs/experiments/<name>.yaml``."""
    p = Path(name_or_path)
    if p.is_file():
        return p
    from importlib import resources

    root = Path(str(resources.files("dfmpc.configs").joinpath("experiments")))
    builtin = root / f"{name_or_path}.yaml"
    if builtin.is_file():
        return builtin
    names = sorted(f.stem for f in root.glob("*.yaml"))
    raise ValidationError("CONFIG", f"an experiment YAML file or one of {names}", str(name_or_path))


def read_experiment_yaml(path: str | Path, _chain: tuple[Path, ...] = ()) -> dict[str, Any]:
    """An experiment YAML as a mapping, with its ``extends:`` chain resolved.

    ``extends: NAME_OR_PATH`` names a parent experiment (a path relative to this file, or a
    built-in name).  The file's keys override the parent's: mappings merge key by key (so a
    ``variants`` entry or an ``evaluation`` key can be changed alone), anything else replaces."""
    file = experiment_path(path).resolve()
    if file in _chain:
        cycle = " -> ".join(str(p) for p in (*_chain, file))
        raise ConfigError(f"{file}: extends", "a chain of experiment files without a cycle", cycle)
    data = load_yaml(file)
    parent = data.pop("extends", None)
    if parent is None:
        return data
    if not isinstance(parent, str) or not parent.strip():
        raise ConfigError(f"{file}: extends", "the name or path of an experiment YAML", parent)
    local = file.parent / parent
    try:
        base = read_experiment_yaml(local if local.is_file() else parent, (*_chain, file))
    except ValidationError as exc:
        if exc.field != "CONFIG":
            raise
        raise ConfigError(f"{file}: extends", exc.expected, parent) from None
    return _merge(base, data)


def load_experiment(path: str | Path) -> ExperimentConfig:
    """Read and validate an experiment YAML (every variant's training config is built and checked)."""
    cfg = from_mapping(ExperimentConfig, read_experiment_yaml(path))
    from ..envs.registry import DRIVERS

    if cfg.timesteps < 1:
        raise ConfigError("timesteps", "an integer >= 1", cfg.timesteps)
    if cfg.curve_every < 1:
        raise ConfigError("curve_every", "an integer >= 1", cfg.curve_every)
    if cfg.checkpoint_every < 1:
        raise ConfigError("checkpoint_every", "an integer >= 1", cfg.checkpoint_every)
    if not cfg.seeds:
        raise ConfigError("seeds", "a non-empty list of integers", list(cfg.seeds))
    if not cfg.variants:
        raise ConfigError("variants", "at least one named variant", cfg.variants)
    for d in (*cfg.drivers, *cfg.evaluation.drivers):
        if d not in DRIVERS:
            raise ConfigError("drivers", f"names among {sorted(DRIVERS)}", d)
    if cfg.evaluation.shield_mode not in ("certified", "exact"):
        raise ConfigError("evaluation.shield_mode", "one of ['certified', 'exact']", cfg.evaluation.shield_mode)
    if cfg.evaluation.episodes < 0:
        raise ConfigError("evaluation.episodes", "an integer >= 0", cfg.evaluation.episodes)
    for name in cfg.variants:
        if "/" in name or not name.strip():
            raise ConfigError(f"variants.{name}", "a name without '/'", name)
        train_config(cfg, Run(name, cfg.drivers[0], cfg.seeds[0]))
    return cfg


def _merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    out = copy.deepcopy(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else copy.deepcopy(v)
    return out


def train_config(cfg: ExperimentConfig, run: Run, until: int | None = None) -> Any:
    """The training config of one run: ``configs/train/<algo>.yaml`` + the variant's overrides
    (trained to ``min(until, timesteps)`` steps when ``until`` is given)."""
    from ..agents.train import TrainConfig, load_train_config

    over = dict(cfg.variants[run.variant])
    algo = over.get("algo")
    prefix = f"variants.{run.variant}"
    if algo not in ("ppo", "sac", "td3"):
        raise ConfigError(f"{prefix}.algo", "one of ['ppo', 'sac', 'td3']", algo)
    base = to_mapping(load_train_config(algo, None))
    data = _merge(base, over)
    data["total_timesteps"] = cfg.timesteps if until is None else min(int(until), cfg.timesteps)
    data["seed"] = run.seed
    data["env"] = {**data["env"], "driver": run.driver, "scenario": cfg.scenario}
    data["checkpoint_every"] = cfg.checkpoint_every
    try:
        tc = from_mapping(TrainConfig, data)
    except ConfigError as exc:
        raise ConfigError(f"{prefix}.{exc.field}", exc.expected, exc.received, exc.hint) from None
    except ValidationError as exc:  # checks of the sections themselves (e.g. lagrangian.lr < 0)
        raise ValidationError(f"{prefix}.{exc.field}", exc.expected, exc.received, exc.hint) from None
    if tc.shield.learner_action == "applied":
        from ..agents.learners import learner_class

        if not tc.shield.enabled:
            raise ConfigError(f"{prefix}.shield.learner_action", "'proposed' without the shield", "applied")
        try:
            learner_class(tc.algo, "applied")
        except ValidationError as exc:
            raise ConfigError(f"{prefix}.{exc.field}", exc.expected, exc.received) from None
    return tc


# ----------------------------------------------------------------------------- runs
def _train_task(task: tuple[dict[str, Any], str, bool]) -> dict[str, Any]:
    """Train (or, with ``resume``, continue from its checkpoint) one run in this process (a pool
    or Ray worker); returns its ``run.json``.  ``wall_time_s`` sums the run's calls."""
    data, folder, resume = task
    from ..agents.train import TrainConfig, train

    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    env = dict(data["env"])
    scenario = str(env.get("scenario", ""))
    if scenario and not Path(scenario).is_absolute() and Path(scenario).is_file():
        if resume and _saved_scenario(out) == scenario:
            # a run started before runs trained in their folders: its config names the scenario as given
            summary = train(from_mapping(TrainConfig, data), out, progress_bar=False, resume=resume)
            write_json(out / "run.json", summary)
            return summary
        # a scenario file given relative to the working directory, restated relative to the run's folder
        env["scenario"] = Path(os.path.relpath(Path(scenario).resolve(), out.resolve())).as_posix()
    tc = from_mapping(TrainConfig, {**data, "env": env})
    # the run trains in its folder (a fresh process per run: the change of directory ends with it), so
    # what it writes names that folder "." (run.json's "out", the model's tensorboard_log "tb"): the
    # files mean the same wherever the experiment's folder is moved
    here = os.getcwd()
    os.chdir(out)
    try:
        summary = train(tc, Path("."), progress_bar=False, resume=resume)
        write_json(Path("run.json"), summary)
    finally:
        os.chdir(here)
    return summary


def _saved_scenario(folder: Path) -> str | None:
    """The scenario in the ``config.yaml`` of a run's folder (``None`` without one)."""
    try:
        return str(((load_yaml(folder / "config.yaml") or {}).get("env") or {}).get("scenario"))
    except (OSError, ConfigError, ValidationError, AttributeError):
        return None


def _finished(folder: Path, timesteps: int) -> bool:
    """A run whose ``run.json`` says it trained all its steps (an interrupted one is resumed)."""
    try:
        info = json.loads((folder / "run.json").read_text())
    except (OSError, json.JSONDecodeError):
        return False
    return (
        (folder / "model.zip").is_file() and not info.get("interrupted") and int(info.get("timesteps", 0)) >= timesteps
    )


# ----------------------------------------------------------------------------- curves
def read_episodes(path: Path) -> list[dict[str, float]]:
    """The training episodes of ``episodes.csv`` with the curve metrics."""
    out: list[dict[str, float]] = []
    if not path.exists():
        return out
    for r in csv.DictReader(open(path)):
        length = max(1, int(float(r["length"])))
        out.append(
            {
                "timesteps": float(r["timesteps"]),
                "length": float(length),
                "return": float(r["env_return"])
                if r.get("env_return") not in (None, "", "nan")
                else float(r["return"]),
                "stage_cost": float(r.get("stage_cost") or "nan"),
                "violations": float(r["violations"]),
                "intervention_rate": float(r["interventions"]) / length,
                "mean_correction": float(r["mean_correction"]),
            }
        )
    return out


def binned(episodes: list[dict[str, float]], every: int, total: int) -> dict[str, np.ndarray]:
    """Per bin ``((b-1) every, b every]`` of training steps, the mean of each metric over the
    episodes that ended in it (NaN for an empty bin); ``"step"`` holds the bin ends."""
    n_bins = max(1, math.ceil(total / every))
    ends = every * np.arange(1, n_bins + 1)
    out: dict[str, np.ndarray] = {"step": ends.astype(float)}
    idx = np.array([min(n_bins - 1, max(0, math.ceil(e["timesteps"] / every) - 1)) for e in episodes], int)
    for m in CURVE_METRICS:
        vals = np.array([e[m] for e in episodes], float)
        col = np.full(n_bins, np.nan)
        for b in range(n_bins):
            sel = vals[idx == b] if vals.size else vals
            sel = sel[np.isfinite(sel)]
            if sel.size:
                col[b] = float(np.mean(sel))
        out[m] = col
    return out


def mean_ci(values: np.ndarray, bounds: tuple[float, float] = (-math.inf, math.inf)) -> tuple[float, float, float, int]:
    """Mean and 95 % Student-t interval over the finite ``values`` (seeds), the interval clipped to
    the quantity's range ``bounds``; (nan, nan, nan, n) for none."""
    from scipy import stats

    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    n = int(v.size)
    if n == 0:
        return float("nan"), float("nan"), float("nan"), 0
    m = float(np.mean(v))
    if n == 1:
        return m, float("nan"), float("nan"), 1
    h = float(stats.t.ppf(0.975, n - 1) * np.std(v, ddof=1) / math.sqrt(n))
    return m, max(m - h, bounds[0]), min(m + h, bounds[1]), n


def learning_curves(cfg: ExperimentConfig, out: Path) -> list[dict[str, Any]]:
    rows = []
    for variant in cfg.variants:
        for driver in cfg.drivers:
            per_seed = [
                binned(
                    read_episodes(Run(variant, driver, s).folder(out) / "episodes.csv"), cfg.curve_every, cfg.timesteps
                )
                for s in cfg.seeds
            ]
            steps = per_seed[0]["step"]
            for b, step in enumerate(steps):
                for m in CURVE_METRICS:
                    mean, lo, hi, n = mean_ci(np.array([p[m][b] for p in per_seed]), CURVE_RANGES[m])
                    rows.append(
                        {
                            "variant": variant,
                            "driver": driver,
                            "step": int(step),
                            "metric": m,
                            "mean": mean,
                            "ci_low": lo,
                            "ci_high": hi,
                            "seeds": n,
                        }
                    )
    return rows


def plot_curves(cfg: ExperimentConfig, rows: list[dict[str, Any]], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..core.files import write_atomic as _w

    drivers = list(cfg.drivers)
    fig, axes = plt.subplots(
        len(drivers), len(CURVE_METRICS), figsize=(3.2 * len(CURVE_METRICS), 2.6 * len(drivers)), squeeze=False
    )
    colors = plt.get_cmap("tab10")
    for i, d in enumerate(drivers):
        for j, m in enumerate(CURVE_METRICS):
            ax = axes[i][j]
            for c, variant in enumerate(cfg.variants):
                sel = [r for r in rows if r["variant"] == variant and r["driver"] == d and r["metric"] == m]
                x = np.array([r["step"] for r in sel], float)
                y = np.array([r["mean"] for r in sel], float)
                lo = np.array([r["ci_low"] for r in sel], float)
                hi = np.array([r["ci_high"] for r in sel], float)
                ax.plot(
                    x,
                    y,
                    color=colors(c % 10),
                    label=variant,
                    lw=1.4,
                    ls=_STYLES[c % len(_STYLES)],
                    marker=_MARKERS[c % len(_MARKERS)],
                    ms=3,
                    markevery=(c % 3, 3),  # offset markers: two identical curves both show
                )
                ax.fill_between(x, lo, hi, color=colors(c % 10), alpha=0.2, lw=0)
            ax.set_title(CURVE_LABELS[m], fontsize=9)
            ax.set_xlabel("training steps", fontsize=8)
            ax.tick_params(labelsize=7)
            if m == "stage_cost":
                ax.set_yscale("log")
            elif m != "return":
                ax.set_ylim(bottom=0.0)  # counts, rates and corrections are >= 0 (the t-interval is not)
            if j == 0:
                ax.set_ylabel(f"driver {d}", fontsize=8)
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=min(len(labels), 5), fontsize=8, frameon=False)
    fig.suptitle(f"{cfg.name}: mean and 95 % CI over {len(cfg.seeds)} seeds", fontsize=10)
    fig.tight_layout(rect=(0.0, 0.06 + 0.04 * ((len(labels) - 1) // 5), 1.0, 1.0))
    for ext in ("png", "pdf"):
        _w(out / f"curves.{ext}", lambda tmp: fig.savefig(tmp, dpi=140, bbox_inches="tight"))
    plt.close(fig)


def _csv(rows: list[dict[str, Any]]) -> str:
    buf = io.StringIO()
    if rows:
        w = csv.DictWriter(buf, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    return buf.getvalue()


# ----------------------------------------------------------------------------- evaluation
def agent_controllers(cfg: ExperimentConfig, out: Path | None = None) -> dict[str, tuple[str, str, int, bool]]:
    """``dfmpc evaluate`` controller names of the trained agents -> (variant, driver, seed, shielded).

    A name holds the model's path relative to the evaluation's folder (``out/evaluation``), where the
    records that name it are: ``ppo:../runs/ppo/uniform/seed0/model.zip+shield``, the same in every
    copy of the folder (``out`` is not part of it)."""
    names: dict[str, tuple[str, str, int, bool]] = {}
    for variant, over in cfg.variants.items():
        trained_shielded = bool((over.get("shield") or {}).get("enabled", True))
        # a residual agent's base is the shield's candidate: without the shield it has no base input
        residual = train_config(cfg, Run(variant, cfg.drivers[0], cfg.seeds[0])).residual
        needs_shield = residual is not None and residual.base == "candidate"
        for driver in cfg.drivers:
            for s in cfg.seeds:
                path = (Run(variant, driver, s).folder(Path("..")) / "model.zip").as_posix()
                for shield in cfg.evaluation.shield:
                    if shield and not trained_shielded and not cfg.evaluation.shield_unshielded_agents:
                        continue
                    if needs_shield and not shield:
                        continue
                    mode = cfg.evaluation.shield_mode
                    suffix = ("+shield" if mode == "certified" else f"+shield:mode={mode}") if shield else ""
                    names[f"{over['algo']}:{path}{suffix}"] = (variant, driver, s, shield)
    return names


def summarize(
    cfg: ExperimentConfig, out: Path, eval_rows: list[dict[str, Any]], agents: dict[str, tuple[str, str, int, bool]]
) -> list[dict[str, Any]]:
    """One row per (variant, training driver, shield at evaluation, evaluation driver), over seeds."""
    by = {(r["controller"], r["driver"]): r for r in eval_rows}
    rows = []
    for variant in cfg.variants:
        for tdriver in cfg.drivers:
            train_eps = {s: read_episodes(Run(variant, tdriver, s).folder(out) / "episodes.csv") for s in cfg.seeds}
            steps = sum(e["length"] for eps in train_eps.values() for e in eps)
            viol = sum(e["violations"] for eps in train_eps.values() for e in eps)
            last = [e for s in cfg.seeds for e in train_eps[s] if e["timesteps"] > cfg.timesteps - cfg.curve_every]
            for shield in cfg.evaluation.shield:
                for edriver in cfg.evaluation.drivers:
                    found = [
                        by.get((name, edriver))
                        for name, (v, d, _s, sh) in agents.items()
                        if v == variant and d == tdriver and sh == shield
                    ]
                    cells: list[dict[str, Any]] = [c for c in found if c is not None and c.get("episodes")]
                    if not cells:
                        continue
                    ref = by.get(("dfmpc", edriver))

                    def avg(key: str, cells: list[dict[str, Any]] = cells) -> float:
                        vals = [float(c[key]) for c in cells if c.get(key) is not None]
                        vals = [v for v in vals if math.isfinite(v)]
                        return float(np.mean(vals)) if vals else float("nan")

                    cost = avg("mean_stage_cost")
                    ref_cost = float(ref["mean_stage_cost"]) if ref and ref.get("episodes") else float("nan")
                    rows.append(
                        {
                            "variant": variant,
                            "algo": cfg.variants[variant]["algo"],
                            "train_driver": tdriver,
                            "train_shield": bool((cfg.variants[variant].get("shield") or {}).get("enabled", True)),
                            "train_violation_rate": viol / steps if steps else float("nan"),
                            "train_last_bin_intervention_rate": float(np.mean([e["intervention_rate"] for e in last]))
                            if last
                            else float("nan"),
                            "eval_shield": shield,
                            "eval_driver": edriver,
                            "seeds": len(cells),
                            "episodes": int(sum(c["episodes"] for c in cells)),
                            "violation_rate": avg("violation_rate_steps"),
                            "intervention_rate": avg("intervention_rate") if shield else float("nan"),
                            "mean_stage_cost": cost,
                            "stage_cost_to_dfmpc": cost / ref_cost
                            if ref_cost and math.isfinite(ref_cost)
                            else float("nan"),
                            "mean_return": avg("mean_return"),
                        }
                    )
    return rows


SUMMARY_COLUMNS = [
    ("variant", "variant"),
    ("train_driver", "trained on"),
    ("train_violation_rate", "violation rate in training"),
    ("eval_shield", "evaluated with shield"),
    ("eval_driver", "driver"),
    ("seeds", "seeds"),
    ("violation_rate", "violation rate"),
    ("intervention_rate", "intervention rate"),
    ("mean_stage_cost", "stage cost"),
    ("stage_cost_to_dfmpc", "stage cost / DFMPC"),
    ("mean_return", "return"),
]


def summary_markdown(rows: list[dict[str, Any]], refs: list[dict[str, Any]]) -> str:
    def fmt(v: Any) -> str:
        if isinstance(v, bool):
            return "yes" if v else "no"
        if isinstance(v, float):
            return "n/a" if math.isnan(v) else f"{v:.4g}"
        return str(v)

    lines = ["| " + " | ".join(h for _, h in SUMMARY_COLUMNS) + " |", "|" + "---|" * len(SUMMARY_COLUMNS)]
    for r in rows:
        lines.append("| " + " | ".join(fmt(r[k]) for k, _ in SUMMARY_COLUMNS) + " |")
    if refs:
        lines += [
            "",
            "References (same evaluation seeds):",
            "",
            "| controller | driver | violation rate | stage cost | return |",
        ]
        lines.append("|---|---|---|---|---|")
        for r in refs:
            lines.append(
                f"| {r['controller']} | {r['driver']} | {fmt(r['violation_rate_steps'])} | "
                f"{fmt(r['mean_stage_cost'])} | {fmt(r['mean_return'])} |"
            )
    return "\n".join(lines) + "\n"


# ----------------------------------------------------------------------------- training table
def training_table(cfg: ExperimentConfig, out: Path) -> list[dict[str, Any]]:
    """Where training stands, per (variant, training driver): the steps every seed has trained,
    the violation rate over all training steps, and the curve metrics over the last
    ``curve_every`` steps each seed trained (mean and 95 % CI over seeds).  Written at every call,
    so a staged grid (``--until``) shows its end points before the evaluation."""
    rows = []
    for variant in cfg.variants:
        for driver in cfg.drivers:
            folders = [Run(variant, driver, s).folder(out) for s in cfg.seeds]
            per_seed = [read_episodes(f / "episodes.csv") for f in folders]
            ends = [max((e["timesteps"] for e in eps), default=0.0) for eps in per_seed]
            trained = [_trained_steps(f, end) for f, end in zip(folders, ends)]
            steps = sum(e["length"] for eps in per_seed for e in eps)
            viol = sum(e["violations"] for eps in per_seed for e in eps)
            row: dict[str, Any] = {
                "variant": variant,
                "train_driver": driver,
                "steps": int(min(trained)),
                "seeds": int(sum(bool(eps) for eps in per_seed)),
                "train_violation_rate": viol / steps if steps else float("nan"),
            }
            for m in CURVE_METRICS:
                means = []
                for eps, end in zip(per_seed, ends):
                    vals = [e[m] for e in eps if e["timesteps"] > end - cfg.curve_every and math.isfinite(e[m])]
                    means.append(float(np.mean(vals)) if vals else float("nan"))
                mean, lo, hi, _ = mean_ci(np.array(means), CURVE_RANGES[m])
                row[m], row[f"{m}_ci_low"], row[f"{m}_ci_high"] = mean, lo, hi
            rows.append(row)
    return rows


def _trained_steps(folder: Path, last_episode_end: float) -> int:
    """The steps a run has trained: the most of its ``run.json``'s, its checkpoint's and the end of
    its last logged episode (a run in progress is ahead of its last ``run.json``)."""
    steps = int(last_episode_end)
    for name in ("run.json", "checkpoints/state.json"):
        try:
            steps = max(steps, int(json.loads((folder / name).read_text())["timesteps"]))
        except (OSError, KeyError, ValueError):
            continue
    return steps


def training_markdown(rows: list[dict[str, Any]], curve_every: int) -> str:
    def cell(r: dict[str, Any], m: str) -> str:
        v, lo, hi = r[m], r[f"{m}_ci_low"], r[f"{m}_ci_high"]
        if not math.isfinite(v):
            return "n/a"
        return f"{v:.3g}" + (f" [{lo:.3g}, {hi:.3g}]" if math.isfinite(lo) else "")

    head = ["variant", "trained on", "steps (all seeds)", "seeds", "violation rate in training"]
    head += [f"{CURVE_LABELS[m].replace('$^2$', '²')}, last {curve_every} steps" for m in CURVE_METRICS]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        rate = r["train_violation_rate"]
        cells = [r["variant"], r["train_driver"], str(r["steps"]), str(r["seeds"])]
        cells.append("n/a" if not math.isfinite(rate) else f"{rate:.2%}")
        lines.append("| " + " | ".join(cells + [cell(r, m) for m in CURVE_METRICS]) + " |")
    return "\n".join(lines).replace("%", " %") + "\n"


# ----------------------------------------------------------------------------- driver
@dataclass(frozen=True)
class ExperimentOptions:
    """How a grid runs (``dfmpc experiment``'s options but the experiment and ``--out``).

    ``until`` trains every run to at most that many steps in this call (a stage: every seed and
    variant gets as far, and ``resume`` with a larger ``until`` trains on from there); the curves
    cover the steps trained so far and the agents are evaluated (``evaluate_agents``) only once
    every run has trained its full ``timesteps``.  ``report`` trains and evaluates nothing: it
    writes the curves and the training table from the episode logs on disk (of a grid that may
    still be running)."""

    jobs: int = 1
    backend: str = "process"
    ray_address: str | None = None
    #: keep finished runs and evaluated episodes in ``out``; an unfinished run continues
    resume: bool = False
    evaluate_agents: bool = True
    until: int | None = None
    report: bool = False


def run_experiment(
    config: str | Path, out: Path, options: ExperimentOptions | None = None, **fields: Any
) -> dict[str, Any]:
    """Run (or resume) the grid of ``config``, the curves and the evaluation; returns
    ``experiment.json``'s content (a report's summary with ``report``).  ``options`` (or
    :class:`ExperimentOptions` fields as keywords) say how."""
    opts = options_with(ExperimentOptions, options, fields)
    cfg = load_experiment(config)
    target = _target_steps(cfg, opts)
    out.mkdir(parents=True, exist_ok=True)
    runs = [Run(v, d, s) for v in cfg.variants for d in cfg.drivers for s in cfg.seeds]
    t0 = time.perf_counter()
    _train_runs(cfg, out, [] if opts.report else runs, target, opts)
    train_wall = time.perf_counter() - t0
    _write_training(cfg, out)
    run_info = _run_info(runs, out)
    complete = all(_finished(r.folder(out), cfg.timesteps) for r in runs)
    if opts.report:  # a report leaves the evaluation, the summary and experiment.json as they are
        if not (out / "experiment.json").exists():  # a grid stopped before its first call ended
            write_json(out / "experiment.json", _experiment_info(cfg, opts, run_info, complete, 0.0, 0.0, runs))
        return {"report": True, "complete": complete, "runs": run_info, "n_runs": len(runs), "config": to_mapping(cfg)}
    summary_rows: list[dict[str, Any]] = []
    refs: list[dict[str, Any]] = []
    eval_wall = 0.0
    if complete and opts.evaluate_agents and cfg.evaluation.episodes > 0:
        t1 = time.perf_counter()
        summary_rows, refs = _evaluate_agents(cfg, out, opts)
        eval_wall = time.perf_counter() - t1
    write_json(out / "summary.json", {"rows": summary_rows, "references": refs})
    write_atomic(out / "summary.md", summary_markdown(summary_rows, refs))
    info = _experiment_info(cfg, opts, run_info, complete, train_wall, eval_wall, runs)
    write_json(out / "experiment.json", info)
    return info


def _experiment_info(
    cfg: ExperimentConfig,
    opts: ExperimentOptions,
    run_info: dict[str, Any],
    complete: bool,
    train_wall: float,
    eval_wall: float,
    runs: list[Run],
) -> dict[str, Any]:
    """``experiment.json``: the resolved grid, the commit of this call, the runs and the wall times."""
    return {
        "name": cfg.name,
        "config": to_mapping(cfg),
        "commit": source_commit(),
        "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "runs": run_info,
        "training_wall_time_s_this_call": train_wall,
        "training_wall_time_s_sum_of_runs": float(sum(float(v.get("wall_time_s", 0.0)) for v in run_info.values())),
        "evaluation_wall_time_s_this_call": eval_wall,
        "jobs": opts.jobs,
        "backend": opts.backend,
        "trained_to": min([int(v.get("timesteps", 0)) for v in run_info.values()] + [0] * (len(runs) - len(run_info))),
        "complete": complete,
    }


def _target_steps(cfg: ExperimentConfig, opts: ExperimentOptions) -> int:
    """The steps every run trains to in this call (``until``, at most the grid's); the options checked."""
    if opts.jobs < 1:
        raise ValidationError("--jobs", "an integer >= 1", opts.jobs)
    if opts.until is not None and opts.until < 1:
        raise ValidationError("--until", "an integer >= 1 (training steps per run)", opts.until)
    if opts.backend not in ("process", "ray"):
        raise ValidationError("--backend", "'process' or 'ray'", opts.backend)
    return cfg.timesteps if opts.until is None else min(int(opts.until), cfg.timesteps)


def _train_runs(cfg: ExperimentConfig, out: Path, runs: list[Run], target: int, opts: ExperimentOptions) -> None:
    """Train every run to ``target`` steps (with ``resume``, the finished ones are kept), ``jobs`` at a
    time, each in a fresh worker process."""
    tasks = []
    for r in runs:
        folder = r.folder(out)
        if opts.resume and _finished(folder, target):
            continue
        tasks.append((to_mapping(train_config(cfg, r, target)), os.path.abspath(folder), opts.resume))
    # the runs behind the shield are the long ones: they go first, so that the pool ends together
    tasks.sort(key=lambda t: not t[0]["shield"]["enabled"])
    workers = Workers(opts.jobs, opts.backend, opts.ray_address)
    for _ in run_tasks(tasks, _train_task, workers, fresh=True, desc="training runs", unit="run"):
        pass


def _write_training(cfg: ExperimentConfig, out: Path) -> None:
    """The learning curves (``curves.{csv,png,pdf}``) and the training table (``training.{json,md}``)
    of the runs' episode logs in ``out``."""
    curves = learning_curves(cfg, out)
    write_atomic(out / "curves.csv", _csv(curves))
    plot_curves(cfg, curves, out)
    training = training_table(cfg, out)
    write_json(out / "training.json", {"curve_every": cfg.curve_every, "rows": training})
    write_atomic(out / "training.md", training_markdown(training, cfg.curve_every))


def _run_info(runs: list[Run], out: Path) -> dict[str, Any]:
    """The ``run.json`` of every run that has one, by ``variant/driver/seed<k>``; its ``out`` (the run's
    folder, ``"."`` in its own ``run.json``) restated relative to ``out``, where ``experiment.json`` is."""
    info = {}
    for r in runs:
        path = r.folder(out) / "run.json"
        if path.is_file():
            run = json.loads(path.read_text())
            # "." of a run's own run.json, or an older run's absolute path of this folder
            if run.get("out") in (".", os.path.abspath(r.folder(out))):
                run["out"] = f"runs/{r.key}"
            info[r.key] = run
    return info


def _evaluate_agents(
    cfg: ExperimentConfig, out: Path, opts: ExperimentOptions
) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """Evaluate every trained agent and the references (``out/evaluation``); the summary rows and the
    references' result rows."""
    from .evaluate import evaluate

    agents = agent_controllers(cfg, out)
    controllers = list(agents) + list(cfg.evaluation.references)
    eval_rows = evaluate(
        controllers,
        list(cfg.evaluation.drivers),
        cfg.evaluation.episodes,
        cfg.evaluation.seed,
        out / EVALUATION,
        relative_to=str(out / EVALUATION),  # the names are relative to the records' folder already
        jobs=opts.jobs,
        backend=opts.backend,
        resume=opts.resume,
        scenario=cfg.scenario,
        steps=cfg.evaluation.steps,
        ray_address=opts.ray_address,
        random_start=cfg.evaluation.random_start,
    )
    refs = [r for r in eval_rows if r["controller"] in cfg.evaluation.references]
    return summarize(cfg, out, eval_rows, agents), refs


#: What ``dfmpc experiment`` writes into ``--out`` (removed first by ``--overwrite``).
EXPERIMENT_OUTPUTS = (
    "runs",
    "evaluation",
    "curves.csv",
    "training.json",
    "training.md",
    "summary.json",
    "summary.md",
    "experiment.json",
)


def experiment_command(name: str, out: str | Path, overwrite: bool, options: ExperimentOptions) -> int:
    """``dfmpc experiment``: the experiment checked before ``out`` is created (or cleared, with
    ``overwrite`` and neither ``resume`` nor ``report``), then :func:`run_experiment`; prints the
    training table and the summary."""
    from ..core.files import out_dir

    load_experiment(name)  # validate before creating the folder
    keep = options.resume or options.report
    folder = out_dir(out, resume=keep, overwrite=overwrite)
    if overwrite and not keep:
        from ..core.files import clear

        clear(folder, EXPERIMENT_OUTPUTS)  # a new grid: no earlier runs or episodes mixed in
    info = run_experiment(name, folder, options)
    _print_outcome(folder, info)
    return 0


def _print_outcome(out: Path, info: dict[str, Any]) -> None:
    """Print the training table and a report's or a grid's outcome (its summary table)."""
    print((out / "training.md").read_text())
    if info.get("report"):
        steps = sorted(int(v.get("timesteps", 0)) for v in info["runs"].values())
        trained = f", trained {steps[0]}-{steps[-1]} steps each" if steps else ""
        print(
            f"report of {out}: {len(steps)} of the grid's {info['n_runs']} runs have a finished stage{trained} "
            f"(of {info['config']['timesteps']}); nothing was trained or evaluated"
        )
        return
    print((out / "summary.md").read_text())
    print(
        f"{len(info['runs'])} runs (training {info['training_wall_time_s_sum_of_runs']:.0f} s summed over runs, "
        f"evaluation {info['evaluation_wall_time_s_this_call']:.0f} s) -> {out}/"
        "{curves.png,summary.md,experiment.json}"
    )
    if not info["complete"]:
        print(
            f"trained to {info['trained_to']} of {info['config']['timesteps']} steps per run (at least); "
            "the agents are evaluated once every run has all its steps (--resume, with a larger --until or none)"
        )
