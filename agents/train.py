"""``dfmpc train``: Stable-Baselines3 agents (PPO, SAC, TD3) trained behind the DFMPC shield.

Readable top to bottom (CleanRL style), with explicit seeding::

    config  = load_train_config("ppo", overrides)     # configs/train/ppo.yaml + CLI flags
    env     = make_vec_env(make_env(config), ...)     # dfmpc/Platoon-v0 [+ DFMPCShield] + Monitor
    model   = PPO("MlpPolicy", env, **explicit hyperparameters)
    model.learn(total_timesteps, callback=[SafetyLogCallback, AtomicCheckpointCallback])

Outputs in ``--out DIR``: ``model.zip``, ``config.yaml`` (the resolved config), ``episodes.csv``
(one row per training episode), ``checkpoints/`` (``last.zip`` and the resumable state every
``checkpoint_every`` steps, see ``--resume``) and TensorBoard logs in ``tb/`` with the ``safety/``
scalars.

``torch.set_num_threads(1)`` is the default (SAC/TD3 are several times slower with more threads
on a machine with few cores, docs/records.md) and the device is the CPU.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, Optional

import gymnasium as gym
import numpy as np
import yaml

from ..core.config import from_mapping, load_yaml, to_mapping
from ..core.errors import ConfigError, ValidationError
from ..core.files import write_atomic
from ..core.threads import single_threaded_blas
from .callbacks import AtomicCheckpointCallback, SafetyLogCallback
from .lagrangian import CostPenalty, LagrangianCallback, LagrangianSection
from .learners import learner_class
from .saved import ScaledObservation, save_agent

if TYPE_CHECKING:
    from stable_baselines3.common.base_class import BaseAlgorithm

ALGOS = ("ppo", "sac", "td3")
#: What ``dfmpc train`` writes into ``--out`` (removed first by ``--overwrite``).
TRAIN_OUTPUTS = ("model.zip", "config.yaml", "episodes.csv", "checkpoints", "tb", "run.json", "state.json")


# ----------------------------------------------------------------------------- config
@dataclass(frozen=True)
class PPOHyperparameters:
    learning_rate: float = 3e-4
    n_steps: int = 256
    batch_size: int = 64
    n_epochs: int = 10
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_range: float = 0.2
    ent_coef: float = 0.0
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    net_arch: tuple[int, ...] = (64, 64)


@dataclass(frozen=True)
class OffPolicyHyperparameters:
    """What SB3's SAC and TD3 share (replay buffer, target networks, update schedule)."""

    learning_rate: float = 3e-4
    buffer_size: int = 100_000
    learning_starts: int = 100
    batch_size: int = 128
    tau: float = 0.005
    gamma: float = 0.99
    train_freq: int = 1
    gradient_steps: int = 1


@dataclass(frozen=True)
class SACHyperparameters(OffPolicyHyperparameters):
    ent_coef: str = "auto"
    net_arch: tuple[int, ...] = (64, 64)


@dataclass(frozen=True)
class TD3Hyperparameters(OffPolicyHyperparameters):
    learning_rate: float = 1e-3
    policy_delay: int = 2
    target_policy_noise: float = 0.2
    target_noise_clip: float = 0.5
    action_noise_sigma: float = 0.1  # Gaussian exploration noise on the normalised action
    net_arch: tuple[int, ...] = (64, 64)


@dataclass(frozen=True)
class EnvSection:
    scenario: str = "paper"
    driver: str = "uniform"
    options: dict[str, Any] = field(default_factory=dict)  # more gym.make keywords of dfmpc/Platoon-v0
    #: divide observations (p_x, v_x, p_o1, v_o1, p_o2, v_o2, k) by these [m, m/s, m, m/s, m, m/s, steps]
    observation_scale: tuple[float, ...] = (100.0, 10.0, 100.0, 10.0, 100.0, 10.0, 30.0)  # extended to a lane


@dataclass(frozen=True)
class ShieldSection:
    enabled: bool = True
    #: ``certified`` (every input certified, the correction not always minimal; fast) or ``exact``
    mode: Literal["certified", "exact"] = "certified"
    beta: float = 0.0  # reward shaping: - beta |u_0 - a|
    #: what SAC/TD3 store in the replay buffer: the policy's "proposed" action or the "applied" one
    learner_action: Literal["proposed", "applied"] = "proposed"


@dataclass(frozen=True)
class ResidualSection:
    """The policy's action as a correction of a base input (:class:`~dfmpc.agents.residual.ResidualDFMPC`)."""

    #: ``candidate`` (the shield's shifted candidate, no solve) or ``dfmpc`` (the DFMPC's solve per step)
    base: Literal["candidate", "dfmpc"] = "candidate"
    scale: float = 2.0  # the correction at action 1 [m/s^2]


@dataclass(frozen=True)
class TrainConfig:
    algo: Literal["ppo", "sac", "td3"] = "ppo"
    total_timesteps: int = 20_000
    seed: int = 0
    n_envs: int = 1
    vec_env: Literal["dummy", "subproc"] = "dummy"
    device: str = "cpu"
    torch_threads: int = 1
    checkpoint_every: int = 5_000
    policy: str = "MlpPolicy"
    env: EnvSection = EnvSection()
    shield: ShieldSection = ShieldSection()
    ppo: Optional[PPOHyperparameters] = None
    sac: Optional[SACHyperparameters] = None
    td3: Optional[TD3Hyperparameters] = None
    #: a Lagrangian multiplier on the episode cost (PPO-/SAC-Lagrangian, see dfmpc.agents.lagrangian)
    lagrangian: Optional[LagrangianSection] = None
    #: residual learning on top of the DFMPC (the action corrects a base input); off when absent
    residual: Optional[ResidualSection] = None

    def hyperparameters(self) -> Any:
        section = getattr(self, self.algo)
        if section is None:
            section = {"ppo": PPOHyperparameters, "sac": SACHyperparameters, "td3": TD3Hyperparameters}[self.algo]()
        return section


def default_config_path(algo: str) -> Path:
    return Path(str(resources.files("dfmpc.configs").joinpath("train", f"{algo}.yaml")))


#: The overrides :func:`load_train_config` takes (the flags of ``dfmpc train``).
OVERRIDES = ("timesteps", "seed", "n_envs", "shield", "shield_mode", "vec_env", "driver", "scenario")


def load_train_config(algo: str, path: str | None = None, **overrides: Any) -> TrainConfig:
    """Load ``configs/train/<algo>.yaml`` (or ``path``) and apply CLI overrides (``None`` = keep)."""
    if algo not in ALGOS:
        raise ValidationError("--algo", f"one of {list(ALGOS)}", algo)
    unknown = sorted(set(overrides) - set(OVERRIDES))
    if unknown:  # a misspelt override would otherwise train the YAML's value without a word
        raise ValidationError("overrides", f"keys among {list(OVERRIDES)}", unknown)
    data = load_yaml(path or default_config_path(algo))
    cfg = from_mapping(TrainConfig, data)
    if cfg.algo != algo:
        raise ConfigError("algo", f"'{algo}' (the --algo flag)", cfg.algo, f"in {path or default_config_path(algo)}")
    cfg = _with_run_overrides(cfg, overrides)
    cfg = _with_env_overrides(cfg, path, overrides)
    _check_train_config(cfg)
    return cfg


def _with_run_overrides(cfg: TrainConfig, overrides: dict[str, Any]) -> TrainConfig:
    """``cfg`` with the overrides of the run (timesteps, seed, environments, vectorisation) and of
    the shield (on or off, mode) applied."""
    changes: dict[str, Any] = {}
    if overrides.get("timesteps") is not None:
        changes["total_timesteps"] = int(overrides["timesteps"])
    if overrides.get("seed") is not None:
        changes["seed"] = int(overrides["seed"])
    if overrides.get("n_envs") is not None:
        changes["n_envs"] = int(overrides["n_envs"])
    cfg = dataclasses.replace(cfg, **changes)
    if overrides.get("shield") is not None:
        cfg = dataclasses.replace(cfg, shield=dataclasses.replace(cfg.shield, enabled=bool(overrides["shield"])))
    if overrides.get("shield_mode") is not None:
        if overrides["shield_mode"] not in ("certified", "exact"):
            raise ValidationError("--shield-mode", "one of ['certified', 'exact']", overrides["shield_mode"])
        cfg = dataclasses.replace(cfg, shield=dataclasses.replace(cfg.shield, mode=overrides["shield_mode"]))
    if overrides.get("vec_env") is not None:
        if overrides["vec_env"] not in ("dummy", "subproc"):
            raise ValidationError("--vec-env", "one of ['dummy', 'subproc']", overrides["vec_env"])
        cfg = dataclasses.replace(cfg, vec_env=overrides["vec_env"])
    elif overrides.get("n_envs") is not None and int(overrides["n_envs"]) > 1:
        cfg = dataclasses.replace(cfg, vec_env="subproc")  # --n-envs N: one process per environment
    return cfg


def _with_env_overrides(cfg: TrainConfig, path: str | None, overrides: dict[str, Any]) -> TrainConfig:
    """``cfg`` with the driver and scenario overrides applied; without a scenario override, a relative
    scenario path in the training YAML ``path`` made relative to that YAML's folder."""
    if overrides.get("driver") is not None:
        cfg = dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, driver=str(overrides["driver"])))
    if overrides.get("scenario") is not None:
        cfg = dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, scenario=str(overrides["scenario"])))
    elif path is not None:
        # a relative scenario path in a training YAML is relative to that YAML, not to the current folder
        scen = Path(cfg.env.scenario)
        if cfg.env.scenario.endswith((".yaml", ".yml")) and not scen.is_absolute():
            cfg = dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, scenario=str(Path(path).parent / scen)))
    return cfg


def _check_train_config(cfg: TrainConfig) -> None:
    """Raise on a config that cannot train, before any file is written: an unknown scenario or driver,
    no steps or environments, or a learner action or residual base that does not fit the shield."""
    from ..core.scenario import scenario_config

    scenario_config(cfg.env.scenario)  # a missing file or unknown name is an error now, before any file is written
    from ..envs.registry import DRIVERS

    if cfg.env.driver not in DRIVERS:  # checked here, before any file is written
        raise ValidationError("driver", f"one of {sorted(DRIVERS)}", cfg.env.driver)
    if cfg.total_timesteps < 1:
        raise ValidationError("total_timesteps", "an integer >= 1", cfg.total_timesteps)
    if cfg.n_envs < 1:
        raise ValidationError("n_envs", "an integer >= 1", cfg.n_envs)
    if cfg.shield.learner_action == "applied" and not cfg.shield.enabled:
        raise ValidationError("shield.learner_action", "'proposed' without the shield", "applied")
    learner_class(cfg.algo, cfg.shield.learner_action)  # PPO + applied is an error
    if cfg.residual is not None:
        if cfg.residual.base == "candidate" and not cfg.shield.enabled:
            raise ValidationError(
                "residual.base", "'dfmpc' without the shield (the candidate is the shield's)", "candidate"
            )
        if cfg.shield.learner_action == "applied":
            raise ValidationError(
                "shield.learner_action", "'proposed' with residual (the action is a correction)", "applied"
            )


# ----------------------------------------------------------------------------- environment
def build_env(
    env_cfg: EnvSection,
    shield: ShieldSection,
    render_mode: str | None = None,
    residual: ResidualSection | None = None,
    worker: bool = False,
) -> gym.Env:
    """``dfmpc/Platoon-v0`` [+ ``DFMPCShield``] [+ ``ResidualDFMPC``] + observation scaling (picklable
    via partial; the residual's base input, already in ``[-1, 1]``, is not scaled).

    It also limits BLAS to one thread in the process that builds it (a ``SubprocVecEnv`` worker):
    the shield's linear algebra is small, and threads of parallel environments compete for the cores.
    ``worker=True`` (a ``SubprocVecEnv`` worker) ignores SIGINT there: a terminal's Ctrl-C reaches
    the whole process group, and the parent stops the run, checkpoints and closes its workers."""
    single_threaded_blas()
    if worker:
        import signal

        signal.signal(signal.SIGINT, signal.SIG_IGN)  # a terminal's Ctrl-C is the parent's to handle
    # (importing any dfmpc module imports the package, which registers the environment)
    env = gym.make(
        "dfmpc/Platoon-v0",
        scenario=env_cfg.scenario,
        driver=env_cfg.driver,
        render_mode=render_mode,
        **dict(env_cfg.options),
    )
    if shield.enabled:
        from .shield import DFMPCShield

        env = DFMPCShield(env, mode=shield.mode, beta=shield.beta, timing=True)
    if residual is not None:
        from .residual import ResidualDFMPC

        env = ResidualDFMPC(env, base=residual.base, scale=residual.scale)
    return ScaledObservation(env, observation_scale(env_cfg, residual))


#: The default scaling: the platoon's (p_x, v_x, p_o1, v_o1, p_o2, v_o2, k).
PLATOON_SCALE = (100.0, 10.0, 100.0, 10.0, 100.0, 10.0, 30.0)


def observation_scale(env_cfg: EnvSection, residual: ResidualSection | None) -> tuple[float, ...]:
    """The scaling of the policy's observation (one more entry, 1, for a residual's base input).  The
    default (the platoon's) is extended to a lane of any size: 100 m for every position, 10 m/s for
    every speed, 1 for an event's indicator, 30 steps for ``k``; with the env option
    ``observe_input``, a scale that ends at ``k`` is extended by ``U``'s largest magnitude for
    ``u_(k-1)``."""
    from ..core.scenario import load_scenario

    scale = tuple(float(s) for s in env_cfg.observation_scale)
    sc = load_scenario(env_cfg.scenario)
    pairs = (sc.n_x + sc.without_events.n_o) // 2
    events = sc.n_o - sc.without_events.n_o
    if scale == PLATOON_SCALE and sc.lane is not None and 2 * pairs + events + 1 != len(scale):
        scale = (100.0, 10.0) * pairs + (1.0,) * events + (30.0,)
    if env_cfg.options.get("observe_input") and len(scale) == sc.n_x + sc.n_o + 1:
        lo, hi = sc.U.bounding_box()  # u_(k-1), by U's largest magnitude
        scale = (*scale, *(float(v) for v in np.maximum(np.abs(lo), np.abs(hi))))
    return (*scale, *((1.0,) if residual is not None else ()))


def make_env_fn(cfg: TrainConfig) -> Any:
    return functools.partial(build_env, cfg.env, cfg.shield, residual=cfg.residual, worker=cfg.vec_env == "subproc")


# ----------------------------------------------------------------------------- training
def train(cfg: TrainConfig, out: Path, progress_bar: bool = True, resume: bool = False) -> dict[str, Any]:
    """Train one agent; returns a summary (also printed by the CLI).

    With ``resume=True`` a run with a checkpoint in ``out/checkpoints`` (see
    :class:`~dfmpc.agents.callbacks.AtomicCheckpointCallback`) continues from it: the model, the
    replay buffer, the Lagrangian multiplier, the episode log up to the checkpoint and the wall
    time so far are restored and the remaining steps are trained.  The environments restart with
    a fresh episode from a seed drawn from ``(seed, t)``, so a resumed run is reproducible but
    not step-for-step the run that was not interrupted.  Without a checkpoint it starts afresh.
    """
    import torch

    torch.set_num_threads(cfg.torch_threads)
    out.mkdir(parents=True, exist_ok=True)
    state = _checkpoint_to_resume(cfg, out, resume)
    write_atomic(out / "config.yaml", yaml.safe_dump(to_mapping(cfg), sort_keys=False))
    done = int(state["timesteps"]) if state is not None else 0
    env_seed = cfg.seed if state is None else int(np.random.SeedSequence([cfg.seed, done]).generate_state(1)[0])
    venv = _vec_env(cfg, env_seed)
    lagrangian = LagrangianCallback(cfg.lagrangian) if cfg.lagrangian is not None else None
    if state is None:
        model = _new_model(cfg, venv, out)
    else:
        model = _resumed_model(cfg, venv, out, state, env_seed, lagrangian)
    wall_before = float(state.get("wall_time_s", 0.0)) if state is not None else 0.0
    log = SafetyLogCallback(out / "episodes.csv")
    log.episodes = int(state["episodes"]) if state is not None else 0
    t0 = time.perf_counter()

    def extra_state() -> dict[str, Any]:
        extra: dict[str, Any] = {"wall_time_s": wall_before + time.perf_counter() - t0}
        if lagrangian is not None:
            extra["lagrangian"] = lagrangian.state()
        return extra

    checkpoint = AtomicCheckpointCallback(
        out / "checkpoints",
        cfg.checkpoint_every,
        episodes=lambda: log.episodes,
        extra_state=extra_state,
        meta=lambda t: agent_meta(cfg, t),
    )
    callbacks: list[Any] = [log, checkpoint] + ([lagrangian] if lagrangian is not None else [])
    interrupted = _learn(model, cfg, callbacks, done, fresh=state is None, progress_bar=progress_bar)
    if cfg.total_timesteps > done:  # the end of a run is a checkpoint too: it can be trained on (--resume)
        checkpoint.save()
    wall = wall_before + time.perf_counter() - t0
    save_agent(model, out / "model.zip", agent_meta(cfg, int(model.num_timesteps)))
    try:
        venv.close()
    except (EOFError, BrokenPipeError, ConnectionResetError):  # workers already ended by the Ctrl-C
        pass
    return _run_summary(out, model, lagrangian, wall, interrupted, done if state is not None else None)


def _checkpoint_to_resume(cfg: TrainConfig, out: Path, resume: bool) -> dict[str, Any] | None:
    """The checkpoint state a resumed run continues from (its config checked to be the run's), or
    ``None``: not resuming, or nothing to resume (said on stdout)."""
    from .callbacks import read_checkpoint

    ckpt_dir = out / "checkpoints"
    state = read_checkpoint(ckpt_dir) if resume else None
    if state is not None:
        _check_same_run(out, cfg)
    elif resume:
        print(f"dfmpc train: --resume, but {ckpt_dir} holds no checkpoint: training from step 0", flush=True)
    return state


def _vec_env(cfg: TrainConfig, seed: int) -> Any:
    """The SB3 vector env of ``cfg`` seeded with ``seed`` (with the Lagrangian's cost penalty when
    there is one)."""
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    vec_cls = SubprocVecEnv if cfg.vec_env == "subproc" else DummyVecEnv
    # the Lagrangian penalty sits outside Monitor: the episode log keeps the environment's own reward
    wrapper = CostPenalty if cfg.lagrangian is not None else None
    return make_vec_env(make_env_fn(cfg), n_envs=cfg.n_envs, seed=seed, vec_env_cls=vec_cls, wrapper_class=wrapper)


def _learner(cfg: TrainConfig) -> Any:
    """The SB3 class that learns ``cfg`` (with the applied action in the replay buffer, if asked)."""
    return learner_class(cfg.algo, cfg.shield.learner_action if cfg.shield.enabled else "proposed")


def _new_model(cfg: TrainConfig, venv: Any, out: Path) -> BaseAlgorithm:
    """A fresh learner of ``cfg``'s hyperparameters (TD3 with Gaussian action noise); the episode log
    and the checkpoints of an earlier run in ``out`` are removed."""
    from stable_baselines3.common.noise import NormalActionNoise

    hp: dict[str, Any] = dataclasses.asdict(cfg.hyperparameters())
    common: dict[str, Any] = dict(
        seed=cfg.seed,
        device=cfg.device,
        verbose=0,
        tensorboard_log=str(out / "tb"),
        policy_kwargs={"net_arch": list(hp.pop("net_arch"))},
    )
    if cfg.algo == "td3":
        sigma = hp.pop("action_noise_sigma")
        assert venv.action_space.shape is not None
        n_act = venv.action_space.shape[0]
        common["action_noise"] = NormalActionNoise(mean=np.zeros(n_act), sigma=sigma * np.ones(n_act))
    model = _learner(cfg)(cfg.policy, venv, **hp, **common)
    csv_path = out / "episodes.csv"
    if csv_path.exists():
        csv_path.unlink()
    for old in (out / "checkpoints").glob("*"):
        if old.is_file():
            old.unlink()
    return model


def _resumed_model(
    cfg: TrainConfig, venv: Any, out: Path, state: dict[str, Any], seed: int, lagrangian: Any
) -> BaseAlgorithm:
    """The learner of the checkpoint ``state`` on ``venv`` (re-seeded with ``seed``), with its replay
    buffer and Lagrangian multiplier; the episode log cut back to the checkpoint."""
    ckpt_dir = out / "checkpoints"
    # force_reset: the resumed run starts a fresh episode
    model = _learner(cfg).load(ckpt_dir / state["model"], env=venv, device=cfg.device, force_reset=True)
    if state.get("buffer"):
        model.load_replay_buffer(ckpt_dir / state["buffer"])  # type: ignore[attr-defined]
    model.set_random_seed(seed)
    _truncate_csv(out / "episodes.csv", int(state["episodes"]))
    if lagrangian is not None and state.get("lagrangian"):
        lagrangian.restore(state["lagrangian"])
    return model


def _learn(
    model: BaseAlgorithm, cfg: TrainConfig, callbacks: list[Any], done: int, fresh: bool, progress_bar: bool
) -> bool:
    """``model.learn`` for the steps of ``cfg`` after ``done``; ``True`` when Ctrl-C or SIGTERM (``kill``,
    a scheduler's preemption) interrupted it (the callers then write a full resumable checkpoint of
    where the run is; the episode in progress is lost)."""
    import signal
    import threading

    remaining = cfg.total_timesteps - done
    if remaining <= 0:  # a finished run: nothing to learn (and no empty progress bar)
        return False
    if cfg.algo == "ppo":  # PPO learns whole rollouts: the progress bar counts the steps it will run
        rollout = int(cfg.hyperparameters().n_steps) * cfg.n_envs
        remaining = -(-remaining // rollout) * rollout
    from .callbacks import StopOnSignal

    stop = StopOnSignal()  # last: the step it ends has been logged and checkpointed by the others
    previous: dict[Any, Any] = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):  # SIGTERM (kill, a scheduler) checkpoints as Ctrl-C does
            previous[sig] = signal.signal(sig, stop.request)
    try:
        model.learn(
            total_timesteps=remaining,
            callback=[*callbacks, stop],
            progress_bar=progress_bar,
            tb_log_name=f"{cfg.algo}{'_shield' if cfg.shield.enabled else ''}",
            reset_num_timesteps=fresh,
        )
    except KeyboardInterrupt:
        return True
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return stop.requested


def _run_summary(
    out: Path, model: BaseAlgorithm, lagrangian: Any, wall: float, interrupted: bool, resumed_from: int | None
) -> dict[str, Any]:
    """The summary of a run: its episode log's totals (:func:`summarize`), the Lagrangian multiplier,
    the wall time and the steps trained."""
    summary = summarize(out / "episodes.csv")
    if lagrangian is not None:
        summary["lagrangian_multiplier"] = lagrangian.multiplier
        summary["lagrangian_updates"] = len(lagrangian.history)
    summary.update(
        {
            "wall_time_s": wall,
            "steps_per_s": model.num_timesteps / wall if wall > 0 else float("nan"),
            "timesteps": int(model.num_timesteps),
            "interrupted": interrupted,
            "resumed_from": resumed_from,
            "out": str(out),
        }
    )
    return summary


def _check_same_run(out: Path, cfg: TrainConfig) -> None:
    """A resumed run keeps its config; only ``total_timesteps`` may grow (to train on)."""
    path = out / "config.yaml"
    if not path.is_file():
        return
    saved = yaml.safe_load(path.read_text()) or {}
    now = yaml.safe_load(yaml.safe_dump(to_mapping(cfg), sort_keys=False))
    for key in sorted(set(saved) | set(now)):
        if key != "total_timesteps" and saved.get(key) != now.get(key):
            raise ValidationError(
                f"resume: {key}",
                f"{saved.get(key)!r} (the checkpointed run's, in {path})",
                now.get(key),
                "a resumed run keeps its config; start a new one in another --out DIR",
            )


def _truncate_csv(path: Path, rows: int) -> None:
    """Keep the header and the first ``rows`` episodes of ``episodes.csv`` (those before the checkpoint)."""
    if not path.exists():
        return
    lines = path.read_text().splitlines(keepends=True)
    write_atomic(path, "".join(lines[: 1 + rows]))


def agent_meta(cfg: TrainConfig, timesteps: int) -> dict[str, Any]:
    """What ``model.zip`` carries in its ``dfmpc.json`` (see :mod:`dfmpc.agents.saved`)."""
    return {
        "algo": cfg.algo,
        "observation_scale": list(observation_scale(cfg.env, cfg.residual)),
        "env": to_mapping(cfg.env),
        "shield": to_mapping(cfg.shield),
        "residual": to_mapping(cfg.residual) if cfg.residual is not None else None,
        "lagrangian": to_mapping(cfg.lagrangian) if cfg.lagrangian is not None else None,
        "seed": cfg.seed,
        "timesteps": timesteps,
    }


def summarize(csv_path: Path) -> dict[str, Any]:
    import csv

    rows = list(csv.DictReader(open(csv_path))) if csv_path.exists() else []
    if not rows:
        return {"episodes": 0}
    viol = [int(r["violations"]) for r in rows]
    return {
        "episodes": len(rows),
        "episodes_with_violation": int(sum(v > 0 for v in viol)),
        "violations": int(sum(viol)),
        "max_violation": max(float(r["max_violation"]) for r in rows),
        "interventions": int(sum(int(r["interventions"]) for r in rows)),
        "fallbacks": int(sum(int(r["fallbacks"]) for r in rows)),
        "mean_return_last10": float(np.mean([float(r["return"]) for r in rows[-10:]])),
    }


@dataclass(frozen=True)
class TrainOptions:
    """What ``dfmpc train`` trains (its options but ``--out`` and ``--overwrite``): the training YAML
    ``train_config`` (default ``configs/train/<algo>.yaml``) with every option that is not ``None``
    put over it (:func:`load_train_config`); ``resume`` continues the run in ``--out`` from its
    checkpoint."""

    algo: str
    train_config: str | None = None
    timesteps: int | None = None
    seed: int | None = None
    shield: bool | None = None
    shield_mode: str | None = None
    driver: str | None = None
    scenario: str | None = None
    n_envs: int | None = None
    vec_env: str | None = None
    resume: bool = False

    def config(self) -> TrainConfig:
        """The resolved and checked training config."""
        return load_train_config(
            self.algo,
            self.train_config,
            timesteps=self.timesteps,
            seed=self.seed,
            shield=self.shield,
            driver=self.driver,
            n_envs=self.n_envs,
            scenario=self.scenario,
            shield_mode=self.shield_mode,
            vec_env=self.vec_env,
        )


def train_command(out: str | Path, overwrite: bool, options: TrainOptions) -> int:
    """``dfmpc train``: the config resolved and checked before ``out`` is created (or cleared, with
    ``overwrite``), then :func:`train`; prints what it trains and the outcome."""
    from ..core.files import out_dir as _out_dir

    cfg = options.config()
    saved = Path(out) / "config.yaml"
    if options.resume and options.timesteps is None and saved.is_file():
        # the run continues as it was started: its own total, not the YAML's default
        total = (yaml.safe_load(saved.read_text()) or {}).get("total_timesteps")
        if isinstance(total, int) and total >= 1:
            cfg = dataclasses.replace(cfg, total_timesteps=total)
    folder = _out_dir(out, resume=options.resume, overwrite=overwrite)
    if overwrite and not options.resume:
        from ..core.files import clear

        clear(folder, TRAIN_OUTPUTS)  # a new run: no old TensorBoard events or checkpoints mixed in
    print(f"dfmpc train: {_plan(cfg)} -> {folder}")
    summary = train(cfg, folder, resume=options.resume)
    return _report(cfg, folder, summary)


def _plan(cfg: TrainConfig) -> str:
    """What a run trains, in words (PPO's budget rounded up to whole rollouts, as SB3 runs it)."""
    steps = f"{cfg.total_timesteps} steps"
    if cfg.algo == "ppo":  # PPO learns from whole rollouts: SB3 rounds the budget up to them
        rollout = int(cfg.hyperparameters().n_steps) * cfg.n_envs
        runs = -(-cfg.total_timesteps // rollout) * rollout
        if runs != cfg.total_timesteps:
            steps = f"{cfg.total_timesteps} steps asked, {runs} run (whole PPO rollouts of {rollout})"
    return (
        f"{cfg.algo.upper()} "
        f"{f'behind the DFMPC shield ({cfg.shield.mode})' if cfg.shield.enabled else 'without shield'}, "
        f"{steps}, driver {cfg.env.driver}, seed {cfg.seed}, {cfg.n_envs} env(s) ({cfg.vec_env})"
    )


def _report(cfg: TrainConfig, out: Path, summary: dict[str, Any]) -> int:
    """Print how a run ended; the exit code (130 when interrupted)."""
    resumed = summary.get("resumed_from")
    if resumed is not None and resumed >= cfg.total_timesteps:
        print(f"the run in {out} has trained {resumed} steps already: nothing to do (a larger --timesteps trains on)")
        return 0
    if resumed is not None:
        print(f"resumed from the checkpoint at {resumed} steps")
    if summary.get("interrupted"):
        print(
            f"interrupted at {summary['timesteps']} steps: checkpoint written to {out / 'checkpoints'}; continue with "
            f"dfmpc train --algo {cfg.algo} --out {out} --resume (and the same options)",
            flush=True,
        )
        return 130
    print(
        f"done in {summary['wall_time_s']:.0f} s ({summary['steps_per_s']:.0f} steps/s): "
        f"{summary.get('episodes', 0)} episodes, {summary.get('violations', 0)} violating steps, "
        f"{summary.get('interventions', 0)} interventions, {summary.get('fallbacks', 0)} fallbacks"
    )
    print(f"model: {out / 'model.zip'}   log: {out / 'episodes.csv'}   tensorboard --logdir {out / 'tb'}")
    return 0
