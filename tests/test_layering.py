"""The layers import only the layers below them (the README's Layout)."""

from __future__ import annotations

import subprocess
import sys

import pytest


def imported_after(code: str) -> set[str]:
    out = subprocess.run(
        [sys.executable, "-c", code + "\nimport sys\nprint(' '.join(sorted(sys.modules)))"],
        capture_output=True,
        text=True,
        check=True,
    )
    return set(out.stdout.split())


@pytest.mark.parametrize(
    "module",
    [
        "dfmpc.core",
        "dfmpc.core.polytope",
        "dfmpc.core.prediction",
        "dfmpc.core.checks",
        "dfmpc.core.trajectories",
        "dfmpc.core.worstcase",
        "dfmpc.core.scenario",
    ],
)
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


GENERIC = ("envs", "agents", "controllers", "configs", "core", "ocp", "experiments")


def test_generic_top_level_names_are_not_installed(tmp_path):
    """The wheel that setuptools builds from the tree (as pip does for a non-editable install) holds
    the one import name ``dfmpc``: every layer folder's modules land under it, and a process importing
    from the unpacked wheel finds the layers there and none of the generic names."""
    import os
    import shutil
    import zipfile

    src = tmp_path / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, src / name)
    for folder in sorted({*LAYERS, "dfmpc", "configs"}):  # a folder the build needs besides these fails it
        shutil.copytree(ROOT / folder, src / folder, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    build = "import sys, setuptools.build_meta as b; b.build_wheel(sys.argv[1])"
    subprocess.run([sys.executable, "-c", build, str(tmp_path / "dist")], cwd=src, capture_output=True, check=True)
    (wheel,) = (tmp_path / "dist").glob("*.whl")
    with zipfile.ZipFile(wheel) as zf:
        names = set(zf.namelist())
        zf.extractall(tmp_path / "site")
    dist_info = "-".join(wheel.name.split("-")[:2]) + ".dist-info"  # dfmpc-<version>-py3-none-any.whl
    assert {n.split("/")[0] for n in names} == {"dfmpc", dist_info}
    for folder, (package, _) in LAYERS.items():
        modules = [p.relative_to(ROOT / folder).as_posix() for p in (ROOT / folder).rglob("*.py")]
        missing = [m for m in modules if f"{package.replace('.', '/')}/{m}" not in names]
        assert modules and not missing, (folder, missing)
    site = str(tmp_path / "site")
    probe = (
        "import importlib.util, dfmpc.core, dfmpc.envs\n"
        "print(dfmpc.core.__file__, dfmpc.envs.__file__)\n"
        f"print(*[n for n in {GENERIC!r} if importlib.util.find_spec(n) is not None])"
    )
    env = {**os.environ, "PYTHONPATH": site}
    out = subprocess.run([sys.executable, "-c", probe], cwd=tmp_path, env=env, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    files, generic = (out.stdout.splitlines() + [""])[:2]
    assert all(f.startswith(site) for f in files.split()) and len(files.split()) == 2, files
    assert generic == "", generic


# ----------------------------------------------------------------------------- static import graph
import ast  # noqa: E402
from pathlib import Path  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
#: folder -> (import name, the layers it may import); the house of the README's Layout
LAYERS = {
    "core": ("dfmpc.core", {"dfmpc.core"}),
    "ocp": ("dfmpc.ocp", {"dfmpc.core", "dfmpc.ocp"}),
    "controllers": ("dfmpc.controllers", {"dfmpc.core", "dfmpc.ocp", "dfmpc.controllers"}),
    "envs": ("dfmpc.envs", {"dfmpc.core", "dfmpc.envs"}),
    "agents": ("dfmpc.agents", {"dfmpc.core", "dfmpc.ocp", "dfmpc.controllers", "dfmpc.envs", "dfmpc.agents"}),
    "experiments": (
        "dfmpc.experiments",
        {
            "dfmpc.core",
            "dfmpc.ocp",
            "dfmpc.controllers",
            "dfmpc.envs",
            "dfmpc.agents",
            "dfmpc.experiments",
            "dfmpc.configs",
        },
    ),
}


def _imports(path: Path, package: str) -> list[tuple[str, list[str], int]]:
    """(absolute module, imported names, line) of every import in a file whose package is ``package``."""
    tree = ast.parse(path.read_text())
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(alias.name, [], node.lineno) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                parts = package.split(".")
                base = parts[: len(parts) - node.level + 1]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            out.append((module, [a.name for a in node.names], node.lineno))
    return out


FOLDERS = {package: folder for folder, (package, _) in LAYERS.items()} | {"dfmpc.configs": "configs"}


def _exists(module: str) -> bool:
    """Does the ``dfmpc`` module exist as a file of the tree (``dfmpc.X.Y`` -> ``X/Y.py``)?"""
    parts = module.split(".")
    if len(parts) < 2 or ".".join(parts[:2]) not in FOLDERS:
        return True  # the top package and third-party modules are not checked here
    base = ROOT / FOLDERS[".".join(parts[:2])] / Path(*parts[2:]) if len(parts) > 2 else ROOT / FOLDERS[module]
    return base.with_suffix(".py").is_file() or (base / "__init__.py").is_file() or base.is_dir()


def _layer(module: str) -> str | None:
    parts = module.split(".")
    return ".".join(parts[:2]) if parts[0] == "dfmpc" and len(parts) > 1 else ("dfmpc" if module == "dfmpc" else None)


@pytest.mark.parametrize("folder", sorted(LAYERS))
def test_every_layer_imports_only_the_layers_below_it(folder):
    package, allowed = LAYERS[folder]
    files = sorted((ROOT / folder).rglob("*.py"))
    assert files, folder
    bad = []
    for path in files:
        sub = path.relative_to(ROOT / folder).with_suffix("").parts
        own = ".".join((package, *sub)).removesuffix(".__init__")
        context = own if sub[-1] == "__init__" else own.rsplit(".", 1)[0]
        for module, names, line in _imports(path, context):
            layer = _layer(module)
            if not _exists(module):
                bad.append(f"{path.relative_to(ROOT)}:{line} imports {module}, which does not exist")
            if layer is not None and layer not in allowed:
                bad.append(f"{path.relative_to(ROOT)}:{line} imports {module}")
            private = [n for n in names if n.startswith("_") and not n.startswith("__")]
            if layer is not None and private and module != own:
                bad.append(f"{path.relative_to(ROOT)}:{line} imports the private {private} of {module}")
    assert not bad, "\n".join(bad)


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in graph:
        if v not in index:
            visit(v)
    return found


def test_cycles_finds_a_circle_and_only_circles():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


def test_no_module_imports_itself_through_others():
    """No import circle between the project's modules, counting imports inside functions too (the
    drivers' registration once imported sumo.py and replay.py, which import drivers.py)."""
    graph: dict[str, set[str]] = {}
    for folder, (package, _) in [*LAYERS.items(), ("dfmpc", ("dfmpc", set()))]:
        for path in sorted((ROOT / folder).rglob("*.py")):
            sub = path.relative_to(ROOT / folder).with_suffix("").parts
            own = ".".join((package, *sub)).removesuffix(".__init__")
            context = own if sub[-1] == "__init__" else own.rsplit(".", 1)[0]
            deps = set()
            for module, names, _line in _imports(path, context):
                if module.startswith("dfmpc"):
                    deps |= {module} | {f"{module}.{n}" for n in names}
            graph[own] = deps
    graph = {m: {d for d in deps if d in graph and d != m} for m, deps in graph.items()}
    assert _cycles(graph) == []
