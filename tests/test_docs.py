"""The README and the docs link only to files that exist (relative links, anchors stripped)."""

from __future__ import annotations

import re
from pathlib import Path
from types import ModuleType

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: the experiment folders of the README's RL table, in its order
RL_TABLE = ("shielded-rl-100k", "shielded-rl-100k-beta5", "shielded-rl-residual-dfmpc")
LINK = re.compile(r"\]\(([^)\s]+)\)")


def _benchmark(name: str) -> ModuleType:
    """``benchmarks/<name>.py`` as a module (the benchmarks are scripts, not a package)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(name, ROOT / "benchmarks" / f"{name}.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _pages() -> list[Path]:
    return [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]


@pytest.mark.parametrize("page", _pages(), ids=lambda p: str(p.relative_to(ROOT)))
def test_relative_links_resolve(page):
    missing = []
    for target in LINK.findall(page.read_text()):
        if re.match(r"^[a-z]+:", target) or target.startswith("#"):
            continue  # a web address, or an anchor on the same page
        path = (page.parent / target.split("#", 1)[0]).resolve()
        if not path.exists():
            missing.append(target)
    assert not missing, f"{page.relative_to(ROOT)} links to missing files: {missing}"


def test_readme_is_under_10k_characters():
    assert len((ROOT / "README.md").read_text()) < 10_000


def test_files_named_in_code_and_configs_exist():
    """Every ``*.md`` a module, test or config names is a file of the project (the project stands
    alone: no pointer to documents its users do not have)."""
    # pointers to documents: a path under docs/, or a page named in capitals (like README.md);
    # files a command writes (results.md, training.md) are outputs, not pointers
    named = re.compile(r"(?<![\w/.-])(docs/[\w/.-]+\.md|[A-Z][A-Z_-]+\.md)\b")
    missing = []
    for path in [*ROOT.glob("*/*.py"), *ROOT.glob("configs/**/*.yaml")]:
        if "build" in path.parts:
            continue
        for name in named.findall(path.read_text()):
            if not any((base / name).exists() for base in (ROOT, ROOT / "docs", path.parent)):
                missing.append(f"{path.relative_to(ROOT)}: {name}")
    assert not missing, missing


def test_the_readmes_speed_table_is_generated_from_the_committed_bench():
    """README's Speed block is what benchmarks/speed_table.py makes of docs/bench/bench.json (whose
    ``machine.commit`` names the code it measured): no figure in the front door without its file."""
    import json

    module = _benchmark("speed_table")
    bench = json.loads((ROOT / "docs" / "bench" / "bench.json").read_text())
    block = re.search(r"<!-- speed:begin -->\n(.*?)\n<!-- speed:end -->", (ROOT / "README.md").read_text(), re.S)
    assert block is not None
    assert block.group(1) == module.table(bench, short=True)
    assert f"Commit `{bench['machine']['commit']}`" in block.group(1)


def test_the_shield_tables_are_generated_from_the_committed_comparison():
    """README's shields block and docs/shields.md's full table are what benchmarks/shield_table.py
    makes of docs/shields/random-200, and its agents block of docs/shields/agents-100 (whose run.json
    names the commit)."""
    module = _benchmark("shield_table")
    rows, run = module.load(ROOT / "docs" / "shields" / "random-200")
    for path, name, text in (
        (ROOT / "README.md", "shields", module.short_table(rows, run)),
        (ROOT / "docs" / "shields.md", "shields-full", module.full_table(rows, run)),
    ):
        block = re.search(rf"<!-- {name}:begin -->\n(.*?)\n<!-- {name}:end -->", path.read_text(), re.S)
        assert block is not None and block.group(1) == text, path
        assert f"`{run['commit']}`" in text
    # the trained agent behind each filter (docs/shields/agents-100)
    agents = ROOT / "docs" / "shields" / "agents-100"
    rows, run = module.load(agents / "ppo-seed0-541fddf", agents / "residual-seed0-541fddf")
    text = module.full_table(rows, run)
    block = re.search(
        r"<!-- shields-agents:begin -->\n(.*?)\n<!-- shields-agents:end -->",
        (ROOT / "docs" / "shields.md").read_text(),
        re.S,
    )
    assert block is not None and block.group(1) == text
    assert f"`{run['commit']}`" in text and "ppo-shield-beta (seed 0)" in text and "sac-residual (seed 0)" in text


def test_the_rl_table_is_generated_from_the_committed_experiment():
    """docs/experiments/README.md's rl block is what benchmarks/experiment_table.py makes of the
    committed 100k grids (each experiment.json names its commit)."""
    import json

    module = _benchmark("experiment_table")
    folders = [ROOT / "docs" / "experiments" / name for name in RL_TABLE]
    text = (ROOT / "docs" / "experiments" / "README.md").read_text()
    block = re.search(r"<!-- rl:begin -->\n(.*?)\n<!-- rl:end -->", text, re.S)
    assert block is not None and block.group(1) == module.table(folders, "uniform", gain=False)
    for folder in folders:
        info = json.loads((folder / "experiment.json").read_text())
        assert f"`{info['config']['name']}` at `{info['commit']}`" in block.group(1)
        assert all(f"| {v} |" in block.group(1) for v in info["config"]["variants"])


def test_the_rl_table_refuses_folders_evaluated_differently(tmp_path):
    """One table of several grids only when their evaluations match (episodes, seed, starts, mode)."""
    import json
    import shutil

    module = _benchmark("experiment_table")
    first = ROOT / "docs" / "experiments" / RL_TABLE[0]
    other = tmp_path / "other"
    shutil.copytree(ROOT / "docs" / "experiments" / RL_TABLE[1], other, ignore=shutil.ignore_patterns("runs"))
    info = json.loads((other / "experiment.json").read_text())
    info["config"]["evaluation"]["episodes"] = 50
    (other / "experiment.json").write_text(json.dumps(info))
    with pytest.raises(ValueError, match="evaluation.*50.*expected.*100"):
        module.table([first, other], "uniform")


def test_the_family_tables_are_generated_from_the_committed_bench():
    """README's family block and docs/scenarios.md's full table are what benchmarks/family_table.py
    makes of docs/bench/family/bench.json (whose commit they name)."""
    import json

    module = _benchmark("family_table")
    bench = json.loads((ROOT / "docs" / "bench" / "family" / "bench.json").read_text())
    light = json.loads((ROOT / "docs" / "bench" / "family-light" / "bench.json").read_text())
    cut_in = json.loads((ROOT / "docs" / "bench" / "family-cut-in" / "bench.json").read_text())
    assert [row["scenario"] for row in light["family"]] == ["light"]
    assert [row["scenario"] for row in cut_in["family"]] == ["cut-in"]
    short = module.short_table(bench, light, cut_in)
    assert f"(`light`: `{light['machine']['commit']}`; `cut-in`: `{cut_in['machine']['commit']}`)" in short
    assert "| `dfmpc/CutIn-v0` | 4 (1) |" in short
    for path, name, text in (
        (ROOT / "README.md", "family", short),
        (ROOT / "docs" / "scenarios.md", "family-full", module.full_table(bench)),
    ):
        block = re.search(rf"<!-- {name}:begin -->\n(.*?)\n<!-- {name}:end -->", path.read_text(), re.S)
        assert block is not None and block.group(1) == text, path
        assert f"`{bench['machine']['commit']}`" in text
    assert {row["scenario"] for row in bench["family"]} >= {"lane-3", "lane-5", "lane-5-2"}


def test_the_light_soak_table_and_crossing_table_are_generated_from_their_files():
    """docs/soak-light/README.md's table is what benchmarks/soak_table.py makes of its folders, and
    docs/scenarios.md's crossing table what benchmarks/light_crossing.py makes of its record."""
    import json

    soak = _benchmark("soak_table")
    base = ROOT / "docs" / "soak-light"
    text = soak.table([base / "light", base / "light-exact"])
    block = re.search(
        r"<!-- soak-light:begin -->\n(.*?)\n<!-- soak-light:end -->", (base / "README.md").read_text(), re.S
    )
    assert block is not None and block.group(1) == text
    assert "| `light` | DFMPC | adversarial | 51 | 1530 | 0 | 0 | 0 |" in text
    crossing = _benchmark("light_crossing")
    data = json.loads((ROOT / "docs" / "bench" / "light" / "crossing.json").read_text())
    table = crossing.table(data["records"], data["machine"]["commit"])
    block = re.search(
        r"<!-- light-crossing:begin -->\n(.*?)\n<!-- light-crossing:end -->",
        (ROOT / "docs" / "scenarios.md").read_text(),
        re.S,
    )
    assert block is not None and block.group(1) == table
    assert all(not r["crossed_on_red"] for r in data["records"])


def test_the_cut_in_gaps_table_is_generated_from_its_record():
    """docs/scenarios.md's cut-in table is what benchmarks/cut_in_gaps.py makes of its record, and the
    record's gaps to the merged car hold (margins >= 0) for both controllers."""
    import json

    gaps = _benchmark("cut_in_gaps")
    data = json.loads((ROOT / "docs" / "bench" / "cut-in" / "gaps.json").read_text())
    block = re.search(
        r"<!-- cut-in-gaps:begin -->\n(.*?)\n<!-- cut-in-gaps:end -->",
        (ROOT / "docs" / "scenarios.md").read_text(),
        re.S,
    )
    assert block is not None and block.group(1) == gaps.table(data["records"], data["machine"]["commit"])
    merged = [r for r in data["records"] if r["merge"] is not None]
    assert merged and all(r["min_gap_margin"] >= -1e-6 and r["min_ttc_margin"] >= -1e-6 for r in merged)
    assert {r["merge"] for r in data["records"]} == {2, 3, 4, 5, 6, 7, 8, None}


def test_the_vector_gap_table_is_generated_from_its_record():
    """docs/scenarios.md's table of the certified against the exact mode for a vector action is what
    benchmarks/vector_shield_gap.py makes of its record; the exact answer's correction, recomputed from
    the record, is never larger than the certified one (it is the projection)."""
    import json

    import numpy as np

    gap = _benchmark("vector_shield_gap")
    data = json.loads((ROOT / "docs" / "bench" / "lane-5-two" / "vector-gap.json").read_text())
    block = re.search(
        r"<!-- vector-gap:begin -->\n(.*?)\n<!-- vector-gap:end -->", (ROOT / "docs" / "scenarios.md").read_text(), re.S
    )
    assert block is not None and block.group(1) == gap.table(data["records"], data["machine"]["commit"])
    a, c, e = (np.array([r[key] for r in data["records"]]) for key in ("a", "certified", "exact"))
    assert np.all(np.linalg.norm(e - a, axis=1) <= np.linalg.norm(c - a, axis=1) + 1e-6)


def test_the_cut_in_soak_table_is_generated_from_its_folder():
    """docs/soak-cut-in/README.md's table is what benchmarks/soak_table.py makes of its folder."""
    module = _benchmark("soak_table")
    base = ROOT / "docs" / "soak-cut-in"
    text = module.table([base / "cut-in"])
    block = re.search(
        r"<!-- soak-cut-in:begin -->\n(.*?)\n<!-- soak-cut-in:end -->", (base / "README.md").read_text(), re.S
    )
    assert block is not None and block.group(1) == text
    assert "| `cut-in` | DFMPC | adversarial | 200 | 6000 | 0 | 0 | 0 |" in text


def test_the_lane_soak_table_is_generated_from_the_committed_soaks():
    """docs/soak-lanes/README.md's table is what benchmarks/soak_table.py makes of its folders, and
    it names their commit."""
    module = _benchmark("soak_table")
    base = ROOT / "docs" / "soak-lanes"
    folders = [base / "lane-5", base / "lane-5-two", base / "lane-5-two-exact"]
    text = module.table(folders)
    block = re.search(
        r"<!-- soak-lanes:begin -->\n(.*?)\n<!-- soak-lanes:end -->", (base / "README.md").read_text(), re.S
    )
    assert block is not None and block.group(1) == text
    assert "| `lane-5` | random + shield (exact) | adversarial | 200 |" in text


#: The task experiments whose table the README shows (docs/tasks.md).
TASK_TABLE = ("task-light-crossing",)


def test_the_readmes_task_table_is_generated_from_the_committed_task_experiments():
    """README's tasks block is what benchmarks/task_table.py makes of the committed task folders
    (each experiment.json names its commit; every variant has a row)."""
    import json

    module = _benchmark("task_table")
    folders = [ROOT / "docs" / "experiments" / name for name in TASK_TABLE]
    block = re.search(r"<!-- tasks:begin -->\n(.*?)\n<!-- tasks:end -->", (ROOT / "README.md").read_text(), re.S)
    assert block is not None and block.group(1) == module.table(folders, "uniform")
    for folder in folders:
        info = json.loads((folder / "experiment.json").read_text())
        assert f"`{info['config']['name']}` at `{info['commit']}`" in block.group(1)
        assert all(f" {v} (" in block.group(1) for v in info["config"]["variants"])
