"""A saved agent that carries what it needs: ``model.zip`` with its observation scaling inside.

``dfmpc train`` writes ``model.zip`` with an extra member ``dfmpc.json`` (SB3 ignores members it
does not know, so ``PPO.load("model.zip")`` still works)::

    {"format": 1, "algo": "sac", "observation_scale": [100, 10, ...], "env": {...},
     "shield": {...}, "timesteps": 20000, "dfmpc_version": "0.1.0"}

:func:`load_agent` reads it, picks the SB3 class, and returns an :class:`Agent` whose
:meth:`~Agent.predict` takes the environment's raw observation, so the model can be moved or
copied alone.  A model without ``dfmpc.json`` (saved by SB3 directly, or by an older ``dfmpc``)
takes its scaling from a ``config.yaml`` next to it, or from ``observation_scale=``; with
neither, loading stops with an error instead of feeding unscaled observations to the network.
An algorithm prefix that does not match the saved model (``ppo:`` on a SAC model) is an error
that names both.

:class:`ScaledObservation` is the public wrapper that applies the same scaling to an
environment (``agent.wrap(env)``), for users who call ``agent.model`` themselves.
"""

from __future__ import annotations

import json
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from ..core.errors import ValidationError

ALGOS = ("ppo", "sac", "td3")
META_NAME = "dfmpc.json"
META_FORMAT = 1

#: Keys of SB3's saved ``data`` member that only one algorithm has (for models without dfmpc.json).
_SIGNATURES = {"ppo": ("clip_range", "n_epochs"), "sac": ("target_entropy", "ent_coef"), "td3": ("policy_delay",)}


class ScaledObservation(gym.ObservationWrapper):
    """Divide the observation by fixed constants (no running statistics to save).

    ``scale`` has one positive entry per observation entry; the observation space is scaled
    with it.  The scaling a model was trained with is in its ``dfmpc.json`` (:func:`load_agent`).
    """

    def __init__(self, env: gym.Env, scale: Any) -> None:
        super().__init__(env)
        space = env.observation_space
        assert isinstance(space, gym.spaces.Box)
        self.scale = _check_scale(scale, space.shape, "observation_scale")
        self.observation_space = gym.spaces.Box(space.low / self.scale, space.high / self.scale, dtype=np.float32)

    def observation(self, observation: np.ndarray) -> np.ndarray:
        return (observation / self.scale).astype(np.float32)


def _check_scale(scale: Any, shape: tuple[int, ...] | None, field: str) -> np.ndarray:
    arr = np.asarray(scale, dtype=np.float32).reshape(-1)
    if shape is not None and arr.shape != tuple(shape):
        raise ValidationError(field, f"{int(np.prod(shape or (0,)))} entries", list(np.asarray(scale).tolist()))
    if not np.all(np.isfinite(arr)) or np.any(arr <= 0):
        raise ValidationError(field, "finite positive numbers", list(np.asarray(scale).tolist()))
    return arr


def save_agent(model: Any, path: str | Path, meta: dict[str, Any]) -> None:
    """``model.save(path)`` plus the ``dfmpc.json`` member (written into a temporary file, then renamed).

    ``meta`` must hold ``algo`` and ``observation_scale``; everything else is kept as given.
    """
    from ..core.files import write_atomic

    if meta.get("algo") not in ALGOS:
        raise ValidationError("meta.algo", f"one of {list(ALGOS)}", meta.get("algo"))
    _check_scale(meta.get("observation_scale"), None, "meta.observation_scale")
    from importlib.metadata import PackageNotFoundError, version

    try:
        dfmpc_version = version("dfmpc")
    except PackageNotFoundError:  # pragma: no cover - running from a checkout without install
        dfmpc_version = "unknown"
    data = {"format": META_FORMAT, "dfmpc_version": dfmpc_version, **meta}
    data["observation_scale"] = [float(s) for s in meta["observation_scale"]]

    def write(tmp: Path) -> None:
        model.save(tmp)
        with zipfile.ZipFile(tmp, "a") as zf:
            zf.writestr(META_NAME, json.dumps(data, indent=2, default=str))

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(path, write)


def read_meta(path: str | Path) -> dict[str, Any] | None:
    """The ``dfmpc.json`` of a saved model, or ``None`` when it has none."""
    with zipfile.ZipFile(path) as zf:
        if META_NAME not in zf.namelist():
            return None
        return dict(json.loads(zf.read(META_NAME)))


def saved_algo(path: str | Path) -> str | None:
    """The algorithm of a saved model: from ``dfmpc.json``, else from the keys of SB3's ``data``."""
    meta = read_meta(path)
    if meta is not None:
        return str(meta["algo"])
    try:
        with zipfile.ZipFile(path) as zf:
            data = json.loads(zf.read("data"))
    except (KeyError, json.JSONDecodeError, zipfile.BadZipFile):
        return None
    found = [a for a, keys in _SIGNATURES.items() if all(k in data for k in keys)]
    return found[0] if len(found) == 1 else None


@dataclass
class Agent:
    """A loaded SB3 model with its observation scaling: ``predict`` takes raw observations."""

    algo: str
    model: Any
    observation_scale: np.ndarray
    meta: dict[str, Any]
    path: str

    def predict(
        self,
        observation: Any,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        """``(action, state)`` for a raw observation of ``dfmpc/Platoon-v0`` (one, or a batch of
        them), as SB3's ``predict`` returns them; the action is normalised to ``[-1, 1]``."""
        raw = np.asarray(observation, dtype=np.float64)
        n = self.observation_scale.size
        if raw.shape[-1:] != (n,) or raw.ndim > 2:
            raise ValidationError("observation", f"an array of shape ({n},) or (batch, {n})", raw.shape)
        if not np.all(np.isfinite(raw)):
            raise ValidationError("observation", "finite values (no NaN or inf)", observation)
        obs = (raw / self.observation_scale).astype(np.float32)
        action, state = self.model.predict(obs, state=state, episode_start=episode_start, deterministic=deterministic)
        return np.asarray(action, dtype=np.float32), state

    def wrap(self, env: gym.Env) -> ScaledObservation:
        """``env`` with the observation scaling this agent was trained with."""
        return ScaledObservation(env, self.observation_scale)

    def reset(self) -> None:  # the agents are memoryless (MlpPolicy)
        pass


def load_agent(path: str | Path, algo: str | None = None, observation_scale: Any = None) -> Agent:
    """Load a saved agent (a ``model.zip`` or the folder holding one).

    ``algo`` (``"ppo"``, ``"sac"``, ``"td3"``; default: the saved one) must match the model.
    ``observation_scale`` overrides the saved scaling.  A model that carries none (no ``dfmpc.json``
    inside, no ``config.yaml`` next to it: a model you saved with SB3 yourself) is taken to have been
    trained on the environment's raw observations (scale 1, with a warning that says so); pass
    ``observation_scale=`` if it saw scaled ones (``dfmpc train`` divides them by ``[100, 10, 100, 10,
    100, 10, 30]``).

    Loading unpickles parts of the zip, as SB3's ``load`` does: a ``model.zip`` from an untrusted
    source can run code on your machine.  Load only models you trust.
    """
    p = Path(path)
    if p.is_dir():
        p = p / "model.zip"
    if not p.is_file():
        raise ValidationError("model", "an existing SB3 model file (model.zip)", str(p))
    if not zipfile.is_zipfile(p):
        raise ValidationError("model", "an SB3 model zip file", f"{p} (not a zip file)")
    if algo is not None and algo not in ALGOS:
        raise ValidationError("algo", f"one of {list(ALGOS)}", algo)
    saved = saved_algo(p)
    if algo is not None and saved is not None and algo != saved:
        raise ValidationError(
            "algo", f"'{saved}' (the algorithm {p} was trained with)", f"'{algo}' (prefix {algo}:{p})"
        )
    chosen = algo or saved
    if chosen is None:
        raise ValidationError("algo", f"one of {list(ALGOS)} (it cannot be read from {p})", None)
    meta = read_meta(p) or {}
    scale = observation_scale if observation_scale is not None else meta.get("observation_scale")
    if scale is None:
        cfg = p.with_name("config.yaml")
        if cfg.is_file():  # a model saved by an older dfmpc train: its resolved config sits next to it
            import yaml

            scale = ((yaml.safe_load(cfg.read_text()) or {}).get("env") or {}).get("observation_scale")
            meta = {"algo": chosen, "observation_scale": scale, "source": str(cfg)}
    from stable_baselines3 import PPO, SAC, TD3

    cls: Any = {"ppo": PPO, "sac": SAC, "td3": TD3}[chosen]
    model = cls.load(str(p), device="cpu")
    n_obs = model.observation_space.shape
    if scale is None:  # a plain SB3 model: trained on the raw observations, said where it is used
        import warnings

        warnings.warn(
            f"{p} carries no observation scaling (no dfmpc.json inside, no config.yaml next to it): its "
            "observations are taken raw (observation_scale=1); dfmpc train's agents saw them divided by "
            "[100, 10, 100, 10, 100, 10, 30]: pass observation_scale= if yours did too",
            UserWarning,
            stacklevel=2,
        )
        scale = [1.0] * int(np.prod(n_obs))
        meta = {"algo": chosen, "observation_scale": scale, "source": "default (raw observations)"}
    return Agent(chosen, model, _check_scale(scale, n_obs, "observation_scale"), meta, str(p))
