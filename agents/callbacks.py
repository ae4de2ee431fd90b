"""SB3 callbacks: per-episode safety log (CSV + TensorBoard ``safety/`` scalars) and checkpoints.

SB3's ``Monitor`` only copies the last step's ``info``; the environment keeps running episode
totals and the shield adds ``info["shield_episode"]`` at the end of each episode, so one row per
episode can be written from the final ``info`` alone.
"""

from __future__ import annotations

import csv
import os
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from .files import write_atomic

EPISODE_FIELDS = [
    "episode",
    "return",
    "env_return",
    "stage_cost",
    "length",
    "violations",
    "max_violation",
    "interventions",
    "mean_correction",
    "fallbacks",
    "solver_failures",
    "candidate_feasible_all",
    "assumption_failures",
    "timesteps",
]


class SafetyLogCallback(BaseCallback):
    """Writes ``episodes.csv`` (one row per finished training episode) and ``safety/*`` scalars.

    Columns: ``episode, return, env_return, stage_cost, length, violations, max_violation,
    interventions, mean_correction, fallbacks, solver_failures, candidate_feasible_all,
    assumption_failures, timesteps`` (``assumption_failures``: steps where the humans left the
    prediction sets).  ``return`` is what SB3's ``Monitor`` saw (the environment's reward, with the
    shield's correction penalty when ``beta > 0``), ``env_return`` the environment's own reward
    (``info["episode_return"]``) and ``stage_cost`` the MPC stage cost ``sum_k l(x_k, u_k)`` of the
    episode (``info["episode_stage_cost"]``, not Safety-Gymnasium's ``cost``).  Unshielded
    runs have zero interventions/fallbacks and ``candidate_feasible_all`` empty.
    """

    def __init__(self, path: str | Path, verbose: int = 0) -> None:
        super().__init__(verbose)
        self.path = Path(path)
        self.episodes = 0
        self._fh: Any = None
        self._writer: Any = None
        self._returns: dict[int, float] = {}
        self._lengths: dict[int, int] = {}

    def _on_training_start(self) -> None:
        new = not self.path.exists() or self.path.stat().st_size == 0
        self._fh = open(self.path, "a", newline="")
        self._writer = csv.DictWriter(self._fh, fieldnames=EPISODE_FIELDS)
        if new:
            self._writer.writeheader()
            self._fh.flush()

    def _on_step(self) -> bool:
        infos = self.locals.get("infos", [])
        dones = self.locals.get("dones", np.zeros(len(infos), dtype=bool))
        rewards = self.locals.get("rewards", np.zeros(len(infos)))
        for i, (info, done) in enumerate(zip(infos, dones)):
            self._returns[i] = self._returns.get(i, 0.0) + float(rewards[i])
            self._lengths[i] = self._lengths.get(i, 0) + 1
            shield = info.get("shield")
            if shield is not None:
                self.logger.record_mean("safety/intervention", float(shield["intervened"]))
                self.logger.record_mean("safety/correction", float(shield["correction"]))
                self.logger.record_mean("safety/solve_time_ms", 1e3 * float(shield["solve_time"]))
            self.logger.record_mean("safety/cost", float(info.get("cost", 0.0)))
            if not done:
                continue
            ep = info.get("shield_episode", {})
            row = {
                "episode": self.episodes,
                "return": info.get("episode", {}).get("r", self._returns[i]),
                "env_return": float(info.get("episode_return", float("nan"))),
                "stage_cost": float(info.get("episode_stage_cost", float("nan"))),
                "length": info.get("episode", {}).get("l", self._lengths[i]),
                "violations": int(info.get("episode_violations", ep.get("violations", 0))),
                "max_violation": float(info.get("episode_max_violation", ep.get("max_violation", 0.0))),
                "interventions": int(ep.get("interventions", 0)),
                "mean_correction": float(ep.get("mean_correction", 0.0)),
                "fallbacks": int(ep.get("fallbacks", 0)),
                "solver_failures": int(ep.get("solver_failures", 0)),
                "candidate_feasible_all": ep.get("candidate_feasible_all", ""),
                "assumption_failures": int(info.get("episode_assumption_failures", 0)),
                "timesteps": self.num_timesteps,
            }
            self._writer.writerow(row)
            self._fh.flush()
            os.fsync(self._fh.fileno())
            self.episodes += 1
            self._returns[i] = 0.0
            self._lengths[i] = 0
            for key in (
                "violations",
                "max_violation",
                "interventions",
                "mean_correction",
                "fallbacks",
                "solver_failures",
            ):
                self.logger.record(f"safety/episode_{key}", float(row[key]))
            if row["candidate_feasible_all"] != "":
                self.logger.record("safety/episode_candidate_feasible_all", float(bool(row["candidate_feasible_all"])))
        return True

    def _on_training_end(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None


class AtomicCheckpointCallback(BaseCallback):
    """Saves ``checkpoints/last.zip`` every ``every`` steps, atomically (temporary file, then rename)."""

    def __init__(self, folder: str | Path, every: int, verbose: int = 0) -> None:
        super().__init__(verbose)
        self.folder = Path(folder)
        self.every = max(1, int(every))

    def _on_step(self) -> bool:
        if self.num_timesteps % self.every < self.training_env.num_envs:
            save_atomic(self.model, self.folder / "last.zip")
        return True


def save_atomic(model: Any, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(path, model.save)
