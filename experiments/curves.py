"""The learning curves and the training table of an experiment, from its runs' episode logs
(``episodes.csv``): per training-step bin, and over each run's last ``curve_every`` steps, the mean
and the 95 % interval over seeds of each metric."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from .experiment_config import ExperimentConfig, Run
from .intervals import mean_ci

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
CURVE_LABELS = {
    "return": "episode return",
    "stage_cost": "stage cost  sum l(x_k, u_k)",
    "violations": "violating steps / episode",
    "intervention_rate": "intervention rate",
    "mean_correction": "mean correction [m/s$^2$]",
}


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
