"""The layers import only the layers below them (STYLE.md)."""

from __future__ import annotations

import subprocess
import sys

import pytest


def imported_after(code: str) -> set[str]:
    out = subprocess.run([sys.executable, "-c", code + "\nimport sys\nprint(' '.join(sorted(sys.modules)))"],
                         capture_output=True, text=True, check=True)
    return set(out.stdout.split())


@pytest.mark.parametrize("module", ["dfmpc.core", "dfmpc.core.polytope", "dfmpc.core.prediction", "dfmpc.core.checks",
                                    "dfmpc.core.trajectories", "dfmpc.core.worstcase", "dfmpc.core.scenario"])
def test_set_math_imports_no_cvxpy_or_gymnasium(module):
    mods = imported_after(f"import {module}")
    assert "cvxpy" not in mods and "gymnasium" not in mods and "torch" not in mods


def test_envs_do_not_import_the_ocp():
    mods = imported_after("import dfmpc.envs")
    assert not any(m.startswith(("dfmpc.ocp", "dfmpc.controllers", "dfmpc.agents")) for m in mods)
    assert "cvxpy" not in mods


def test_import_dfmpc_is_light_and_registers_the_env():
    mods = imported_after("import dfmpc")
    assert "cvxpy" not in mods and "gymnasium" not in mods
    mods = imported_after("import dfmpc, gymnasium as gym\nassert 'dfmpc/Platoon-v0' in gym.registry")
    assert "gymnasium" in mods
    imported_after("import gymnasium as gym, dfmpc\nassert 'dfmpc/Platoon-v0' in gym.registry")


def test_generic_top_level_names_are_not_installed():
    import importlib.util

    for name in ("envs", "agents", "controllers", "configs", "core", "ocp"):
        spec = importlib.util.find_spec(name)
        assert spec is None or "site-packages" not in str(spec.origin or spec.submodule_search_locations), name
