"""``dfmpc experiment`` end to end on a tiny grid: the learning curves are recomputed by hand from
the runs' episode logs, the summary from the evaluation table, and the Ray backend gives the
same numbers as local processes.  The grid trains 4 runs in fresh processes, so its tests are in the
long tier; the default tier remakes a committed grid's curves from its logs (``report``) instead."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest
from dfmpc.core.errors import ConfigError, ValidationError
from dfmpc.experiments.experiment import binned, load_experiment, mean_ci, read_experiment_yaml, run_experiment
from scipy import stats

from dfmpc.cli import main

GRID = """
name: test-grid
timesteps: 60
curve_every: 30
seeds: [0, 1]
drivers: [uniform]
variants:
  ppo-shield: {algo: ppo, shield: {enabled: true}, ppo: {n_steps: 30, batch_size: 30, n_epochs: 1}}
  ppo-lagrangian:
    algo: ppo
    shield: {enabled: false}
    lagrangian: {cost_limit: 0.0, lr: 0.1}
    ppo: {n_steps: 30, batch_size: 30, n_epochs: 1}
evaluation:
  episodes: 1
  drivers: [uniform]
  seed: 1000
  shield: [false, true]
  shield_unshielded_agents: false
  shield_mode: exact
  references: [dfmpc]
  steps: 5
"""


@pytest.fixture(scope="module")
def grid(tmp_path_factory):
    root = tmp_path_factory.mktemp("exp")
    path = root / "grid.yaml"
    path.write_text(GRID)
    out = root / "out"
    info = run_experiment(path, out)
    return path, out, info


def _episodes(folder):
    return list(csv.DictReader(open(folder / "episodes.csv")))


@pytest.mark.slow
def test_runs_curves_and_figures_are_written(grid):
    _, out, info = grid
    for v in ("ppo-shield", "ppo-lagrangian"):
        for s in (0, 1):
            folder = out / "runs" / v / "uniform" / f"seed{s}"
            assert (folder / "model.zip").is_file() and (folder / "run.json").is_file()
            assert len(_episodes(folder)) == 2  # 60 steps of 30-step episodes
    for name in ("curves.csv", "curves.png", "curves.pdf", "summary.md", "summary.json", "experiment.json"):
        assert (out / name).is_file(), name
    assert set(info["runs"]) == {f"{v}/uniform/seed{s}" for v in ("ppo-shield", "ppo-lagrangian") for s in (0, 1)}
    assert info["commit"]


def _check_curves_by_hand(out: Path, variants, seeds, ends, every: int) -> None:
    """curves.csv against the runs' episode logs: per bin of ``every`` steps, each seed's mean, then the
    mean over seeds with its t-interval, clipped to the quantity's range."""
    rows = list(csv.DictReader(open(out / "curves.csv")))
    n = len(seeds)
    for variant in variants:
        logs = [_episodes(out / "runs" / variant / "uniform" / f"seed{s}") for s in seeds]
        for end in ends:
            for metric, get, lowest, highest in (
                ("violations", lambda r: float(r["violations"]), 0.0, math.inf),
                ("intervention_rate", lambda r: int(r["interventions"]) / int(r["length"]), 0.0, 1.0),
                ("stage_cost", lambda r: float(r["stage_cost"]), 0.0, math.inf),
            ):
                per_seed = [np.mean([get(r) for r in log if end - every < int(r["timesteps"]) <= end]) for log in logs]
                m = np.mean(per_seed)
                h = stats.t.ppf(0.975, n - 1) * np.std(per_seed, ddof=1) / math.sqrt(n)
                row = next(
                    r for r in rows if r["variant"] == variant and r["metric"] == metric and int(r["step"]) == end
                )
                assert float(row["mean"]) == pytest.approx(m, rel=1e-9, abs=1e-12)
                # the t-interval, clipped to the quantity's range (a count or a cost is >= 0, a rate <= 1)
                assert float(row["ci_low"]) == pytest.approx(max(m - h, lowest), rel=1e-9, abs=1e-12)
                assert float(row["ci_high"]) == pytest.approx(min(m + h, highest), rel=1e-9, abs=1e-12)


def test_a_committed_grids_report_remakes_its_curves_by_hand(tmp_path):
    """``report`` on a copy of a committed grid's episode logs (docs/experiments/shielded-rl-short, 9
    variants x 3 seeds x 2048 steps; no training): curves.csv is recomputed by hand from the logs, and
    the curves' figures and the training table are written."""
    import shutil

    import yaml

    src = Path(__file__).resolve().parents[1] / "docs" / "experiments" / "shielded-rl-short"
    out = tmp_path / "grid"
    shutil.copytree(src, out, ignore=shutil.ignore_patterns("model.zip", "*.png", "*.pdf", "evaluation", "curves.csv"))
    config = json.loads((src / "experiment.json").read_text())["config"]
    (tmp_path / "grid.yaml").write_text(yaml.safe_dump(config, sort_keys=False))
    info = run_experiment(tmp_path / "grid.yaml", out, report=True)
    assert info["report"] and info["n_runs"] == 27  # not "complete": the copy has no model.zip
    _check_curves_by_hand(out, ("ppo-shield", "ppo-lagrangian", "sac"), (0, 1, 2), (256, 1280, 2048), 256)
    for name in ("curves.png", "curves.pdf", "training.md", "training.json"):
        assert (out / name).is_file(), name


@pytest.mark.slow
def test_learning_curves_recomputed_by_hand(grid):
    _, out, _ = grid
    _check_curves_by_hand(out, ("ppo-shield", "ppo-lagrangian"), (0, 1), (30, 60), 30)
    rows = list(csv.DictReader(open(out / "curves.csv")))
    shield_viol = [r for r in rows if r["variant"] == "ppo-shield" and r["metric"] == "violations"]
    assert all(float(r["mean"]) == 0.0 for r in shield_viol)
    lag_viol = [r for r in rows if r["variant"] == "ppo-lagrangian" and r["metric"] == "violations"]
    assert any(float(r["mean"]) > 0 for r in lag_viol)  # the curves are live: without a shield it violates


@pytest.mark.slow
def test_summary_matches_the_evaluation_table(grid):
    _, out, _ = grid
    evaluation = json.loads((out / "evaluation" / "results.json").read_text())
    summary = json.loads((out / "summary.json").read_text())["rows"]
    keyed = {(r["variant"], r["eval_shield"]): r for r in summary}
    # the unshielded baseline is evaluated without the shield only (shield_unshielded_agents: false)
    assert set(keyed) == {("ppo-shield", False), ("ppo-shield", True), ("ppo-lagrangian", False)}
    for (variant, shield), row in keyed.items():
        cells = [
            r for r in evaluation if f"/{variant}/" in r["controller"] and ("+shield" in r["controller"]) == shield
        ]
        assert len(cells) == 2 and row["seeds"] == 2
        assert row["violation_rate"] == pytest.approx(np.mean([c["violation_rate_steps"] for c in cells]))
        assert row["mean_stage_cost"] == pytest.approx(np.mean([c["mean_stage_cost"] for c in cells]))
        ref = next(r for r in evaluation if r["controller"] == "dfmpc")
        assert row["stage_cost_to_dfmpc"] == pytest.approx(row["mean_stage_cost"] / ref["mean_stage_cost"])
    assert keyed[("ppo-shield", True)]["violation_rate"] == 0.0
    assert keyed[("ppo-shield", False)]["train_violation_rate"] == 0.0
    # the agents are evaluated behind the shield in the grid's evaluation.shield_mode, not the training's
    episodes = [json.loads(line) for line in open(out / "evaluation" / "episodes.jsonl")]
    shielded = [e for e in episodes if "+shield" in e["controller"]]
    assert shielded and {e["shield_mode"] for e in shielded} == {"exact"}
    # the evaluation draws each episode's initial state (the default): held-out seeds mean something
    assert json.loads((out / "evaluation" / "run.json").read_text())["random_start"] is True
    assert keyed[("ppo-lagrangian", False)]["train_violation_rate"] > 0.0


@pytest.mark.slow
def test_resume_keeps_finished_runs(grid):
    path, out, _ = grid
    before = {p: p.stat().st_mtime_ns for p in (out / "runs").rglob("model.zip")}
    summary = (out / "summary.json").read_text()
    run_experiment(path, out, resume=True)
    assert {p: p.stat().st_mtime_ns for p in (out / "runs").rglob("model.zip")} == before
    assert json.loads((out / "summary.json").read_text()) == json.loads(summary)


@pytest.mark.slow
def test_ray_backend_gives_the_same_curves(grid, tmp_path):
    """The unshielded variant again, on a local Ray cluster with 2 workers: the same curves as the
    local run (each run gets a fresh process with one BLAS thread on either backend).  The
    shielded runs are left out to keep CI short; evaluate's Ray test covers shielded episodes."""
    pytest.importorskip("ray", reason="Ray is an optional extra (pip install -e '.[ray]')")
    path, out, _ = grid
    only = tmp_path / "lagrangian.yaml"
    text = path.read_text()
    start = text.index("  ppo-shield:")
    only.write_text(text[:start] + text[text.index("  ppo-lagrangian:") :])
    run_experiment(only, tmp_path / "ray", jobs=2, backend="ray", evaluate_agents=False)
    local = [r for r in csv.DictReader(open(out / "curves.csv")) if r["variant"] == "ppo-lagrangian"]
    remote = list(csv.DictReader(open(tmp_path / "ray" / "curves.csv")))
    assert len(local) == len(remote) > 0
    for a, b in zip(local, remote):
        assert (a["variant"], a["metric"], a["step"]) == (b["variant"], b["metric"], b["step"])
        assert a["mean"] == b["mean"] and a["ci_low"] == b["ci_low"]  # the same numbers, not close ones


def test_binning_and_intervals_by_hand():
    eps = [
        {"timesteps": t, "length": 30.0, **{m: float(v) for m in ("return", "stage_cost", "violations")}}
        | {"intervention_rate": 0.5, "mean_correction": 0.1}
        for t, v in ((30, 1), (60, 3), (90, 5), (200, 7))
    ]
    b = binned(eps, 64, 256)
    assert list(b["step"]) == [64, 128, 192, 256]
    assert b["violations"][0] == 2.0 and b["violations"][1] == 5.0
    assert math.isnan(b["violations"][2]) and b["violations"][3] == 7.0
    m, lo, hi, n = mean_ci(np.array([1.0, 2.0, 3.0, np.nan]))
    assert (m, n) == (2.0, 3)
    assert hi - m == pytest.approx(4.302652729911275 * 1.0 / math.sqrt(3))  # t_{0.975, 2} * s / sqrt(n)
    assert math.isnan(mean_ci(np.array([4.0]))[1])


def test_bad_grids_name_the_key(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text(GRID.replace("algo: ppo, shield: {enabled: true}", "algo: a2c, shield: {enabled: true}"))
    with pytest.raises(ConfigError, match="variants.ppo-shield.algo"):
        load_experiment(bad)
    bad.write_text(GRID.replace("n_epochs: 1}}", "n_epoch: 1}}", 1))
    with pytest.raises(ConfigError, match="variants.ppo-shield.ppo.n_epoch"):
        load_experiment(bad)
    bad.write_text(GRID.replace("lr: 0.1", "lr: -0.1"))
    with pytest.raises(ValidationError, match="variants.ppo-lagrangian.lagrangian.lr"):
        load_experiment(bad)
    applied = "shield: {enabled: true, learner_action: applied}, ppo"
    bad.write_text(GRID.replace("shield: {enabled: true}, ppo", applied))
    with pytest.raises(ConfigError, match="learner_action.*PPO"):
        load_experiment(bad)
    with pytest.raises(ValidationError, match="CONFIG.*tiny"):
        load_experiment("no-such-experiment")
    assert main(["experiment", "no-such-experiment", "--out", str(tmp_path / "o")]) == 2
    assert not (tmp_path / "o").exists()  # validated before the folder was made


def test_builtin_experiments_load():
    from importlib import resources

    folder = resources.files("dfmpc.configs").joinpath("experiments")
    shipped = sorted(p.name.removesuffix(".yaml") for p in folder.iterdir() if p.name.endswith(".yaml"))
    assert {"tiny", "shielded-rl", "shielded-rl-100k", "shielded-rl-residual-dfmpc"} <= set(shipped)
    for name in shipped:
        cfg = load_experiment(name)
        assert cfg.name == name and cfg.variants and cfg.seeds


def test_extends_overrides_the_parents_keys(tmp_path):
    """``shielded-rl-20k`` is ``shielded-rl`` with another name and budget, read here with plain
    YAML; a child's mappings merge key by key, other values replace, and a bad chain names
    ``extends``."""
    import yaml

    root = Path(__file__).parent.parent / "configs" / "experiments"
    parent = yaml.safe_load((root / "shielded-rl.yaml").read_text())
    child = read_experiment_yaml("shielded-rl-20k")
    assert {k: v for k, v in child.items() if k not in ("name", "timesteps")} == {
        k: v for k, v in parent.items() if k not in ("name", "timesteps")
    }
    assert (child["name"], child["timesteps"], parent["timesteps"]) == ("shielded-rl-20k", 20000, 100000)

    (tmp_path / "base.yaml").write_text(GRID)
    (tmp_path / "child.yaml").write_text(
        "extends: base.yaml\nseeds: [7]\nevaluation: {episodes: 3}\nvariants: {ppo-shield: {shield: {beta: 2.0}}}\n"
    )
    base, got = yaml.safe_load(GRID), read_experiment_yaml(tmp_path / "child.yaml")
    assert got["seeds"] == [7] and got["evaluation"]["episodes"] == 3
    assert {k: v for k, v in got["evaluation"].items() if k != "episodes"} == {
        k: v for k, v in base["evaluation"].items() if k != "episodes"
    }
    assert got["variants"]["ppo-shield"]["shield"] == {**base["variants"]["ppo-shield"]["shield"], "beta": 2.0}
    assert got["variants"]["ppo-shield"]["algo"] == base["variants"]["ppo-shield"]["algo"]
    assert list(load_experiment(tmp_path / "child.yaml").seeds) == [7]

    (tmp_path / "loop.yaml").write_text("extends: loop.yaml\n")
    with pytest.raises(ConfigError, match="extends: expected a chain of experiment files without a cycle"):
        load_experiment(tmp_path / "loop.yaml")
    (tmp_path / "orphan.yaml").write_text("extends: no-such-parent\n")
    with pytest.raises(ConfigError, match="extends: expected an experiment YAML file or one of .*no-such-parent"):
        load_experiment(tmp_path / "orphan.yaml")


@pytest.mark.slow
def test_stages_train_every_run_on_from_its_checkpoint(tmp_path, capsys):
    """``until=30`` trains every run to 30 steps and evaluates nothing; the resumed call trains
    on from each run's checkpoint at 30 to 60 and evaluates.  The episode of the first stage is
    kept as written, and a finished run is not trained again."""
    path = tmp_path / "grid.yaml"
    path.write_text(
        GRID.replace("curve_every: 30", "curve_every: 30\ncheckpoint_every: 30").replace("seeds: [0, 1]", "seeds: [0]")
    )
    out = tmp_path / "out"
    info = run_experiment(path, out, until=30)
    assert not info["complete"] and info["trained_to"] == 30
    assert json.loads((out / "summary.json").read_text())["rows"] == []  # no evaluation yet
    # a report of the stage trains nothing and leaves experiment.json alone
    before = (out / "experiment.json").read_text()
    (out / "training.json").unlink()
    report = run_experiment(path, out, report=True)
    assert report["report"] and not report["complete"] and (out / "experiment.json").read_text() == before
    assert report["n_runs"] == 2 and sorted(int(v["timesteps"]) for v in report["runs"].values()) == [30, 30]
    main(["experiment", str(path), "--out", str(out), "--report"])
    assert "2 of the grid's 2 runs have a finished stage, trained 30-30 steps each (of 60)" in capsys.readouterr().out
    assert [r["steps"] for r in json.loads((out / "training.json").read_text())["rows"]] == [30, 30]
    # a grid stopped before its first call ended has no experiment.json: a report writes one
    (out / "experiment.json").unlink()
    run_experiment(path, out, report=True)
    written = json.loads((out / "experiment.json").read_text())
    assert not written["complete"] and written["trained_to"] == 30 and written["commit"]
    assert written["config"]["timesteps"] == 60 and set(written["runs"]) == set(report["runs"])
    folders = sorted((out / "runs").glob("*/uniform/seed0"))
    assert len(folders) == 2
    first = {f: _episodes(f) for f in folders}
    for f in folders:
        assert json.loads((f / "checkpoints" / "state.json").read_text())["timesteps"] == 30
        assert [r["timesteps"] for r in first[f]] == ["30"]
    info = run_experiment(path, out, resume=True)
    assert info["complete"] and info["trained_to"] == 60
    for f in folders:
        run = json.loads((f / "run.json").read_text())
        assert run["resumed_from"] == 30 and run["timesteps"] == 60
        rows = _episodes(f)
        assert len(rows) == 2 and rows[0] == first[f][0]
    assert len(json.loads((out / "summary.json").read_text())["rows"]) > 0
    mtimes = {f: (f / "model.zip").stat().st_mtime_ns for f in folders}
    run_experiment(path, out, resume=True, evaluate_agents=False)
    assert {f: (f / "model.zip").stat().st_mtime_ns for f in folders} == mtimes


@pytest.mark.slow
def test_training_table_by_hand(grid):
    """training.json: per variant, the violation rate over all training steps and, over each
    seed's last 30 steps, the intervention rate and stage cost, averaged with a t-interval."""
    _, out, _ = grid
    rows = {r["variant"]: r for r in json.loads((out / "training.json").read_text())["rows"]}
    assert set(rows) == {"ppo-shield", "ppo-lagrangian"}
    for variant, row in rows.items():
        eps = {s: _episodes(out / "runs" / variant / "uniform" / f"seed{s}") for s in (0, 1)}
        steps = sum(int(e["length"]) for s in eps for e in eps[s])
        assert row["steps"] == 60
        violations = sum(int(e["violations"]) for s in eps for e in eps[s])
        assert row["train_violation_rate"] == pytest.approx(violations / steps)
        last = [[e for e in eps[s] if int(e["timesteps"]) > 30] for s in (0, 1)]
        rate = [np.mean([int(e["interventions"]) / int(e["length"]) for e in seed]) for seed in last]
        cost = [np.mean([float(e["stage_cost"]) for e in seed]) for seed in last]
        half = stats.t.ppf(0.975, 1) * np.std(cost, ddof=1) / math.sqrt(2)
        assert row["intervention_rate"] == pytest.approx(np.mean(rate))
        assert row["stage_cost"] == pytest.approx(np.mean(cost))
        assert row["stage_cost_ci_high"] == pytest.approx(np.mean(cost) + half)
    assert rows["ppo-shield"]["train_violation_rate"] == 0.0
    assert "| ppo-shield | uniform | 60 | 2 | 0.00 % |" in (out / "training.md").read_text()


def test_curve_intervals_stay_in_the_quantitys_range():
    """A t-interval over 2 seeds is wide: clipped to [0, 1] for a rate, <= 0 for a return, >= 0 for
    a cost (it drew intervention rates above 1 and returns above 0)."""
    from dfmpc.experiments.experiment import CURVE_RANGES, mean_ci

    m, lo, hi, n = mean_ci(np.array([0.95, 1.0]), CURVE_RANGES["intervention_rate"])
    assert n == 2 and m == 0.975 and 0.0 <= lo < m < hi == 1.0
    assert mean_ci(np.array([-1.0, -0.01]), CURVE_RANGES["return"])[2] == 0.0
    assert mean_ci(np.array([0.01, 3.0]), CURVE_RANGES["mean_correction"])[1] == 0.0
    assert mean_ci(np.array([0.01, 3.0]))[1] < 0  # unclipped without a range


def test_residual_agents_are_evaluated_behind_the_shield_only(tmp_path):
    """The candidate base of a residual agent is the shield's plan: no shield, no base input.  The
    other variants get both evaluations, in the grid's shield mode."""
    from dfmpc.experiments.experiment import agent_controllers, load_experiment

    path = tmp_path / "grid.yaml"
    path.write_text(
        GRID.replace(
            "  ppo-lagrangian:\n",
            "  sac-residual: {algo: sac, shield: {enabled: true}, residual: {base: candidate}}\n"
            "  sac-residual-dfmpc: {algo: sac, shield: {enabled: true}, residual: {base: dfmpc}}\n"
            "  sac-plain: {algo: sac, shield: {enabled: true}, residual: null}\n  ppo-lagrangian:\n",
        )
    )
    cfg = load_experiment(path)
    names = agent_controllers(cfg, tmp_path)
    residual = {n: v for n, v in names.items() if v[0] == "sac-residual"}
    assert len(residual) == 2 and all(n.endswith("+shield:mode=exact") for n in residual)
    # the DFMPC's own solve as the base, or no residual at all: evaluated without the shield too
    for variant in ("ppo-shield", "sac-residual-dfmpc", "sac-plain"):
        assert {v[3] for v in names.values() if v[0] == variant} == {False, True}, variant


# ----------------------------------------------------------------------------- a folder that travels
def _machine_paths(folder: Path, *paths: Path) -> list[str]:
    """``file: path`` for every text file (and model zip member) of ``folder`` that names one of ``paths``."""
    import zipfile

    needles = {str(p) for p in paths} | {str(p.resolve()) for p in paths}
    found = []
    for f in sorted(folder.rglob("*")):
        if not f.is_file() or f.suffix in (".png", ".pdf", ".pkl"):
            continue
        if f.suffix == ".zip":
            with zipfile.ZipFile(f) as zf:
                texts = [(f"{f}!{n}", zf.read(n).decode("utf-8")) for n in ("data", "dfmpc.json") if n in zf.namelist()]
        else:
            try:
                texts = [(str(f), f.read_text())]
            except UnicodeDecodeError:  # TensorBoard's event files
                continue
        found += [f"{where}: {n}" for where, text in texts for n in needles if n in text]
    return found


@pytest.mark.slow
def test_the_folder_names_no_path_of_its_machine(grid):
    """The records name the agents relative to ``evaluation/``, the runs relative to the file that names
    them (``"out": "."`` in a run's run.json, ``runs/<key>`` in experiment.json, ``tb`` in its model)."""
    import zipfile

    _, out, info = grid
    assert _machine_paths(out, out, out.parent) == []
    run = json.loads((out / "evaluation" / "run.json").read_text())
    assert "ppo:../runs/ppo-shield/uniform/seed0/model.zip+shield:mode=exact" in run["controllers"]
    assert "ppo:../runs/ppo-lagrangian/uniform/seed1/model.zip" in run["controllers"]
    for key, entry in info["runs"].items():
        assert entry["out"] == f"runs/{key}"
        folder = out / "runs" / key
        assert json.loads((folder / "run.json").read_text())["out"] == "."
        with zipfile.ZipFile(folder / "model.zip") as zf:
            assert json.loads(zf.read("data"))["tensorboard_log"] == "tb"
        assert (folder / "tb").is_dir()  # the TensorBoard logs went into the run's own folder


def _hidden(out: Path):
    """The grid's folder renamed while the block runs: nothing may read it through an old path."""
    import contextlib

    @contextlib.contextmanager
    def block():
        away = out.with_name(out.name + "-away")
        out.rename(away)
        try:
            yield away
        finally:
            away.rename(out)

    return block()


@pytest.mark.slow
def test_a_moved_experiment_resumes_summarizes_and_evaluates(grid, tmp_path):
    """The grid copied elsewhere and its first folder out of the way: ``--resume`` trains and evaluates
    nothing again and writes the same summary; the README's table of the copy is the original's; a
    record's agent re-runs its episode from the copy; one more evaluation episode is evaluated with the
    copy's models; and the copy names no path of the first folder."""
    import importlib.util
    import shutil

    from dfmpc.experiments.evaluate import EpisodeRunner, read_records, resolve_controller

    path, out, _ = grid
    moved = tmp_path / "elsewhere" / "copy"
    shutil.copytree(out, moved)
    spec = importlib.util.spec_from_file_location(
        "experiment_table", Path(__file__).parents[1] / "benchmarks" / "experiment_table.py"
    )
    assert spec is not None and spec.loader is not None
    table = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(table)
    first_table = table.table(out, "uniform")
    records = read_records(out / "evaluation" / "episodes.jsonl")
    with _hidden(out) as away:
        models = {p: p.stat().st_mtime_ns for p in (moved / "runs").rglob("model.zip")}
        info = run_experiment(path, moved, resume=True)
        assert info["complete"]
        assert {p: p.stat().st_mtime_ns for p in (moved / "runs").rglob("model.zip")} == models
        assert read_records(moved / "evaluation" / "episodes.jsonl") == records  # no episode run again
        assert json.loads((moved / "summary.json").read_text()) == json.loads((away / "summary.json").read_text())
        assert table.table(moved, "uniform") == first_table

        rec = next(
            r for r in records if r["controller"].startswith("ppo:../runs/ppo-shield/") and "+shield" in r["controller"]
        )
        agent = resolve_controller(rec["controller"], moved / "evaluation")
        assert agent.path is not None and Path(agent.path).is_relative_to(moved) and Path(agent.path).is_file()
        again = EpisodeRunner("paper", 5, random_start=True).run(agent, rec["driver"], rec["episode"], rec["seed"])
        for key in ("controller", "steps", "violations", "interventions", "fallbacks", "stage_cost", "correction"):
            assert again[key] == rec[key], key

        more = tmp_path / "more.yaml"
        more.write_text(path.read_text().replace("  episodes: 1\n", "  episodes: 2\n"))
        run_experiment(more, moved, resume=True)
        now = read_records(moved / "evaluation" / "episodes.jsonl")
        assert now[: len(records)] == records
        added = now[len(records) :]
        assert {r["controller"] for r in added} == {r["controller"] for r in records} and {
            r["episode"] for r in added
        } == {1}
        rows = json.loads((moved / "summary.json").read_text())["rows"]
        assert rows and all(r["episodes"] == 2 * r["seeds"] for r in rows)
    assert _machine_paths(moved, out, away, out.parent) == []


@pytest.mark.slow
def test_resume_keeps_the_episodes_older_records_named_by_absolute_paths(grid, tmp_path):
    """Records written before the names were relative hold the machine's path of each model: resumed in
    the same place, those episodes are the same agents' (renamed, not run again)."""
    import shutil

    from dfmpc.experiments.evaluate import read_records

    path, out, _ = grid
    old = tmp_path / "old"
    shutil.copytree(out, old)
    log = old / "evaluation" / "episodes.jsonl"
    records = read_records(log)
    log.write_text(log.read_text().replace('"ppo:../runs/', f'"ppo:{old}/runs/'))
    assert f"ppo:{old}/runs/" in log.read_text()
    run_experiment(path, old, resume=True)
    assert read_records(log) == records  # renamed back, none evaluated again
    assert json.loads((old / "summary.json").read_text()) == json.loads((out / "summary.json").read_text())


@pytest.mark.slow
def test_evaluate_names_a_relative_agent_from_its_records_folder(grid, tmp_path, monkeypatch):
    """``dfmpc evaluate --controllers ppo:PATH``: a path relative to the working directory is named
    relative to ``--out`` in the records, an absolute one as given; a resume from another folder, with
    the path spelt from there, or over records that name it as an older version did (relative to the
    working directory), evaluates nothing again."""
    import shutil

    from dfmpc.experiments.evaluate import read_records

    _, out, _ = grid
    (tmp_path / "models").mkdir()
    model = tmp_path / "models" / "model.zip"
    shutil.copy(out / "runs" / "ppo-shield" / "uniform" / "seed0" / "model.zip", model)
    monkeypatch.chdir(tmp_path)
    args = ["--drivers", "uniform", "--episodes", "1", "--episode-steps", "3", "--out", str(tmp_path / "e")]
    assert main(["evaluate", "--controllers", f"ppo:models/model.zip,ppo:{model}+shield:mode=exact", *args]) == 0
    log = tmp_path / "e" / "episodes.jsonl"
    names = [r["controller"] for r in read_records(log)]
    assert names == ["ppo:../models/model.zip", f"ppo:{model}+shield:mode=exact"]
    assert json.loads((tmp_path / "e" / "run.json").read_text())["controllers"] == names

    monkeypatch.chdir(tmp_path / "models")
    assert main(["evaluate", "--controllers", f"ppo:model.zip,ppo:{model}+shield:mode=exact", *args, "--resume"]) == 0
    assert [r["controller"] for r in read_records(log)] == names  # the same agents: nothing run again

    monkeypatch.chdir(tmp_path)
    log.write_text(log.read_text().replace('"ppo:../models/model.zip"', '"ppo:models/model.zip"'))
    assert (
        main(["evaluate", "--controllers", f"ppo:models/model.zip,ppo:{model}+shield:mode=exact", *args, "--resume"])
        == 0
    )
    assert [r["controller"] for r in read_records(log)] == names
