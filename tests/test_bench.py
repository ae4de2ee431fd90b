"""`dfmpc bench` runs end to end and its agreement figures hold (timings are recorded, not asserted)."""

from __future__ import annotations

import json

from dfmpc.experiments.bench import run_bench


def test_quick_bench_writes_agreeing_figures(tmp_path):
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
    assert on_disk["memory"]["peak_rss_mb"] > 0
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
