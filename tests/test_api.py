"""Small contracts of the public API: settings are not shared, reprs stay short, bad
observations and actions name the field."""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest
from dfmpc.agents.policy import DFMPCPolicy
from dfmpc.agents.shield import DFMPCShield
from dfmpc.controllers.dfmpc import DFMPC, DFMPCConfig, DFMPCController
from dfmpc.core.errors import ValidationError
from dfmpc.ocp.rowgen import RowGenSettings
from dfmpc.ocp.solution import Solution
from shifted import worst_row

import dfmpc  # noqa: F401  (registers the environment)


def test_controllers_do_not_share_or_change_the_callers_settings(paper):
    settings = RowGenSettings()
    before = settings.qp
    a = DFMPC(paper, rowgen=settings)
    b = DFMPC(paper, DFMPCConfig(rowgen=settings))
    assert settings.qp is before and settings.qp.solver == "PIQP"
    assert a.settings is not settings and b.settings is not a.settings and a.settings.qp.solver == "PIQP"
    a.settings.backoff = 1e-3
    assert b.settings.backoff == settings.backoff != 1e-3


def test_the_qp_solver_is_set_in_one_place(paper):
    """No argument silently overrides the settings: a solver given both ways must agree, and a
    setting of another name is refused."""
    from dfmpc.ocp.qp import QPSettings

    clarabel = RowGenSettings(qp=QPSettings(solver="CLARABEL"))
    assert DFMPC(paper, rowgen=clarabel).settings.qp.solver == "CLARABEL"
    assert DFMPC(paper, rowgen=clarabel, solver="clarabel").solver == "CLARABEL"
    with pytest.raises(ValidationError, match="solver: expected the solver of rowgen.qp"):
        DFMPC(paper, rowgen=clarabel, solver="PIQP")
    with pytest.raises(ValidationError, match="settings: expected a field of DFMPCConfig"):
        DFMPC(paper, settings=clarabel)


def test_a_steps_status_is_its_solutions_and_cannot_disagree_with_it(paper):
    step = DFMPCController(paper).act(paper.x0, paper.o0, 0)
    assert step.status == step.solution.status == "optimal"
    failed = dataclasses.replace(step, solution=Solution.failure("infeasible", paper.m, 0.0, 0, "disturbance"))
    assert failed.status == "infeasible" and step.status == "optimal"
    with pytest.raises(TypeError):
        dataclasses.replace(step, status="optimal")  # not a field: it is read from the solution


def test_reprs_are_one_line(paper):
    step = DFMPCController(paper).act(paper.x0, paper.o0, 0)
    for text in (repr(step), repr(step.solution)):
        assert "\n" not in text and len(text) < 400
    assert "status='optimal'" in repr(step.solution)


def test_policy_predict_names_a_bad_observation(paper):
    policy = DFMPCPolicy(paper)
    obs = np.concatenate([paper.x0, paper.o0, [0.0]])
    with pytest.raises(ValidationError, match="observation"):
        policy.predict(obs[:6])
    with pytest.raises(ValidationError, match="observation"):
        policy.predict(np.where(np.arange(obs.size) == 0, np.nan, obs))
    action, _ = policy.predict(obs)
    assert action.shape == (1,) and action.dtype == np.float32
    # the DFMPC's first input at the paper's start (its policy certified by every row's own LP, at
    # the paper's optimal cost), mapped from U = [-6, 4] onto [-1, 1]
    sol = policy.last.solution
    assert sol.objective == pytest.approx(10968.914, rel=1e-5)
    assert worst_row(paper, (sol.mu, sol.M), paper.x0, paper.o0, 0) <= 1e-6
    assert -6.0 + 5.0 * (float(action[0]) + 1.0) == pytest.approx(float(sol.u0[0]), abs=1e-5)


def test_shield_nan_action_is_a_validation_error():
    env = DFMPCShield(gym.make("dfmpc/Platoon-v0"))
    env.reset(seed=0)
    with pytest.raises(ValidationError, match="action"):
        env.step(np.array([np.nan], np.float32))


def test_cli_validates_before_writing_and_names_the_subcommand(tmp_path, capsys):
    from dfmpc.cli import main

    out = tmp_path / "run"
    assert main(["train", "--algo", "ppo", "--driver", "reckless", "--out", str(out)]) == 2
    assert "driver" in capsys.readouterr().err and not out.exists()
    assert main(["evaluate", "--controllers", "dfmpc", "--drivers", "nobody", "--out", str(out)]) == 2
    assert "--drivers" in capsys.readouterr().err and not out.exists()
    with pytest.raises(SystemExit):
        main(["soak", "--out", str(out), "--bogus"])
    assert "dfmpc soak: error: unrecognized arguments: --bogus" in capsys.readouterr().err


def test_cli_help_describes_every_option(capsys):
    import argparse

    from dfmpc.cli import build_parser, main

    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    for name, command in sub.choices.items():
        bare = [a.dest for a in command._actions if a.dest != "help" and not (a.help or "").strip()]
        assert not bare, (name, bare)
    with pytest.raises(SystemExit):
        main(["evaluate", "--help"])
    text = capsys.readouterr().out
    assert "+shield" in text and "brake" in text and "(default: 200)" in text


def test_one_meaning_per_flag_name_and_old_spellings_warn(capsys):
    """``--scenario`` is a scenario everywhere, ``--train-config`` a training YAML, ``EXPERIMENT`` /
    ``--experiment`` an experiment; ``--config`` still works for one release, with a warning."""
    from dfmpc.cli import build_parser

    parser = build_parser()
    args = parser.parse_args(["evaluate", "--controllers", "dfmpc", "--scenario", "my.yaml", "--out", "x"])
    assert args.scenario == "my.yaml" and not hasattr(args, "config")
    args = parser.parse_args(["train", "--algo", "ppo", "--train-config", "t.yaml", "--scenario", "s", "--out", "x"])
    assert (args.train_config, args.scenario) == ("t.yaml", "s")
    args = parser.parse_args(["experiment", "--experiment", "tiny", "--out", "x"])
    assert (args.experiment, args.experiment_option) == (None, "tiny")
    assert parser.parse_args(["check", "my.yaml"]).scenario == "my.yaml"
    with pytest.warns(DeprecationWarning, match="--config is deprecated.*--scenario"):
        args = parser.parse_args(["evaluate", "--controllers", "dfmpc", "--config", "old.yaml", "--out", "x"])
    assert args.scenario == "old.yaml"
    with pytest.warns(DeprecationWarning, match="--train-config"):
        args = parser.parse_args(["train", "--algo", "ppo", "--config", "t.yaml", "--out", "x"])
    assert args.train_config == "t.yaml"
    assert "use --train-config" in capsys.readouterr().err
    assert "--config" not in parser._subparsers._group_actions[0].choices["evaluate"].format_help()


def test_experiment_names_one_experiment(tmp_path, capsys):
    from dfmpc.cli import main

    assert main(["experiment", "--out", str(tmp_path / "a")]) == 2
    assert main(["experiment", "tiny", "--experiment", "shielded-rl", "--out", str(tmp_path / "b")]) == 2
    err = capsys.readouterr().err
    assert "EXPERIMENT" in err and "tiny and --experiment shielded-rl" in err
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


def test_the_other_commands_take_an_options_object_or_its_fields_too(tmp_path):
    """``run_bench``/``reproduce``/``run_experiment``/``record_episode`` take their options object or its
    fields as keywords (an unknown field is refused before anything is written); ``dfmpc train``'s is
    frozen and resolves to the training YAML with its overrides."""
    import dataclasses

    from dfmpc.agents.train import TrainOptions
    from dfmpc.experiments.bench import BenchOptions, run_bench
    from dfmpc.experiments.experiment import run_experiment
    from dfmpc.experiments.reproduce import reproduce
    from dfmpc.experiments.video import record_episode

    calls = [
        ("BenchOptions", lambda: run_bench(tmp_path / "b", colour="red")),
        ("ReproduceOptions", lambda: reproduce(tmp_path / "r", colour="red")),
        ("ExperimentOptions", lambda: run_experiment("tiny", tmp_path / "x", colour="red")),
        ("VideoOptions", lambda: record_episode("brake", "uniform", tmp_path / "v.gif", colour="red")),
    ]
    for name, call in calls:
        with pytest.raises(ValidationError, match=f"colour.*a field of {name}"):
            call()
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(ValidationError, match="--include"):
        BenchOptions(include="dfmpc,nothing").parts()
    options = TrainOptions(algo="sac", timesteps=123, shield=False)
    with pytest.raises(dataclasses.FrozenInstanceError):
        options.seed = 1  # type: ignore[misc]
    cfg = options.config()
    assert (cfg.algo, cfg.total_timesteps, cfg.shield.enabled) == ("sac", 123, False)


def test_experiment_functions_take_an_options_object_or_its_fields(tmp_path):
    """``evaluate``/``soak``/``calibrate`` take one frozen options object (the CLI builds it) or its
    fields as keywords; an unknown field names itself and the known ones, before anything is written."""
    import dataclasses

    from dfmpc.core.config import options_with
    from dfmpc.experiments.calibrate import CalibrateOptions
    from dfmpc.experiments.evaluate import EvaluateOptions, evaluate
    from dfmpc.experiments.soak import SoakOptions, soak

    with pytest.raises(ValidationError, match="colour.*a field of EvaluateOptions"):
        evaluate(["brake"], ["idm"], 1, 0, tmp_path / "e", colour="red")
    assert not (tmp_path / "e").exists()
    with pytest.raises(ValidationError, match="a field of SoakOptions"):
        soak(episodes=1, mode="fast")
    with pytest.raises(ValidationError, match="--controller"):
        SoakOptions(controller="agent")
    with pytest.raises(ValidationError, match="--eval-episodes"):
        CalibrateOptions(eval_episodes=-1)
    base = EvaluateOptions(jobs=2, random_start=True)
    assert options_with(EvaluateOptions, base, {"seed": 4}) == dataclasses.replace(base, seed=4)
    with pytest.raises(dataclasses.FrozenInstanceError):
        base.jobs = 1  # type: ignore[misc]
    assert SoakOptions(drivers=["idm"], shield_modes=["exact", "certified"]).modes == [
        "shield:exact",
        "shield:certified",
    ]
