"""`dfmpc bench` runs end to end and its agreement figures hold (timings are recorded, not asserted)."""

from __future__ import annotations

import json

from dfmpc.experiments.bench import run_bench


def _peak_rss_mb() -> float:
    """The process's peak resident set so far, read from /proc (not from getrusage, as the bench does)."""
    for line in open("/proc/self/status"):
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024.0
    raise AssertionError("no VmHWM in /proc/self/status")


def test_quick_bench_writes_agreeing_figures(tmp_path):
    before = _peak_rss_mb()
    result = run_bench(quick=True, out=tmp_path, include="dfmpc,reference,memory")
    on_disk = json.loads((tmp_path / "bench.json").read_text())
    assert on_disk["quick"] is True and on_disk["N"] == 12
    d = on_disk["dfmpc"]
    assert d["steps"] == 60 and d["unsolved_steps"] == 0 and d["fallbacks"] == 0
    assert d["step"]["n"] == 59 and 0 < d["step"]["p50_ms"] <= d["step"]["p95_ms"]
    ref = on_disk["reference"]
    # the optimized solver and the straightforward formulation agree on the same states
    assert ref["states"] == 6 and ref["verdict_mismatches"] == 0
    assert ref["objective_rel_diff_max"] <= 1e-6
    # the recorded peak lies between the peaks read from /proc before and after the run (1 MB slack)
    assert before - 1.0 <= on_disk["memory"]["peak_rss_mb"] <= _peak_rss_mb() + 1.0
    assert result["speedup_p50_vs_reference"] == on_disk["speedup_p50_vs_reference"]


def test_lower_bound_benchmark_solves_relaxations_of_the_optimum(tmp_path):
    """benchmarks/bench_bound.py: the master with only the active rows is a relaxation of the OCP,
    so its optimum is never above the controller's (checked per state; timings are only recorded)."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).parent.parent / "benchmarks" / "bench_bound.py"
    spec = importlib.util.spec_from_file_location("bench_bound", path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert mod.main(["--episodes", "1", "--steps", "4", "--repeat", "1", "--out", str(tmp_path)]) == 0
    out = json.loads((tmp_path / "bench_bound.json").read_text())
    assert out["states"] == 4 and out["bound_unsolved"] == 0
    for row in out["rows"]:
        # J(theta*) - J(relaxation) >= 0 up to the solver tolerance and the master's row back-off
        assert row["objective_rel_gap"] >= -1e-6, row
    assert out["bound"]["p50_ms"] > 0


def test_episode_benchmark_runs_evaluates_episodes_and_compares_them():
    """benchmarks/bench_episodes.py: its episodes are evaluate's (same seed, same record), and its
    comparison names the outcome fields that differ and sums the walls per controller."""
    import importlib.util
    from pathlib import Path

    from dfmpc.experiments.evaluate import EpisodeRunner, episode_seed, parse_controller

    path = Path(__file__).parent.parent / "benchmarks" / "bench_episodes.py"
    spec = importlib.util.spec_from_file_location("bench_episodes", path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    recs = mod.run([("brake", "idm")], episodes=2, seed=3, random_start=True)
    assert [r["episode"] for r in recs] == [0, 1] and all(r["wall"] > 0 for r in recs)
    # the same episode through evaluate's runner, independently
    ref = EpisodeRunner("paper", None, True).run(parse_controller("brake"), "idm", 1, episode_seed(3, "idm", 1))
    assert {k: ref[k] for k in mod.OUTCOME} == {k: recs[1][k] for k in mod.OUTCOME}
    assert ref["stage_cost"] == recs[1]["stage_cost"]
    changed = [
        dict(r, fallbacks=r["fallbacks"] + 1, stage_cost=r["stage_cost"] * 1.5, wall=2 * r["wall"]) for r in recs
    ]
    out = mod.compare(recs, changed)
    assert [row["differs"] for row in out["episodes"]] == [
        {"fallbacks": [r["fallbacks"], r["fallbacks"] + 1]} for r in recs
    ]
    assert all(abs(row["stage_cost_rel"] - 0.5) < 1e-12 for row in out["episodes"])
    assert abs(out["wall"]["brake"]["ratio"] - 0.5) < 1e-12
