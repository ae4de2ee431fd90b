"""``dfmpc reproduce``: the paper's simulation (section 4, Fig. 2) and its claims, in one command.

Produces in ``--out DIR``:

* ``fig2a_closed_loop_A.png``, ``fig2b_closed_loop_B.png`` - closed loop in the (p, v) plane with
  the actual constraint sets X(k) and X_f (green), like Fig. 2(a), (b);
* ``fig2c_constraint_sets_k5.png`` - X(5) for environments A and B, which do not intersect;
* ``fig2d_positions_B.png`` - positions over time of the ego and the human-driven vehicles (B);
* ``feasible_regions.png`` - where DFMPC, open-loop robust MPC and multi-stage MPC are feasible at
  k = 0 over a grid of ego initial states (the conservatism argument of the introduction);
* ``problem_size.png`` - variables and constraints of the fully dualized OCP against N;
* ``summary.json`` - the DFMPC's feasibility, objective and input at k = 0, the open-loop robust
  MPC's feasibility at k = 0, whether X(5) of A and B are disjoint, the closed loops, the
  feasible-region areas and the figures; ``claims.json`` with the verdicts.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..controllers import rollout
from ..controllers.baselines import MultistageMPC, OpenLoopRobustMPC
from ..controllers.dfmpc import DFMPC, DFMPCController
from ..core.config import options_with
from ..core.errors import ValidationError
from ..core.files import write_atomic, write_json
from ..core.polytope import Polytope
from ..core.scenario import Scenario, load_scenario
from ..core.trajectories import episode_set, paper_environment, planning_steps
from ..envs.plotting import constraint_polygon
from ..ocp.structure import OCPStructure

#: One colour per role, used in every figure.
COLORS = {
    "ego": "black",
    "leader": "#c0392b",
    "follower": "#e67e22",
    "A": "#1f5fbf",
    "B": "#c0392b",
    "X_f": "#2e9e44",
    "dfmpc": "#1f5fbf",
    "open_loop_rmpc": "#c0392b",
    "multistage": "#e6a117",
}


def closed_loop(scenario: Scenario, which: str, steps: int) -> dict[str, Any]:
    """Run the DFMPC against environment A or B; returns the trajectories and the RUN record."""
    H = planning_steps(scenario, steps)
    w = paper_environment(scenario, which, steps=H)
    o_traj = episode_set(scenario, H).states(w)
    loop = rollout.run(scenario, DFMPCController(scenario), o_traj, steps)
    results = loop.results
    run = {
        "steps": steps,
        "solved_every_step": all(r.status == "optimal" for r in results),
        "candidate_feasible_every_step": bool(all(r.candidate_feasible for r in results)),
        "fallbacks": sum(int(r.fallback) for r in results),
        "max_violation": loop.max_violation,
        "final_state_norm": float(np.linalg.norm(loop.x[-1])),
    }
    return {"run": run, "x": loop.x, "u": loop.u, "o": o_traj[: steps + 1], "times": [r.solve_time for r in results]}


def disjoint(scenario: Scenario, o_a: np.ndarray, o_b: np.ndarray) -> bool:
    both = scenario.X(o_a).intersect(scenario.X(o_b))
    return both.is_empty()


def feasible_region(scenario: Scenario, grid: int) -> dict[str, Any]:
    """Feasibility at k = 0 over a grid of ego initial states (o(0) fixed)."""
    o0 = scenario.o0
    X0 = scenario.X(o0)
    lo, hi = X0.intersect(Polytope.from_box([-200, -0.05], [200, 12.0])).bounding_box()
    ps = np.linspace(lo[0] - 1.0, hi[0] + 1.0, grid)
    vs = np.linspace(max(lo[1] - 0.5, -0.5), hi[1] + 0.5, grid)
    solvers: dict[str, Any] = {
        "dfmpc": DFMPC(scenario),
        "open_loop_rmpc": OpenLoopRobustMPC(scenario),
        "multistage": MultistageMPC(scenario, n_robust=1),
    }
    feas = {name: np.zeros((grid, grid), dtype=bool) for name in solvers}
    for i, v in enumerate(vs):
        order = range(grid) if i % 2 == 0 else range(grid - 1, -1, -1)  # snake order: warm starts
        for j in order:
            x = np.array([ps[j], v])
            if not X0.contains(x, tol=1e-9):
                continue
            for name, solver in solvers.items():
                feas[name][i, j] = solver.solve(x, o0, 0).feasible
    cell = (ps[1] - ps[0]) * (vs[1] - vs[0])
    area = {name: float(f.sum() * cell) for name, f in feas.items()}
    outline = X0.intersect(Polytope.from_box([ps[0], vs[0]], [ps[-1], vs[-1]])).vertices_2d()
    return {"p": ps, "v": vs, "feasible": feas, "area": area, "X0": outline}


def problem_sizes(horizons: list[int]) -> dict[str, Any]:
    rows = []
    for N in horizons:
        sc = load_scenario("paper", horizon=N)
        rows.append(OCPStructure(sc).problem_size())
    Ns = np.array([r["horizon"] for r in rows], float)
    fits = {}
    for key in ("multipliers", "variables", "equalities", "inequalities"):
        y = np.array([r[key] for r in rows], float)
        fits[key] = {
            "exponent": float(np.polyfit(np.log(Ns), np.log(y), 1)[0]),
            "quadratic_fit": np.polyfit(Ns, y, 2).tolist(),
        }
    return {"rows": rows, "fits": fits}


# ----------------------------------------------------------------------------- figures
def _plt():  # type: ignore[no-untyped-def]
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plt.rcParams.update({"font.size": 10, "axes.grid": True, "grid.alpha": 0.3, "figure.dpi": 150})
    return plt


def _state_plane(ax: Any, box: tuple[float, float, float, float], title: str, legend_loc: str) -> None:
    """Axes of the ego's (p, v) plane: the limits ``box`` (p_min, p_max, v_min, v_max), the labels,
    the title and the legend."""
    ax.set_xlim(box[0], box[1])
    ax.set_ylim(box[2], box[3])
    ax.set_xlabel("ego position p_x [m]")
    ax.set_ylabel("ego velocity v_x [m/s]")
    ax.set_title(title)
    ax.legend(loc=legend_loc, fontsize=8)


def _region(ax: Any, vertices: np.ndarray, color: str, alpha: float, label: str | None, **style: Any) -> None:
    """A set of the (p, v) plane (its polygon's ``vertices``) filled with ``color`` at ``alpha`` and
    outlined in it."""
    from matplotlib.patches import Polygon

    ax.add_patch(Polygon(vertices, closed=True, facecolor=color, alpha=alpha, edgecolor=color, label=label, **style))


def _save(fig: Any, path: Path) -> None:
    """Lay the figure out, write it to ``path`` and close it."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def fig_closed_loop(scenario: Scenario, data: dict[str, Any], which: str, path: Path) -> None:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(5.2, 3.8))
    xs, o = data["x"], data["o"]
    box = (min(xs[:, 0].min(), -75) - 5, 5.0, -1.0, 13.0)
    # the actual constraint sets while the human-driven cars constrain the ego (k < N); later
    # sets are large and would hide the picture
    for k in range(0, min(scenario.N, len(xs) - 1)):
        poly = constraint_polygon(scenario, o[k], box)
        if len(poly):
            _region(ax, poly, COLORS[which], 0.06, "X(k), actual (k < N)" if k == 0 else None, lw=0.6)
    _region(ax, scenario.terminal.X_f.vertices_2d(), COLORS["X_f"], 0.6, "X_f")
    ax.plot(xs[:, 0], xs[:, 1], "-o", color=COLORS["ego"], ms=3, lw=1.2, label="closed loop x(k)")
    _state_plane(ax, box, f"Closed loop with environment {which}", "upper left")
    _save(fig, path)


def fig_sets_k5(scenario: Scenario, oA: np.ndarray, oB: np.ndarray, path: Path) -> None:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(5.2, 3.8))
    box = (-60.0, 10.0, -0.5, 12.5)
    for name, o in (("A", oA), ("B", oB)):
        _region(ax, constraint_polygon(scenario, o, box), COLORS[name], 0.3, f"X(5), environment {name}")
    _state_plane(ax, box, "Constraint sets at k = 5 do not intersect", "upper right")
    _save(fig, path)


def fig_positions(data: dict[str, Any], path: Path, which: str = "B") -> None:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(5.2, 3.4))
    k = np.arange(len(data["x"]))
    ax.plot(k, data["o"][:, 0], "-", color=COLORS["leader"], label="leader (human) p_o1")
    ax.plot(k, data["x"][:, 0], "-", color=COLORS["ego"], lw=1.6, label="ego p_x")
    ax.plot(k, data["o"][:, 2], "--", color=COLORS["follower"], label="follower (human) p_o2")
    ax.axhline(0.0, color="grey", lw=0.8, ls=":")
    ax.set_xlabel("time step k [s]")
    ax.set_ylabel("position [m]")
    ax.set_title(f"Positions, environment {which}")
    ax.legend(fontsize=8)
    _save(fig, path)


def fig_feasible(region: dict[str, Any], path: Path) -> None:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(5.2, 4.6))
    ps, vs = region["p"], region["v"]
    P, V = np.meshgrid(ps, vs)
    markers = {"multistage": ("s", 34), "dfmpc": ("o", 16), "open_loop_rmpc": ("x", 22)}
    labels = {"dfmpc": "DFMPC", "open_loop_rmpc": "open-loop robust MPC", "multistage": "multi-stage MPC (n_robust=1)"}
    X0 = region.get("X0")
    if X0 is not None and len(X0):
        ax.fill(X0[:, 0], X0[:, 1], facecolor="none", edgecolor="grey", lw=1.0, ls="--", label="X(0)")
    for name in ("multistage", "dfmpc", "open_loop_rmpc"):
        f = region["feasible"][name]
        mk, size = markers[name]
        ax.scatter(
            P[f],
            V[f],
            marker=mk,
            s=size,
            color=COLORS[name],
            facecolors="none" if mk == "s" else None,
            label=f"{labels[name]} ({region['area'][name]:.1f} m·m/s)",
        )
    ax.set_xlabel("initial ego position p_x(0) [m]")
    ax.set_ylabel("initial ego velocity v_x(0) [m/s]")
    ax.set_title("Feasible at k = 0 (o(0) of the paper)")
    # below the axes: inside, it would cover grid points
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=2, frameon=False)
    _save(fig, path)


def fig_sizes(sizes: dict[str, Any], path: Path) -> None:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(5.2, 3.6))
    Ns = np.array([r["horizon"] for r in sizes["rows"]])
    for key, style in (("variables", "-o"), ("multipliers", "--"), ("inequalities", "-s"), ("equalities", ":")):
        y = [r[key] for r in sizes["rows"]]
        ax.plot(Ns, y, style, ms=3, label=f"{key} (fitted exponent {sizes['fits'][key]['exponent']:.2f})")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ticks = [n for n in (4, 6, 8, 12, 16, 20, 30) if Ns.min() <= n <= Ns.max()]
    ax.set_xticks(ticks, [str(n) for n in ticks])
    ax.minorticks_off()
    ax.set_xlabel("horizon N [steps]")
    ax.set_ylabel("count")
    ax.set_title("Size of the fully dualized OCP")
    ax.legend(fontsize=7)
    _save(fig, path)


# ----------------------------------------------------------------------------- main
@dataclass(frozen=True)
class ReproduceOptions:
    """What ``dfmpc reproduce`` computes (its options but ``--out``): ``grid`` points per axis of the
    feasible-region grid (default 13), ``horizons`` of the problem-size fit (default 4, 6, ..., 30);
    ``verbose`` prints the progress and the verdicts."""

    scenario: str = "paper"
    grid: int | None = None
    horizons: tuple[int, ...] | None = None
    verbose: bool = True


def reproduce(out: Path, options: ReproduceOptions | None = None, **fields: Any) -> dict[str, Any]:
    """The paper's simulation and claims into ``out`` (figures, ``summary.json``, ``claims.json``);
    returns the summary with ``all_claims_hold`` and the wall time.  ``options`` (or
    :class:`ReproduceOptions` fields as keywords) say how."""
    opts = options_with(ReproduceOptions, options, fields)
    t0 = time.perf_counter()
    out = Path(out)
    sc = load_scenario(opts.scenario)
    grid = 13 if opts.grid is None else int(opts.grid)
    horizons = list(range(4, 31, 2)) if opts.horizons is None else list(opts.horizons)
    say = print if opts.verbose else (lambda *a, **k: None)
    say(f"dfmpc reproduce: scenario '{sc.name}', N = {sc.N}, output {out}")

    sol0 = DFMPC(sc).solve(sc.x0, sc.o0, 0)
    ol0 = OpenLoopRobustMPC(sc).solve(sc.x0, sc.o0, 0)
    steps = sc.config.episode_steps
    if steps < 6:  # Fig. 2c shows the constraint sets at k = 5
        raise ValidationError("episode_steps", "at least 6 steps (Fig. 2c is at k = 5)", steps)
    runs = {w: closed_loop(sc, w, steps) for w in ("A", "B")}
    oA5, oB5 = runs["A"]["o"][5], runs["B"]["o"][5]
    sets_disjoint = disjoint(sc, oA5, oB5)
    say("  closed loops done; computing the feasible regions ...")
    region = feasible_region(sc, grid)
    sizes = problem_sizes(horizons)
    figures = _figures(sc, runs, region, sizes, out)

    summary = {
        "feasible_k0": bool(sol0.feasible),
        "open_loop_feasible_k0": bool(ol0.feasible),
        "objective_k0": float(sol0.objective),
        "u0_k0": float(np.asarray(sol0.u0).ravel()[0]),
        "constraint_sets_k5_disjoint": bool(sets_disjoint),
        "closed_loop": {w: runs[w]["run"] for w in ("A", "B")},
        "feasible_region_area": region["area"],
        "figures": figures,
    }
    _write_json(out / "summary.json", summary)
    claims = _claims(summary, runs, region, sizes)
    wall = time.perf_counter() - t0
    claims_out = {
        "claims": [{"claim": c, "holds": bool(h)} for c, h in claims],
        "all_claims_hold": all(h for _, h in claims),
        "wall_time_s": wall,
        "grid": grid,
        "objective_k0": summary["objective_k0"],
        "problem_sizes": sizes["rows"],
        "size_fits": sizes["fits"],
    }
    _write_json(out / "claims.json", claims_out)
    say(f"  J*(k=0) = {summary['objective_k0']:.3f}, u0 = {summary['u0_k0']:.4f} m/s^2")
    say("  feasible-region areas [m·m/s]: " + ", ".join(f"{k} {v:.1f}" for k, v in region["area"].items()))
    for text, holds in claims:
        say(f"  [{'holds' if holds else 'FAILS'}] {text}")
    say(
        f"{'All claims hold' if claims_out['all_claims_hold'] else 'Some claims fail'} ({wall:.0f} s); "
        f"figures and summary.json in {out}"
    )
    return {**summary, "all_claims_hold": claims_out["all_claims_hold"], "wall_time_s": wall}


def _figures(sc: Scenario, runs: dict[str, Any], region: dict[str, Any], sizes: dict[str, Any], out: Path) -> list[str]:
    """Draw the figures into ``out`` (each written atomically); their file names."""
    oA5, oB5 = runs["A"]["o"][5], runs["B"]["o"][5]
    figures = {
        "fig2a_closed_loop_A.png": lambda p: fig_closed_loop(sc, runs["A"], "A", p),
        "fig2b_closed_loop_B.png": lambda p: fig_closed_loop(sc, runs["B"], "B", p),
        "fig2c_constraint_sets_k5.png": lambda p: fig_sets_k5(sc, oA5, oB5, p),
        "fig2d_positions_B.png": lambda p: fig_positions(runs["B"], p, "B"),
        "feasible_regions.png": lambda p: fig_feasible(region, p),
        "problem_size.png": lambda p: fig_sizes(sizes, p),
    }
    for name, draw in figures.items():
        write_atomic(out / name, draw)
    return list(figures)


def _claims(
    summary: dict[str, Any], runs: dict[str, Any], region: dict[str, Any], sizes: dict[str, Any]
) -> list[tuple[str, bool]]:
    """The paper's claims and whether each holds in this reproduction."""
    ol_region = region["feasible"]["open_loop_rmpc"]
    df_region = region["feasible"]["dfmpc"]
    aux_exp = sizes["fits"]["multipliers"]["exponent"]
    loops = [runs[w]["run"] for w in "AB"]
    return [
        ("DFMPC OCP feasible at k = 0 from the paper's initial state", summary["feasible_k0"]),
        ("open-loop robust MPC (K = 0) infeasible at k = 0", not summary["open_loop_feasible_k0"]),
        ("X(5) of environments A and B do not intersect (Fig. 2c)", summary["constraint_sets_k5_disjoint"]),
        ("closed loop A and B: OCP solved at every step (Prop. 2)", all(r["solved_every_step"] for r in loops)),
        (
            "closed loop A and B: shifted candidate feasible at every step (Prop. 2)",
            all(r["candidate_feasible_every_step"] for r in loops),
        ),
        ("closed loop A and B: no constraint violated", all(r["max_violation"] <= 1e-6 for r in loops)),
        (
            "closed loop A and B: converges to the origin (Prop. 3)",
            all(r["final_state_norm"] <= 1e-2 for r in loops),
        ),
        (
            "DFMPC feasible wherever open-loop robust MPC is, on a larger region",
            bool(np.all(df_region[ol_region])) and region["area"]["dfmpc"] > region["area"]["open_loop_rmpc"],
        ),
        (f"auxiliary variables grow quadratically in N (fitted exponent {aux_exp:.2f})", 1.7 <= aux_exp <= 2.3),
    ]


_write_json = write_json
