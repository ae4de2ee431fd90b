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
    from dfmpc.cli import build_parser, main

    _, parsers = build_parser()
    for name, command in parsers.items():
        shown = [
            a for a in command._get_optional_actions() + command._get_positional_actions() if a.help != "==SUPPRESS=="
        ]
        bare = [a.dest for a in shown if a.dest != "help" and not (a.help or "").strip()]
        assert not bare, (name, bare)
    with pytest.raises(SystemExit):
        main(["evaluate", "--help"])
    text = capsys.readouterr().out
    assert "+shield" in text and "brake" in text and "(default: 200)" in text


def test_one_meaning_per_flag_name_and_old_spellings_warn(capsys):
    """``--scenario`` is a scenario on every command that takes one, ``--train-config`` a training YAML,
    ``--episode-steps`` an episode's length, ``--shield-mode`` the shield's mode; ``--config`` is gone;
    the old spellings (a positional scenario, ``--steps``, ``--shield-modes``, soak's ``--controller``)
    still work for one release, with a warning that names the new one."""
    from dfmpc.cli import COMMANDS, _scenario, build_parser

    parser, parsers = build_parser()
    for command in COMMANDS:
        flags = parsers[command.name].format_help()
        assert "--config" not in flags and "--steps " not in flags and "--shield-modes" not in flags
    args = parser.parse_args(["evaluate", "--controllers", "dfmpc", "--scenario", "my.yaml", "--out", "x"])
    assert args.scenario == "my.yaml" and not hasattr(args, "config")
    with pytest.raises(SystemExit):
        parser.parse_args(["evaluate", "--controllers", "dfmpc", "--config", "old.yaml", "--out", "x"])
    args = parser.parse_args(["train", "--algo", "ppo", "--train-config", "t.yaml", "--scenario", "s", "--out", "x"])
    assert (args.train_config, args.scenario) == ("t.yaml", "s")
    args = parser.parse_args(["experiment", "--experiment", "tiny", "--out", "x"])
    assert (args.experiment, args.experiment_option) == (None, "tiny")
    for name in ("check", "solve", "bench"):
        assert (
            _scenario(parser.parse_args([name, "--scenario", "my.yaml"] + (["--out", "x"] if name == "bench" else [])))
            == "my.yaml"
        )
    with pytest.warns(DeprecationWarning, match="positional scenario 'my.yaml'.*--scenario my.yaml"):
        assert _scenario(parser.parse_args(["check", "my.yaml"])) == "my.yaml"
    with pytest.warns(DeprecationWarning, match="--steps is deprecated.*--episode-steps"):
        args = parser.parse_args(["evaluate", "--controllers", "brake", "--steps", "3", "--out", "x"])
    assert args.episode_steps == 3
    with pytest.warns(DeprecationWarning, match="--shield-modes is deprecated.*--shield-mode"):
        args = parser.parse_args(["soak", "--shield-modes", "certified,exact", "--out", "x"])
    assert args.shield_mode == "certified,exact"
    with pytest.warns(DeprecationWarning, match="--controller is deprecated.*--closed-loop"):
        args = parser.parse_args(["soak", "--controller", "dfmpc", "--out", "x"])
    assert args.closed_loop == "dfmpc"
    assert "use --closed-loop" in capsys.readouterr().err


def test_every_commands_options_are_built_field_by_field_from_its_flags():
    """Each command's options object takes every flag's value, not a default: a flag given with a
    non-default value reaches its field (a renamed flag or field would fail here)."""
    from dfmpc.cli import COMMANDS, build_parser

    parser, _ = build_parser()
    given = {
        "bench": (["bench", "--scenario", "s.yaml", "--quick", "--seed", "3", "--include", "dfmpc", "--out", "x"],
                  {"scenario": "s.yaml", "quick": True, "seed": 3, "include": "dfmpc"}),
        "reproduce": (["reproduce", "--scenario", "s.yaml", "--grid", "7", "--out", "x"],
                      {"scenario": "s.yaml", "grid": 7}),
        "train": (["train", "--algo", "sac", "--timesteps", "9", "--seed", "4", "--no-shield", "--shield-mode", "exact",
                   "--driver", "idm", "--scenario", "s", "--n-envs", "2", "--vec-env", "dummy", "--train-config", "t",
                   "--resume", "--out", "x"],
                  {"algo": "sac", "timesteps": 9, "seed": 4, "shield": False, "shield_mode": "exact", "driver": "idm",
                   "scenario": "s", "n_envs": 2, "vec_env": "dummy", "train_config": "t", "resume": True}),
        "evaluate": (["evaluate", "--controllers", "brake", "--episodes", "3", "--seed", "5", "--jobs", "2",
                      "--episode-steps", "4", "--random-start", "--resume", "--quiet", "--scenario", "s",
                      "--backend", "ray", "--ray-address", "auto", "--out", "x"],
                     {"episodes": 3, "seed": 5, "jobs": 2, "steps": 4, "random_start": True, "resume": True,
                      "quiet": True, "scenario": "s", "backend": "ray", "ray_address": "auto"}),
        "calibrate": (["calibrate", "--driver", "idm", "--episodes", "3", "--eval-episodes", "2",
                       "--eval-episode-steps", "4", "--controller", "brake", "--seed", "6", "--fit-target",
                       "--random-start", "--scenario", "s", "--out", "x"],
                      {"episodes": 3, "eval_episodes": 2, "eval_steps": 4, "controller": "brake", "seed": 6,
                       "fit_target": True, "random_start": True, "scenario": "s"}),
        "soak": (["soak", "--episodes", "7", "--drivers", "idm,vertex", "--closed-loop", "both", "--shield-mode",
                  "exact", "--random-start", "--fault-rate", "0.5", "--seed", "2", "--jobs", "2", "--out", "x"],
                 {"episodes": 7, "drivers": ("idm", "vertex"), "controller": "both", "shield_modes": ("exact",),
                  "random_start": True, "fault_rate": 0.5, "seed": 2, "jobs": 2}),
        "experiment": (["experiment", "tiny", "--jobs", "2", "--resume", "--no-evaluation", "--until", "5", "--report",
                        "--backend", "ray", "--out", "x"],
                       {"jobs": 2, "resume": True, "evaluate_agents": False, "until": 5, "report": True,
                        "backend": "ray"}),
        "video": (["video", "--seed", "3", "--episode-steps", "4", "--strip", "2", "--scenario", "s", "--out", "x"],
                  {"seed": 3, "steps": 4, "strip": 2, "scenario": "s"}),
        "highway": (["highway", "--episodes", "3", "--timesteps", "9", "--seed", "4", "--workers", "1", "--no-gif",
                     "--scenario", "s", "--out", "x"],
                    {"episodes": 3, "train_steps": 9, "seed": 4, "workers": 1, "gif": False, "scenario": "s"}),
    }  # fmt: skip
    for command in COMMANDS:
        if not hasattr(command, "options"):
            continue
        argv, want = given[command.name]
        options = command.options(parser.parse_args(argv))
        for field, value in want.items():
            assert getattr(options, field) == value, (command.name, field)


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
