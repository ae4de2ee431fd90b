"""The command line (dfmpc/cli.py): outputs against the library's numbers or an independent
computation, and the exit codes of reproduce and soak when a claim fails or a step violates."""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml
from dfmpc.controllers.dfmpc import DFMPC
from dfmpc.core.scenario import load_scenario
from independent import RobustLP
from toy import binding_toy_config

from dfmpc.cli import main

#: the toy whose robust rows bind at the start (tests/toy.py)
TOY = binding_toy_config()


def test_solve_prints_the_robust_optimum(tmp_path, capsys):
    """``dfmpc solve`` on the toy: J* and u_0 of the robust OCP dualized in tests/independent.py;
    on the paper: the library's DFMPC at k = 0."""
    path = tmp_path / "toy.yaml"
    path.write_text(yaml.safe_dump(TOY))
    assert main(["solve", "--scenario", str(path)]) == 0
    out = json.loads(capsys.readouterr().out)
    sc = load_scenario(TOY)
    value, u, _ = RobustLP(sc, sc.x0, sc.o0, 0).min_cost(np.vstack([sc.o0] * (sc.N + 1)))
    assert out["status"] == "optimal" and out["feasible"] is True
    assert out["objective"] == pytest.approx(value, rel=1e-5)
    assert out["u0"][0] == pytest.approx(u[0], abs=1e-4)
    assert main(["solve"]) == 0
    out = json.loads(capsys.readouterr().out)
    paper = load_scenario("paper")
    sol = DFMPC(paper).solve(paper.x0, paper.o0, 0)
    assert out["objective"] == pytest.approx(sol.objective, rel=1e-9)
    assert out["u0"] == pytest.approx(list(sol.u0), abs=1e-9)


def test_check_passes_on_the_paper_in_text_and_json(capsys):
    paper = load_scenario("paper")
    sol = DFMPC(paper).solve(paper.x0, paper.o0, 0)
    assert main(["check"]) == 0
    text = capsys.readouterr().out
    assert "FAILS" not in text and "holds" in text
    assert main(["check", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["passes"] is True and report["holds"] is True
    first = report["first_step"]
    assert first["feasible"] and first["objective"] == pytest.approx(sol.objective, rel=1e-6)
    assert first["u0"] == pytest.approx(list(sol.u0), abs=1e-6)


@pytest.mark.slow
def test_reproduce_exits_1_when_a_claim_fails(tmp_path, capsys):
    """With 6-step episodes the closed loops do not reach the origin from 60 m behind it at 8 m/s,
    so the convergence claim (Prop. 3 over the episode) fails: ``dfmpc reproduce``
    exits 1 and claims.json names exactly that claim."""
    from dfmpc.core.config import to_mapping
    from dfmpc.core.scenario import scenario_config

    cfg = to_mapping(scenario_config("paper"))
    cfg["episode_steps"] = 6  # (fewer than 6 steps: reproduce fails on the k = 5 sets of Fig. 2c)
    path = tmp_path / "short.yaml"
    path.write_text(yaml.safe_dump(cfg))
    out = tmp_path / "out"
    assert main(["reproduce", "--scenario", str(path), "--grid", "3", "--out", str(out)]) == 1
    claims = json.loads((out / "claims.json").read_text())
    assert claims["all_claims_hold"] is False
    failed = [c["claim"] for c in claims["claims"] if not c["holds"]]
    assert failed == ["closed loop A and B: converges to the origin (Prop. 3)"], failed
    summary = json.loads((out / "summary.json").read_text())
    assert all(run["steps"] == 6 and run["final_state_norm"] > 1.0 for run in summary["closed_loop"].values())


@pytest.mark.slow  # about 20 s: two soak episodes
def test_soak_exits_1_when_a_driver_leaves_the_sets(tmp_path, monkeypatch, capsys):
    """The uniform driver's leader brakes at -6 m/s^2 (V allows -2) from step 3 to standstill: the
    DFMPC behind it collides, soak.json counts the violating steps, and ``dfmpc soak`` exits 1.
    The same soak with the driver left alone exits 0."""
    from dfmpc.envs import drivers

    args = ["soak", "--controller", "dfmpc", "--drivers", "uniform", "--episodes", "1"]
    assert main([*args, "--out", str(tmp_path / "inside")]) == 0
    assert json.loads((tmp_path / "inside" / "soak.json").read_text())["violations"] == 0
    real = drivers.UniformDriver.act

    def reckless(self, t, o, x, u):  # type: ignore[no-untyped-def]
        v = np.array(real(self, t, o, x, u), float)
        if t >= 3:
            v[0] = max(-6.0, -o[1])  # dt = 1 s: down to standstill
        return v

    monkeypatch.setattr(drivers.UniformDriver, "act", reckless)
    capsys.readouterr()
    assert main([*args, "--out", str(tmp_path / "outside")]) == 1
    s = json.loads((tmp_path / "outside" / "soak.json").read_text())
    assert s["violations"] > 0
    assert f"{s['violations']} violating steps" in capsys.readouterr().out


def test_experiment_help_lists_every_built_in_experiment(capsys):
    from importlib import resources

    folder = resources.files("dfmpc.configs").joinpath("experiments")
    shipped = sorted(p.name.removesuffix(".yaml") for p in folder.iterdir() if p.name.endswith(".yaml"))
    assert "shielded-rl-100k" in shipped
    with pytest.raises(SystemExit):
        main(["experiment", "--help"])
    help_text = " ".join(capsys.readouterr().out.split())
    assert f"Built-in experiments: {', '.join(shipped)} (configs/experiments/)" in help_text


def test_a_non_empty_out_is_refused_with_what_it_holds_and_only_the_ways_out_the_command_has(tmp_path, capsys):
    (tmp_path / "notes.txt").write_text("mine")
    assert main(["reproduce", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "it holds notes.txt" in err and "--overwrite" in err and "--resume" not in err
    assert main(["soak", "--episodes", "1", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "it holds notes.txt" in err and "--resume" in err and "results" not in err
    assert (tmp_path / "notes.txt").read_text() == "mine"
