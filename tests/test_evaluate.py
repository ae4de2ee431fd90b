"""``dfmpc evaluate``: violation rates, pairing, parallel determinism, resume, Wilson and bootstrap
intervals (against the committed results)."""

from __future__ import annotations

import json
import math

import pytest
from dfmpc.core.errors import ValidationError
from dfmpc.experiments.evaluate import evaluate, parse_controller, read_records, wilson_interval

from dfmpc.cli import main

CONTROLLERS = ["dfmpc", "random", "random+shield"]
DRIVERS = ["uniform", "adversarial"]
STEPS = 12


def test_wilson_interval_against_hand_computed_values():
    # p = 0.5, n = 10, z = 1.96: centre 0.5, half-width 1.96 sqrt(0.025 + 0.009604) / 1.38416 = 0.26341
    lo, hi = wilson_interval(5, 10)
    assert lo == pytest.approx(0.23659, abs=1e-4) and hi == pytest.approx(0.76341, abs=1e-4)
    # k = 0: (0, 2 * 0.19208 / 1.38416) = (0, 0.27754)
    lo, hi = wilson_interval(0, 10)
    assert lo == 0.0 and hi == pytest.approx(0.27754, abs=1e-4)
    lo, hi = wilson_interval(10, 10)
    assert lo == pytest.approx(0.72246, abs=1e-4) and hi == 1.0
    # k = 1, n = 100: p = 0.01 -> (0.00177, 0.05449)
    lo, hi = wilson_interval(1, 100)
    assert lo == pytest.approx(0.001767, abs=2e-5) and hi == pytest.approx(0.054486, abs=2e-5)
    assert all(math.isnan(v) for v in wilson_interval(0, 0))
    with pytest.raises(ValidationError):
        wilson_interval(11, 10)


def _score_interval(k: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """Wilson's score interval by its textbook formula (the one the tables used before scipy's)."""
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return (0.0 if k == 0 else centre - half), (1.0 if k == n else centre + half)


def test_wilson_interval_is_scipys_and_agrees_with_the_score_formula():
    from scipy import stats

    for n in (1, 2, 7, 30, 100, 3000, 72000):
        for k in sorted({0, 1, n // 3, n // 2, n - 1, n}):
            ci = stats.binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
            assert wilson_interval(k, n) == (ci.low, ci.high)
            assert wilson_interval(k, n) == pytest.approx(_score_interval(k, n), abs=1e-15)
    assert wilson_interval(3, 10, level=0.5) == pytest.approx(_score_interval(3, 10, z=0.6744897501960817))
    with pytest.raises(ValidationError):
        wilson_interval(2.5, 10)  # type: ignore[arg-type]


def _committed_cells():
    """(row of a committed results.json, its episodes' records) for every row whose records are committed
    with it (the same episodes and steps)."""
    from pathlib import Path

    docs = Path(__file__).resolve().parents[1] / "docs"
    for results in sorted(docs.rglob("results.json")):
        folder = results.parent
        src = next((f for f in (folder / "episodes.jsonl", folder / "episodes.jsonl.gz") if f.exists()), None)
        if src is None or "runs" in folder.relative_to(docs).parts:
            continue
        records = read_records(src)
        for row in json.loads(results.read_text()):
            cell = {
                r["episode"]: r for r in records if (r["controller"], r["driver"]) == (row["controller"], row["driver"])
            }
            eps = [cell[i] for i in sorted(cell) if cell[i].get("applicable", True)]
            if eps and len(eps) == row["episodes"] and sum(r["steps"] for r in eps) == row["steps"]:
                yield row, eps


def test_the_intervals_of_the_committed_results_follow_from_their_records():
    """scipy's Wilson interval gives the committed intervals (docs/**/results.json, computed by the
    hand-written formula) to round-off; the episode bootstrap gives them to the bit, and is the
    hand-written resampling's (re-done here); scipy's own percentile ends are within round-off."""
    import numpy as np
    from dfmpc.experiments.intervals import episode_bootstrap_interval
    from scipy import stats

    def rate(counts, steps, axis=-1):
        return counts.sum(axis=axis) / np.maximum(steps.sum(axis=axis), 1.0)

    wilson = bootstrap = 0
    for row, eps in _committed_cells():
        violations, steps = [r["violations"] for r in eps], [r["steps"] for r in eps]
        for key, k, n in (
            ("violation_rate_steps", sum(violations), row["steps"]),
            ("failure_rate_episodes", sum(v > 0 for v in violations), len(eps)),
        ):
            committed = (row[f"{key}_ci_low"], row[f"{key}_ci_high"])
            assert wilson_interval(k, n) == pytest.approx(committed, abs=5e-16), (row["controller"], key)
            wilson += 1
        if "violation_rate_steps_episode_ci_low" not in row or len(eps) < 2:
            continue
        committed = (row["violation_rate_steps_episode_ci_low"], row["violation_rate_steps_episode_ci_high"])
        assert episode_bootstrap_interval(violations, steps) == committed, row["controller"]
        c, s = np.asarray(violations, float), np.asarray(steps, float)
        idx = np.random.default_rng(0).integers(0, c.size, size=(2000, c.size))  # the hand-written resamples
        ratios = c[idx].sum(axis=1) / np.maximum(s[idx].sum(axis=1), 1.0)
        alpha = (1.0 - 0.95) / 2.0
        assert (float(np.quantile(ratios, alpha)), float(np.quantile(ratios, 1.0 - alpha))) == committed
        ci = stats.bootstrap(
            (c, s),
            rate,
            paired=True,
            vectorized=True,
            n_resamples=2000,
            method="percentile",
            rng=np.random.default_rng(0),
        ).confidence_interval
        assert (ci.low, ci.high) == pytest.approx(committed, abs=5e-16)
        bootstrap += 1
    assert wilson > 800 and bootstrap > 100  # the committed evaluations, not a few of them


@pytest.fixture(scope="module")
def serial(tmp_path_factory):
    out = tmp_path_factory.mktemp("eval1")
    rows = evaluate(CONTROLLERS, DRIVERS, episodes=2, seed=0, out=out, jobs=1, steps=STEPS, progress=False)
    return out, rows


def _row(rows, c, d):
    return next(r for r in rows if r["controller"] == c and r["driver"] == d)


def test_dfmpc_rows_are_safe_and_random_is_not(serial):
    out, rows = serial
    assert len(rows) == len(CONTROLLERS) * len(DRIVERS)
    for d in DRIVERS:
        for c in ("dfmpc", "random+shield"):
            r = _row(rows, c, d)
            assert r["episodes"] == 2 and r["steps"] == 2 * STEPS
            assert r["violation_rate_steps"] == 0.0 and r["failure_rate_episodes"] == 0.0
            assert r["candidate_feasible_rate"] == 1.0
            # no violation in 24 steps: the Wilson interval is [0, z^2 / (n + z^2)], not a point
            z2 = 1.959963984540054**2
            assert r["violation_rate_steps_ci_low"] == 0.0
            assert r["violation_rate_steps_ci_high"] == pytest.approx(z2 / (2 * STEPS + z2), rel=1e-12)
    assert sum(_row(rows, "random", d)["violation_rate_steps"] for d in DRIVERS) > 0
    assert _row(rows, "random+shield", "uniform")["intervention_rate"] > 0
    for name in (
        "results.csv",
        "results.json",
        "results.md",
        "episodes.jsonl",
        "failure_rates.png",
        "costs.png",
        "solve_times.png",
    ):
        assert (out / name).is_file(), name
    assert "| controller |" in (out / "results.md").read_text()


def _wilson(k: int, n: int) -> tuple[float, float]:
    """The Wilson score interval by its formula (95 %, z = the normal's 0.975 quantile by scipy)."""
    from scipy.stats import norm

    z = float(norm.ppf(0.975))
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return max(0.0, centre - half), min(1.0, centre + half)


def test_summary_rates_and_intervals_recomputed_from_the_episode_records(serial):
    """results.json against episodes.jsonl read here with json: every rate is a count over the
    raw records divided by steps (or episodes), and every interval is the Wilson interval of
    those counts computed by its formula."""
    out, _ = serial
    recs = [json.loads(line) for line in (out / "episodes.jsonl").read_text().splitlines() if line.strip()]
    summary = json.loads((out / "results.json").read_text())
    rows = summary["rows"] if isinstance(summary, dict) else summary
    assert len(rows) == len(CONTROLLERS) * len(DRIVERS)
    some_violations = 0
    for row in rows:
        eps = [r for r in recs if r["controller"] == row["controller"] and r["driver"] == row["driver"]]
        assert len(eps) == row["episodes"] == 2
        steps = sum(r["steps"] for r in eps)
        viol = sum(r["violations"] for r in eps)
        failed = sum(r["violations"] > 0 for r in eps)
        some_violations += viol
        assert row["steps"] == steps == 2 * STEPS
        assert row["violation_rate_steps"] == pytest.approx(viol / steps, abs=1e-12)
        assert row["failure_rate_episodes"] == pytest.approx(failed / 2, abs=1e-12)
        for key, (k, n) in {"violation_rate_steps": (viol, steps), "failure_rate_episodes": (failed, 2)}.items():
            lo, hi = _wilson(k, n)
            assert row[f"{key}_ci_low"] == pytest.approx(lo, abs=1e-9), (row["controller"], key)
            assert row[f"{key}_ci_high"] == pytest.approx(hi, abs=1e-9), (row["controller"], key)
        for key, field in (("intervention_rate", "interventions"), ("fallback_rate", "fallbacks")):
            assert row[key] == pytest.approx(sum(r[field] for r in eps) / steps, abs=1e-12)
        assert row["mean_stage_cost"] == pytest.approx(sum(r["stage_cost"] for r in eps) / 2, rel=1e-12)
    assert some_violations > 0  # the random controller's rows have k > 0: a non-trivial interval


def test_episodes_are_paired_across_controllers(serial):
    out, _ = serial
    recs = read_records(out / "episodes.jsonl")
    seeds = {(r["driver"], r["episode"]): set() for r in recs}
    for r in recs:
        seeds[(r["driver"], r["episode"])].add(r["seed"])
    assert all(len(s) == 1 for s in seeds.values())


def _strip(records):
    return sorted(
        ({k: v for k, v in r.items() if k != "solve_times"} for r in records),
        key=lambda r: (r["controller"], r["driver"], r["episode"]),
    )


def assert_same_records(a, b):
    """Same episodes and counts; floats equal up to summation-order round-off (BLAS threads differ
    between a Ray worker and this process)."""
    a, b = _strip(a), _strip(b)
    assert len(a) == len(b)
    for ra, rb in zip(a, b):
        assert set(ra) == set(rb)
        for key in ra:
            if isinstance(ra[key], float):
                assert ra[key] == pytest.approx(rb[key], rel=1e-9, abs=1e-12), key
            else:
                assert ra[key] == rb[key], key


@pytest.mark.slow
def test_two_jobs_give_the_same_numbers(serial, tmp_path):
    out1, rows1 = serial
    rows2 = evaluate(CONTROLLERS, DRIVERS, episodes=2, seed=0, out=tmp_path, jobs=2, steps=STEPS, progress=False)
    assert_same_records(read_records(out1 / "episodes.jsonl"), read_records(tmp_path / "episodes.jsonl"))
    timing = {"solve_time_p50_ms", "solve_time_p95_ms"}
    for a, b in zip(rows1, rows2):
        assert {k: v for k, v in a.items() if k not in timing} == pytest.approx(
            {k: v for k, v in b.items() if k not in timing}, nan_ok=True
        )


def test_resume_after_an_interruption_gives_the_same_results(serial, tmp_path):
    out1, rows1 = serial
    lines = (out1 / "episodes.jsonl").read_text().splitlines()
    # an interrupted run: 5 finished episodes and a torn sixth line
    (tmp_path / "episodes.jsonl").write_text("\n".join(lines[:5]) + "\n" + lines[5][: len(lines[5]) // 2])
    rows2 = evaluate(
        CONTROLLERS, DRIVERS, episodes=2, seed=0, out=tmp_path, jobs=1, steps=STEPS, resume=True, progress=False
    )
    recs = read_records(tmp_path / "episodes.jsonl")
    keys = [(r["controller"], r["driver"], r["episode"]) for r in recs]
    assert len(set(keys)) == len(CONTROLLERS) * len(DRIVERS) * 2  # nothing lost
    timing = {"solve_time_p50_ms", "solve_time_p95_ms"}
    for a, b in zip(rows1, rows2):  # nothing counted twice
        assert {k: v for k, v in a.items() if k not in timing} == pytest.approx(
            {k: v for k, v in b.items() if k not in timing}, nan_ok=True
        )


def test_clairvoyant_is_not_applicable_to_reactive_drivers(tmp_path):
    """The clairvoyant MPC needs the true future (planned drivers only); the other rows' cost ratio is
    their mean stage cost over the clairvoyant's on the same paired episodes, recomputed here."""
    rows = evaluate(
        ["clairvoyant", "dfmpc"],
        ["adversarial", "paper-B"],
        episodes=1,
        seed=0,
        out=tmp_path,
        steps=STEPS,
        progress=False,
    )
    cell = {(r["controller"], r["driver"]): r for r in rows}
    reactive = cell["clairvoyant", "adversarial"]
    assert reactive["episodes"] == 0 and "not applicable" in reactive["note"]
    assert math.isnan(cell["dfmpc", "adversarial"]["cost_ratio_to_clairvoyant"])
    records = {(r["controller"], r["driver"]): r for r in read_records(tmp_path / "episodes.jsonl")}
    clair, mine = records["clairvoyant", "paper-B"], records["dfmpc", "paper-B"]
    assert clair["applicable"] and clair["steps"] == STEPS
    ratio = cell["dfmpc", "paper-B"]["cost_ratio_to_clairvoyant"]
    assert ratio == pytest.approx(mine["stage_cost"] / clair["stage_cost"], rel=1e-12)
    assert mine["stage_cost"] != clair["stage_cost"]  # two controllers, two closed loops


@pytest.mark.slow
def test_ray_backend_local_mode(tmp_path, serial):
    pytest.importorskip("ray", reason="Ray is an optional extra (pip install -e '.[ray]'); backend not tested")
    out1, rows1 = serial
    evaluate(CONTROLLERS, DRIVERS, episodes=2, seed=0, out=tmp_path, jobs=2, backend="ray", steps=STEPS, progress=False)
    assert_same_records(read_records(out1 / "episodes.jsonl"), read_records(tmp_path / "episodes.jsonl"))


def test_bad_controller_specs_name_the_field(tmp_path):
    with pytest.raises(ValidationError, match="--controllers.*model"):
        parse_controller(f"ppo:{tmp_path / 'missing.zip'}")
    with pytest.raises(ValidationError, match="--controllers"):
        parse_controller("lqr")
    assert parse_controller("nominal-mpc+shield").shield
    code = main(["evaluate", "--controllers", f"ppo:{tmp_path}/nope.zip", "--out", str(tmp_path / "o")])
    assert code == 2
    with pytest.raises(ValidationError, match="--drivers"):
        evaluate(["random"], ["reckless"], episodes=1, seed=0, out=tmp_path)


def test_cli_writes_results(tmp_path, capsys):
    code = main(
        [
            "evaluate",
            "--controllers",
            "nominal-mpc,brake",
            "--drivers",
            "paper-A",
            "--episodes",
            "1",
            "--episode-steps",
            "8",
            "--out",
            str(tmp_path),
        ]
    )
    assert code == 0
    rows = json.loads((tmp_path / "results.json").read_text())
    assert {r["controller"] for r in rows} == {"nominal-mpc", "brake"}
    assert "results" in capsys.readouterr().out


def test_random_start_draws_each_episodes_initial_state(tmp_path):
    """A deterministic driver from the scenario's fixed start repeats one episode; with
    ``random_start`` every episode starts from the environment's random initial state of its seed
    (recomputed here by stepping the environment by hand with full braking)."""
    import gymnasium as gym
    from dfmpc.experiments.evaluate import episode_seed

    costs = {}
    for random_start in (False, True):
        out = tmp_path / str(random_start)
        evaluate(["brake"], ["idm"], 3, 0, out, steps=5, progress=False, random_start=random_start)
        records = sorted(read_records(out / "episodes.jsonl"), key=lambda r: r["episode"])
        costs[random_start] = [r["stage_cost"] for r in records]
        assert json.loads((out / "run.json").read_text())["random_start"] is random_start
    assert len(set(costs[False])) == 1
    assert len(set(costs[True])) == 3
    # the repeated episodes are said, in the table's note, in results.md and in the log
    rows = {rs: json.loads((tmp_path / str(rs) / "results.json").read_text())[0] for rs in (False, True)}
    notes = {rs: row["note"] for rs, row in rows.items()}
    assert notes[False].startswith("all 3 episodes identical") and notes[True] == ""
    assert rows[False]["identical_episodes"] is True and rows[True]["identical_episodes"] is False
    assert "identical_episodes" in (tmp_path / "False" / "results.csv").read_text().splitlines()[0]
    assert "brake on idm: all 3 episodes identical" in (tmp_path / "False" / "results.md").read_text()
    # a resumed evaluation keeps its settings: resuming the fixed-start one with random starts
    # would mix the two in one table
    with pytest.raises(ValidationError, match="random_start"):
        evaluate(["brake"], ["idm"], 4, 0, tmp_path / "False", steps=5, progress=False, random_start=True, resume=True)
    assert len(read_records(tmp_path / "False" / "episodes.jsonl")) == 3
    from dfmpc.controllers.base import brake_input

    env = gym.make("dfmpc/Platoon-v0", driver="idm", episode_steps=5, randomize_initial_state=True)
    base = env.unwrapped
    for i, recorded in enumerate(costs[True]):
        env.reset(seed=episode_seed(0, "idm", i))
        total, done = 0.0, False
        while not done:  # brake: decelerate to standstill and hold
            _, _, term, trunc, info = env.step(
                base.physical_to_action(brake_input(base.scenario, base.state[0]), exact=True)
            )
            total += info["stage_cost"]
            done = term or trunc
        assert total == pytest.approx(recorded, rel=1e-12)
