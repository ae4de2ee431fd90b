"""`dfmpc bench` runs end to end and its agreement figures hold (timings are recorded, not asserted)."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest
from dfmpc.experiments.bench import run_bench


def benchmark_script(name: str):  # type: ignore[no-untyped-def]
    """A script of benchmarks/ imported as a module."""
    path = Path(__file__).parent.parent / "benchmarks" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _status_mb(key: str) -> float:
    """A size of /proc/self/status in MB (not from getrusage, as the bench reads it)."""
    for line in open("/proc/self/status"):
        if line.startswith(f"{key}:"):
            return int(line.split()[1]) / 1024.0
    raise AssertionError(f"no {key} in /proc/self/status")


class ResidentSampler:
    """The largest resident set (VmRSS) seen by a thread that reads /proc every few milliseconds while
    the block runs: a lower bound on the peak, measured outside the code under test."""

    def __enter__(self):
        import threading

        self.largest = _status_mb("VmRSS")
        self._stop = threading.Event()

        def sample():
            while not self._stop.wait(0.005):
                self.largest = max(self.largest, _status_mb("VmRSS"))

        self._thread = threading.Thread(target=sample, daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()
        return False


def test_quick_bench_writes_agreeing_figures(tmp_path):
    import time

    with ResidentSampler() as sampled:
        t0 = time.perf_counter()
        result = run_bench(quick=True, out=tmp_path, include="dfmpc,reference,memory")
        wall = time.perf_counter() - t0
    on_disk = json.loads((tmp_path / "bench.json").read_text())
    assert on_disk["quick"] is True and on_disk["N"] == 12
    d = on_disk["dfmpc"]
    assert d["steps"] == 60 and d["unsolved_steps"] == 0 and d["fallbacks"] == 0
    assert d["step"]["n"] == 59 and 0 < d["step"]["p50_ms"] <= d["step"]["p95_ms"]
    # 59 steps take at least 59 / 2 times the median each (the upper half): within the call's wall
    assert 59 / 2 * d["step"]["p50_ms"] <= 1e3 * wall
    ref = on_disk["reference"]
    # the optimized solver and the straightforward formulation agree on the same states
    assert ref["states"] == 6 and ref["verdict_mismatches"] == 0
    assert ref["objective_rel_diff_max"] <= 1e-6
    # the recorded peak is at least every resident size sampled during the run and at most the
    # kernel's high-water mark read afterwards (1 MB slack: the pages move between the readings)
    assert sampled.largest - 1.0 <= on_disk["memory"]["peak_rss_mb"] <= _status_mb("VmHWM") + 1.0
    assert result["speedup_p50_vs_reference"] == on_disk["speedup_p50_vs_reference"]


def test_lower_bound_benchmark_solves_relaxations_of_the_optimum(tmp_path):
    """benchmarks/bench_bound.py: the master with only the active rows is a relaxation of the OCP,
    so its optimum is never above the controller's (checked per state; timings are only recorded)."""
    import time

    mod = benchmark_script("bench_bound")
    t0 = time.perf_counter()
    assert mod.main(["--episodes", "1", "--steps", "4", "--repeat", "1", "--out", str(tmp_path)]) == 0
    wall = time.perf_counter() - t0
    out = json.loads((tmp_path / "bench_bound.json").read_text())
    assert out["states"] == 4 and out["bound_unsolved"] == 0
    for row in out["rows"]:
        # J(theta*) - J(relaxation) >= 0 up to the solver tolerance and the master's row back-off
        assert row["objective_rel_gap"] >= -1e-6, row
    # the p50 is the median of the bound solves the rows record, and those solves and the controller's
    # steps, run one after the other inside the call, fit in its wall by a clock outside the benchmark
    ok = [row for row in out["rows"] if row["bound_status"] == "optimal"]
    assert out["bound"]["p50_ms"] == pytest.approx(1e3 * float(np.median([row["bound_s"] for row in ok])))
    assert all(row["bound_s"] > 0 and row["step_s"] > 0 for row in out["rows"])
    assert sum(row["bound_s"] + row["step_s"] for row in out["rows"]) <= wall


def test_episode_benchmark_runs_evaluates_episodes_and_compares_them():
    """benchmarks/bench_episodes.py: its episodes are evaluate's (same seed, same record), and its
    comparison names the outcome fields that differ and sums the walls per controller."""
    import time

    from dfmpc.experiments.evaluate import EpisodeRunner, episode_seed, parse_controller

    mod = benchmark_script("bench_episodes")
    t0 = time.perf_counter()
    recs = mod.run([("brake", "idm")], episodes=2, seed=3, random_start=True)
    wall = time.perf_counter() - t0
    # each episode's wall is a positive part of the call's, by a clock outside the benchmark
    assert [r["episode"] for r in recs] == [0, 1] and all(r["wall"] > 0 for r in recs)
    assert sum(r["wall"] for r in recs) <= wall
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
