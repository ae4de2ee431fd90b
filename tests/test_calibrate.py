"""Tests of ``dfmpc calibrate`` (experiments/calibrate.py).

Coverage claims are recounted here from the written ``observations.csv`` and the written scenario
YAMLs, loaded through the scenario loader (never from the command's own bookkeeping)."""

from __future__ import annotations

import csv

import numpy as np
import pytest
from dfmpc.core.errors import ValidationError
from dfmpc.core.scenario import load_scenario
from dfmpc.envs.sumo import sumo_available
from dfmpc.experiments.calibrate import calibrate, fit_rows


def test_union_bound_gives_the_joint_coverage():
    rng = np.random.default_rng(0)
    values = {f"r{i}": rng.normal(size=5000) for i in range(7)}
    for q in (0.9, 0.99):
        off = fit_rows(values, q)
        inside_all = np.all(np.vstack([values[k] <= off[k] for k in values]), axis=0)
        assert inside_all.mean() >= q  # a share q of the (joint) observations inside every row
        for k, s in values.items():
            assert np.mean(s <= off[k]) >= 1 - (1 - q) / len(values)
    hull = fit_rows(values, 1.0)
    assert all(hull[k] == values[k].max() for k in values)
    with pytest.raises(ValidationError, match="--quantiles"):
        fit_rows(values, 1.5)
    kept = fit_rows(values, 0.5, keep={"r0": np.array([10.0])})
    assert kept["r0"] == 10.0 and kept["r1"] == fit_rows(values, 0.5)["r1"]


@pytest.mark.skipif(sumo_available() is not None, reason=str(sumo_available()))
def test_calibrate_writes_checked_scenarios_that_contain_the_observations(tmp_path):
    rows = calibrate("sumo:model=IDM:sigma=0.5", tmp_path, [0.9, 1.0], episodes=3, eval_episodes=0, progress=False)
    assert [r["quantile"] for r in rows] == ["base", "0.9", "1"]
    with open(tmp_path / "observations.csv") as f:
        obs = list(csv.DictReader(f))
    a = np.array([[float(r["a_o1"]), float(r["a_o2"])] for r in obs])
    o = np.array([[float(r[c]) for c in ("p_o1", "v_o1", "p_o2", "v_o2")] for r in obs])
    t = np.array([int(r["t"]) for r in obs])
    hull = load_scenario(str(tmp_path / "scenarios" / "calibrated-q1.yaml"))
    # the hull's V contains every observed input; its O(t) every observed driving state and o(0)
    assert all(hull.V.contains(v, tol=1e-6) for v in a)
    assert all(hull.O(int(tk)).contains(ok, tol=1e-6) for tk, ok in zip(t, o) if 1 <= tk < hull.N)
    assert hull.O(0).contains(hull.o0)
    base = load_scenario("paper")
    assert not all(base.V.contains(v, tol=1e-6) for v in a)  # SUMO's humans leave the paper's V
    for r in rows[1:]:
        assert r["check_passes"] is True  # dfmpc check on the written YAML
        fitted = load_scenario(r["scenario"])
        assert fitted.O(0).contains(fitted.o0)  # a quantile never cuts the initial state out
    assert rows[-1]["dfmpc_feasible_k0"] is True
    for name in ("tradeoff.csv", "tradeoff.md", "tradeoff.png", "calibration.json"):
        assert (tmp_path / name).stat().st_size > 0


@pytest.mark.slow
@pytest.mark.skipif(sumo_available() is not None, reason=str(sumo_available()))
def test_calibrate_evaluates_the_fitted_scenario(tmp_path):
    """The trade-off columns come from dfmpc evaluate on the fitted scenario (one short episode)."""
    from dfmpc.experiments.evaluate import read_records

    rows = calibrate(
        "sumo:model=IDM:sigma=0.5", tmp_path, [1.0], episodes=2, eval_episodes=1, progress=False, eval_steps=8
    )
    q1 = rows[-1]
    recs = [r for r in read_records(tmp_path / "evaluation" / "q1" / "episodes.jsonl") if r["controller"] == "dfmpc"]
    assert len(recs) == 1
    assert q1["dfmpc_assumption_failure_rate"] == pytest.approx(recs[0]["assumption_failures"] / recs[0]["steps"])
    assert q1["dfmpc_violation_rate"] == pytest.approx(recs[0]["violations"] / recs[0]["steps"])


@pytest.mark.skipif(sumo_available() is not None, reason=str(sumo_available()))
def test_fit_target_widens_the_target_region_to_the_observations(tmp_path):
    """With ``fit_target`` the hull's O(t) contains every observed state from t = 1 on, the target
    region's too (recounted from observations.csv), and no target row is tighter than the paper's."""
    rows = calibrate(
        "sumo:model=IDM:sigma=0.5", tmp_path, [1.0], episodes=3, eval_episodes=0, progress=False, fit_target=True
    )
    with open(tmp_path / "observations.csv") as f:
        obs = list(csv.DictReader(f))
    o = np.array([[float(r[c]) for c in ("p_o1", "v_o1", "p_o2", "v_o2")] for r in obs])
    t = np.array([int(r["t"]) for r in obs])
    hull = load_scenario(str(tmp_path / "scenarios" / "calibrated-q1.yaml"))
    base = load_scenario("paper")
    target = t >= hull.N
    assert target.any()
    assert not all(base.O(int(tk)).contains(ok, tol=1e-6) for tk, ok in zip(t[target], o[target]))
    assert all(hull.O(int(tk)).contains(ok, tol=1e-6) for tk, ok in zip(t, o) if tk >= 1)
    # the target region only grows: same row normals, offsets at least the paper's
    np.testing.assert_array_equal(hull.target_region.H, base.target_region.H)
    assert np.all(hull.target_region.h >= base.target_region.h - 1e-9)
    assert isinstance(rows[-1]["check_passes"], bool)


@pytest.mark.slow
@pytest.mark.skipif(sumo_available() is not None, reason=str(sumo_available()))
def test_random_start_observes_distinct_episodes_of_a_deterministic_driver(tmp_path):
    """SUMO's IDM is deterministic: from the fixed start every observed episode is the same; with
    ``random_start`` the initial states (t = 0 rows of observations.csv) all differ."""
    starts = {}
    for random_start in (False, True):
        out = tmp_path / str(random_start)
        calibrate(
            "sumo:model=IDM:sigma=0.0",
            out,
            [1.0],
            episodes=3,
            eval_episodes=0,
            progress=False,
            random_start=random_start,
        )
        with open(out / "observations.csv") as f:
            rows = [r for r in csv.DictReader(f) if r["t"] == "0"]
        starts[random_start] = {tuple(r[c] for c in ("p_o1", "v_o1", "p_o2", "v_o2")) for r in rows}
    assert len(starts[False]) == 1
    assert len(starts[True]) == 3


@pytest.mark.skipif(sumo_available() is not None, reason=str(sumo_available()))
def test_a_fit_that_cannot_be_evaluated_is_reported_not_fatal(tmp_path, monkeypatch):
    """An evaluation that refuses a fitted scenario (as a tight fitted O(0) refused random starts
    for EIDM) leaves a note in that row; the other rows and the files are still written."""
    import dfmpc.experiments.evaluate as ev

    def refuse(*args, **kwargs):
        raise ValidationError("randomize_initial_state", "an initial range that contains admissible states", "none")

    monkeypatch.setattr(ev, "evaluate", refuse)
    rows = calibrate("sumo:model=IDM:sigma=0.0", tmp_path, [1.0], episodes=2, eval_episodes=1, progress=False)
    assert [r["quantile"] for r in rows] == ["base", "1"]
    assert all("randomize_initial_state" in r["note"] for r in rows if r["dfmpc_feasible_k0"])
    assert (tmp_path / "tradeoff.md").stat().st_size > 0
