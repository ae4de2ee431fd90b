"""SB3 callbacks: per-episode safety log (CSV + TensorBoard ``safety/`` scalars) and checkpoints.

SB3's ``Monitor`` only copies the last step's ``info``; the environment keeps running episode
totals and the shield adds ``info["shield_episode"]`` at the end of each episode, so one row per
episode can be written from the final ``info`` alone.
"""

from __future__ import annotations

import csv
import json
import os
import shutil
from pathlib import Path
from typing import Any, Callable

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from ..core.files import write_atomic

#: The episode totals that are also TensorBoard scalars (``safety/episode_<key>``).
EPISODE_SCALARS = ("violations", "max_violation", "interventions", "mean_correction", "fallbacks", "solver_failures")
#: The columns of ``episodes.csv``.
EPISODE_FIELDS = [
    "episode",
    "return",
    "env_return",
    "stage_cost",
    "length",
    *EPISODE_SCALARS,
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
                if "solve_time" in shield:  # the shield's timing option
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
            for key in EPISODE_SCALARS:
                self.logger.record(f"safety/episode_{key}", float(row[key]))
            if row["candidate_feasible_all"] != "":
                self.logger.record("safety/episode_candidate_feasible_all", float(bool(row["candidate_feasible_all"])))
        return True

    def _on_training_end(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None


class AtomicCheckpointCallback(BaseCallback):
    """A resumable checkpoint every ``every`` steps, in ``folder`` (``checkpoints/``):

    * ``last.zip``: the model (any SB3 ``load`` reads it; with ``meta``, also
      :func:`~dfmpc.agents.saved.load_agent` with its ``dfmpc.json``);
    * ``model-<t>.zip`` and, for off-policy learners, ``buffer-<t>.pkl`` (the replay buffer);
    * ``state.json``, written last: ``timesteps`` ``t``, the files above, the episodes in
      ``episodes.csv`` at ``t`` and what ``extra_state()`` returns (the Lagrangian multiplier, the
      wall time so far).  :func:`dfmpc.agents.train.train` with ``resume=True`` continues from it.

    A checkpoint is taken at the start of a rollout, after the learner's update on everything it
    collected, so that a resumed run has lost at most the episode in progress.  Every file is
    written atomically and the older ``model-*``/``buffer-*`` files are removed only after the
    new ``state.json``: an interruption at any moment leaves one complete checkpoint.
    """

    def __init__(
        self,
        folder: str | Path,
        every: int,
        episodes: Callable[[], int] | None = None,
        extra_state: Callable[[], dict[str, Any]] | None = None,
        verbose: int = 0,
        meta: Callable[[int], dict[str, Any]] | None = None,
    ) -> None:
        super().__init__(verbose)
        #: the ``dfmpc.json`` of a checkpoint's model at step ``t`` (its scaling, a residual agent's
        #: base): a checkpoint then loads and evaluates like the final ``model.zip``
        self.meta = meta
        self.folder = Path(folder)
        self.every = max(1, int(every))
        self.episodes = episodes or (lambda: 0)
        self.extra_state = extra_state or dict
        self._last = 0

    def _on_training_start(self) -> None:
        self._last = int(self.num_timesteps)

    def _on_rollout_start(self) -> None:
        t = int(self.num_timesteps)
        if t // self.every > self._last // self.every:
            self.save()

    def _on_step(self) -> bool:
        return True

    def save(self) -> None:
        t = int(self.model.num_timesteps)
        self.folder.mkdir(parents=True, exist_ok=True)
        model_name = f"model-{t}.zip"
        if self.meta is not None:
            from .saved import save_agent

            save_agent(self.model, self.folder / model_name, self.meta(t))
        else:
            save_atomic(self.model, self.folder / model_name)
        buffer_name = None
        if getattr(self.model, "replay_buffer", None) is not None:
            buffer_name = f"buffer-{t}.pkl"
            write_atomic(self.folder / buffer_name, self.model.save_replay_buffer)  # type: ignore[attr-defined]
        state = {"timesteps": t, "model": model_name, "buffer": buffer_name, "episodes": int(self.episodes())}
        state.update(self.extra_state())
        write_atomic(self.folder / "state.json", json.dumps(state, indent=2))
        write_atomic(self.folder / "last.zip", lambda tmp: shutil.copyfile(self.folder / model_name, tmp))
        for old in (*self.folder.glob("model-*.zip"), *self.folder.glob("buffer-*.pkl")):
            if old.name not in (model_name, buffer_name):
                old.unlink(missing_ok=True)
        self._last = t


def read_checkpoint(folder: str | Path) -> dict[str, Any] | None:
    """The state of the resumable checkpoint in ``folder``, or ``None`` when there is none."""
    folder = Path(folder)
    try:
        state = json.loads((folder / "state.json").read_text())
    except (OSError, json.JSONDecodeError):
        return None
    if not (folder / state["model"]).is_file():
        return None
    if state.get("buffer") and not (folder / state["buffer"]).is_file():
        return None
    return dict(state)


def save_atomic(model: Any, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(path, model.save)


class StopOnSignal(BaseCallback):
    """Ends ``model.learn`` cleanly at the next step after Ctrl-C (SIGINT) or SIGTERM.

    :meth:`request` is the signal handler: it only sets a flag, which this callback's ``_on_step``
    reads (returning ``False`` stops SB3's loop).  An exception raised from the handler, Python's
    default for SIGINT, can be lost: a C extension that checks for signals inside a long call (an LP,
    a BLAS kernel) may take the pending exception and go on.  A second Ctrl-C raises
    ``KeyboardInterrupt`` at once, for a loop that no longer reaches a step."""

    def __init__(self) -> None:
        super().__init__()
        self.requested = False

    def request(self, signum: int, frame: Any) -> None:
        import signal

        if self.requested and signum == signal.SIGINT:
            raise KeyboardInterrupt
        self.requested = True

    def _on_step(self) -> bool:
        return not self.requested
