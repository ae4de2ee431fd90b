"""The figures of an evaluation (``failure_rates.png``, ``costs.png``, ``solve_times.png``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ..agents.specs import LEARNED
from ..core.files import write_atomic


def plot_results(out: Path, rows: list[dict[str, Any]], records: list[dict[str, Any]]) -> None:
    """``failure_rates.png`` (failing episodes per controller and driver), ``costs.png`` (stage cost per
    episode) and ``solve_times.png`` (solve time per step) in ``out``."""
    import matplotlib

    matplotlib.use("Agg")
    controllers = list(dict.fromkeys(r["controller"] for r in rows))
    drivers = list(dict.fromkeys(r["driver"] for r in rows))
    _plot_failure_rates(out / "failure_rates.png", rows, controllers, drivers)
    _plot_costs(out / "costs.png", records, controllers, drivers)
    _plot_solve_times(out / "solve_times.png", records, controllers)


def _plot_failure_rates(path: Path, rows: list[dict[str, Any]], controllers: list[str], drivers: list[str]) -> None:
    import matplotlib.pyplot as plt

    colors = plt.get_cmap("tab10")
    fig, ax = plt.subplots(figsize=(max(6, 1.1 * len(controllers) * len(drivers) / 2), 3.8))
    width = 0.8 / max(1, len(drivers))
    for j, d in enumerate(drivers):
        xs, ys, lo, hi = [], [], [], []
        for i, c in enumerate(controllers):
            r = next(r for r in rows if r["controller"] == c and r["driver"] == d)
            if r["episodes"] == 0:
                continue
            xs.append(i + (j - (len(drivers) - 1) / 2) * width)
            ys.append(r["failure_rate_episodes"])
            lo.append(r["failure_rate_episodes"] - r["failure_rate_episodes_ci_low"])
            hi.append(r["failure_rate_episodes_ci_high"] - r["failure_rate_episodes"])
        ax.bar(xs, ys, width=width, yerr=[lo, hi], capsize=2, color=colors(j), label=d)
    ax.set_xticks(range(len(controllers)))
    ax.set_xticklabels([_label(c) for c in controllers], rotation=30, ha="right", fontsize=8)
    ax.set_ylabel("failing episodes\n(95 % Wilson CI)")
    ax.set_ylim(0, 1.05)
    ax.legend(title="driver", fontsize=7)
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)


def _plot_costs(path: Path, records: list[dict[str, Any]], controllers: list[str], drivers: list[str]) -> None:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(max(6, 0.9 * len(controllers)), 3.6))
    data = [
        [r["stage_cost"] for r in records if r["controller"] == c and r.get("applicable", True) and "stage_cost" in r]
        for c in controllers
    ]
    ax.boxplot([d if d else [np.nan] for d in data], showfliers=False)
    ax.set_xticks(range(1, len(controllers) + 1))
    ax.set_xticklabels([_label(c) for c in controllers], rotation=30, ha="right", fontsize=8)
    ax.set_ylabel("closed-loop stage cost  sum l(x_k, u_k)")
    ax.set_yscale("log")
    ax.set_title(f"per episode, all drivers pooled ({', '.join(drivers)})", fontsize=9)
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)


def _plot_solve_times(path: Path, records: list[dict[str, Any]], controllers: list[str]) -> None:
    import matplotlib.pyplot as plt

    colors = plt.get_cmap("tab10")
    fig, ax = plt.subplots(figsize=(6, 3.6))
    for i, c in enumerate(controllers):
        t = np.concatenate(
            [np.asarray(r.get("solve_times", []), float) for r in records if r["controller"] == c] or [np.zeros(0)]
        )
        if t.size:
            ax.hist(
                t * 1e3, bins=np.logspace(-1, 4, 60).tolist(), histtype="step", color=colors(i % 10), label=_label(c)
            )
    ax.set_xscale("log")
    ax.set_xlabel("solve time per step [ms]")
    ax.set_ylabel("steps")
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7)
    else:  # no controller of this evaluation solves anything (random, brake, agents without the shield)
        ax.text(0.5, 0.5, "no solver ran", transform=ax.transAxes, ha="center", va="center")
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)


def _label(controller: str) -> str:
    """A short plot label: ``ppo:runs/ppo_shield/model.zip+shield`` -> ``ppo:ppo_shield+shield``."""
    head, sep, rest = controller.partition(":")
    if not sep or head not in LEARNED:
        return controller
    path, plus, shield = rest.partition("+")
    p = Path(path)
    name = p.parent.name if p.stem == "model" and p.parent.name else p.stem
    return f"{head}:{name}{plus}{shield}"


def _save(fig: Any, path: Path) -> None:
    write_atomic(path, lambda tmp: fig.savefig(tmp, dpi=130, bbox_inches="tight"))
