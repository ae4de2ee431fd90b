"""The ``dfmpc`` command line.

Subcommands (each imports its layer lazily)::

    dfmpc check [CONFIG] [--json]          assumption checks; exit 1 when one fails
    dfmpc solve [CONFIG] [--k K]           one OCP solve from the scenario's initial state
    dfmpc bench [--quick] --out DIR        speed benchmark (bench.json)
    dfmpc reproduce --out DIR              the paper's simulation and claims
    dfmpc train --algo ppo ...             SB3 training behind the shield
    dfmpc evaluate --controllers ...       constraint-violation rates across controllers and drivers
    dfmpc soak --episodes 10000 ...        soak run of the shield with a random policy
    dfmpc experiment CONFIG --out DIR      a training grid: learning curves, baselines, evaluation
    dfmpc video --controller ... --out F   one rendered episode as a GIF, MP4 or frame strip
    dfmpc calibrate --driver D --out DIR   prediction sets fitted to a driver; the trade-off of set widths

A non-empty --out needs --resume (continue it) or --overwrite (replace this command's results).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any, Sequence


class _Deprecated(argparse.Action):
    """An old spelling of an option (kept for one release): stores the value under the new option's
    ``dest`` and warns once, naming the new spelling."""

    def __init__(self, option_strings: list[str], dest: str, new: str = "", **kwargs: Any) -> None:
        self.new = new
        super().__init__(option_strings, dest, **kwargs)

    def __call__(
        self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, values: Any, option: Any = None
    ) -> None:
        import warnings

        warnings.warn(
            f"{option} is deprecated and will be removed in the next release: use {self.new}",
            DeprecationWarning,
            stacklevel=2,
        )
        print(f"dfmpc: warning: {option} is deprecated, use {self.new}", file=sys.stderr)
        setattr(namespace, self.dest, values)


def _deprecated(p: argparse.ArgumentParser, old: str, new: str, dest: str) -> None:
    p.add_argument(old, dest=dest, action=_Deprecated, new=new, default=argparse.SUPPRESS, help=argparse.SUPPRESS)


def _scenario_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "scenario",
        nargs="?",
        default="paper",
        metavar="SCENARIO",
        help="built-in scenario name or scenario YAML path (default: paper)",
    )


def _scenario_option(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--scenario", default="paper", metavar="SCENARIO", help="built-in scenario name or scenario YAML path"
    )
    _deprecated(p, "--config", "--scenario", "scenario")


def _out_dir(args: argparse.Namespace) -> Path:
    """``--out`` of a command: a non-empty folder needs ``--resume`` (where the command has it) or
    ``--overwrite``."""
    from .core.files import out_dir

    return out_dir(args.out, resume=bool(getattr(args, "resume", False)), overwrite=bool(args.overwrite))


def _backend_args(p: argparse.ArgumentParser) -> None:
    """``--backend`` and ``--ray-address`` of the commands that run tasks in parallel."""
    p.add_argument("--backend", choices=["process", "ray"], default="process", help="local processes or Ray")
    p.add_argument("--ray-address", default=None, help="an existing Ray cluster (default: RAY_ADDRESS or local)")


def _flag(p: argparse.ArgumentParser, name: str, help_text: str) -> None:
    """An on/off option (``store_true``)."""
    p.add_argument(name, action="store_true", help=help_text)


def _out_args(p: argparse.ArgumentParser, what: str) -> None:
    """``--out DIR`` (``what`` the command writes there) and ``--overwrite``."""
    p.add_argument("--out", required=True, metavar="DIR", help=what)
    _flag(p, "--overwrite", "write into a non-empty --out, replacing this command's results there")


def _options(cls: Any, args: argparse.Namespace, **given: Any) -> Any:
    """A command's options object: every field of ``cls`` that the command's parser has, from ``args``
    (``given`` for those that need parsing first)."""
    import dataclasses

    names = {f.name for f in dataclasses.fields(cls)}
    return cls(**{**{n: getattr(args, n) for n in names if hasattr(args, n)}, **given})


def cmd_check(args: argparse.Namespace) -> int:
    from .controllers.dfmpc import first_step_solve
    from .core.checks import check_assumptions
    from .core.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    report = check_assumptions(scenario)
    first = first_step_solve(scenario)
    if args.json:
        # "holds": the assumptions; "passes": they hold and the OCP has a solution at k = 0 (the exit code)
        passes = bool(report.holds and first["feasible"])
        print(json.dumps({**report.to_dict(), "first_step": first, "passes": passes}, indent=2))
    else:
        print(report.format())
        print(
            f"[{'holds ' if first['feasible'] else 'FAILS '}] the OCP from the scenario's initial state at k = 0: "
            f"{first['status']}"
            + (f", J* = {first['objective']:.6g}, u_0 = {first['u0']}" if first["feasible"] else "")
        )
        if report.holds and not first["feasible"]:
            print(
                "The assumptions hold, but the DFMPC has no solution from this initial state: the sets "
                "leave the ego no robust input (try a wider gap between the humans, a narrower V or a "
                "wider U; docs/scenario.md)."
            )
    return 0 if report.holds and first["feasible"] else 1


def cmd_solve(args: argparse.Namespace) -> int:
    import numpy as np

    from .controllers.dfmpc import DFMPC
    from .core.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    sol = DFMPC(scenario, policy=args.policy, method=args.method).solve(scenario.x0, scenario.o0, args.k)
    out = {
        "status": sol.status,
        "feasible": sol.feasible,
        "objective": sol.objective,
        "u0": np.asarray(sol.u0).tolist(),
        "solve_time_s": sol.solve_time,
    }
    print(json.dumps(out, indent=2))
    return 0 if sol.feasible else 1


def cmd_bench(args: argparse.Namespace) -> int:
    from .experiments.bench import BenchOptions, run_bench

    run_bench(_out_dir(args), _options(BenchOptions, args))
    return 0


def cmd_reproduce(args: argparse.Namespace) -> int:
    from .experiments.reproduce import ReproduceOptions, reproduce

    summary = reproduce(_out_dir(args), _options(ReproduceOptions, args))
    return 0 if summary.get("all_claims_hold", False) else 1


def cmd_train(args: argparse.Namespace) -> int:
    from .agents.train import TrainOptions, train_command

    return train_command(args.out, args.overwrite, _options(TrainOptions, args))


def cmd_evaluate(args: argparse.Namespace) -> int:
    from .experiments.evaluate import EvaluateOptions, evaluate_command

    options = _options(EvaluateOptions, args)
    return evaluate_command(args.controllers, args.drivers, args.out, args.overwrite, options)


def cmd_calibrate(args: argparse.Namespace) -> int:
    from .experiments.calibrate import CalibrateOptions, calibrate_command

    options = _options(CalibrateOptions, args)
    return calibrate_command(args.driver, args.out, args.overwrite, args.quantiles, options)


def cmd_soak(args: argparse.Namespace) -> int:
    from .experiments.soak import SoakOptions, soak

    options = _options(
        SoakOptions,
        args,
        drivers=tuple(d.strip() for d in args.drivers.split(",") if d.strip()),
        shield_modes=tuple(m.strip() for m in args.shield_modes.split(",")),
    )
    out = _out_dir(args)
    s = soak(options, out, resume=args.resume)
    untimed = (
        f" (+ {s['unrecorded_episodes']} resumed episodes without a wall-time record)"
        if s["unrecorded_episodes"]
        else ""
    )
    print(
        f"{s['episodes']} episodes ({s['steps']} steps) in {s['wall_time_s']:.0f} s{untimed}: "
        f"{s['violations']} violating steps, "
        f"{s['fallbacks']} fallbacks ({s['logged_fallbacks']} logged), {s['solver_failures']} solver failures, "
        f"candidate feasible at {100 * s['candidate_feasible_rate']:.2f} % of checked steps -> {out / 'soak.json'}"
    )
    return 0 if s["violations"] == 0 else 1


def cmd_experiment(args: argparse.Namespace) -> int:
    from .experiments.experiment import ExperimentOptions, experiment_command

    options = _options(ExperimentOptions, args, evaluate_agents=not args.no_evaluation)
    return experiment_command(_experiment_name(args), args.out, args.overwrite, options)


def _experiment_name(args: argparse.Namespace) -> str:
    """The one experiment of ``dfmpc experiment``: the positional name or ``--experiment`` (both only
    when they agree)."""
    from .core.errors import ValidationError

    name = args.experiment_option or args.experiment
    if name is None or (args.experiment_option and args.experiment and args.experiment_option != args.experiment):
        got = None if name is None else f"{args.experiment} and --experiment {args.experiment_option}"
        raise ValidationError("EXPERIMENT", "one built-in experiment name or experiment YAML path", got)
    return str(name)


def cmd_video(args: argparse.Namespace) -> int:
    from .experiments.video import VideoOptions, video_command

    return video_command(args.controller, args.driver, args.out, args.overwrite, _options(VideoOptions, args))


EVALUATE_HELP = """\
Controllers (comma-separated): dfmpc, open-loop-rmpc, nominal-mpc, clairvoyant, multistage,
multistage-dompc (do-mpc's solve of the multistage tree, the [dompc] extra), random (uniform
actions), brake (decelerate to standstill and hold), ppo:PATH, sac:PATH, td3:PATH
(a saved SB3 model.zip); dfmpc and open-loop-rmpc take settings as name:key=value, e.g.
dfmpc:recovery=none; append +shield to any of them to run it behind the DFMPC shield, e.g.
random+shield or ppo:runs/ppo/model.zip+shield (loading a model.zip runs code from it: load only
zips you trust), with options +shield:mode=exact (the exact projection), +shield:action=replace
(the DFMPC's own input for an unsafe proposal), or another shield to compare: +shield:filter=nominal
(a nominal predictive safety filter) or +shield:filter=cbf (a robust CBF filter).  Drivers:
uniform, idm, adversarial, vertex, paper-A, paper-B, sumo (the [sumo] extra), replay (recorded
CommonRoad trajectories, the [replay] extra; with --scenario car-following), each optionally with
options as name:key=value:..., e.g. sumo:model=IDM:sigma=0.5 or replay:path=DIR:pair=0.  Episode i
of a driver has the same seed for every controller."""


def _sub(sub: Any, name: str, help_text: str, description: str | None = None) -> argparse.ArgumentParser:
    return sub.add_parser(
        name,
        help=help_text,
        description=description or help_text[0].upper() + help_text[1:] + ".",
        formatter_class=_Formatter,
    )


class _Formatter(argparse.RawDescriptionHelpFormatter):
    """Descriptions kept as written; an option's default shown unless it is None, False or already said."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        hidden = action.default is None or action.default is False or action.default == argparse.SUPPRESS
        if not hidden and "default" not in text and not action.required:
            text += " (default: %(default)s)"
        return text


def _add_check(sub: Any) -> None:
    p = _sub(sub, "check", "check the paper's assumptions for a scenario")
    _scenario_arg(p)
    _flag(p, "--json", "print the report as JSON")
    p.set_defaults(func=cmd_check)


def _add_solve(sub: Any) -> None:
    p = _sub(sub, "solve", "solve the OCP once from the scenario's initial state")
    _scenario_arg(p)
    p.add_argument("--k", type=int, default=0, help="time index of the solve")
    p.add_argument(
        "--policy",
        choices=["disturbance", "state"],
        default="disturbance",
        help="u = mu + M v (disturbance) or u = c + K o (state feedback)",
    )
    p.add_argument(
        "--method",
        choices=["rowgen", "dualized"],
        default="rowgen",
        help="the fast exact solver or the straightforward dualized reference",
    )
    p.set_defaults(func=cmd_solve)


def _add_bench(sub: Any) -> None:
    p = _sub(sub, "bench", "speed benchmark; writes DIR/bench.json")
    _scenario_arg(p)
    _flag(p, "--quick", "small run (a few minutes)")
    _out_args(p, "writes DIR/bench.json")
    p.add_argument("--seed", type=int, default=0, help="seed of the closed loops")
    p.add_argument(
        "--include", default="all", help="comma-separated parts: dfmpc,reference,casadi,scaling,shield,memory"
    )
    p.set_defaults(func=cmd_bench)


def _add_reproduce(sub: Any) -> None:
    p = _sub(sub, "reproduce", "reproduce the paper's simulation and claims")
    _out_args(p, "figures, summary.json and claims.json")
    _scenario_option(p)
    p.add_argument("--grid", type=int, default=None, help="points per axis of the feasible-region grid")
    p.set_defaults(func=cmd_reproduce)


def _add_train(sub: Any) -> None:
    p = _sub(
        sub,
        "train",
        "train an SB3 agent (behind the DFMPC shield by default)",
        "Train an SB3 agent on dfmpc/Platoon-v0, behind the DFMPC shield unless --no-shield.\n"
        "Options left out come from the training YAML (configs/train/<algo>.yaml by default).\n"
        "PPO collects whole rollouts (n_steps x n_envs), so --timesteps is rounded up to them.",
    )
    p.add_argument("--algo", choices=["ppo", "sac", "td3"], required=True, help="SB3 algorithm")
    p.add_argument(
        "--shield",
        dest="shield",
        action="store_true",
        default=None,
        help="train behind the shield (default: the YAML's shield.enabled)",
    )
    p.add_argument("--no-shield", dest="shield", action="store_false", default=None, help="train without the shield")
    p.add_argument("--timesteps", type=int, default=None, help="total environment steps (default: the YAML's)")
    p.add_argument("--seed", type=int, default=0, help="seed of the agent and the environments")
    p.add_argument(
        "--train-config", default=None, metavar="YAML", help="training YAML (default: configs/train/<algo>.yaml)"
    )
    _deprecated(p, "--config", "--train-config", "train_config")
    _train_env_args(p)
    _out_args(p, "model.zip, config.yaml, episodes.csv, tb/")
    _flag(p, "--resume", "continue from DIR/checkpoints (written every checkpoint_every steps); --timesteps may grow")
    p.set_defaults(func=cmd_train)


def _train_env_args(p: argparse.ArgumentParser) -> None:
    """The options of ``dfmpc train`` that override the training YAML's environment: the scenario, the
    driver, the vector env and the shield's mode."""
    p.add_argument(
        "--scenario",
        default=None,
        metavar="SCENARIO",
        help="built-in scenario name or scenario YAML path (default: the training YAML's env.scenario)",
    )
    p.add_argument(
        "--driver",
        default=None,
        help="human driver: uniform, idm, adversarial, vertex, paper-A, paper-B (default: the YAML's)",
    )
    p.add_argument(
        "--n-envs",
        type=int,
        default=None,
        help="parallel environments (default: the YAML's); N > 1 runs one process each (SubprocVecEnv)",
    )
    p.add_argument(
        "--vec-env",
        choices=["dummy", "subproc"],
        default=None,
        help="SB3 vector env: dummy (one process) or subproc (default: the YAML's, subproc with --n-envs > 1)",
    )
    p.add_argument(
        "--shield-mode",
        choices=["certified", "exact"],
        default=None,
        help="certified (every input certified, fast) or exact (minimal correction); default: the YAML's",
    )


def _add_evaluate(sub: Any) -> None:
    p = _sub(
        sub,
        "evaluate",
        "constraint-violation rates across controllers and drivers",
        "Constraint-violation rates across controllers and drivers (Wilson intervals, paired seeds).\n\n"
        + EVALUATE_HELP,
    )
    p.add_argument("--controllers", required=True, help="comma-separated controllers (see above)")
    p.add_argument("--drivers", default="uniform,idm,adversarial,paper-A,paper-B", help="comma-separated drivers")
    p.add_argument("--episodes", type=int, default=200, help="episodes per controller and driver")
    p.add_argument("--seed", type=int, default=0, help="base seed of the paired episodes")
    p.add_argument("--jobs", type=int, default=1, help="worker processes (same numbers for any value)")
    _backend_args(p)
    p.add_argument("--steps", type=int, default=None, help="episode length (default: the scenario's)")
    _flag(
        p,
        "--random-start",
        "draw each episode's initial state (from its seed); a deterministic driver otherwise repeats one episode",
    )
    _flag(p, "--resume", "skip the episodes already in DIR/episodes.jsonl")
    _flag(p, "--quiet", "no log lines of the episodes (solver fallbacks, humans outside the sets)")
    _out_args(p, "results.{csv,json,md}, episodes.jsonl, plots")
    _scenario_option(p)
    p.set_defaults(func=cmd_evaluate)


def _add_calibrate(sub: Any) -> None:
    p = _sub(
        sub,
        "calibrate",
        "fit V and the driving rows of O(t) to a driver's observed steps; the trade-off of set widths",
        "Fit V and the driving rows of O(t) to what a driver does (e.g. sumo:model=IDM:sigma=0.5), at\n"
        "each quantile: writes DIR/scenarios/calibrated-q*.yaml, checks them (dfmpc check, DFMPC at\n"
        "k = 0) and evaluates dfmpc and random+shield on held-out seeds (DIR/tradeoff.{csv,md,png}).",
    )
    p.add_argument("--driver", required=True, help="the observed driver, with options (name:key=value:...)")
    p.add_argument("--quantiles", default="0.9,0.99,0.999,1", help="comma-separated shares of steps inside")
    p.add_argument("--episodes", type=int, default=20, help="observed episodes")
    p.add_argument("--eval-episodes", type=int, default=5, help="evaluation episodes per fitted scenario (0: none)")
    p.add_argument("--eval-steps", type=int, default=None, help="evaluation episode length (default: the scenario's)")
    p.add_argument(
        "--controller", default="nominal-mpc", help="the ego while observing (an evaluate controller, random, brake)"
    )
    p.add_argument("--seed", type=int, default=0, help="base seed (the evaluation uses held-out seeds)")
    _flag(
        p, "--fit-target", "widen the target region's rows to the observations too (t >= N; dfmpc check: Assumption 3)"
    )
    _flag(
        p,
        "--random-start",
        "draw each observed and evaluated episode's initial state (a deterministic driver repeats one)",
    )
    _out_args(p, "observations.csv, scenarios/, tradeoff.*")
    _scenario_option(p)
    p.set_defaults(func=cmd_calibrate)


def _add_soak(sub: Any) -> None:
    p = _sub(sub, "soak", "many shielded random-policy episodes; violations, fallbacks, failures")
    p.add_argument("--episodes", type=int, default=10_000, help="number of episodes")
    p.add_argument("--drivers", default="uniform,idm,adversarial,vertex", help="comma-separated drivers, round-robin")
    p.add_argument(
        "--controller",
        choices=["shield", "dfmpc", "both"],
        default="shield",
        help="a random policy behind the shield, the DFMPC itself, or both alternately",
    )
    p.add_argument(
        "--shield-modes",
        default="certified",
        help="comma-separated shield modes, round-robin: certified, exact (default: certified)",
    )
    _flag(p, "--random-start", "draw each episode's initial state from its seed")
    p.add_argument("--fault-rate", type=float, default=0.0, help="fraction of solves made to fail (seeded)")
    p.add_argument("--seed", type=int, default=0, help="episode i uses seed 1000003*SEED + i")
    p.add_argument("--jobs", type=int, default=1, help="worker processes")
    _flag(p, "--resume", "skip the episodes already in DIR/episodes.jsonl")
    _out_args(p, "writes DIR/episodes.jsonl and DIR/soak.json")
    p.set_defaults(func=cmd_soak)


def _builtin_experiments() -> list[str]:
    from importlib import resources

    folder = resources.files("dfmpc.configs").joinpath("experiments")
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".yaml"))


def _add_experiment(sub: Any) -> None:
    p = _sub(
        sub,
        "experiment",
        "a grid of training runs with learning curves, baselines and evaluation",
        "Train every variant x driver x seed of an experiment YAML (behind the shield or not, with\n"
        "cost penalties or a Lagrangian multiplier), record learning curves (mean and 95 % CI over\n"
        "seeds), then evaluate every agent with and without the shield next to the DFMPC.\n"
        f"Built-in experiments: {', '.join(_builtin_experiments())} (configs/experiments/).",
    )
    p.add_argument(
        "experiment",
        nargs="?",
        default=None,
        metavar="EXPERIMENT",
        help="built-in experiment name or experiment YAML path",
    )
    p.add_argument(
        "--experiment", dest="experiment_option", default=None, metavar="EXPERIMENT", help="the same, as an option"
    )
    p.add_argument("--jobs", type=int, default=1, help="runs (and evaluation episodes) in parallel")
    _backend_args(p)
    _flag(p, "--resume", "keep finished runs and evaluated episodes in DIR")
    _flag(p, "--no-evaluation", "train and plot the curves only")
    p.add_argument(
        "--until",
        type=int,
        default=None,
        metavar="STEPS",
        help="train every run to at most STEPS this call (a stage; --resume --until MORE trains on)",
    )
    _flag(
        p, "--report", "train nothing: write the curves and training.md from the logs in DIR (also of a running grid)"
    )
    _out_args(p, "runs/, curves.{csv,png,pdf}, summary.md, ...")
    p.set_defaults(func=cmd_experiment)


def _add_video(sub: Any) -> None:
    p = _sub(
        sub,
        "video",
        "render one episode as a GIF, an MP4 (RecordVideo) or a frame strip",
        "Render one episode: the road and cars, the red light, the gap bars and, behind the shield,\n"
        "the proposed and applied inputs.  .gif and .png need nothing more; .mp4 uses Gymnasium's\n"
        "RecordVideo (pip install -e '.[video]').\n\n" + EVALUATE_HELP.split("Drivers:")[0].strip(),
    )
    p.add_argument("--controller", default="random+shield", help="one controller, as for evaluate")
    p.add_argument("--driver", default="adversarial", help="human driver")
    p.add_argument("--seed", type=int, default=0, help="episode seed")
    p.add_argument("--steps", type=int, default=None, help="episode length (default: the scenario's)")
    p.add_argument("--strip", type=int, default=0, help="also write a strip of this many frames (.strip.png)")
    p.add_argument(
        "--scenario", default="paper", metavar="SCENARIO", help="built-in scenario name or scenario YAML path"
    )
    p.add_argument("--out", required=True, metavar="FILE", help="FILE.gif, FILE.mp4 or FILE.png")
    _flag(p, "--overwrite", "replace an existing FILE")
    p.set_defaults(func=cmd_video)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="dfmpc",
        description="dfmpc: disturbance-feedback MPC in uncertain environments (robust OCP, platoon env, shield, "
        "evaluation).",
    )
    parser.add_argument("--version", action="version", version=_version())
    sub = parser.add_subparsers(dest="command", required=True)
    _add_check(sub)
    _add_solve(sub)
    _add_bench(sub)
    _add_reproduce(sub)
    _add_train(sub)
    _add_evaluate(sub)
    _add_calibrate(sub)
    _add_soak(sub)
    _add_experiment(sub)
    _add_video(sub)
    return parser


def _version() -> str:
    from . import __version__

    return f"dfmpc {__version__}"


def main(argv: Sequence[str] | None = None) -> int:
    from .core.errors import DFMPCError
    from .experiments.backends import single_threaded_blas

    single_threaded_blas()

    parser = build_parser()
    args, extra = parser.parse_known_args(argv)
    if extra:  # an unknown option of a subcommand: let that subcommand's parser say so (with its usage)
        subparsers = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
        subparsers.choices[args.command].error(f"unrecognized arguments: {' '.join(extra)}")
    try:
        return int(args.func(args) or 0)
    except DFMPCError as exc:
        print(f"dfmpc {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # pragma: no cover
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
