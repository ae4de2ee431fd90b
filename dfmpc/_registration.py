"""Registration of ``dfmpc/Platoon-v0`` and the scenario family's ids with Gymnasium.

Gymnasium 1.x no longer loads entry-point plugins, so ``import dfmpc`` registers the environment.
To keep ``import dfmpc.core`` free of gymnasium (the set-math layer must not import it), the
registration runs right away when gymnasium is already imported, and otherwise as soon as
gymnasium is imported, through a one-shot import hook.  Both documented forms then work::

    import dfmpc, gymnasium as gym;  gym.make("dfmpc/Platoon-v0")
    import gymnasium as gym;         gym.make("dfmpc:dfmpc/Platoon-v0")
"""

from __future__ import annotations

import importlib.abc
import importlib.machinery
import sys
from types import ModuleType
from typing import Any, Sequence

ENV_ID = "dfmpc/Platoon-v0"
ENTRY_POINT = "dfmpc.envs.platoon:PlatoonEnv"
#: The shipped members of the scenario family other than the paper's platoon, one id each: the id and
#: its built-in scenario (``gym.make("dfmpc/Platoon-v0", scenario=...)`` takes any YAML).
FAMILY = {
    "dfmpc/Lane5-v0": "lane-5",
    "dfmpc/Lane5TwoAutomated-v0": "lane-5-two",
    "dfmpc/UncertainLight-v0": "light",
    "dfmpc/CutIn-v0": "cut-in",
}
#: Default episode length [steps] of the built-in paper scenario (configs/scenarios/paper.yaml).
DEFAULT_EPISODE_STEPS = 30


def register() -> None:
    """Register the environments (idempotent)."""
    from gymnasium.envs.registration import register as gym_register
    from gymnasium.envs.registration import registry

    for env_id, scenario in {ENV_ID: None, **FAMILY}.items():
        if env_id not in registry:
            gym_register(
                id=env_id,
                entry_point=ENTRY_POINT,
                max_episode_steps=DEFAULT_EPISODE_STEPS,
                disable_env_checker=False,
                kwargs={} if scenario is None else {"scenario": scenario},
            )


class _Loader(importlib.abc.Loader):
    def __init__(self, inner: importlib.abc.Loader) -> None:
        self._inner = inner

    def create_module(self, spec: importlib.machinery.ModuleSpec) -> ModuleType | None:
        return self._inner.create_module(spec)

    def exec_module(self, module: ModuleType) -> None:
        self._inner.exec_module(module)
        register()


class _Hook(importlib.abc.MetaPathFinder):
    def find_spec(self, fullname: str, path: Sequence[str] | None, target: Any = None) -> Any:
        if fullname != "gymnasium":
            return None
        sys.meta_path.remove(self)
        spec = importlib.machinery.PathFinder.find_spec(fullname, path)
        if spec is None:
            for finder in sys.meta_path:
                find = getattr(finder, "find_spec", None)
                if find is not None:
                    spec = find(fullname, path, target)
                    if spec is not None:
                        break
        if spec is not None and spec.loader is not None:
            spec.loader = _Loader(spec.loader)
        return spec


def install() -> None:
    if "gymnasium" in sys.modules:
        register()
    elif not any(isinstance(f, _Hook) for f in sys.meta_path):
        sys.meta_path.insert(0, _Hook())
