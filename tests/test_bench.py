"""`dfmpc bench` runs end to end and its agreement figures hold (timings are recorded, not asserted)."""

from __future__ import annotations

import json

from dfmpc.agents.bench import run_bench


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
