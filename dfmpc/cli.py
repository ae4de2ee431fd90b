"""The ``dfmpc`` command line.

Subcommands (each imports its layer lazily)::

    dfmpc check [CONFIG] [--json]          assumption checks; exit 1 when one fails
    dfmpc solve [CONFIG] [--k K]           one OCP solve from the scenario's initial state
    dfmpc bench [--quick] --out DIR        speed benchmark (bench.json)
    dfmpc reproduce --out DIR              the paper's simulation and claims
    dfmpc train --algo ppo ...             SB3 training behind the shield
    dfmpc evaluate --controllers ...       constraint-violation rates across controllers and drivers
    dfmpc soak --episodes 10000 ...        soak run of the shield with a random policy
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Sequence


def _scenario_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("config", nargs="?", default="paper", help="built-in scenario name or YAML path (default: paper)")


def _out_dir(path: str) -> Path:
    """Create the output directory; an unwritable one is a clear error."""
    from .core.errors import ValidationError

    out = Path(path)
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".write-test"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise ValidationError("--out", "a writable directory", str(out), exc.strerror or str(exc)) from None
    return out


def cmd_check(args: argparse.Namespace) -> int:
    from .core.checks import check_assumptions
    from .core.scenario import load_scenario

    scenario = load_scenario(args.config)
    report = check_assumptions(scenario)
    if args.json:
        print(json.dumps(report.to_dict(), indent=2))
    else:
        print(report.format())
    return 0 if report.holds else 1


def cmd_solve(args: argparse.Namespace) -> int:
    import numpy as np

    from .controllers.dfmpc import DFMPC
    from .core.scenario import load_scenario

    scenario = load_scenario(args.config)
    sol = DFMPC(scenario, policy=args.policy, method=args.method).solve(scenario.x0, scenario.o0, args.k)
    out = {"status": sol.status, "feasible": sol.feasible, "objective": sol.objective,
           "u0": np.asarray(sol.u0).tolist(), "solve_time_s": sol.solve_time}
    print(json.dumps(out, indent=2))
    return 0 if sol.feasible else 1


def cmd_bench(args: argparse.Namespace) -> int:
    from .agents.bench import run_bench

    run_bench(quick=args.quick, out=_out_dir(args.out), scenario=args.config, seed=args.seed,
              include=args.include)
    return 0


def cmd_reproduce(args: argparse.Namespace) -> int:
    from .agents.reproduce import reproduce

    summary = reproduce(out=_out_dir(args.out), scenario=args.config, grid=args.grid)
    return 0 if summary.get("all_claims_hold", False) else 1


def cmd_train(args: argparse.Namespace) -> int:
    from .agents.train import train_from_cli

    return train_from_cli(args)


def cmd_evaluate(args: argparse.Namespace) -> int:
    from .agents.evaluate import evaluate_from_cli

    return evaluate_from_cli(args)


def cmd_soak(args: argparse.Namespace) -> int:
    from .agents.soak import soak

    out = _out_dir(args.out)
    s = soak(episodes=args.episodes, drivers=args.drivers.split(","), fault_rate=args.fault_rate, seed=args.seed,
             jobs=args.jobs, controller=args.controller, out=out, resume=args.resume)
    untimed = f" (+ {s['unrecorded_episodes']} resumed episodes without a wall-time record)" if s["unrecorded_episodes"] else ""
    print(f"{s['episodes']} episodes ({s['steps']} steps) in {s['wall_time_s']:.0f} s{untimed}: {s['violations']} violating steps, "
          f"{s['fallbacks']} fallbacks ({s['logged_fallbacks']} logged), {s['solver_failures']} solver failures, "
          f"candidate feasible at {100 * s['candidate_feasible_rate']:.2f} % of checked steps -> {out / 'soak.json'}")
    return 0 if s["violations"] == 0 else 1


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="dfmpc",
        description="dfmpc: disturbance-feedback MPC in uncertain environments (robust OCP, platoon env, shield, "
                    "evaluation).",
    )
    parser.add_argument("--version", action="version", version=_version())
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("check", help="check the paper's assumptions for a scenario")
    _scenario_arg(p)
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.set_defaults(func=cmd_check)

    p = sub.add_parser("solve", help="solve the OCP once from the scenario's initial state")
    _scenario_arg(p)
    p.add_argument("--k", type=int, default=0)
    p.add_argument("--policy", choices=["disturbance", "state"], default="disturbance")
    p.add_argument("--method", choices=["rowgen", "dualized"], default="rowgen")
    p.set_defaults(func=cmd_solve)

    p = sub.add_parser("bench", help="speed benchmark; writes DIR/bench.json")
    _scenario_arg(p)
    p.add_argument("--quick", action="store_true", help="small run (under 2 minutes)")
    p.add_argument("--out", required=True)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--include", default="all",
                   help="comma-separated parts: dfmpc,reference,casadi,scaling,shield,memory (default all)")
    p.set_defaults(func=cmd_bench)

    p = sub.add_parser("reproduce", help="reproduce the paper's simulation and claims")
    p.add_argument("--out", required=True)
    p.add_argument("--config", default="paper")
    p.add_argument("--grid", type=int, default=None, help="points per axis of the feasible-region grid")
    p.set_defaults(func=cmd_reproduce)

    p = sub.add_parser("train", help="train an SB3 agent (behind the DFMPC shield by default)")
    p.add_argument("--algo", choices=["ppo", "sac", "td3"], required=True)
    p.add_argument("--shield", dest="shield", action="store_true", default=None)
    p.add_argument("--no-shield", dest="shield", action="store_false")
    p.add_argument("--timesteps", type=int, default=None)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--config", default=None, help="training YAML (default: configs/train/<algo>.yaml)")
    p.add_argument("--driver", default=None)
    p.add_argument("--n-envs", type=int, default=None)
    p.add_argument("--out", required=True)
    p.set_defaults(func=cmd_train)

    p = sub.add_parser("evaluate", help="constraint-violation rates across controllers and drivers")
    p.add_argument("--controllers", required=True)
    p.add_argument("--drivers", default="uniform,idm,adversarial,paper-A,paper-B")
    p.add_argument("--episodes", type=int, default=200)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--jobs", type=int, default=1)
    p.add_argument("--backend", choices=["process", "ray"], default="process")
    p.add_argument("--ray-address", default=None)
    p.add_argument("--steps", type=int, default=None, help="episode length (default: scenario)")
    p.add_argument("--resume", action="store_true")
    p.add_argument("--out", required=True)
    p.add_argument("--config", default="paper")
    p.set_defaults(func=cmd_evaluate)
    p = sub.add_parser("soak", help="many shielded random-policy episodes; violations, fallbacks, failures")
    p.add_argument("--episodes", type=int, default=10_000, help="number of episodes (default 10000)")
    p.add_argument("--drivers", default="uniform,idm,adversarial,vertex",
                   help="comma-separated drivers, used round-robin (default uniform,idm,adversarial,vertex)")
    p.add_argument("--controller", choices=["shield", "dfmpc", "both"], default="shield",
                   help="a random policy behind the shield, the DFMPC itself, or both alternately")
    p.add_argument("--fault-rate", type=float, default=0.0, help="fraction of solves made to fail (seeded)")
    p.add_argument("--seed", type=int, default=0, help="episode i uses seed 1000003*SEED + i")
    p.add_argument("--jobs", type=int, default=1, help="worker processes")
    p.add_argument("--resume", action="store_true", help="skip the episodes already in DIR/episodes.jsonl")
    p.add_argument("--out", required=True, metavar="DIR", help="writes DIR/episodes.jsonl and DIR/soak.json")
    p.set_defaults(func=cmd_soak)
    return parser


def _version() -> str:
    from . import __version__

    return f"dfmpc {__version__}"


def main(argv: Sequence[str] | None = None) -> int:
    from .core.errors import DFMPCError

    parser = build_parser()
    args = parser.parse_args(argv)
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
