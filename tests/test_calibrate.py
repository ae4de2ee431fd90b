"""Tests of ``dfmpc calibrate`` (experiments/calibrate.py).

Coverage claims are recounted here from the written ``observations.csv`` and the written scenario
YAMLs, loaded through the scenario loader (never from the command's own bookkeeping)."""

from __future__ import annotations

import csv

import numpy as np
import pytest
from dfmpc.controllers.dfmpc import DFMPC
from dfmpc.core.errors import ValidationError
from dfmpc.core.scenario import load_scenario
from dfmpc.envs.sumo import sumo_available
from dfmpc.experiments.calibrate import calibrate, fit_rows
from independent import assumption_numbers, assumptions_hold
from shifted import worst_row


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


def test_union_bound_is_exact_for_mutually_exclusive_events():
    """Each observation leaves at most one row (the rows' excess events are disjoint): the union
    bound is then an equality, so the joint coverage of the fit is q itself, up to the quantile's
    rounding (one observation per row), not more; a fit that returned the sample maximum (joint
    coverage 1) fails here.  On fresh observations of the same law the joint coverage is at least
    q minus a binomial margin of three standard deviations."""
    R, n = 5, 20000

    def draw(rng, size):
        owner = rng.integers(0, R, size)  # the one row each observation may leave
        high = rng.uniform(1.0, 2.0, size)  # its value there; every other row reads a value in [-2, -1]
        return {f"r{r}": np.where(owner == r, high, rng.uniform(-2.0, -1.0, size)) for r in range(R)}

    values = draw(np.random.default_rng(1), n)
    fresh = draw(np.random.default_rng(2), n)
    for q in (0.5, 0.9, 0.99):
        off = fit_rows(values, q)
        # the bounds are strictly inside the sample extremes where q < 1
        assert all(off[k] < values[k].max() for k in values)
        inside = np.all(np.vstack([values[k] <= off[k] for k in values]), axis=0)
        assert q <= inside.mean() <= q + R / n, (q, inside.mean())
        inside_fresh = np.all(np.vstack([fresh[k] <= off[k] for k in fresh]), axis=0)
        assert inside_fresh.mean() >= q - 3 * np.sqrt(q * (1 - q) / n), (q, inside_fresh.mean())
        assert inside_fresh.mean() <= q + 3 * np.sqrt(q * (1 - q) / n) + R / n  # and not far above


def test_a_row_pooled_over_both_humans_counts_twice_in_the_union_bound():
    """One bound for both humans' accelerations: a step is outside when either human is.  With the
    humans' excesses in different steps, a quantile of the pooled values at level q leaves up to
    2 (1 - q) of the steps outside; counted twice (PER_STEP) the steps inside are >= q again."""
    from dfmpc.experiments.calibrate import PER_STEP

    rng = np.random.default_rng(3)
    n = 20000
    owner = rng.integers(0, 3, n)  # 0: nobody, 1 or 2: the one human who may be extreme this step
    a = rng.uniform(-1.0, 0.0, (n, 2))
    for h in (1, 2):
        a[owner == h, h - 1] = rng.uniform(1.0, 2.0, int(np.sum(owner == h)))
    values = {"accel_max": a.ravel()}  # as _row_values pools them
    for q in (0.9, 0.99):
        off = fit_rows(values, q, per_step=PER_STEP)["accel_max"]
        steps_inside = np.mean(np.all(a <= off, axis=1))
        assert q <= steps_inside <= q + 2 / n, (q, steps_inside)
        pooled = fit_rows(values, q)["accel_max"]  # one count per row: too few steps covered
        assert np.mean(np.all(a <= pooled, axis=1)) < q - 0.5 * (1 - q)


def test_written_yaml_covers_a_share_q_of_fresh_steps(tmp_path):
    """The scenario YAML written for q < 1, loaded through the scenario loader: on fresh episodes of
    the same driver (other seeds, run here), the share of steps with v(t) in the fitted V and, in the
    driving phase (1 <= t < N), o(t) in the fitted O(t) is at least q minus a binomial margin; and its
    bounds are strictly inside the observed extremes (the fit is not the hull)."""
    import gymnasium as gym

    q = 0.8
    calibrate("uniform", tmp_path, [q, 1.0], episodes=12, eval_episodes=0, progress=False, controller="brake")
    fitted = load_scenario(str(tmp_path / f"scenarios/calibrated-q{q:g}.yaml"))
    hull = load_scenario(str(tmp_path / "scenarios/calibrated-q1.yaml"))
    with open(tmp_path / "observations.csv") as f:
        obs = list(csv.DictReader(f))
    a = np.array([[float(r["a_o1"]), float(r["a_o2"])] for r in obs])
    # V is a box: its fitted bounds strictly inside the observed extremes, the hull's on them
    lo, hi = -fitted.V.h[2:], fitted.V.h[:2]
    assert np.all(lo > a.min()) and np.all(hi < a.max()), (lo, hi, a.min(), a.max())
    assert hull.V.h[:2].max() == pytest.approx(a.max(), abs=1e-5)
    env = gym.make("dfmpc/Platoon-v0", driver="uniform")
    base = env.unwrapped
    inside = []
    for seed in range(500, 530):
        env.reset(seed=seed)
        done = False
        while not done:
            _, o, k = base.state
            _, _, term, trunc, info = env.step(np.zeros(1, np.float32))
            _, o_next, _ = base.state
            ok = fitted.V.contains(np.asarray(info["v"], float), tol=1e-9)
            if 1 <= k < fitted.N:
                ok = ok and fitted.O(k).contains(o, tol=1e-9)
            inside.append(ok)
            done = term or trunc
    share, n = float(np.mean(inside)), len(inside)
    assert share >= q - 3 * np.sqrt(q * (1 - q) / n), (share, n)
    assert share < 1.0  # the fit cut something off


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
        fitted = load_scenario(r["scenario"])
        # dfmpc check on the written YAML, recomputed by the scipy LPs of tests/independent.py
        # (Assumption 1 holds by construction for the absolute-time sets O(t) the YAML writes)
        held = assumptions_hold(assumption_numbers(fitted))
        assert r["check_passes"] is all(held.values()) is True, held
        assert fitted.O(0).contains(fitted.o0)  # a quantile never cuts the initial state out
    # feasible at k = 0 on the hull: a policy of the DFMPC that every row's own LP certifies
    sol = DFMPC(hull).solve(hull.x0, hull.o0, 0)
    feasible = sol.feasible and worst_row(hull, (sol.mu, sol.M), hull.x0, hull.o0, 0) <= 1e-6
    assert rows[-1]["dfmpc_feasible_k0"] is feasible is True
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


@pytest.mark.slow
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
    # the reported verdicts, recounted on the written YAML: dfmpc check, and feasibility at k = 0 by
    # the independent dualized LP (tests/independent.py, a feasibility problem for HiGHS)
    from dfmpc.core.checks import check_assumptions
    from independent import RobustLP

    assert rows[-1]["check_passes"] is check_assumptions(hull).holds
    lp = RobustLP(hull, hull.x0, hull.o0, 0)
    # HiGHS's interior point decides this LP in about a second; its dual simplex ran out of
    # numerics after 276 s (status 4), which would have passed as "not feasible"
    res = lp.lp(np.zeros(lp.n_y), method="highs-ipm", time_limit=60)
    assert res.status in (0, 2), res.message  # a verdict: feasible or infeasible
    assert rows[-1]["dfmpc_feasible_k0"] is (res.status == 0)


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
